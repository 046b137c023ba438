"""`cmmvib identify` reads a real run's MCAP log as it reads the same data from CSV."""

import csv
import json

from click.testing import CliRunner

from cmmvib.cli.main import cli
from cmmvib.cosim.logreader import read_log


def test_identify_from_a_run_log_equals_identify_from_the_same_data_as_csv(tmp_path):
    runner = CliRunner()
    out = tmp_path / "run"
    done = runner.invoke(cli, ["run", "--out", str(out), "--set", "motion.cycles=1"])
    assert done.exit_code == 0, done.output
    log_path = out / "none.mcap"
    log = read_log(log_path)
    t, u = log.signal("controller.velocity_command")
    _, y = log.signal("controller.measurement")
    csv_path = tmp_path / "data.csv"
    with open(csv_path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["time", "velocity_command", "accelerometer"])
        for row in zip(t, u, y):
            writer.writerow([repr(float(v)) for v in row])
    from_mcap = runner.invoke(cli, ["identify", str(log_path), "--input", "controller.velocity_command",
                                    "--output", "controller.measurement", "--json"])
    from_csv = runner.invoke(cli, ["identify", str(csv_path), "--json"])
    assert from_mcap.exit_code == 0, from_mcap.output
    assert from_csv.exit_code == 0, from_csv.output
    a, b = json.loads(from_mcap.output), json.loads(from_csv.output)
    assert a["final_order"] == b["final_order"]
    assert a["order_changes"] == b["order_changes"]
    for ma, mb in zip(a["models"], b["models"]):
        assert ma["a"] == mb["a"] and ma["b"] == mb["b"]
    # the run moved the arm: the identified order-2 model is not the zero model
    assert any(abs(x) > 1e-3 for x in a["models"][1]["a"])
