"""``cmmvib identify``: JSON, plot, bad data (CliRunner and the installed console script)."""

import json
import pathlib
import shutil
import subprocess

import numpy as np
import pytest
from click.testing import CliRunner

from cmmvib.cli.identify import identify
from cmmvib.cosim.errors import DataError
from cmmvib.ident.data import read_signals
from cmmvib.ident.series import identify_series
from cmmvib.ident.settings import IdentifierSettings


def _write(path, count=900, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(count)
    y = np.zeros(count)
    for t in range(2, count):
        y[t] = 1.84 * y[t - 1] - 0.94 * y[t - 2] + 0.5 * u[t - 1] - 0.5 * u[t - 2] + 0.01 * rng.standard_normal()
    time = np.arange(count) * 0.0025
    np.savetxt(path, np.column_stack([time, u, y]), delimiter=",",
               header="time,velocity_command,accelerometer", comments="")
    return time, u, y


def _main():
    from cmmvib.cli.main import cli

    return cli


def test_json_matches_the_library_and_the_two_step_error_is_recomputed(tmp_path):
    data = tmp_path / "run.csv"
    time, u, y = _write(data)
    result = CliRunner().invoke(identify, [str(data), "--json", "--max-order", "4"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    assert set(document) == {"final_order", "models", "order_changes", "two_step_nrmse"}
    series = identify_series(time, y, u, IdentifierSettings(max_order=4))
    assert document == json.loads(json.dumps(series.as_dict()))
    assert [model["order"] for model in document["models"]] == [1, 2, 3, 4]
    assert all(len(m["a"]) == len(m["b"]) == m["order"] for m in document["models"])
    # Independent two-step prediction from the selected models (numpy dot products).
    errors = []
    for k in range(series.orders.size - 2):
        a, b, mean = series.selected_a[k], series.selected_b[k], series.mean_estimates[k]
        n = a.size
        yc = np.concatenate([np.zeros(n), y - mean])  # padded so that index k+n is y[k]
        up = np.concatenate([np.zeros(n), u])
        one = a @ yc[k + n + 1 - np.arange(1, n + 1)] + b @ up[k + n + 1 - np.arange(1, n + 1)]
        lags_y = np.append(one, yc[k + n + 2 - np.arange(2, n + 1)])
        two = a @ lags_y + b @ up[k + n + 2 - np.arange(1, n + 1)]
        if k + 2 >= 120:
            errors.append(y[k + 2] - (two + mean))
    expected = np.sqrt(np.mean(np.square(errors))) / np.std(y[120:])
    assert document["two_step_nrmse"] == pytest.approx(expected, rel=1e-9)
    assert document["final_order"] == 2  # the simulated process is one mode
    assert document["two_step_nrmse"] < 0.1


def test_plot_is_written(tmp_path):
    data = tmp_path / "run.csv"
    _write(data, count=400)
    figure = tmp_path / "ident.png"
    result = CliRunner().invoke(identify, [str(data), "--plot", str(figure), "--max-order", "3"])
    assert result.exit_code == 0, result.output
    assert figure.stat().st_size > 10_000
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("content, row, column", [
    ("time,velocity_command\n0,1\n", 1, "accelerometer"),
    ("time,velocity_command,accelerometer\n0,1,2\n0.0025,x,3\n0.005,1,1\n", 3, "velocity_command"),
    ("time,velocity_command,accelerometer\n0,1,2\n0.0025,1,3\n0.0025,1,1\n", 4, "time"),
    ("time,velocity_command,accelerometer\n0,1,2\n0.0025,1,nan\n0.005,1,1\n", 3, "accelerometer"),
])
def test_bad_data_names_row_and_column(tmp_path, content, row, column):
    data = tmp_path / "bad.csv"
    data.write_text(content)
    result = CliRunner().invoke(_main(), ["identify", str(data)])
    assert result.exit_code == 2
    assert f"row {row}" in result.output and f"column '{column}'" in result.output
    assert str(data) in result.output


def test_mcap_signals_are_resolved_by_variable_name(tmp_path, monkeypatch):
    from cmmvib.cosim import logreader

    time = np.arange(6) * 0.0025
    log = logreader.LogData(signals={
        "plant.accelerometer": (time, np.arange(6.0)),
        "controller.velocity_command": (time[::2], np.array([1.0, 2.0, 3.0])),
    })
    monkeypatch.setattr(logreader, "read_log", lambda path: log)
    signals = read_signals(tmp_path / "run.mcap", "velocity_command", "accelerometer")
    assert np.array_equal(signals.time_s, time)
    assert np.array_equal(signals.output, np.arange(6.0))
    assert np.array_equal(signals.input, [1.0, 1.0, 2.0, 2.0, 3.0, 3.0])  # zero-order hold


def test_a_runs_log_defaults_to_what_the_controller_sent_and_sampled(tmp_path, monkeypatch):
    """cmmvib's own logs have 'accelerometer' and 'velocity_command' in two slaves each; the
    defaults for a log are the controller's command and its A/D sample, not an ambiguity error."""
    from cmmvib.cosim import logreader

    time = np.arange(6) * 0.0025
    log = logreader.LogData(signals={
        "plant.accelerometer": (time, np.full(6, 9.0)),
        "controller.accelerometer": (time, np.full(6, 8.0)),
        "controller.measurement": (time, np.arange(6.0)),
        "controller.velocity_command": (time, np.arange(6.0) + 1.0),
        "servo.velocity_command": (time, np.full(6, 7.0)),
    })
    monkeypatch.setattr(logreader, "read_log", lambda path: log)
    signals = read_signals(tmp_path / "run.mcap")
    assert (signals.input_name, signals.output_name) == ("controller.velocity_command", "controller.measurement")
    assert np.array_equal(signals.output, np.arange(6.0)) and np.array_equal(signals.input, np.arange(6.0) + 1.0)
    with pytest.raises(DataError, match="ambiguous"):
        read_signals(tmp_path / "run.mcap", "velocity_command", "accelerometer")


def test_a_log_whose_input_channel_has_no_samples_names_the_column(tmp_path, monkeypatch):
    """A channel without messages (a log cut short, or a slave that logged nothing): the
    error names the file and the input column; it was an IndexError traceback."""
    from cmmvib.cosim import logreader

    time = np.arange(6) * 0.0025
    log = logreader.LogData(signals={
        "controller.measurement": (time, np.arange(6.0)),
        "controller.velocity_command": (np.zeros(0), np.zeros(0)),
    })
    monkeypatch.setattr(logreader, "read_log", lambda path: log)
    path = tmp_path / "run.mcap"
    path.write_bytes(b"")  # (read_log is replaced: the content is not read)
    with pytest.raises(DataError, match="no samples of 'controller.velocity_command'") as error:
        read_signals(path)
    assert error.value.column == "controller.velocity_command"
    result = CliRunner().invoke(_main(), ["identify", str(path)])
    assert result.exit_code == 2 and not isinstance(result.exception, IndexError)
    assert str(path) in result.output and "column 'controller.velocity_command'" in result.output
    assert "0 .. 0.0125 s" in result.output
    log.signals["controller.measurement"] = (time[:2], np.arange(2.0))  # too short an output
    with pytest.raises(DataError, match="only 2 samples of 'controller.measurement'; need at "
                                        "least 3") as error:
        read_signals(path)
    assert error.value.column == "controller.measurement"


def test_a_log_without_signals_or_with_a_nan_sample_is_named_plainly(tmp_path, monkeypatch):
    """A log without any signal said 'it has: ' and stopped; a NaN sample was shown as
    'value np.float64(nan)'."""
    from cmmvib.cosim import logreader

    time = np.arange(6) * 0.0025
    log = logreader.LogData(signals={})
    monkeypatch.setattr(logreader, "read_log", lambda path: log)
    path = tmp_path / "run.mcap"
    with pytest.raises(DataError) as error:
        read_signals(path)
    assert str(error.value) == (f"{path}, column 'controller.measurement': the log has no signal "
                                "'controller.measurement', nor any other")
    log.signals.update({"controller.measurement": (time, np.array([0, 1, np.nan, 2, 3, 4.0])),
                        "controller.velocity_command": (time, np.zeros(6))})
    with pytest.raises(DataError) as error:
        read_signals(path)
    assert str(error.value) == (f"{path}, row 2, column 'controller.measurement': value nan is not "
                                "finite (message sample 2)")


def test_an_input_that_ends_before_the_output_is_refused_not_held(tmp_path, monkeypatch):
    """In a log cut short each slave's channel ends at another time. The zero-order hold held
    the input's last value over the rest of the output (2399 samples of a cut run's 4 kHz
    accelerometer were identified against an invented constant command); now that is refused,
    naming the input column and both ends. An input that ends within one of its own
    intervals of the output (a 400 Hz command and a 4 kHz output of a complete run) is held."""
    from cmmvib.cosim import logreader

    output_time = np.arange(600) * 0.00025
    log = logreader.LogData(signals={
        "plant.accelerometer": (output_time, np.sin(np.arange(600.0))),
        "controller.velocity_command": (np.arange(60) * 0.0025, np.arange(60.0)),  # to 0.1475 s
    })
    monkeypatch.setattr(logreader, "read_log", lambda path: log)
    path = tmp_path / "run.mcap"
    signals = read_signals(path, "controller.velocity_command", "plant.accelerometer")
    assert np.array_equal(signals.input, np.repeat(np.arange(60.0), 10))  # ends together
    log.signals["controller.velocity_command"] = (np.arange(40) * 0.0025, np.arange(40.0))
    with pytest.raises(DataError, match=r"'controller.velocity_command' ends at 0.0975 s, before "
                                        r"'plant.accelerometer' \(0.14975 s\): the input of its "
                                        r"last 200 samples is unknown") as error:
        read_signals(path, "controller.velocity_command", "plant.accelerometer")
    assert error.value.column == "controller.velocity_command" and error.value.file == str(path)


def test_a_figure_that_cannot_be_written_is_named(tmp_path):
    data = tmp_path / "run.csv"
    _write(data, count=300)
    blocker = tmp_path / "afile"
    blocker.write_text("")
    result = CliRunner().invoke(_main(), ["identify", str(data), "--max-order", "2", "--plot",
                                          str(blocker / "f.png")])
    assert result.exit_code == 2 and not isinstance(result.exception, OSError)
    assert f"cannot write '{blocker / 'f.png'}' (the figure)" in result.output


def test_a_figure_format_matplotlib_cannot_write_is_refused_before_the_run(tmp_path, monkeypatch):
    data = tmp_path / "run.csv"
    _write(data, count=300)
    import cmmvib.cli.identify as module

    monkeypatch.setattr(module, "identify_series", lambda *a, **k: pytest.fail("identified"))
    for name in ("id.xyz", "id.pgf"):  # (pgf: matplotlib lists it, but it needs LaTeX)
        result = CliRunner().invoke(_main(), ["identify", str(data), "--plot", str(tmp_path / name)])
        assert result.exit_code == 2
        assert "'--plot'" in result.output and name in result.output and ".png" in result.output


def test_a_gap_in_the_samples_is_refused_with_its_row(tmp_path):
    """The ARX models are per sample: 100 rows missing (0.25 s) would misplace every lag."""
    data = tmp_path / "run.csv"
    _write(data, count=1500)
    lines = data.read_text().splitlines()
    (tmp_path / "gap.csv").write_text("\n".join(lines[:1001] + lines[1101:]) + "\n")
    result = CliRunner().invoke(_main(), ["identify", str(tmp_path / "gap.csv")])
    assert result.exit_code == 2
    # rows 2.. hold samples 0..; the gap is after sample 999, before the next row (1002)
    assert "row 1002" in result.output and "column 'time'" in result.output
    assert "0.2525 s" in result.output and "0.0025 s (400 Hz)" in result.output
    # a blank line (skipped) before the gap moves the row the message names with it
    (tmp_path / "gap.csv").write_text("\n".join(lines[:11] + [""] + lines[11:1001] + lines[1101:]) + "\n")
    result = CliRunner().invoke(_main(), ["identify", str(tmp_path / "gap.csv")])
    assert result.exit_code == 2 and "row 1003" in result.output
    assert (tmp_path / "gap.csv").read_text().splitlines()[1003 - 1].startswith("2.75")
    # Unix-epoch time stamps: the gap's times are given from the first sample (2.4975 ->
    # 2.75 s), not as 1.7e+09 -> 1.7e+09 s
    header, *rows = lines
    epoch = [f"{1.7e9 + float(row.split(',', 1)[0]):.6f}," + row.split(",", 1)[1] for row in rows]
    (tmp_path / "gap.csv").write_text("\n".join([header] + epoch[:1000] + epoch[1100:]) + "\n")
    result = CliRunner().invoke(_main(), ["identify", str(tmp_path / "gap.csv")])
    assert result.exit_code == 2 and "row 1002" in result.output
    assert "(time 2.4975 -> 2.75 s from the first sample)" in result.output
    assert "1.7e+09" not in result.output


def test_another_time_column_a_bom_and_the_rate_in_the_output(tmp_path):
    """``--time`` names the time column; a spreadsheet's UTF-8 byte-order mark is not part of
    the first column's name; the text output states the rate it read (the times are s)."""
    data = tmp_path / "run.csv"
    time, u, y = _write(data, count=400)
    text = data.read_text().replace("time,", "t_s,", 1)
    (tmp_path / "t.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())
    result = CliRunner().invoke(_main(), ["identify", str(tmp_path / "t.csv"), "--time", "t_s",
                                          "--max-order", "3", "--json"])
    assert result.exit_code == 0, result.output
    expected = identify_series(time, y, u, IdentifierSettings(max_order=3))
    assert json.loads(result.output) == json.loads(json.dumps(expected.as_dict()))
    result = CliRunner().invoke(_main(), ["identify", str(tmp_path / "t.csv"), "--max-order", "3"])
    assert result.exit_code == 2 and "column 'time'" in result.output and "--time" in result.output
    data.write_bytes(b"\xef\xbb\xbf" + data.read_bytes())
    result = CliRunner().invoke(_main(), ["identify", str(data), "--max-order", "3"])
    assert result.exit_code == 0, result.output
    assert "400 samples at 400 Hz" in result.output


def test_installed_console_script(tmp_path):
    executable = shutil.which("cmmvib")
    assert executable is not None, "the cmmvib console script is not installed"
    data = tmp_path / "run.csv"
    _write(data, count=500)
    done = subprocess.run([executable, "identify", str(data), "--json", "--max-order", "3"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["final_order"] in (1, 2, 3)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,velocity_command\n0,1\n")
    done = subprocess.run([executable, "identify", str(bad)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "column 'accelerometer'" in done.stderr


@pytest.mark.parametrize("content, message", [
    ("time,velocity_command,accelerometer\n0,1,2\n0.0025,1,3 caf\xe9\n".encode("latin-1"),
     "not UTF-8 text: byte 0xe9 at line 3, column 15; save the file as UTF-8"),
    ("time,velocity_command,accelerometer\n0,1,2\n".encode("utf-16"), "the file is UTF-16 text, not UTF-8"),
    (b"\x89MCAP0\r\n" + bytes(100), "this is an MCAP log, read as CSV because its name does not end in .mcap"),
])
def test_a_file_that_is_not_utf8_text_is_named(tmp_path, content, message):
    data = tmp_path / "measured.dat"
    data.write_bytes(content)
    scenario = pathlib.Path(__file__).resolve().parents[1] / "scenarios" / "paper_table2.yaml"
    for command in (["identify", str(data)],
                    ["calibrate", str(data), "--scenario", str(scenario), "--out", str(tmp_path / "out")]):
        result = CliRunner().invoke(_main(), command)
        assert result.exit_code == 2, (command, result.output)
        assert message in result.output and str(data) in result.output
        assert "Traceback" not in result.output

@pytest.mark.parametrize("content", [b"", b"\x89MCAP0\r\n", b"\x89MCAP0\r\n" + bytes(32)])
def test_an_empty_or_headless_mcap_log_says_what_is_wrong(tmp_path, content):
    """An empty .mcap, or one cut before its first channel: mcap's EndOfFile has no message,
    and the error ended in 'not a readable MCAP file: ' with nothing after it (or, for 32
    zero bytes after the magic, in struct's 'unpack requires a buffer of 8 bytes')."""
    log = tmp_path / "run.mcap"
    log.write_bytes(content)
    result = CliRunner().invoke(_main(), ["identify", str(log)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert (f"{log}: not a readable MCAP file: no channel in its {len(content)} bytes (empty, "
            "cut short or not an MCAP log") in result.output
    assert "); give a log written by cmmvib run" in result.output



def test_a_setting_the_identifier_refuses_names_the_option(tmp_path):
    data = tmp_path / "id.csv"
    _write(data)
    result = CliRunner().invoke(_main(), ["identify", str(data), "--window", "10"])
    assert result.exit_code == 2
    assert "Invalid value for '--window': must exceed 2 * --max-order + 1 = 17" in result.output
    assert "IdentifierSettings" not in result.output


def _true_arx(u, a, b, noise, rng):
    y = np.zeros(u.size)
    for t in range(len(a), u.size):
        y[t] = sum(a[i] * y[t - 1 - i] + b[i] * u[t - 1 - i] for i in range(len(a))) \
            + noise * rng.standard_normal()
    return y


def _batch_arx(y, u, order):
    """Batch least squares of ARX(order, order - 1) and the parameters' standard errors."""
    start = order
    rows = np.array([[y[t - 1 - i] for i in range(order)] + [u[t - 1 - i] for i in range(order)]
                     for t in range(start, y.size)])
    theta, *_ = np.linalg.lstsq(rows, y[start:], rcond=None)
    residual = y[start:] - rows @ theta
    variance = residual @ residual / (rows.shape[0] - rows.shape[1])
    return theta, np.sqrt(np.diag(variance * np.linalg.inv(rows.T @ rows)))


@pytest.mark.parametrize("kind", ["accelerometer", "static_gain"])
def test_identify_recovers_a_known_process(tmp_path, kind):
    """What `cmmvib identify` prints against the true process and batch least squares.

    ``accelerometer``: one mode with a zero at z = 1 (no static gain, as the CMM's
    velocity-to-acceleration path) and a 0.3 V sensor offset, the default mean removal.
    ``static_gain``: an ARX(2, 1) with DC gain 7.5 driven by an input of mean 1, with
    ``--no-mean-removal`` (eq. 11 takes the mean of y for an offset, which it is not here:
    the default then gives order 7 and an order-2 b of [0.56, -0.10]; docs/identification.md).
    Forgetting 1, so that the on-line estimate is the batch one (up to the prior)."""
    rng = np.random.default_rng(12)
    count = 5000
    if kind == "accelerometer":
        a, b, offset, options = [1.84, -0.94], [0.5, -0.5], 0.3, []
        u = rng.standard_normal(count)
    else:
        a, b, offset, options = [1.5, -0.7], [1.0, 0.5], 0.0, ["--no-mean-removal"]
        u = 1.0 + rng.standard_normal(count)
    y = _true_arx(u, a, b, 0.1, rng)
    data = tmp_path / "run.csv"
    np.savetxt(data, np.column_stack([np.arange(count) * 0.0025, u, y + offset]), delimiter=",",
               header="time,velocity_command,accelerometer", comments="")
    result = CliRunner().invoke(identify, [str(data), "--json", "--forgetting", "1.0", *options])
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    assert document["final_order"] == 2
    model = next(m for m in document["models"] if m["order"] == 2)
    identified = np.array(model["a"] + model["b"])
    theta, se = _batch_arx(y, u, 2)
    assert np.all(np.abs(identified - np.array(a + b)) < 5 * se)  # the truth, statistically
    assert np.all(np.abs(identified - theta) < 0.5 * se)  # and the batch fit, closely


def test_a_frozen_estimation_is_said_with_its_count(tmp_path):
    """Signals of 1e-6 V: the identifiability check (D below the covariance limit of 1e10,
    which is in data units) refused most updates, and the models printed, fitted to the
    other samples, came without a word of it (order 4 where the process has 2, two-step
    NRMSE 0.61). Now a note gives the count; with --json it goes to stderr and the JSON is
    unchanged. Data that never freeze print no note."""
    time, u, y = _write(tmp_path / "run.csv", count=4000)
    small = tmp_path / "small.csv"
    np.savetxt(small, np.column_stack([time, 1e-6 * u, 1e-6 * y]), delimiter=",",
               header="time,velocity_command,accelerometer", comments="")
    expected = identify_series(time, 1e-6 * y, 1e-6 * u, IdentifierSettings(max_order=4))
    frozen = int(np.count_nonzero(expected.frozen))
    assert frozen > 1000
    result = CliRunner().invoke(identify, [str(small), "--max-order", "4"])
    assert result.exit_code == 0, result.output
    assert (f"note: the identifiability check froze the estimation at {frozen} of 4000 samples "
            f"({100 * frozen / 4000:.3g} %)") in result.stdout
    assert "covariance limit 1e+10 (rms y = " in result.stdout
    result = CliRunner().invoke(identify, [str(small), "--max-order", "4", "--json"])
    assert result.exit_code == 0
    assert json.loads(result.stdout) == json.loads(json.dumps(expected.as_dict()))
    assert f"froze the estimation at {frozen} of 4000 samples" in result.stderr
    result = CliRunner().invoke(identify, [str(tmp_path / "run.csv"), "--max-order", "4"])
    assert result.exit_code == 0 and "froze the estimation" not in result.output
