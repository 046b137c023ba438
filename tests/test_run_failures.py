"""A run that fails midway leaves a finalised, readable MCAP and exits non-zero clearly."""

import pytest
from click.testing import CliRunner
from support.thirdparty import fmu_without_binaries

from cmmvib.cli.main import cli
from cmmvib.cosim.cases import PassThrough, register_case
from cmmvib.cosim.logreader import read_log

SMALL = """\
schema_version: 1
name: small
timing: {initial_rest: 0.25}
motion:
  moves:
    - {direction: +X, command: 2.0, duration: 0.25, dwell: 0.25}
logging: {block_steps: 100}
"""


class Exploding(PassThrough):
    """Raises ``error`` in its step at ``at_s``."""

    def __init__(self, name, context, at_s, error):
        super().__init__(name, context)
        self.at_ns, self.error = int(at_s * 1e9), error

    def update(self, sample, command_v):
        if sample.time_ns >= self.at_ns:
            raise self.error


class InterruptedEarly(PassThrough):
    """Ctrl-C while its command at ``at_s`` is computed: before any slave is logged at ``at_s``."""

    def __init__(self, name, context, at_s):
        super().__init__(name, context)
        self.at_ns = int(round(at_s * 1e9))

    def command(self, sample):
        if sample.time_ns >= self.at_ns:
            raise KeyboardInterrupt
        return super().command(sample)


class NotStarting(PassThrough):
    """Its start() cannot read a file it needs."""

    def start(self):
        raise FileNotFoundError(2, "No such file or directory", "gains.csv")


register_case("test_exploding", lambda name, p, c: Exploding(name, c, p["at"], RuntimeError("boom")))
register_case("test_not_starting", lambda name, p, c: NotStarting(name, c))
register_case("test_interrupted", lambda name, p, c: Exploding(name, c, p["at"], KeyboardInterrupt()))
register_case("test_interrupted_early", lambda name, p, c: InterruptedEarly(name, c, p["at"]))


def _run(tmp_path, extra):
    path = tmp_path / "s.yaml"
    path.write_text(SMALL + extra)
    out = tmp_path / "out"
    return CliRunner().invoke(cli, ["run", str(path), "--out", str(out)]), out


def _check_log(path, failed_at_s):
    log = read_log(path)
    assert log.complete  # finalised: footer and summary written
    status = log.metadata["cmmvib.status"]
    assert status["status"] == "failed"
    t, speed = log.signal("plant.motor_speed")
    # Everything up to the failure, nothing after it.
    assert t[-1] == pytest.approx(failed_at_s, abs=1e-9)
    assert len(t) == round(failed_at_s / 0.00025) + 1
    return status


def test_fmu_error_status_stops_the_run_with_a_readable_log(tmp_path):
    # arm_extension is limited to [0, 1]: the FMU answers fmi2SetReal with fmi2Error (a
    # bias: an override that far out is refused when the file loads; a bias adds to the
    # value the run has then)
    result, out = _run(tmp_path, "events:\n  - {time: 0.3, variable: plant.arm_extension, "
                                 "action: bias, value: 5.0}\n")
    assert result.exit_code == 4
    message = result.output.strip().splitlines()[-1]
    assert "slave(s) plant failed at t = 0.300000 s" in message
    assert "fmi2SetReal for" in message and "fmi2Error" in message and "arm_extension" in message
    assert "CmmPlant.fmu" in message and str(out / "none.mcap") in message
    status = _check_log(out / "none.mcap", 0.3 - 0.00025)
    assert "FmuError" in status["error"] or "SlaveError" in status["error"]


@pytest.mark.parametrize("variant", ["", "plant: {fmi_version: 3}\n", "plant: {interface: me}\n"])
def test_a_diverging_fmu_is_one_line_on_stderr_without_numpys_warning(tmp_path, variant):
    """The finiteness check's dot product overflows for a value beyond 1e154, which is the
    check failing; numpy's "RuntimeWarning: overflow encountered in dot" and the source line
    came first on stderr (outside pytest, whose filters make warnings errors)."""
    import subprocess
    import sys

    path = tmp_path / "s.yaml"
    path.write_text(SMALL + variant + "events:\n  - {time: 0.3, variable: plant.disturbance_force, action: bias, "
                                      "value: 1e300}\n")
    done = subprocess.run([sys.executable, "-m", "cmmvib.cli.main", "run", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True)
    assert done.returncode == 4
    (line,) = done.stderr.splitlines()
    assert line.startswith("cmmvib: error: case 'none': slave(s) plant failed at t = 0.300000 s") and "1e154" in line


def test_python_slave_exception_stops_the_run_with_a_readable_log(tmp_path):
    result, out = _run(tmp_path, "cases:\n  - {name: bad, type: test_exploding, parameters: {at: 0.4}}\n")
    assert result.exit_code == 4
    assert "slave(s) controller failed at t = 0.400000 s: controller: boom" in result.output
    # The fine slaves were observed at 0.4 s (phase 4) before the controller's step failed.
    _check_log(out / "bad.mcap", 0.4)


def test_a_controller_failing_to_start_is_a_slave_failure_not_an_output_error(tmp_path):
    # before: "cmmvib: error: cannot write 'gains.csv': No such file or directory", exit 2
    result, out = _run(tmp_path, "cases:\n  - {name: bad, type: test_not_starting}\n")
    assert result.exit_code == 4
    assert result.output.splitlines() == [
        "cmmvib: error: case 'bad': slave(s) controller failed at t = 0.000000 s: controller: [Errno 2] No such "
        "file or directory: 'gains.csv'; no log of this run was written (the case failed before its first point)"]
    assert not (out / "bad.mcap").exists()


def test_ctrl_c_keeps_the_log_and_exits_130(tmp_path):
    result, out = _run(tmp_path, "cases:\n  - {name: stop, type: test_interrupted, parameters: {at: 0.2}}\n")
    assert result.exit_code == 130
    assert "case 'stop' interrupted at t = 0.20000 s (the last point logged)" in result.output
    status = _check_log(out / "stop.mcap", 0.2)
    assert status["error"] == ("KeyboardInterrupt: the run was interrupted (Ctrl-C); the log holds every "
                               "point up to then")


def test_the_ctrl_c_message_gives_the_time_of_the_last_point_logged(tmp_path):
    # interrupted at 0.2 s before the point was observed: the log ends a fine step earlier
    result, out = _run(tmp_path, "cases:\n  - {name: stop, type: test_interrupted_early, parameters: {at: 0.2}}\n")
    assert result.exit_code == 130
    log = read_log(out / "stop.mcap")
    last = max(t[-1] for t, _ in log.signals.values())
    assert last == pytest.approx(0.2 - 0.00025, abs=1e-12)
    assert f"case 'stop' interrupted at t = {last:.5f} s (the last point logged)" in result.output


def test_every_case_is_checked_before_the_first_runs(tmp_path):
    """A bad last case is refused before anything runs: no log of the first case is made only
    to be followed by the error."""
    result, out = _run(tmp_path, "cases:\n  - none\n  - {name: a, type: adaptive, parameters: "
                                 "{prediction_horizon: 0}}\n  - {name: b, type: nosuchtype}\n")
    assert result.exit_code == 2 and "key 'cases[1].parameters'" in result.output
    assert not out.exists()
    result, out = _run(tmp_path, "cases:\n  - none\n  - {name: b, type: nosuchtype}\n")
    assert result.exit_code == 2 and "key 'cases[1].type'" in result.output


def test_the_cases_that_finished_keep_their_table_when_a_later_one_fails(tmp_path):
    import json

    result, out = _run(tmp_path, "cases:\n  - none\n  - {name: bad, type: test_exploding, parameters: {at: 0.4}}\n")
    assert result.exit_code == 4
    table = json.loads((out / "j_table.json").read_text())
    assert [c["name"] for c in table["cases"]] == ["none"]
    assert table["cases"][0]["j"] and (out / "bad.mcap").is_file()


def test_ctrl_c_outside_the_stepping_exits_130(tmp_path, monkeypatch):
    import cmmvib.cli.run as run_module

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(run_module, "load_scenario", interrupted)
    result, _ = _run(tmp_path, "")
    assert result.exit_code == 130 and "cmmvib: interrupted" in result.output


def test_ctrl_c_while_the_command_starts_exits_130_without_a_traceback():
    """Ctrl-C in the second the sub-commands' imports (numpy, scipy, fmpy) take, before click
    runs: a KeyboardInterrupt traceback of those imports, exit 1."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import sys

        class Interrupt:  # Ctrl-C as cmmvib.cli.run is imported
            def find_spec(self, name, path=None, target=None):
                if name == "cmmvib.cli.run":
                    raise KeyboardInterrupt

        sys.meta_path.insert(0, Interrupt())
        from cmmvib.cli.main import main
        main()
    """)
    done = subprocess.run([sys.executable, "-c", code, "run", "--help"], capture_output=True, text=True)
    assert (done.returncode, done.stderr, done.stdout) == (130, "cmmvib: interrupted\n", "")


class _FullDisk:
    """The log's file on a disk that holds ``room`` more bytes: a write that does not fit
    raises ENOSPC (and writes nothing), as on a full disk; the rest is the real file's."""

    def __init__(self, file, room):
        self._file, self.room, self.refused = file, room, 0

    def write(self, data):
        import errno

        if len(data) > self.room:
            self.refused += 1
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(data)
        return self._file.write(data)

    def __getattr__(self, name):
        return getattr(self._file, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self._file.close()


def _full_disk(monkeypatch, room, tables=None):
    """Let each log file hold ``room`` bytes (a function of its path, or a number) and,
    with ``tables``, each J(s) table ``tables`` bytes; returns the list of fakes made."""
    from cmmvib.cosim import mcaplog, runner

    made = []

    def opener(room_of):
        def open_on_full_disk(path, mode="r", *args, **kwargs):
            made.append(_FullDisk(open(path, mode, *args, **kwargs), room_of(path)))
            return made[-1]

        return open_on_full_disk

    monkeypatch.setattr(mcaplog, "open", opener(room if callable(room) else lambda path: room), raising=False)
    if tables is not None:
        monkeypatch.setattr(runner, "open", opener(lambda path: tables), raising=False)
    return made


#: A scale or offset on a role keeps the whole run in the master's Python loop.
PYTHON_LOOP = "plant:\n  mapping:\n    carriage_position: {variable: carriage_position, scale: 1.0, offset: 0.5}\n"


@pytest.mark.parametrize("loop, extra", [("C", ""), ("Python", PYTHON_LOOP)])
def test_a_disk_error_while_logging_is_an_output_error_and_keeps_what_was_written(tmp_path, monkeypatch,
                                                                                    loop, extra):
    made = _full_disk(monkeypatch, room=200_000)  # the log of SMALL is about 600 kB
    result, out = _run(tmp_path, extra)
    log_path = out / "none.mcap"
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and "slave(s)" not in result.output
    message = result.output.strip().splitlines()[-1]
    assert message.startswith(f"cmmvib: error: cannot write '{log_path}' (the log of case 'none'): "
                              "No space left on device at t = ")
    failed_at = float(message.split(" at t = ")[1].split(" s")[0])
    assert 0.0 < failed_at < 0.75
    assert (f"; the log in {log_path} holds what was written before, up to its last complete chunk, "
            "without the summary a plain MCAP reader needs (read_log and cmmvib report read it)") in message
    # nothing was written after the first refused write (it would follow a partial record)
    assert made[0].refused == 1
    log = read_log(log_path)
    assert not log.complete
    t, speed = log.signal("plant.motor_speed")
    assert 0.0 < t[-1] < failed_at and len(t) == round(t[-1] / 0.00025) + 1


def _earlier_tables(out):
    """The tables of an earlier run in ``out``; returns their text."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "j_table.json").write_text('{"scenario": "an earlier run"}\n')
    (out / "j_table.md").write_text("# an earlier run\n")
    return {name: (out / name).read_text() for name in ("j_table.json", "j_table.md")}


def test_a_disk_that_fills_during_a_later_case_keeps_its_error_and_leaves_no_truncated_table(tmp_path,
                                                                                           monkeypatch):
    # the first case logs, the second's log fills the disk, and then the table cannot be written
    _full_disk(monkeypatch, lambda path: 10**9 if str(path).endswith("none.mcap") else 100_000, tables=0)
    earlier = _earlier_tables(tmp_path / "out")
    result, out = _run(tmp_path, "cases:\n  - none\n  - {name: second, type: none}\n")
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    message = result.output.strip().splitlines()[-1]
    # the error that ended the run is the one reported, the table's failure added to it
    assert message.startswith(f"cmmvib: error: cannot write '{out / 'second.mcap'}' (the log of case "
                              "'second'): No space left on device at t = ")
    assert (f"; the J(s) table of the case(s) that finished (none) was not written: cannot write "
            f"'{out / 'j_table.json'}' (the J(s) table): No space left on device") in message
    # no table is left truncated, nor a temporary file; the earlier run's tables went when this
    # run started (they are not this run's)
    assert earlier and sorted(p.name for p in out.iterdir()) == ["none.mcap", "second.mcap"]
    assert read_log(out / "none.mcap").metadata["cmmvib.status"]["status"] == "ok"


def test_a_table_that_cannot_be_written_is_an_output_error_naming_it(tmp_path, monkeypatch):
    _full_disk(monkeypatch, 10**9, tables=100)
    earlier = _earlier_tables(tmp_path / "out")
    result, out = _run(tmp_path, "")
    assert result.exit_code == 2, result.output
    assert result.output.strip().splitlines()[-1] == (
        f"cmmvib: error: cannot write '{out / 'j_table.json'}' (the J(s) table): No space left on device")
    assert earlier and sorted(p.name for p in out.iterdir()) == ["none.mcap"]


def _earlier_run(tmp_path):
    """A good run's log and tables in ``tmp_path / "out"``; returns the folder and their bytes."""
    result, out = _run(tmp_path, "")
    assert result.exit_code == 0, result.output
    return out, {p.name: p.read_bytes() for p in out.iterdir()}


def test_a_case_that_fails_before_its_first_point_leaves_no_earlier_log_to_pass_for_its_own(tmp_path):
    from cmmvib.fmus.build import ensure_built

    out, earlier = _earlier_run(tmp_path)
    assert sorted(earlier) == ["j_table.json", "j_table.md", "none.mcap"]
    # fmi2Instantiate cannot load what is not there
    no_binary = fmu_without_binaries(ensure_built("CmmPlant"), tmp_path / "nobin.fmu")
    result, out = _run(tmp_path, f"plant: {{fmu: {no_binary}}}\n")
    assert result.exit_code == 4, result.output
    message = result.output.strip().splitlines()[-1]
    assert message.startswith("cmmvib: error: case 'none': FMU 'plant' (nobin.fmu): cannot load its binary")
    assert message.endswith("; no log of this run was written (the case failed before its first point)")
    # the earlier run's log and tables are gone: nothing in the folder passes for this run's
    assert list(out.iterdir()) == []
    report = CliRunner().invoke(cli, ["report", str(out), "-o", str(tmp_path / "r.html")])
    assert report.exit_code == 2 and "folder has no .mcap log" in report.output


@pytest.mark.parametrize("interface", ["cs", "me"])
def test_an_fmi3_fmu_without_a_binary_for_this_platform_is_an_fmu_error_not_a_traceback(tmp_path, interface):
    # A vendor's FMI 3.0 archive with binaries for another platform only (here: none): fmpy
    # raises a bare Exception ("Cannot find shared library"), which the FMI 3.0 slaves let
    # through as a traceback (exit 1) where the FMI 2.0 slave says what is wrong (exit 4).
    from cmmvib.fmus.build import ensure_built

    no_binary = fmu_without_binaries(ensure_built("CmmPlant", fmi_version=3, interface=interface),
                                     tmp_path / "nobin3.fmu")
    result, out = _run(tmp_path, f"plant: {{fmu: {no_binary}}}\n")
    assert result.exit_code == 4, result.output
    message = result.output.strip().splitlines()[-1]
    assert message.startswith("cmmvib: error: case 'none': FMU 'plant' (nobin3.fmu): cannot load its "
                              "binary for the interface the model description declares: Cannot find "
                              "shared library"), message
    assert message.endswith("; no log of this run was written (the case failed before its first point)")
    assert not (out / "none.mcap").exists()


def _read_only(monkeypatch, folder):
    """``folder`` as a read-only folder is for a user who is not root: its files cannot be
    removed or created (the tests run as root, for whom chmod would not do)."""
    import errno
    import pathlib

    from cmmvib.cosim import mcaplog

    def refused(path):
        return PermissionError(errno.EACCES, "Permission denied", str(path))

    unlink = pathlib.Path.unlink

    def read_only_unlink(self, missing_ok=False):
        if self.parent == folder and self.exists():
            raise refused(self)
        return unlink(self, missing_ok=missing_ok)

    def read_only_open(path, mode="r", *args, **kwargs):
        if "w" in mode and pathlib.Path(path).parent == folder:
            raise refused(path)
        return open(path, mode, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "unlink", read_only_unlink)
    monkeypatch.setattr(mcaplog, "open", read_only_open, raising=False)


@pytest.mark.parametrize("left, expected", [
    (("j_table.json", "j_table.md", "none.mcap"),
     "cannot write '{out}/j_table.json' (the J(s) table): Permission denied; nothing was run, and what is "
     "there is an earlier run's, not this run's"),
    (("none.mcap",),
     "cannot write '{out}/none.mcap' (the log of case 'none'): Permission denied; case 'none' was not run, "
     "and what is there is an earlier run's, not this run's"),
    ((), "cannot write '{out}/none.mcap' (the log of case 'none'): Permission denied; no log of this run "
         "was written"),
])
def test_a_read_only_output_folder_is_named_and_no_earlier_log_is_called_this_runs(tmp_path, monkeypatch,
                                                                                    left, expected):
    out, earlier = _earlier_run(tmp_path)
    for name in set(earlier) - set(left):
        (out / name).unlink()
    _read_only(monkeypatch, out)
    result, _ = _run(tmp_path, "")
    assert result.exit_code == 2, result.output
    assert result.output.strip().splitlines()[-1] == "cmmvib: error: " + expected.format(out=out)
    assert "the log up to then" not in result.output
    assert {p.name: p.read_bytes() for p in out.iterdir()} == {name: earlier[name] for name in left}


def test_compare_leaves_no_earlier_table_in_a_folder_whose_scenario_did_not_finish_a_case(tmp_path):
    """compare over two scenarios, each folder holding an earlier run's tables: the first
    scenario's only case fails at t = 0.1 s (its log kept, no case finished), so the second
    never runs. Neither folder may keep the earlier tables, which would pass for this
    comparison's (compare wrote a table only when a case had finished)."""
    first, second = tmp_path / "first.yaml", tmp_path / "second.yaml"
    first.write_text(SMALL.replace("name: small", "name: first")
                     + "cases:\n  - {name: boom, type: test_exploding, parameters: {at: 0.1}}\n")
    second.write_text(SMALL.replace("name: small", "name: second"))
    out = tmp_path / "out"
    for name in ("first", "second"):
        _earlier_tables(out / name)
    result = CliRunner().invoke(cli, ["compare", str(first), str(second), "--out", str(out),
                                      "-o", str(tmp_path / "r.html")])
    assert result.exit_code != 0, result.output
    assert "case 'boom'" in result.output.strip().splitlines()[-1]
    assert sorted(p.name for p in (out / "first").iterdir()) == ["boom.mcap"]
    assert list((out / "second").iterdir()) == []
    _check_log(out / "first" / "boom.mcap", 0.1)


def test_the_tables_get_the_mode_of_the_log_beside_them(tmp_path):
    """The tables are written atomically through a temporary file; they must still get
    the mode a plain open gives (0666 less the umask), as the log beside them: a
    temporary file made by mkstemp is 0600, and os.replace keeps that, so the group and
    others could read the log of a shared results folder but not its tables."""
    import os
    import stat

    for umask in (0o022, 0o077):
        (tmp_path / oct(umask)).mkdir()
        old = os.umask(umask)
        try:
            result, out = _run(tmp_path / oct(umask), "")
        finally:
            os.umask(old)
        assert result.exit_code == 0, result.output
        modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in out.iterdir()}
        assert modes == dict.fromkeys(("none.mcap", "j_table.json", "j_table.md"), 0o666 & ~umask)
