"""The measured data against the model: a data problem is refused before any fit
(``calibrate/loop.py``)."""

import numpy as np
import pytest
from click.testing import CliRunner

from cmmvib.calibrate.data import read_measured_data
from cmmvib.calibrate.loop import calibrate
from cmmvib.cosim.errors import DataError
from cmmvib.cosim.scenario import load_scenario
from support.measured_data import STEP_S, measure, write_csv, write_scenario


def test_an_inverted_accelerometer_is_refused_with_its_column_and_exit_code_2(tmp_path, monkeypatch):
    """accel = -y: the best gain on the model's output is -1, which the sensor-gain candidate
    (1 + gain_error > 0) cannot be; it used to end in a ValueError traceback from _fit_gain."""
    import cmmvib.calibrate.loop as loop
    from cmmvib.cli.main import cli

    t, u, y, _ = measure()
    path = write_csv(tmp_path / "flip.csv", t, u, -y, columns=("time", "command", "acc_v"))
    scenario_path = write_scenario(tmp_path / "model.yaml")
    monkeypatch.setattr(loop, "fit_candidate", lambda *a, **k: pytest.fail("a candidate was fitted"))
    with pytest.raises(DataError, match="moves opposite to the model's") as info:
        calibrate(load_scenario(scenario_path), read_measured_data(path, STEP_S, {"accel": "acc_v"}))
    assert info.value.column == "acc_v"
    # the gain it names, against a least-squares slope computed here from a replay
    from cmmvib.calibrate.replay import replay

    simulated = replay(load_scenario(scenario_path), u).accel
    x = simulated - simulated.mean()
    slope = np.dot(x, -y - np.mean(-y)) / np.dot(x, x)
    assert slope == pytest.approx(-1.0, abs=0.02)
    assert f"best gain on the model's output is {slope:.2f}" in str(info.value)
    result = CliRunner().invoke(cli, ["calibrate", str(path), "--scenario", str(scenario_path),
                                      "--accel-column", "acc_v", "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert "column 'acc_v'" in result.output and "inverted" in result.output
    assert "Traceback" not in result.output


def test_the_gain_candidate_never_raises_on_a_gain_below_minus_one(tmp_path, monkeypatch):
    """Past the sign check (turned off here), the candidate says why it has no fit."""
    import cmmvib.calibrate.loop as loop

    t, u, y, _ = measure()
    data = read_measured_data(write_csv(tmp_path / "flip.csv", t, u, -y), STEP_S)
    monkeypatch.setattr(loop, "INVERTED_GAIN", -np.inf)
    result = calibrate(load_scenario(write_scenario(tmp_path / "model.yaml")), data,
                       candidates=("sensor_gain",))
    assert result.effects == []
    gain = [r for r in result.rounds if r.name == "sensor_gain"]
    assert len(gain) == 1 and gain[0].note.startswith("not fitted: the best gain is -1")
