"""Can this FMU play its role? The checks behind ``cmmvib fmus validate``.

:func:`validate_fmu_for_role` collects every problem it finds instead of stopping at
the first, in this order:

1. the model description can be read, and fmpy's ``validate_fmu`` (schema, variable
   and ``ModelStructure`` consistency) has nothing to say;
2. FMI version 2.0 or 3.x, and a co-simulation or model-exchange interface;
3. the project's loader accepts it (:func:`cmmvib.cosim.isolation.make_fmu_slave`: what
   ``cmmvib run`` would build), and the archive lists a binary for this platform and the
   interface that slave drives;
4. with a scenario: the role mapping resolves (names, causality, real type, units or a
   ``scale``), the parameters set by name exist and can be set, and the events on the
   slave target inputs or tunable parameters (:mod:`cmmvib.cosim.mapping`); then the
   run's connections with the FMU in its role close no algebraic loop (an output that
   declares no dependencies is taken to depend on every input, as FMI says);
5. a trial run, in an isolated process (:class:`~cmmvib.cosim.isolation.IsolatedSlave`)
   so that a crash or a hang is a finding, not the end of the validator: instantiate
   with the scenario's parameters, initialise, read every output and local, then
   ``trial_steps`` steps at the scenario's fine step with inputs at their start values,
   reading the outputs after each. Any error status, non-finite value, crash or timeout
   is a problem. This catches a model description that lies (a declared variable the
   binary does not serve) and failures after a few steps.

The result is a :class:`ValidationReport`; the CLI prints it and exits with
:attr:`FmuValidationError.code <cmmvib.cosim.errors.FmuValidationError>` (5) when there
are problems, 0 otherwise.
"""

import pathlib
from dataclasses import dataclass, field

from cmmvib.cosim.errors import CmmvibError, FmuError

__all__ = ["DEFAULT_TRIAL_STEPS", "DEFAULT_TRIAL_STEP_S", "DEFAULT_TRIAL_TIMEOUT_S",
           "ValidationReport", "validate_fmu_for_role"]

#: Steps of the trial run (0.1 s at the default fine step).
DEFAULT_TRIAL_STEPS = 400
#: Communication step of the trial run without a scenario [s] (the runner's fine step).
DEFAULT_TRIAL_STEP_S = 0.25e-3
#: Longest wall time of one call in the trial run without a scenario [s].
DEFAULT_TRIAL_TIMEOUT_S = 10.0


@dataclass
class ValidationReport:
    """What :func:`validate_fmu_for_role` found.

    Attributes
    ----------
    path : pathlib.Path
        The FMU.
    role : str or None
        ``"plant"`` or ``"servo"`` when checked against a scenario.
    fmi_version : str or None
    interfaces : list of str
        ``"co-simulation"`` and/or ``"model exchange"``.
    problems : list of str
        Each says what is wrong, where (check, key or variable) and what to do.
    checks : list of str
        The checks that ran, for the printed summary.
    notes : list of str
        What the checks could not settle and the user should know (not problems: the
        exit status does not count them), e.g. what is not checked without a scenario.
    """

    path: pathlib.Path
    role: str | None = None
    fmi_version: str | None = None
    interfaces: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    checks: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def ok(self):
        """True when no problem was found."""
        return not self.problems

    def format(self):
        """The report as text lines (one per problem)."""
        head = f"{self.path}: FMI {self.fmi_version or '?'}, {', '.join(self.interfaces) or 'no interface'}"
        if self.role:
            head += f", as the {self.role}"
        lines = [head, "checks: " + ", ".join(self.checks)]
        lines += [f"note: {n}" for n in self.notes]
        if self.ok:
            lines.append("no problems")
        else:
            lines.append(f"{len(self.problems)} problem(s):")
            lines += [f"  - {p}" for p in self.problems]
        return "\n".join(lines)


def _key(path):
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _connection_problem(scenario, spec, path):
    """Why ``cmmvib run`` could not connect the FMU at ``path`` in its role, or None.

    Builds the master of the scenario's first case with the FMU in the role (what the
    runner builds, nothing is run) and orders its slaves: an algebraic loop (an output
    that depends directly on the input the loop feeds back, for instance one that
    declares no dependencies) is a problem, named as the runner names it.
    """
    import dataclasses

    from cmmvib.cosim.runner import build_master

    role_spec = dataclasses.replace(spec, fmu=path.resolve())
    trial = dataclasses.replace(scenario, **{spec.role: role_spec})
    try:
        build_master(trial, trial.cases[0]).order()
    except CmmvibError as exc:
        return f"connections in the scenario's run: {exc}"
    return None


def _without_scenario_notes(model_description):
    """What validation without a scenario leaves unchecked, and the outputs that would
    close an algebraic loop in any loop that feeds one of the FMU's inputs back from them
    (no ``dependencies`` declared: FMI takes each to depend directly on every input)."""
    from cmmvib.cosim.fmu_slave import undeclared_dependencies

    notes = ["not checked without --scenario: the role's mapping, units, causality and "
             "parameters, and the run's connections (an algebraic loop)"]
    has_inputs = any(v.causality == "input" for v in model_description.modelVariables)
    undeclared = undeclared_dependencies(model_description)
    if undeclared and has_inputs:
        notes.append(f"the ModelStructure declares no dependencies for the output(s) "
                     f"{', '.join(undeclared)}: FMI then takes each to depend directly on every "
                     "input, which closes an algebraic loop wherever an input is fed back from "
                     "them (a plant's speed through the servo to its torque); declare the "
                     'dependencies each output has, dependencies="" for one without direct '
                     "feedthrough, and check with --scenario")
    return notes


def _binary_problem(path, model_description, slave):
    """The archive's binary for this platform and the interface ``slave`` drives, if it is
    not in the archive (read from its listing: nothing is loaded or run), else None."""
    import zipfile

    import fmpy

    from cmmvib.cosim.me_slave import ModelExchangeSlave

    md = model_description
    interface = md.modelExchange if isinstance(slave, ModelExchangeSlave) else md.coSimulation
    folder = fmpy.platform_tuple if md.fmiVersion.startswith("3") else fmpy.platform
    member = f"binaries/{folder}/{interface.modelIdentifier}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
    if member in names:
        return None
    present = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2
                      and n.split("/")[1]})
    has = f"binaries for {', '.join(present)} only" if present else "no binaries"
    return (f"no binary for this platform: the archive has no {member} ({has}); cmmvib runs the "
            "FMU's compiled binary, not its sources: export it for this platform")


def _trial_run(report, path, parameters, steps, step_ns, timeout_s):
    from cmmvib.cosim.isolation import IsolatedSlave

    report.checks.append(f"trial run ({steps} steps of {step_ns * 1e-6:g} ms, isolated)")
    try:
        slave = IsolatedSlave("trial", path, parameters, step_timeout_s=timeout_s)
    except CmmvibError as exc:
        report.problems.append(f"trial run: {exc}")
        return
    indices = slave.indices_with("output") + slave.indices_with("local")
    port = slave.real_port(indices) if indices else None
    try:
        slave.setup(0, steps * step_ns)
        slave.start()
        step = slave.stepper(step_ns)
        if port is not None:
            port.read()
        for n in range(steps):
            step(n * step_ns)
            if port is not None:
                port.read()
    except FmuError as exc:
        report.problems.append(f"trial run: {exc}")
    finally:
        slave.end()


def validate_fmu_for_role(path, scenario=None, role=None, trial_steps=DEFAULT_TRIAL_STEPS,
                          step_timeout_s=None):
    """Check that an FMU loads, runs and, with a scenario, can play its role there.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    scenario : Scenario, optional
        Loaded without FMU checks (``load_scenario(S, check_fmus=False)``); gives the
        mapping, the parameters, the step and the timeout of the role.
    role : {"plant", "servo"}, optional
        The role the FMU plays; by default the one whose ``fmu`` in the scenario is
        ``path``, else ``"plant"``.
    trial_steps : int, optional
        Steps of the trial run (0 skips it).
    step_timeout_s : float, optional
        Longest wall time of one call in the trial run; the role's ``step_timeout`` by
        default.

    Returns
    -------
    ValidationReport
    """
    import fmpy
    from fmpy.validation import validate_fmu

    from cmmvib.cosim.isolation import make_fmu_slave
    from cmmvib.cosim.mapping import check_event_targets, check_mapping, check_parameters, converted_variables
    from cmmvib.cosim.scenario import PLANT_ROLES, SERVO_ROLES

    path = pathlib.Path(path)
    report = ValidationReport(path)
    report.checks.append("model description")
    if not path.is_file():
        report.problems.append(f"'{path}' does not exist or is not a file")
        return report
    try:
        md = fmpy.read_model_description(str(path))
    except Exception as exc:  # noqa: BLE001 - fmpy raises bare exceptions
        report.problems.append(f"cannot read the model description: {exc}")
        return report
    report.fmi_version = str(md.fmiVersion)
    if md.coSimulation is not None:
        report.interfaces.append("co-simulation")
    if md.modelExchange is not None:
        report.interfaces.append("model exchange")
    report.checks.append("fmpy validate_fmu")
    try:
        report.problems += [f"fmpy validate_fmu: {p}" for p in validate_fmu(str(path))]
    except Exception as exc:  # noqa: BLE001
        report.problems.append(f"fmpy validate_fmu failed: {exc}")
    report.checks.append("FMI version and interface")
    if not (report.fmi_version == "2.0" or report.fmi_version.startswith("3.")):
        report.problems.append(f"FMI {report.fmi_version} is not supported: cmmvib loads FMI 2.0 "
                               "and 3.0 FMUs; export the model as one of those")
        return report
    if not report.interfaces:
        report.problems.append("the FMU has neither a co-simulation nor a model-exchange interface")
        return report

    spec = None
    if scenario is not None:
        if role is None:
            role = "servo" if scenario.servo.fmu is not None and scenario.servo.fmu == path.resolve() else "plant"
        spec = scenario.plant if role == "plant" else scenario.servo
        report.role = role
    parameters, role_problems = {}, False
    if spec is not None:
        report.checks.append(f"{role} mapping, units, causality, parameters")
        roles = PLANT_ROLES if role == "plant" else SERVO_ROLES
        found = check_mapping(md, path.name, role, roles, spec.role_mappings, spec.unmapped)
        bad_parameters = check_parameters(md, path.name, role, spec.parameters)
        found += check_event_targets(md, path.name, role, scenario.events,
                                     converted_variables(spec.role_mappings))  # as the loader does
        role_problems = bool(found + bad_parameters)
        for problem in found + bad_parameters:
            file, line = scenario.where(problem.key)
            where = f"{file}:{line}" if line else str(file)
            report.problems.append(f"{where}: key '{_key(problem.key)}': {problem.message}")
        # Load and try it with the scenario's parameters unless they are already reported.
        parameters = {} if bad_parameters else dict(spec.parameters)

    report.checks.append("loader")
    try:
        slave = make_fmu_slave(role or "fmu", path, parameters)
        loadable = True
    except FmuError as exc:
        report.problems.append(f"cmmvib cannot load it: {exc}")
        loadable = False
    if loadable:
        problem = _binary_problem(path, md, slave)
        if problem:
            report.problems.append(problem)
            loadable = False

    if spec is not None and loadable and not role_problems:  # (the connections need a good mapping)
        report.checks.append("connections")
        problem = _connection_problem(scenario, spec, path)
        if problem:
            report.problems.append(problem)
    if scenario is None:
        report.notes += _without_scenario_notes(md)

    if trial_steps and loadable:
        step_ns = scenario.fine_step_ns if scenario is not None else int(round(DEFAULT_TRIAL_STEP_S * 1e9))
        timeout = step_timeout_s or (spec.step_timeout_s if spec is not None else DEFAULT_TRIAL_TIMEOUT_S)
        _trial_run(report, path, parameters, int(trial_steps), step_ns, timeout)
    return report
