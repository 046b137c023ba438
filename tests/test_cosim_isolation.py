"""Crash isolation: a broken FMU ends the run with a clear error and a complete log.

The broken plants (tests/support/broken_fmus) are set to fail at step 1040 of the
0.25 ms fine step, 10 ms into the move: the 1040th ``doStep`` starts at t = 1039 h, so
the log must hold the plant's communication points 0, h, ..., 1039 h (observed before
each step) and nothing after,
and the motor speed logged must be what the plant's Euler recursion gives for the
torques logged (nothing lost, nothing garbled). A segfault, an abort and a hang are
only run isolated (in process they would kill or block the test process).
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from cmmvib.cosim.errors import FmuError
from cmmvib.cosim.isolation import IsolatedSlave
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.runner import run_case
from cmmvib.cosim.scenario import load_scenario

from support.broken_fmus import build_broken_fmu, reference_speed
from support.thirdparty import BROKEN_PLANT_YAML, FINE_STEP_S, SMALL, run_cli, write_scenario


FAIL_AT = 1040  # the move starts at 0.25 s = step 1000


@pytest.fixture(scope="module")
def broken(tmp_path_factory):
    out = tmp_path_factory.mktemp("broken_fmus")
    return {kind: build_broken_fmu(kind, out)
            for kind in ("good", "error_status", "nan", "segfault", "abort", "exit", "hang", "liar")}


def _run(tmp_path, fmu, isolate, timeout=5.0):
    text = SMALL + BROKEN_PLANT_YAML.format(fmu=fmu, isolate=str(isolate).lower(), timeout=timeout,
                                            fail_at=FAIL_AT)
    path = write_scenario(tmp_path, text)
    out = tmp_path / "out"
    result = run_cli("run", path, "--out", out)
    return result, out / "none.mcap"


def _check_log_up_to(log_path, steps):
    """The log is finalised, marked failed, and has the plant's first ``steps`` points, intact."""
    log = read_log(log_path)
    assert log.complete
    assert log.metadata["cmmvib.status"]["status"] == "failed"
    t, speed = log.signal("plant.motor_speed")
    np.testing.assert_allclose(t, np.arange(steps) * FINE_STEP_S, rtol=0, atol=1e-12)
    _, torque = log.signal("plant.motor_torque")
    # speed at point k comes from the torques of points 0..k-1 (held over each step)
    expected = [0.0] + reference_speed(torque[:-1], FINE_STEP_S)
    np.testing.assert_allclose(speed, expected, rtol=1e-12, atol=1e-15)
    assert np.abs(speed).max() > 0.1  # the servo drove it: the comparison is not 0 == 0
    return log


@pytest.mark.parametrize("build", ["fmi_version: 2", "fmi_version: 3, interface: me"])
def test_isolated_run_is_bit_identical_to_in_process(tmp_path, build):
    logs = {}
    for isolate in (False, True):
        path = write_scenario(tmp_path, SMALL + f"plant: {{isolate: {str(isolate).lower()}, {build}}}\n"
                                              f"servo: {{isolate: {str(isolate).lower()}}}\n",
                              f"s{isolate}.yaml")
        scenario = load_scenario(path)
        result = run_case(scenario, scenario.cases[0], tmp_path / f"out{isolate}")
        logs[isolate] = read_log(result.log_path)
    assert sorted(logs[False].signals) == sorted(logs[True].signals)
    for name in logs[False].signals:
        np.testing.assert_array_equal(logs[True].signal(name)[1], logs[False].signal(name)[1], err_msg=name)
    kinds = {s["name"]: s["kind"] for s in logs[True].metadata["cmmvib.run"]["slaves"]}
    assert kinds["plant"] == kinds["servo"] == "IsolatedSlave"


@pytest.mark.parametrize("kind, what", [("segfault", "was killed by signal 11 (SIGSEGV)"),
                                        ("abort", "was killed by signal 6 (SIGABRT)"),
                                        ("exit", "exited with code 3")])
def test_crash_in_isolated_fmu_names_fmu_step_and_signal(tmp_path, broken, kind, what):
    result, log_path = _run(tmp_path, broken[kind], isolate=True)
    assert result.exit_code == 4, result.output
    message = result.output.strip().splitlines()[-1]
    assert f"BrokenPlant_{kind}.fmu" in message and "fmi2DoStep" in message
    assert f"at step {FAIL_AT} (t = {(FAIL_AT - 1) * FINE_STEP_S:.6f} s)" in message
    assert f"the process {what}" in message
    assert str(log_path) in message
    _check_log_up_to(log_path, FAIL_AT)


def test_hang_in_isolated_fmu_times_out(tmp_path, broken):
    result, log_path = _run(tmp_path, broken["hang"], isolate=True, timeout=0.5)
    assert result.exit_code == 4, result.output
    message = result.output.strip().splitlines()[-1]
    assert "BrokenPlant_hang.fmu" in message and "fmi2DoStep" in message
    assert f"at step {FAIL_AT}" in message and "no answer within 0.5 s" in message
    _check_log_up_to(log_path, FAIL_AT)


@pytest.mark.parametrize("isolate", [False, True])
def test_error_status_is_reported_with_the_fmu_log_message(tmp_path, broken, isolate):
    result, log_path = _run(tmp_path, broken["error_status"], isolate)
    assert result.exit_code == 4, result.output
    message = result.output.strip().splitlines()[-1]
    assert "BrokenPlant_error_status.fmu" in message
    assert "fmi2DoStep returned fmi2Error" in message
    # The FMU's own log line travels with the error, also in process with two FMUs loaded
    # (fmpy's logger proxy has one global callback; messages are filed by instance name).
    assert "the FMU said: BrokenPlant: the internal solver diverged" in message
    assert f"at t = {(FAIL_AT - 1) * FINE_STEP_S:.6f} s" in message
    _check_log_up_to(log_path, FAIL_AT)


@pytest.mark.parametrize("isolate", [False, True])
def test_nan_output_is_reported_at_the_same_point_isolated_or_not(tmp_path, broken, isolate):
    result, log_path = _run(tmp_path, broken["nan"], isolate)
    assert result.exit_code == 4, result.output
    message = result.output.strip().splitlines()[-1]
    assert "non-finite value for accelerometer" in message and "BrokenPlant_nan.fmu" in message
    # the NaN appears after step 40, at t = 40 h: the master fails there, before logging it
    assert f"failed at t = {FAIL_AT * FINE_STEP_S:.6f} s" in message
    log = _check_log_up_to(log_path, FAIL_AT)
    assert np.isfinite(log.signal("plant.accelerometer")[1]).all()


@pytest.mark.parametrize("isolate", [False, True])
def test_lying_model_description_is_caught_at_the_first_read(tmp_path, broken, isolate):
    result, log_path = _run(tmp_path, broken["liar"], isolate)
    assert result.exit_code == 4, result.output
    message = result.output.strip().splitlines()[-1]
    assert "fmi2GetReal for" in message and "carriage_acceleration" in message
    assert "failed at t = 0.000000 s" in message
    if isolate:  # the FMU's own words (in process: see the error-status test)
        assert "unknown value reference 14" in message
    log = read_log(log_path)
    assert log.complete and log.metadata["cmmvib.status"]["status"] == "failed"
    assert len(log.signal("plant.motor_speed")[0]) == 0  # it failed before the first point was logged


def test_isolated_slave_refuses_calls_after_its_process_died(broken):
    slave = IsolatedSlave("plant", broken["segfault"], {"fail_at_step": 2}, step_timeout_s=5.0)
    step_ns = 250_000
    try:
        slave.setup(0, 10 * step_ns)
        slave.start()
        step = slave.stepper(step_ns)
        step(0)
        with pytest.raises(FmuError, match=r"at step 2 .*signal 11 \(SIGSEGV\)"):
            step(step_ns)
        with pytest.raises(FmuError, match="the isolated process is not running"):
            step(2 * step_ns)
    finally:
        slave.end()


def test_a_second_ctrl_c_while_a_hung_child_ends_still_kills_and_reaps_it(broken):
    # Ctrl-C during a step that hangs, then Ctrl-C again while end() waits for the child to
    # terminate: before, the second KeyboardInterrupt left end() before it killed the child,
    # which then hung on (an orphan once the parent exited).
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    slave = IsolatedSlave("plant", broken["hang"], {"fail_at_step": 2}, step_timeout_s=30.0)
    process = None
    try:
        slave.setup(0, 10 * 250_000)
        slave.start()
        process = slave._process
        step = slave.stepper(250_000)
        step(0)
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        with pytest.raises(KeyboardInterrupt):
            step(250_000)  # hangs in fmi2DoStep
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        with pytest.raises(KeyboardInterrupt):
            slave.end()  # waits up to 5 s for the hung child to answer fmi2Terminate
        assert process.returncode is not None  # killed and reaped, not left running
        assert slave._process is None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if process is not None and process.poll() is None:
            process.kill()
            process.wait()
        slave.end()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_parent_killed_while_its_child_hangs_takes_the_child_with_it(broken, tmp_path):
    # (master-review: a hung child never reads the pipe whose close tells it that the parent
    # is gone; a parent killed by SIGKILL, or a SIGTERM without Ctrl-C's handler, left it
    # running for good, an orphan under init)
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(f"""
        from cmmvib.cosim.isolation import IsolatedSlave
        slave = IsolatedSlave("plant", {str(broken["hang"])!r}, {{"fail_at_step": 2}}, step_timeout_s=60.0)
        slave.setup(0, 10 * 250_000)
        slave.start()
        print(slave._process.pid, flush=True)
        step = slave.stepper(250_000)
        step(0)
        step(250_000)  # hangs in fmi2DoStep
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    time.sleep(0.5)  # into the hung step
    assert _alive(child)
    parent.kill()
    parent.wait()
    parent.stdout.close()
    deadline = time.monotonic() + 5.0
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    if _alive(child):
        os.kill(child, signal.SIGKILL)
        pytest.fail("the hung child outlived its killed parent")


def _alive(pid):
    """Whether process `pid` runs (a zombie, dead but not yet reaped by init, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
