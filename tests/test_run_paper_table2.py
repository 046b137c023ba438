"""`cmmvib run scenarios/paper_table2.yaml` reproduces the paper's "without control" row,
and the tables it writes agree with the metrics recomputed from its log."""

import json
import pathlib

import numpy as np
import pytest
from click.testing import CliRunner

from cmmvib.cli.main import cli
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.metrics import EVENT_LABELS

SCENARIOS = pathlib.Path(__file__).resolve().parents[1] / "scenarios"
#: Shi & Ni, Table 2, "Without control": J(s) at start(+X), stop(+X), start(-X), stop(-X).
PAPER_WITHOUT_CONTROL = dict(zip(EVENT_LABELS, (37.9, 31.1, 25.6, 33.6)))


@pytest.fixture(scope="module")
def nominal_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    result = CliRunner().invoke(cli, ["run", str(SCENARIOS / "paper_table2.yaml"), "--out", str(out),
                                      "--case", "none"])
    assert result.exit_code == 0, result.output
    return out, result.output


def test_without_control_row_within_20_percent_of_the_paper(nominal_run):
    out, _ = nominal_run
    table = json.loads((out / "j_table.json").read_text())
    j = table["cases"][0]["j"]
    deviations = {label: (j[label] - PAPER_WITHOUT_CONTROL[label]) / PAPER_WITHOUT_CONTROL[label]
                  for label in EVENT_LABELS}
    assert all(abs(d) <= 0.20 for d in deviations.values()), (
        f"J(s) {j} deviates from the paper by {deviations}")


def test_table_is_printed_and_matches_an_independent_recomputation(nominal_run):
    out, output = nominal_run
    table = json.loads((out / "j_table.json").read_text())
    assert table["columns"] == list(EVENT_LABELS)
    md = (out / "j_table.md").read_text()
    assert "| none |" in md and "start(+X)" in output
    log = read_log(out / "none.mcap")
    assert log.complete
    # Recompute J(s) by hand from the logged A/D measurement and the motion events.
    t, y = log.signal("controller.measurement")
    events = log.metadata["cmmvib.run"]["motion_events"]
    baseline = y[t < events[0]["time_s"]].mean()
    by_label = {}
    for event, logged in zip(events, table["cases"][0]["events"]):
        first = next(i for i, ti in enumerate(t) if ti >= event["time_s"] - 1e-9)
        expected = float(((y[first:first + 256] - baseline) ** 2).sum())
        assert logged["label"] == event["label"]
        assert logged["j"] == pytest.approx(expected, rel=1e-12)
        by_label.setdefault(event["label"], []).append(expected)
    for label, values in by_label.items():  # three cycles: the mean and the last one
        assert table["cases"][0]["j"][label] == pytest.approx(np.mean(values), rel=1e-12)
        assert table["cases"][0]["j_last_cycle"][label] == pytest.approx(values[-1], rel=1e-12)
        assert len(values) == 3
    # Peak-to-peak by hand too: max - min from the event up to the next one (docs/metrics.md).
    starts = [event["time_s"] - 1e-9 for event in events] + [np.inf]
    for (begin, end), logged in zip(zip(starts, starts[1:]), table["cases"][0]["events"]):
        window = y[(t >= begin) & (t < end)]
        assert logged["peak_to_peak_v"] == pytest.approx(float(np.ptp(window)), rel=1e-12)
    # Travel per move is what the velocity command asks for (plant.md anchor 4): within 1 %.
    for move in table["cases"][0]["moves"]:
        assert abs(move["travel_error_percent"]) < 1.0
        assert move["commanded_travel_m"] == pytest.approx(0.1 * 3.0 * move["direction"])  # 0.1 m/s for 3 s
