"""Run a scenario: build the slaves of each case, step them, log, compute the J(s) table.

The slaves of a run are ``motion`` (:class:`~cmmvib.cosim.motion.MotionSlave`, at the
controller step), ``plant`` and ``servo`` (FMUs, at the fine step) and ``controller``
(the case, at the controller step), connected as in ``docs/runner.md``. Each case
writes ``<out>/<case>.mcap``; :func:`run_scenario` then writes ``j_table.json`` and
``j_table.md``.
"""

import contextlib
import itertools
import json
import os
import pathlib
import platform
import secrets
import time
from dataclasses import dataclass, field

from cmmvib.cosim.cases import CaseContext, build_case
from cmmvib.cosim.errors import (BuildError, CmmvibError, FmuError, OutputError, RunInterrupted, ScenarioError,
                                 SlaveError)
from cmmvib.cosim.mapping import fmu_slave_for
from cmmvib.cosim.logreader import read_log
from cmmvib.cosim.master import Event, Master
from cmmvib.cosim.mcaplog import McapLogger
from cmmvib.cosim.metrics import EVENT_LABELS, improvement_percent, metrics_from_log
from cmmvib.cosim.motion import MotionSlave

__all__ = ["CaseResult", "ScenarioResult", "build_master", "run_case", "run_scenario",
           "write_j_table", "write_j_table_after_failure", "format_j_table"]


@dataclass
class CaseResult:
    """One case: its name and type, the log path, the metrics, timing figures.

    Attributes
    ----------
    name, type : str
    log_path : pathlib.Path or None
    metrics : RunMetrics
    simulated_s : float
        Simulated time [s].
    wall_s : float
        Wall time of the stepping loop [s].
    """

    name: str
    type: str
    log_path: pathlib.Path | None
    metrics: object
    simulated_s: float
    wall_s: float

    @property
    def real_time_factor(self):
        """Simulated time over wall time."""
        return self.simulated_s / self.wall_s if self.wall_s > 0 else float("inf")


@dataclass
class ScenarioResult:
    """All cases of a scenario and where the table went."""

    scenario: object
    cases: list = field(default_factory=list)
    table_json: pathlib.Path | None = None
    table_md: pathlib.Path | None = None


def _versions():
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for package in ("cmmvib", "fmpy", "numpy", "mcap", "scipy"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "unknown"
    return out


def _fmu_path(spec, model):
    if spec.fmu is not None:
        return spec.fmu
    from cmmvib.fmus.build import ensure_built

    return ensure_built(model, fmi_version=spec.fmi_version, interface=spec.interface)


def build_master(scenario, case):
    """The master of one case, with its slaves, connections and events.

    Parameters
    ----------
    scenario : Scenario
    case : CaseSpec

    Returns
    -------
    Master

    Raises
    ------
    ScenarioError
        The case's type or parameters, or an event's variable, are invalid.
    FmuError
        An FMU cannot be loaded.
    """
    master = Master()
    plant_params = dict(scenario.plant.parameters)
    plant_fmu = _fmu_path(scenario.plant, "CmmPlant")
    plant = fmu_slave_for(scenario.plant, "plant", plant_fmu, {})
    if "noise_seed" not in plant_params and "noise_seed" in plant.parameter_names():
        plant_params["noise_seed"] = scenario.seed
    plant = fmu_slave_for(scenario.plant, "plant", plant_fmu, plant_params)
    servo = fmu_slave_for(scenario.servo, "servo", _fmu_path(scenario.servo, "ServoLoop"),
                          scenario.servo.parameters)
    controller = _build_controller(scenario, case)
    motion = MotionSlave(scenario.motion)
    master.add_slave(motion, scenario.controller_step_ns)
    master.add_slave(plant, scenario.fine_step_ns)
    master.add_slave(servo, scenario.fine_step_ns)
    master.add_slave(controller, scenario.controller_step_ns)
    pm, sm = scenario.plant.mapping, scenario.servo.mapping
    for name in ("reference_command", "direction", "move_index", "event_index"):
        if controller.has_variable(name):
            master.connect(f"motion.{name}", f"controller.{name}")
    if pm.get("arm_extension") and controller.has_variable("arm_extension"):
        # the arm position the plant is at (a plant without that role has none to know)
        master.connect("motion.arm_extension", "controller.arm_extension")
    if scenario.effects:  # effects around the plant (cmmvib.calibrate.effects)
        from cmmvib.calibrate.effects import insert_effects

        try:
            accelerometer = insert_effects(
                master, [(e.name, e.parameters) for e in scenario.effects], plant_mapping=pm,
                fine_step_ns=scenario.fine_step_ns, controller_step_ns=scenario.controller_step_ns,
                speed_per_volt=scenario.motion.speed_per_volt,
                command_source="controller.velocity_command",
                command_target=f"servo.{sm['velocity_command']}",
                sensor_source=f"plant.{pm['accelerometer']}")
        except (KeyError, ValueError) as exc:
            message = exc.args[0] if exc.args else str(exc)
            line, note = scenario.where_given(("effects", 0))
            raise ScenarioError(message + note, file=scenario.path, line=line, key="effects") from None
        master.connect(accelerometer, "controller.accelerometer")
    else:
        master.connect(f"plant.{pm['accelerometer']}", "controller.accelerometer")
        master.connect("controller.velocity_command", f"servo.{sm['velocity_command']}")
    master.connect(f"plant.{pm['motor_speed']}", f"servo.{sm['motor_speed']}")
    master.connect(f"servo.{sm['motor_torque']}", f"plant.{pm['motor_torque']}")
    if pm.get("arm_extension"):
        master.connect("motion.arm_extension", f"plant.{pm['arm_extension']}")
    for position, event in enumerate(scenario.events):
        try:
            master.add_event(Event(int(round(event.time_s * 1e9)), event.slave, event.variable,
                                   event.action, event.value))
        except (KeyError, ValueError) as exc:
            message = exc.args[0] if exc.args else str(exc)
            raise ScenarioError(message, file=scenario.path, line=event.line,
                                key=f"events[{position}].variable") from None
    return master


def _run_metadata(scenario, case, master):
    return {
        "scenario_path": str(scenario.path),
        "scenario_name": scenario.name,
        "scenario_yaml": scenario.text,
        "overrides": scenario.overrides,
        "scenario": scenario.data,
        "case": {"name": case.name, "type": case.type, "parameters": case.parameters},
        "versions": _versions(),
        "slaves": [s.metadata() for s in master.slaves],
        "plant_mapping": scenario.plant.mapping,
        "servo_mapping": scenario.servo.mapping,
        "speed_per_volt": scenario.motion.speed_per_volt,
        "metrics": {"samples": scenario.metrics.samples,
                    "settling_threshold_v": scenario.metrics.settling_threshold_v,
                    "speed_fraction": scenario.metrics.speed_fraction,
                    "baseline": scenario.metrics.baseline},
        "motion_events": [
            {"time_s": e.time_ns * 1e-9, "kind": e.kind, "label": e.label, "direction": e.direction,
             "move_index": e.move_index, "commanded_speed_m_per_s": e.commanded_speed_m_per_s,
             "duration_s": e.duration_s}
            for e in scenario.motion.events()
        ],
    }


def run_case(scenario, case, out_dir=None, progress=None, log=True, observers=()):
    """Run one case.

    Parameters
    ----------
    scenario : Scenario
    case : CaseSpec
    out_dir : str or pathlib.Path, optional
        Where ``<case>.mcap`` goes (required when ``log`` is True).
    progress : callable, optional
        ``progress(fraction)``.
    log : bool, optional
        Write the MCAP log (metrics need it; False is for benchmarks).
    observers : sequence of Observer, optional
        Further observers (after the logger).

    Returns
    -------
    CaseResult

    Raises
    ------
    SlaveError, FmuError
        A slave failed; the message names the case and says whether this run's log exists
        (a failure before the first point leaves none: an earlier run's log of the case is
        removed when the case starts) and what it holds: the log up to the failure,
        finalised, or after a failed write what was written before.
    OutputError
        The log cannot be written (a full disk, a read-only folder).
    RunInterrupted
        Ctrl-C; the log is kept, and the message gives the time of its last point.
    """
    log_path = logger = None
    if log:
        out_dir = pathlib.Path(out_dir)
        OutputError.make_folder(out_dir, option="the output folder")
        log_path = out_dir / f"{case.name}.mcap"
        _remove_earlier(log_path, f"the log of case '{case.name}'", f"case '{case.name}' was not run")
    no_log = "; no log of this run was written (the case failed before its first point)" if log else ""
    try:
        master = build_master(scenario, case)
    except (FmuError, BuildError) as exc:  # (a ScenarioError names its file, line and key)
        raise exc.add_context(f"case '{case.name}': ", no_log)
    if log:
        logger = McapLogger(log_path, _run_metadata(scenario, case, master), scenario.log_block_steps,
                            scenario.log_encoding)
        master.add_observer(logger)
    for observer in observers:
        master.add_observer(observer)
    stop_ns = scenario.stop_time_ns()
    start = time.perf_counter()
    error = None
    try:
        master.run(0, stop_ns, progress=progress)
    except KeyboardInterrupt:
        error = RunInterrupted(f"case '{case.name}' interrupted at {_interrupted_at(master, logger)}"
                               f"{_kept(logger)}")
    except SlaveError as exc:
        error = SlaveError(f"case '{case.name}': {exc}{_kept(logger)}", slave=exc.slave, time=exc.time,
                           causes=exc.causes)
        error.__cause__ = exc
    except CmmvibError as exc:  # before the first point: an FMU that cannot start, a loop
        error = exc.add_context(f"case '{case.name}': ", _kept(logger))
    except OSError as exc:
        if logger is not None and exc is logger.write_error:  # the log's disk (full, gone, read-only)
            when = f" at t = {master.time_ns * 1e-9:.4f} s" if logger.started else ""
            error = OutputError(log_path, f"{exc.strerror or exc}{when}{_kept(logger, said=True)}",
                                option=f"the log of case '{case.name}'")
        elif exc.filename:
            error = OutputError(exc.filename, f"{exc.strerror or exc} (case '{case.name}', at t = "
                                f"{master.time_ns * 1e-9:.4f} s){_kept(logger)}")
        else:
            raise
        error.__cause__ = exc
    if error is not None:
        # what compare may report: only a log this run wrote
        error.log_path = log_path if logger is not None and logger.started else None
        raise error
    wall = time.perf_counter() - start
    metrics = metrics_from_log(read_log(log_path)) if log_path else None
    return CaseResult(case.name, case.type, log_path, metrics, stop_ns * 1e-9, wall)


def _remove_earlier(path, what, consequence):
    """Remove ``path``, an earlier run's output that this run replaces, so that a failure
    never leaves it to pass for this run's; an OutputError naming it if it cannot be."""
    try:
        path.unlink(missing_ok=True)
    except OSError as exc:
        raise OutputError(path, f"{exc.strerror or exc}; {consequence}, and what is there is an earlier "
                                "run's, not this run's", option=what) from None


def remove_earlier_tables(out_dir):
    """Make ``out_dir`` and remove the J(s) tables an earlier run left there: this run's
    tables replace them, or none does (a run that fails before any case finishes leaves no
    table to pass for its own). An OutputError if the folder cannot be made or a table
    cannot be removed."""
    OutputError.make_folder(out_dir, option="the output folder")
    for name in ("j_table.json", "j_table.md"):
        _remove_earlier(pathlib.Path(out_dir) / name, "the J(s) table", "nothing was run")


def _interrupted_at(master, logger):
    """When a run was interrupted: the time of the last point in its log, else the master's."""
    if logger is not None and logger.last_time_ns is not None and logger.write_error is None:
        return f"t = {logger.last_time_ns * 1e-9:.5f} s (the last point logged)"
    return f"t = {master.time_ns * 1e-9:.5f} s"


def _kept(logger, said=False):
    """What the error of a failed case says about its log (nothing without one).

    ``said``: the error is the log's own write error, which it already names.
    """
    if logger is None:
        return ""
    failure = logger.write_error
    if not logger.started:
        return "; no log of this run was written" + ("" if said else " (the case failed before its first point)")
    if failure is None:
        return f"; the log up to then is in {logger.path}"
    why = "" if said else f" a write failed ({failure.strerror or failure})"
    return (f"; the log in {logger.path} holds what was written before{why}, up to its last complete "
            "chunk, without the summary a plain MCAP reader needs (read_log and cmmvib report read it)")


def _signal_text(cases):
    """What y is in the cases' metrics (one rule per scenario; all cases share it)."""
    texts = {case.metrics.signal_text() for case in cases if case.metrics is not None}
    return texts.pop() if len(texts) == 1 else "y = A/D accelerometer (see docs/metrics.md, baseline)"


def format_j_table(result):
    """The J(s) table (last cycle), the learning over cycles and the per-event details as Markdown."""
    cases = result.cases
    header = "| J(s) [V^2] | " + " | ".join(EVENT_LABELS) + " |\n|---|" + "---:|" * len(EVENT_LABELS) + "\n"
    rows = []
    for case in cases:
        j = case.metrics.j_last_cycle()
        rows.append(f"| {case.name} | " + " | ".join(_fmt(j[label]) for label in EVENT_LABELS) + " |")
    first = cases[0].metrics.j_last_cycle() if cases else {}
    for case in cases[1:]:
        j = case.metrics.j_last_cycle()
        rows.append(f"| improvement {case.name} vs {cases[0].name} | "
                    + " | ".join(_improvement(first[label], j[label]) for label in EVENT_LABELS) + " |")
    text = f"# J(s) table: {result.scenario.name}\n\n" + header + "\n".join(rows) + "\n"
    cycles = max((len(v) for c in cases for v in c.metrics.j_cycles().values()), default=0)
    text += ("\nJ(s) = sum of y^2 over the first 256 controller samples (400 Hz) at or after each "
             f"event, {_signal_text(cases)} (docs/metrics.md)."
             + (" The last of the cycles (what the controller has learnt); every cycle below."
                if cycles > 1 else "") + "\n")
    if cycles > 1:
        text += ("\n## Learning over cycles\n\n| case | event | "
                 + " | ".join(f"cycle {i + 1}" for i in range(cycles)) + " |\n|---|---|"
                 + "---:|" * cycles + "\n")
        for case in cases:
            for label, values in case.metrics.j_cycles().items():
                cells = [_fmt(v) for v in values] + ["-"] * (cycles - len(values))
                text += f"| {case.name} | {label} | " + " | ".join(cells) + " |\n"
    text += ("\n## Per event\n\n| case | event | time [s] | J(s) [V^2] | peak-to-peak [V] | "
             "settling [s] | 95 % speed [s] | RMS after the J(s) window [V] |\n"
             "|---|---|---:|---:|---:|---:|---:|---:|\n")
    for case in cases:
        for e in case.metrics.events:
            settling = _fmt(e.settling_time_s, 3) if e.settled else "not settled"
            text += (f"| {case.name} | {e.label} | {e.time_s:.3f} | {_fmt(e.j)} | "
                     f"{_fmt(e.peak_to_peak_v, 3)} | {settling} | {_fmt(e.rise_time_s, 4)} | "
                     f"{_fmt(e.late_rms_v, 5)} |\n")
    text += ("\n## Travel per move\n\n| case | move | direction | travel [m] | commanded [m] | "
             "error [%] | overshoot at the stop [mm] |\n|---|---:|---:|---:|---:|---:|---:|\n")
    for case in cases:
        for m in case.metrics.moves:
            text += (f"| {case.name} | {m.move_index} | {'+X' if m.direction > 0 else '-X'} | "
                     f"{m.travel_m:.5f} | {m.commanded_travel_m:.5f} | {m.travel_error_percent:+.2f} | "
                     f"{_fmt(None if m.overshoot_m is None else 1e3 * m.overshoot_m, 2)} |\n")
    return text


def _fmt(value, digits=None):
    if value is None:
        return "-"
    if digits is not None:
        return f"{value:.{digits}f}"
    return f"{value:.2f}" if abs(value) < 10 else f"{value:.1f}"


def _improvement(reference, value):
    percent = improvement_percent(reference, value)
    return "-" if percent is None else f"{percent:.1f}%"


def _improvements(reference, values):
    """Improvement [%] per Table-2 column of ``values`` against ``reference`` (dicts by label)."""
    return {label: improvement_percent(reference[label], values[label]) for label in EVENT_LABELS}


def write_j_table(result, out_dir):
    """Write ``j_table.json`` and ``j_table.md`` into ``out_dir``; return both paths."""
    out_dir = pathlib.Path(out_dir)
    cases = result.cases
    first = cases[0].metrics.j_by_label() if cases else {}
    first_last = cases[0].metrics.j_last_cycle() if cases else {}
    data = {
        "scenario": str(result.scenario.path),
        "columns": list(EVENT_LABELS),
        "unit": "V^2",
        "cases": [{"name": c.name, "type": c.type, "log": str(c.log_path), "j": c.metrics.j_by_label(),
                   "real_time_factor": c.real_time_factor, **c.metrics.to_dict()} for c in cases],
        "improvement_percent_last_cycle": {c.name: _improvements(first_last, c.metrics.j_last_cycle())
                                           for c in cases[1:]},
        "improvement_percent": {c.name: _improvements(first, c.metrics.j_by_label()) for c in cases[1:]},
    }
    json_path, md_path = out_dir / "j_table.json", out_dir / "j_table.md"
    _write_atomically({json_path: json.dumps(data, indent=2) + "\n", md_path: format_j_table(result)})
    result.table_json, result.table_md = json_path, md_path
    return json_path, md_path


def _write_atomically(texts):
    """Write each ``path: text`` so that no file is ever left truncated.

    Every text goes to a temporary file beside its path first; only when all are
    written are they moved into place (``os.replace``), so a failed write (a full disk)
    leaves each path as it was. A move that fails after an earlier one succeeded (it
    does not on one file system) leaves the earlier path new and the others as they
    were; ``run_scenario`` removed the earlier tables before running, so none passes
    for this run's. The files get the mode a plain ``open`` gives (0666 less the
    umask, as the logs beside them), not ``mkstemp``'s 0600. Raises
    :class:`OutputError` naming the path whose write or move failed.
    """
    temporary = {}
    try:
        for path, text in texts.items():
            try:
                for attempt in itertools.count():  # a name no other writer holds
                    temp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
                    try:
                        handle = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
                        break
                    except FileExistsError:
                        if attempt > 100:
                            raise
                temporary[path] = temp
                with open(handle, "w", encoding="utf-8") as file:
                    file.write(text)
            except OSError as exc:
                raise OutputError.from_os_error(path, exc, option="the J(s) table") from None
        for path, temp in list(temporary.items()):
            try:
                os.replace(temp, path)
            except OSError as exc:
                raise OutputError.from_os_error(path, exc, option="the J(s) table") from None
            del temporary[path]
    finally:
        for temp in temporary.values():
            with contextlib.suppress(OSError):
                os.unlink(temp)


def write_j_table_after_failure(result, out_dir, error):
    """Write the table of the cases that finished before ``error`` ended the run.

    The run's error stays the one to report: a table that cannot be written (an
    :class:`OutputError`, the same full disk say) is added to its message, never raised
    in its place. Nothing is written when no case finished.
    """
    if not result.cases:
        return
    try:
        write_j_table(result, out_dir)
    except OutputError as table_error:
        names = ", ".join(case.name for case in result.cases)
        text = f"the J(s) table of the case(s) that finished ({names}) was not written: {table_error}"
        if isinstance(error, CmmvibError):
            error.add_context(suffix=f"; {text}")
        else:  # Ctrl-C between cases, or a bug: its traceback shows the note
            error.add_note(text)


def _build_controller(scenario, case):
    """The case's controller slave; ScenarioError naming the case's key when it cannot be built."""
    context = CaseContext(step_ns=scenario.controller_step_ns, adc_bits=scenario.adc_bits,
                          adc_range_v=scenario.adc_range_v, dac_range_v=scenario.dac_range_v,
                          speed_per_volt=scenario.motion.speed_per_volt, seed=scenario.seed,
                          scenario_dir=str(scenario.path.parent))
    try:
        return build_case(case.type, "controller", case.parameters, context)
    except (KeyError, ValueError, TypeError) as exc:
        message = exc.args[0] if exc.args else str(exc)
        where = " (set by --set)" if case.overridden else ""
        key = case.key.rsplit(".", 1)[0] + ".type" if isinstance(exc, KeyError) else case.key
        raise ScenarioError(f"case '{case.name}': {message}{where}", file=scenario.path, line=case.line,
                            key=key) from None


def check_cases(scenario, cases=None):
    """Build every case's controller once, so that a bad type or parameter of the last case
    is refused before the first case runs (ScenarioError naming its key)."""
    for case in scenario.cases if cases is None else cases:
        _build_controller(scenario, case)


def run_scenario(scenario, out_dir, case_names=None, progress_factory=None):
    """Run the cases of a scenario and write the J(s) table.

    Parameters
    ----------
    scenario : Scenario
    out_dir : str or pathlib.Path
    case_names : sequence of str, optional
        Only these cases (by name), in the scenario's order.
    progress_factory : callable, optional
        ``progress_factory(case_name)`` -> context manager yielding ``progress(fraction)``.

    Returns
    -------
    ScenarioResult

    Raises
    ------
    ScenarioError
        An unknown case name, a case that cannot be built (checked for all before the
        first runs), or an event that would never take effect. On any failure after a
        case has finished, the table of the finished cases is written first (if that
        fails too, the run's error says so: see :func:`write_j_table_after_failure`).
    OutputError
        A log or a table cannot be written (the tables are written atomically: a failure
        leaves no truncated table).
    """
    scenario.check_events_act()
    cases = scenario.cases
    if case_names:
        known = {c.name: c for c in cases}
        for name in case_names:
            if name not in known:
                raise ScenarioError(f"no case '{name}' in the scenario; its cases: "
                                    f"{', '.join(known)}", file=scenario.path, key="cases")
        cases = [c for c in cases if c.name in set(case_names)]
    check_cases(scenario, cases)
    remove_earlier_tables(out_dir)
    result = ScenarioResult(scenario)
    try:
        for case in cases:
            if progress_factory is None:
                result.cases.append(run_case(scenario, case, out_dir))
            else:
                with progress_factory(case.name) as progress:
                    result.cases.append(run_case(scenario, case, out_dir, progress=progress))
    except BaseException as exc:
        write_j_table_after_failure(result, out_dir, exc)  # the cases that finished keep their table
        raise
    write_j_table(result, out_dir)
    return result

