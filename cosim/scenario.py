"""Scenario files: a versioned YAML schema, validated with file, line and key path.

A scenario (``schema_version: 1``) says which plant and servo to use, their parameters,
the timing, the motion program, the timed events, the controller cases, the seed and
the metrics windows. Every key is documented in ``docs/runner.md``; defaults live in
:data:`DEFAULTS`. Paths are relative to the scenario file. Unknown keys, wrong types and
wrong values raise :class:`~cmmvib.cosim.errors.ScenarioError` naming the file, the line
and the key path (``motion.moves[1].duration``); ``--set`` overrides are validated the
same way and named as such.
"""

import copy
import datetime
import math
import pathlib
import re
from dataclasses import dataclass, field

import yaml

from cmmvib.cosim.errors import ScenarioError, decode_utf8
from cmmvib.cosim.mapping import (MappingProblem, RoleMapping, check_event_targets, check_mapping,
                                   check_parameters, converted_variables, parse_mapping_entry)
from cmmvib.cosim.master import EVENT_ACTIONS
from cmmvib.cosim.motion import DEFAULT_SPEED_PER_VOLT, Move, MotionProgram

__all__ = [
    "SCHEMA_VERSION",
    "DEFAULTS",
    "PLANT_ROLES",
    "SERVO_ROLES",
    "SlaveSpec",
    "CaseSpec",
    "EventSpec",
    "EffectSpec",
    "MetricsSpec",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "apply_overrides",
]

SCHEMA_VERSION = 1

#: Roles the runner needs from the plant: role -> (causality, required). ``required`` None:
#: optional and, left unmapped, served by the FMU's variable of the role's name when it has
#: one, otherwise not served (``disturbance_force``, the input the calibration's friction
#: effect drives; a plant without it cannot take that effect).
PLANT_ROLES = {
    "motor_torque": ("input", True),
    "motor_speed": ("output", True),
    "accelerometer": ("output", True),
    "carriage_position": ("output", True),
    "carriage_velocity": ("output", True),
    "arm_extension": ("input", False),
    "disturbance_force": ("input", None),
}
#: Roles the runner needs from the servo.
SERVO_ROLES = {
    "velocity_command": ("input", True),
    "motor_speed": ("input", True),
    "motor_torque": ("output", True),
}

#: Every default, in one place (units in docs/runner.md).
DEFAULTS = {
    "timing": {"fine_step": 0.25e-3, "controller_step": 2.5e-3, "initial_rest": 1.0},
    "converters": {"adc_bits": 12, "adc_range": 10.0, "dac_range": 10.0},
    "motion": {"cycles": 1, "speed_per_volt": DEFAULT_SPEED_PER_VOLT, "arm_extension": 1.0},
    "metrics": {"samples": 256, "settling_threshold": 0.1, "speed_fraction": 0.95,
                "baseline": "initial_rest"},
    "logging": {"block_steps": 400, "encoding": "cdr"},
    "seed": 1,
    "cases": [{"name": "none", "type": "none"}],
    # plant/servo: run the FMU in its own process; longest wall time a call may take [s]
    "slave": {"isolate": False, "step_timeout": 10.0},
}


@dataclass(frozen=True)
class SlaveSpec:
    """Plant or servo: an FMU (built-in when ``fmu`` is None), a role mapping, parameters.

    ``mapping`` is role -> FMU variable name (None: not served); ``role_mappings`` role ->
    :class:`~cmmvib.cosim.mapping.RoleMapping` (with ``scale``/``offset``); ``isolate`` runs
    the FMU in its own process with ``step_timeout_s`` per call (``cosim/isolation.py``).
    """

    role: str
    fmu: pathlib.Path | None
    mapping: dict
    parameters: dict
    role_mappings: dict = field(default_factory=dict)
    isolate: bool = False
    step_timeout_s: float = DEFAULTS["slave"]["step_timeout"]
    #: Built-in FMU only: which build (FMI 2 or 3; "cs" or "me", see fmus/build.py).
    fmi_version: int = 2
    interface: str = "cs"
    #: Roles the scenario does not map (left to the variable of the role's name).
    unmapped: frozenset = frozenset()


@dataclass(frozen=True)
class CaseSpec:
    """One controller case: display ``name``, registered ``type``, ``parameters``, ``line``.

    ``key`` and ``overridden`` say where an error in its parameters points.
    """

    name: str
    type: str
    parameters: dict
    line: int | None = None
    key: str = "cases"  # where its parameters are, e.g. "cases[1].parameters"
    overridden: bool = False  # given by --set, not by the file (line is then None)


@dataclass(frozen=True)
class EventSpec:
    """A timed event: ``time_s``, ``slave``, ``variable``, ``action``, ``value``, ``line``."""

    time_s: float
    slave: str
    variable: str
    action: str
    value: float
    line: int | None = None


@dataclass(frozen=True)
class EffectSpec:
    """An effect added around the plant (``cmmvib.calibrate.effects``): ``name``, ``parameters``."""

    name: str
    parameters: dict
    line: int | None = None


@dataclass(frozen=True)
class MetricsSpec:
    """Metrics windows: J(s) window length [samples], settling threshold [V],
    fraction of the commanded speed for the rise time, baseline window."""

    samples: int = 256
    settling_threshold_v: float = 0.1
    speed_fraction: float = 0.95
    baseline: str = "initial_rest"


@dataclass
class Scenario:
    """A validated scenario (see the module docstring)."""

    path: pathlib.Path
    name: str
    description: str
    plant: SlaveSpec
    servo: SlaveSpec
    fine_step_ns: int
    controller_step_ns: int
    motion: MotionProgram
    events: list
    cases: list
    seed: int
    adc_bits: int
    adc_range_v: float
    dac_range_v: float
    metrics: MetricsSpec
    log_block_steps: int
    log_encoding: str
    data: dict = field(repr=False)
    lines: dict = field(repr=False)
    text: str = field(default="", repr=False)
    overrides: list = field(default_factory=list)
    effects: list = field(default_factory=list)
    #: Key paths (tuples) that ``--set`` gave, for errors raised after loading.
    overridden: list = field(default_factory=list, repr=False)

    def stop_time_ns(self):
        """End of the run [ns]: the motion program's length."""
        return self.motion.duration_ns()

    def check_events_act(self):
        """Raise ScenarioError for an event that would never take effect in a run.

        An event acts at its slave's first step at or after its time (docs/runner.md), so
        one after the slave's last step of the motion program is never applied. Checked
        by the runner, not at loading: ``cmmvib calibrate`` replays over the data's length,
        which the motion program does not bound.
        """
        stop_ns = self.stop_time_ns()
        for i, event in enumerate(self.events):
            step_ns = self.controller_step_ns if event.slave == "controller" else self.fine_step_ns
            if int(round(event.time_s * 1e9)) > stop_ns - step_ns:
                line, note = self.where_given(("events", i, "time"))
                raise ScenarioError(
                    f"{event.time_s:g} s is after the {event.slave}'s last step of the run (at "
                    f"{(stop_ns - step_ns) * 1e-9:g} s; the run ends at {stop_ns * 1e-9:g} s: rest, moves "
                    f"and dwells); the event would never take effect{note}",
                    file=self.path, line=line, key=f"events[{i}].time")

    def where(self, path):
        """``(file, line)`` of a key path tuple, for error messages."""
        return self.path, _line_of(self.lines, path)

    def where_given(self, path):
        """``(line, note)`` for an error about a key path found after loading: its line in
        the file and ``""``, or None and ``" (set by --set)"`` when ``--set`` gave it (the
        file's line would show another value), as the loader's own errors say."""
        path = tuple(path)
        if any(path[: len(o)] == o for o in self.overridden):
            return None, " (set by --set)"
        return _line_of(self.lines, path), ""


# -- YAML with line numbers ------------------------------------------------------------
def _collect_lines(node, path, lines, file):
    lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        seen = set()
        for key_node, value_node in node.value:
            key = key_node.value
            if key in seen:
                raise ScenarioError("duplicate key", file=file, line=key_node.start_mark.line + 1,
                                    key=_format(path + (key,)))
            seen.add(key)
            lines[path + (key,)] = key_node.start_mark.line + 1
            _collect_lines(value_node, path + (key,), lines, file)
            lines[path + (key,)] = key_node.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _collect_lines(item, path + (i,), lines, file)


def _line_of(lines, path):
    """The line of a key path, or of its nearest parent in the file; None when not even
    its first key is there (the document's first line would say nothing)."""
    path = tuple(path)
    if not path:
        return lines.get(path)
    while path and path not in lines:
        path = path[:-1]
    return lines.get(path) if path else None


def _format(path):
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


#: The latest time a run can reach [ns]: its clock is an int64 count of nanoseconds (the
#: master's C loop, the logs' time stamps), about 292 years.
MAX_TIME_NS = 2**63 - 1

_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with the scalars of YAML 1.2's core schema instead of YAML 1.1's
    (PyYAML's): ``4e-4`` and ``1e12`` are numbers (1.1 wants a dot: ``4.0e-4``), so that no
    parameter gets a string; ``1:30`` is not 90 (base 60), ``yes``/``no``/``on``/``off`` are
    not booleans and ``2024-01-01`` is not a date, so that a typo is refused by its key's
    check instead of being read as something else."""


_YAML11 = {"tag:yaml.org,2002:bool", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
           "tag:yaml.org,2002:timestamp"}
_Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in _YAML11]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                              list("tTfF"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"),
                              list("-+0123456789"))


def _construct_int(loader, node):
    """YAML 1.2 integers: ``007`` is 7 (decimal), not YAML 1.1's octal; ``0o17`` and ``0x1f``."""
    text = loader.construct_scalar(node)
    if text.startswith(("0o", "0x")):
        return int(text, 0)
    return int(text, 10)


_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))


def _construct_object(self, node, deep=False):
    """A tagged scalar its constructor cannot read (``!!int 0b1``, ``!!bool maybe``,
    ``!!timestamp x``) is a YAML error at its place, not the constructor's ValueError,
    KeyError or AttributeError (a traceback naming no key)."""
    try:
        return yaml.SafeLoader.construct_object(self, node, deep)
    except (ValueError, KeyError, AttributeError, TypeError, OverflowError):
        raise yaml.constructor.ConstructorError(
            None, None, f"{node.value!r} is not a valid !!{node.tag.rsplit(':', 1)[-1]}", node.start_mark) from None


_Loader.construct_object = _construct_object


def _yaml_load(text):
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


class _Checker:
    def __init__(self, file, lines, overridden):
        self.file = file
        self.lines = lines
        self.overridden = overridden

    def error(self, path, message):
        path = tuple(path)
        for override in self.overridden:
            if path[: len(override)] == override:
                raise ScenarioError(f"{message} (set by --set)", file=self.file, key=_format(path))
        raise ScenarioError(message, file=self.file, line=_line_of(self.lines, path), key=_format(path))

    def mapping(self, value, path, allowed, required=()):
        if value is None:
            value = {}
        if not isinstance(value, dict):
            self.error(path, f"expected a mapping, got {type(value).__name__}")
        for key in value:
            if key not in allowed:
                self.error(tuple(path) + (key,),
                           f"unknown key; allowed here: {', '.join(sorted(allowed))}")
        for key in required:
            if key not in value:
                self.error(path, f"missing required key '{key}'")
        return value

    def number(self, value, path, *, minimum=None, positive=False, integer=False, maximum=None,
               expected="a number"):
        if isinstance(value, str) and _FLOAT.fullmatch(value.strip()):
            value = float(value)  # a quoted "1e5" (unquoted, _Loader reads it as a number)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.error(path, f"expected {expected}, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            self.error(path, f"expected a finite number, got {value!r}")
        if integer and int(value) != value:
            self.error(path, f"expected an integer, got {value!r}")
        if positive and not value > 0:
            self.error(path, f"must be positive, got {value!r}")
        if minimum is not None and value < minimum:
            self.error(path, f"must be at least {minimum}, got {value!r}")
        if maximum is not None and value > maximum:
            self.error(path, f"must be at most {maximum}, got {value!r}")
        return int(value) if integer else float(value)

    def seconds(self, value, path, **kwargs):
        """A time [s], checked as :meth:`number` is and within the run's clock (MAX_TIME_NS)."""
        value = self.number(value, path, **kwargs)
        if value * 1e9 > MAX_TIME_NS:
            self.error(path, f"{value:g} s is beyond the run's clock, which counts nanoseconds in 64 bits: "
                             f"at most {MAX_TIME_NS * 1e-9:.4g} s (292 years)")
        return value

    def string(self, value, path, choices=None):
        if not isinstance(value, str):
            self.error(path, f"expected a string, got {type(value).__name__} {value!r}")
        if choices is not None and value not in choices:
            self.error(path, f"'{value}' is not one of {', '.join(choices)}")
        return value

    def multiple(self, seconds, step_ns, path, what):
        ns = int(round(seconds * 1e9))
        if ns % step_ns:
            self.error(path, f"{what} {seconds:g} s is not a multiple of the controller step "
                             f"{step_ns * 1e-9:g} s")
        return ns


def _slave_spec(check, data, role, roles, base_dir):
    path = (role,)
    data = check.mapping(data, path, {"fmu", "mapping", "parameters", "isolate", "step_timeout",
                                      "fmi_version", "interface"})
    fmu = data.get("fmu", "builtin")
    check.string(fmu, path + ("fmu",))
    fmu_path = None
    if fmu != "builtin":
        fmu_path = (base_dir / fmu).resolve()
        if fmu_path.is_dir():
            check.error(path + ("fmu",), f"'{fmu_path}' is a folder; expected an FMU file (.fmu, a zip archive)")
        if not fmu_path.is_file():
            check.error(path + ("fmu",), f"FMU file '{fmu_path}' does not exist" if not fmu_path.exists()
                        else f"'{fmu_path}' is not a regular file; expected an FMU file (.fmu, a zip archive)")
    fmi_version, interface = _builtin_variant(check, data, role, fmu)
    mapping = check.mapping(data.get("mapping"), path + ("mapping",), set(roles))
    full, entries = {}, {}
    for name in roles:
        entry = parse_mapping_entry(mapping.get(name, name))
        if isinstance(entry, str):
            check.error(path + ("mapping", name), entry)
        full[name], entries[name] = entry.variable, entry
    unmapped = frozenset(name for name in roles if name not in mapping)
    taken = {entry.variable for name, entry in entries.items() if name not in unmapped}
    for name, (_, required) in roles.items():
        # An optional role left unmapped is served by the variable of its name only if that
        # variable can serve it: not when another role plays it.
        if required is None and name in unmapped and entries[name].variable in taken:
            full[name], entries[name] = None, RoleMapping(None)
    isolate = data.get("isolate", DEFAULTS["slave"]["isolate"])
    if not isinstance(isolate, bool):
        check.error(path + ("isolate",), f"expected true or false, got {isolate!r}")
    timeout = check.number(data.get("step_timeout", DEFAULTS["slave"]["step_timeout"]),
                           path + ("step_timeout",), positive=True)
    from cmmvib.cosim.isolation import MAX_TIMEOUT_S

    if timeout > MAX_TIMEOUT_S:
        check.error(path + ("step_timeout",), f"must be at most {MAX_TIMEOUT_S} s (24.8 days: the wait for the "
                                              f"FMU's process counts milliseconds in 32 bits), got {timeout!r}")
    parameters = dict(check.mapping(data.get("parameters"), path + ("parameters",),
                                    set(data.get("parameters") or {})))
    for key, value in list(parameters.items()):
        # true/false is a Boolean parameter's value; whether each value suits its variable's
        # type (number, integer, boolean) and range is checked against the FMU (_check_fmu)
        if not isinstance(value, bool):
            number = check.number(value, path + ("parameters", key),
                                  expected="a number (or true/false for a Boolean parameter)")
            parameters[key] = value if isinstance(value, (int, float)) else number
    return SlaveSpec(role, fmu_path, full, dict(parameters), entries, isolate, timeout, fmi_version, interface,
                     unmapped)


def _builtin_variant(check, data, role, fmu):
    """``fmi_version`` and ``interface`` of a built-in FMU (a file's are read from the file)."""
    from cmmvib.fmus.build import model_sources

    for key in ("fmi_version", "interface"):
        if key in data and fmu != "builtin":
            check.error((role, key), f"'{key}' selects a build of the built-in FMU; the FMI version and "
                                     f"interface of the file '{fmu}' are read from its model description")
    fmi_version = data.get("fmi_version", 2)
    if fmi_version not in (2, 3) or isinstance(fmi_version, bool):
        check.error((role, "fmi_version"), f"expected 2 or 3, got {fmi_version!r}")
    interface = check.string(data.get("interface", "cs"), (role, "interface"), ("cs", "me"))
    try:
        model_sources(_BUILTIN_MODELS[role], fmi_version, interface)
    except ValueError as exc:
        check.error((role, "interface"), str(exc))
    return fmi_version, interface


#: The built-in FMU of each slave role.
_BUILTIN_MODELS = {"plant": "CmmPlant", "servo": "ServoLoop"}


def _check_fmu(check, spec, roles, fmu_path, events=(), seed=None):
    """Check mapping (names, causality, units), parameters and the events on this slave
    against the FMU (cosim/mapping.py); ``seed``, the scenario's, as the value of the
    plant's ``noise_seed`` that the runner gives it unless ``plant.parameters`` sets it."""
    import fmpy

    from cmmvib.fmus.build import exclusive_minimums

    try:
        md = fmpy.read_model_description(str(fmu_path))
    except Exception as exc:  # noqa: BLE001 - fmpy raises bare exceptions
        check.error((spec.role, "fmu"), f"cannot read the FMU '{fmu_path}': {exc}")
    entries = spec.role_mappings or {role: RoleMapping(name) for role, name in spec.mapping.items()}
    for role, (causality, required) in roles.items():
        # An optional role left unmapped is served only by a variable of its name that can
        # serve it; otherwise by nothing (no error: the scenario never asked for it).
        if required is None and role in spec.unmapped and check_mapping(
                md, fmu_path.name, spec.role, {role: (causality, False)}, entries):
            spec.mapping[role] = None
            entries[role] = spec.role_mappings[role] = RoleMapping(None)
    problems = check_mapping(md, fmu_path.name, spec.role, roles, entries, spec.unmapped)
    # the built-in FMUs' parameters that must not be 0 (or their lower bound), from model.c
    exclusive = exclusive_minimums(_BUILTIN_MODELS[spec.role]) if spec.fmu is None else None
    problems += check_parameters(md, fmu_path.name, spec.role, spec.parameters, exclusive)
    problems += check_event_targets(md, fmu_path.name, spec.role, events, converted_variables(entries))
    if seed is not None and "noise_seed" not in spec.parameters and any(
            v.name == "noise_seed" and v.causality == "parameter" for v in md.modelVariables):
        # (an Integer, 32 bits in the built-in plant: a larger seed would wrap around)
        problems += [MappingProblem(("seed",), f"the seed is the plant's noise_seed: {p.message}")
                     for p in check_parameters(md, fmu_path.name, spec.role, {"noise_seed": seed})]
    if problems:
        check.error(problems[0].key, problems[0].message)


def _builtin(model, fmi_version=2, interface="cs"):
    from cmmvib.fmus.build import ensure_built

    return ensure_built(model, fmi_version=fmi_version, interface=interface)


#: Values YAML's tags make that the JSON of a log's metadata (the scenario, ``cmmvib.run``)
#: cannot hold, by what the file writes.
_NOT_PLAIN = {bytes: "!!binary", set: "!!set", datetime.date: "!!timestamp", datetime.datetime: "!!timestamp"}


def _check_plain(check, node, path=()):
    """A ScenarioError at the first ``!!binary``, ``!!set`` or ``!!timestamp`` value or key in the data: a
    scenario goes into its logs as JSON (``cmmvib.run``), which holds numbers, strings,
    true/false, null, lists and mappings only, also where no other check looks (``description``)."""
    why = "which a scenario cannot hold (its logs keep it as JSON)"
    if isinstance(node, dict):
        for key, value in node.items():
            if type(key) in _NOT_PLAIN:
                check.error(path + (key,), f"a {_NOT_PLAIN[type(key)]} key, {why}: expected a string")
            _check_surrogate(check, key, path, f"its key {ascii(key)}")  # (the key path cannot show it)
            _check_plain(check, value, path + (key,))
    elif isinstance(node, (list, tuple)):
        for i, item in enumerate(node):
            _check_plain(check, item, path + (i,))
    elif type(node) in _NOT_PLAIN:
        check.error(path, f"a {_NOT_PLAIN[type(node)]} value, {why}: expected a number, a string, "
                          "true/false, null, a list or a mapping")
    else:
        _check_surrogate(check, node, path)


_SURROGATE = re.compile("[\ud800-\udfff]")


def _check_surrogate(check, text, path, what="it"):
    """A string with a lone surrogate (a double-quoted ``"\\ud800"``: no character, and UTF-8
    cannot encode it) is refused: in the name or a case name it ended in a UnicodeEncodeError
    traceback at the run's folder, the log's metadata or the J(s) table."""
    if isinstance(text, str):
        match = _SURROGATE.search(text)
        if match:
            check.error(path, f"{what} holds \\u{ord(match.group()):04x}, a lone UTF-16 surrogate, which is no character "
                              "(UTF-8, file names and the logs cannot hold it): remove the escape")


TOP_KEYS = {"schema_version", "name", "description", "plant", "servo", "timing", "converters",
            "motion", "events", "cases", "seed", "metrics", "logging", "effects"}


def parse_scenario(data, lines, path, overridden=(), check_fmus=True):
    """Validate loaded YAML data.

    Parameters
    ----------
    data : dict
        The document.
    lines : dict
        Key path tuple -> line number.
    path : pathlib.Path
        The scenario file (for messages and relative paths).
    overridden : sequence of tuple
        Key paths set by ``--set`` (their errors say so).
    check_fmus : bool
        Read the FMUs (building the built-in ones) to check mappings and parameters.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
    """
    path = pathlib.Path(path)
    check = _Checker(path, lines, [tuple(o) for o in overridden])
    data = check.mapping(data, (), TOP_KEYS, required=("schema_version", "motion"))
    _check_plain(check, data)
    version = data["schema_version"]
    if version != SCHEMA_VERSION:
        check.error(("schema_version",), f"unsupported schema version {version!r}; this cmmvib "
                                         f"reads version {SCHEMA_VERSION}")
    base_dir = path.parent
    plant = _slave_spec(check, data.get("plant"), "plant", PLANT_ROLES, base_dir)
    servo = _slave_spec(check, data.get("servo"), "servo", SERVO_ROLES, base_dir)

    timing = check.mapping(data.get("timing"), ("timing",), set(DEFAULTS["timing"]))
    timing = {**DEFAULTS["timing"], **timing}
    fine = check.seconds(timing["fine_step"], ("timing", "fine_step"), positive=True)
    ctrl = check.seconds(timing["controller_step"], ("timing", "controller_step"), positive=True)
    rest = check.seconds(timing["initial_rest"], ("timing", "initial_rest"), minimum=0.0)
    fine_ns, ctrl_ns = int(round(fine * 1e9)), int(round(ctrl * 1e9))
    for key, seconds, ns in (("fine_step", fine, fine_ns), ("controller_step", ctrl, ctrl_ns)):
        if ns < 1 or abs(seconds * 1e9 - ns) > 1e-6 * ns:  # (what the steps' arithmetic rounds away)
            check.error(("timing", key), f"must be a whole number of nanoseconds (the run's clock counts them), "
                                         f"got {seconds:g} s")
    if ctrl_ns % fine_ns:
        check.error(("timing", "controller_step"),
                    f"must be a multiple of timing.fine_step ({fine:g} s), got {ctrl:g} s")
    check.multiple(rest, ctrl_ns, ("timing", "initial_rest"), "the rest")

    conv = check.mapping(data.get("converters"), ("converters",), set(DEFAULTS["converters"]))
    conv = {**DEFAULTS["converters"], **conv}
    adc_bits = check.number(conv["adc_bits"], ("converters", "adc_bits"), integer=True,
                            minimum=2, maximum=24)
    adc_range = check.number(conv["adc_range"], ("converters", "adc_range"), positive=True)
    dac_range = check.number(conv["dac_range"], ("converters", "dac_range"), positive=True)

    motion = check.mapping(data.get("motion"), ("motion",),
                           {"cycles", "speed_per_volt", "arm_extension", "moves"},
                           required=("moves",))
    cycles = check.number(motion.get("cycles", DEFAULTS["motion"]["cycles"]), ("motion", "cycles"),
                          integer=True, minimum=1)
    speed_per_volt = check.number(motion.get("speed_per_volt", DEFAULTS["motion"]["speed_per_volt"]),
                                  ("motion", "speed_per_volt"), positive=True)
    default_ext = check.number(motion.get("arm_extension", DEFAULTS["motion"]["arm_extension"]),
                               ("motion", "arm_extension"), minimum=0.0, maximum=1.0)
    moves_data = motion["moves"]
    if not isinstance(moves_data, list) or not moves_data:
        check.error(("motion", "moves"), "expected a non-empty list of moves")
    moves = []
    for i, move in enumerate(moves_data):
        mp = ("motion", "moves", i)
        move = check.mapping(move, mp, {"direction", "speed", "command", "duration", "dwell",
                                        "arm_extension"}, required=("direction", "duration"))
        direction = check.string(move["direction"], mp + ("direction",), ("+X", "-X"))
        if ("speed" in move) == ("command" in move):
            check.error(mp, "give exactly one of 'speed' [m/s] or 'command' [V]")
        if "speed" in move:
            command = check.number(move["speed"], mp + ("speed",), minimum=0.0) / speed_per_volt
        else:
            command = check.number(move["command"], mp + ("command",), minimum=0.0)
        if command > dac_range:
            check.error(mp + ("speed" if "speed" in move else "command",),
                        f"the command {command:g} V exceeds the D/A range {dac_range:g} V")
        duration = check.seconds(move["duration"], mp + ("duration",), positive=True)
        dwell = check.seconds(move.get("dwell", 0.0), mp + ("dwell",), minimum=0.0)
        check.multiple(duration, ctrl_ns, mp + ("duration",), "the duration")
        check.multiple(dwell, ctrl_ns, mp + ("dwell",), "the dwell")
        extension = check.number(move.get("arm_extension", default_ext), mp + ("arm_extension",),
                                 minimum=0.0, maximum=1.0)
        moves.append(Move(1 if direction == "+X" else -1, command, duration, dwell, extension))
    program = MotionProgram(tuple(moves), cycles, rest, speed_per_volt)
    length_ns = int(round(rest * 1e9)) + cycles * sum(int(round(m.duration_s * 1e9)) + int(round(m.dwell_s * 1e9))
                                                      for m in moves)
    if length_ns > MAX_TIME_NS:
        check.error(("motion", "cycles" if cycles > 1 else "moves"),
                    f"the run would last {length_ns * 1e-9:g} s (the rest, then {cycles} cycle(s) of moves and "
                    f"dwells), beyond its clock, which counts nanoseconds in 64 bits: at most "
                    f"{MAX_TIME_NS * 1e-9:.4g} s (292 years)")

    events = []
    events_data = data.get("events") or []
    if not isinstance(events_data, list):
        check.error(("events",), "expected a list of events")
    for i, event in enumerate(events_data):
        ep = ("events", i)
        event = check.mapping(event, ep, {"time", "variable", "action", "value"},
                              required=("time", "variable", "action"))
        time_s = check.seconds(event["time"], ep + ("time",), minimum=0.0)
        variable = check.string(event["variable"], ep + ("variable",))
        if variable.count(".") < 1:
            check.error(ep + ("variable",), "write the variable as 'slave.variable', "
                                            "e.g. plant.disturbance_force")
        slave, name = variable.split(".", 1)
        if slave not in ("plant", "servo", "controller"):
            check.error(ep + ("variable",), f"unknown slave '{slave}'; events can manipulate "
                                            "plant, servo or controller")
        action = check.string(event["action"], ep + ("action",), EVENT_ACTIONS)
        if action != "reset" and "value" not in event:
            check.error(ep, f"action '{action}' needs a 'value'")
        value = check.number(event.get("value", 0.0), ep + ("value",))
        events.append(EventSpec(time_s, slave, name, action, value, _line_of(lines, ep)))

    cases_data = data.get("cases", DEFAULTS["cases"])
    if not isinstance(cases_data, list) or not cases_data:
        check.error(("cases",), "expected a non-empty list of cases")
    cases, names = [], set()
    for i, case in enumerate(cases_data):
        cp = ("cases", i)
        if isinstance(case, str):
            case = {"name": case, "type": case}
        case = check.mapping(case, cp, {"name", "type", "parameters"}, required=("type",))
        ctype = check.string(case["type"], cp + ("type",))
        name = check.string(case.get("name", ctype), cp + ("name",))
        if not _file_name_ok(name):
            check.error(cp + ("name",), f"case name {name!r} is its log's file name (<name>.mcap in "
                                        "the output folder): it must not be empty, start with '.' "
                                        "or hold '/' or '\\'")
        if name in names:
            check.error(cp + ("name",), f"case name '{name}' is used twice")
        names.add(name)
        parameters = case.get("parameters") or {}
        if not isinstance(parameters, dict):
            check.error(cp + ("parameters",), "expected a mapping")
        overridden = any(cp[: len(o)] == o or o[: len(cp)] == cp for o in check.overridden)
        cases.append(CaseSpec(name, ctype, dict(parameters), None if overridden else _line_of(lines, cp),
                              _format(cp + ("parameters",)), overridden))

    effects = []
    effects_data = data.get("effects") or []
    if not isinstance(effects_data, list):
        check.error(("effects",), "expected a list of effects (name and parameters)")
    if effects_data:
        from cmmvib.calibrate.effects import validate_effect  # the effect library owns its schema
    for i, effect in enumerate(effects_data):
        xp = ("effects", i)
        effect = check.mapping(effect, xp, {"name", "parameters"}, required=("name",))
        name = check.string(effect["name"], xp + ("name",))
        parameters = check.mapping(effect.get("parameters"), xp + ("parameters",),
                                   set(effect.get("parameters") or {}))
        try:
            validate_effect(name, parameters)
        except (KeyError, ValueError) as exc:
            check.error(xp, exc.args[0] if exc.args else str(exc))
        effects.append(EffectSpec(name, dict(parameters), _line_of(lines, xp)))

    seed = check.number(data.get("seed", DEFAULTS["seed"]), ("seed",), integer=True, minimum=0)

    metrics = check.mapping(data.get("metrics"), ("metrics",), set(DEFAULTS["metrics"]))
    metrics = {**DEFAULTS["metrics"], **metrics}
    metrics_spec = MetricsSpec(
        check.number(metrics["samples"], ("metrics", "samples"), integer=True, minimum=1),
        check.number(metrics["settling_threshold"], ("metrics", "settling_threshold"), positive=True),
        check.number(metrics["speed_fraction"], ("metrics", "speed_fraction"), positive=True,
                     maximum=1.0),
        check.string(metrics["baseline"], ("metrics", "baseline"), ("initial_rest", "none")),
    )
    if metrics_spec.baseline == "initial_rest" and rest <= 0:
        check.error(("timing", "initial_rest"), "the baseline needs a rest before the first move; "
                                                "set metrics.baseline: none or a positive rest")

    log = check.mapping(data.get("logging"), ("logging",), set(DEFAULTS["logging"]))
    log = {**DEFAULTS["logging"], **log}
    block = check.number(log["block_steps"], ("logging", "block_steps"), integer=True, minimum=1)
    encoding = check.string(log["encoding"], ("logging", "encoding"), ("cdr", "json"))

    for spec in (plant, servo):  # (a model-exchange FMU is stepped by the master's own solver)
        if spec.fmu is None and spec.interface == "cs":
            from cmmvib.fmus.build import fixed_solver_step_ns

            solver_ns = fixed_solver_step_ns(_BUILTIN_MODELS[spec.role])
            if fine_ns % solver_ns:
                check.error(("timing", "fine_step"),
                            f"must be a multiple of the built-in {_BUILTIN_MODELS[spec.role]} FMU's fixed "
                            f"solver step, {solver_ns * 1e-9:g} s (co-simulation), got {fine:g} s")

    if check_fmus:
        for spec, roles, model in ((plant, PLANT_ROLES, "CmmPlant"), (servo, SERVO_ROLES, "ServoLoop")):
            fmu_path = spec.fmu if spec.fmu is not None else _builtin(model, spec.fmi_version, spec.interface)
            _check_fmu(check, spec, roles, fmu_path, events, seed if spec.role == "plant" else None)

    name = data.get("name", path.stem)
    name = str(name) if isinstance(name, (int, float)) and not isinstance(name, bool) else check.string(
        name, ("name",))
    return Scenario(
        path=path, name=name, description=str(data.get("description", "")),
        plant=plant, servo=servo, fine_step_ns=fine_ns, controller_step_ns=ctrl_ns, motion=program,
        events=events, cases=cases, seed=seed, adc_bits=adc_bits, adc_range_v=adc_range,
        dac_range_v=dac_range, metrics=metrics_spec, log_block_steps=block, log_encoding=encoding,
        data=data, lines=lines, effects=effects, overridden=list(check.overridden),
    )


_INDEXED = re.compile(r"^(.+?)((?:\[-?\d+\])+)$")


def _parse_key_path(text):
    """``motion.moves.0.duration``; ``moves[0]``, as the errors write it, stays one part
    here and is split by :func:`_split_indexed` where the data has a list there (a
    parameter's own name may hold brackets: ``k[2]``)."""
    parts = []
    for part in text.split("."):
        if not part:
            raise ScenarioError(f"--set '{text}': empty key in the path", key=text)
        parts.append(int(part) if part.lstrip("-").isdigit() else part)
    return tuple(parts)


def _split_indexed(node, part):
    """``("moves", 0)`` for the part ``moves[0]`` when ``node["moves"]`` is a list; else
    ``(part,)``."""
    match = _INDEXED.match(part) if isinstance(part, str) else None
    if match is None or not isinstance(node, dict) or not isinstance(node.get(match.group(1)), list):
        return (part,)
    return (match.group(1), *(int(i) for i in re.findall(r"-?\d+", match.group(2))))


def _expand_indexed(data, path):
    """The key path with each ``name[i]`` split where the data holds a list under ``name``."""
    out, node = [], data
    for part in path:
        pieces = _split_indexed(node, part)
        out.extend(pieces)
        for piece in pieces:
            if isinstance(node, dict):
                node = node.get(piece)
            elif isinstance(node, list) and isinstance(piece, int) and -len(node) <= piece < len(node):
                node = node[piece]
            else:
                node = None
    return tuple(out)


def apply_overrides(data, overrides, file=None):
    """Apply ``--set key.path=value`` overrides (the value is read as YAML).

    Parameters
    ----------
    data : dict
        The document (changed in place).
    overrides : sequence of str
        ``"motion.cycles=4"``, ``"motion.moves.0.duration=1.5"`` (or ``moves[0]``), ...
    file : str or pathlib.Path, optional
        The scenario file, named in the errors.

    Returns
    -------
    list of tuple
        The key paths that were set.

    Raises
    ------
    ScenarioError
        A malformed override or a path through a missing list item.
    """
    paths = []
    for text in overrides:
        if "=" not in text:
            raise ScenarioError(f"--set '{text}': write it as key.path=value", key=text, file=file)
        key, raw = text.split("=", 1)
        path = _expand_indexed(data, _parse_key_path(key.strip()))
        try:
            value = _yaml_load(raw)
        except yaml.YAMLError as exc:  # (its problem, as for the file: str(exc) is a multi-line excerpt)
            mark = getattr(exc, "problem_mark", None)
            problem = getattr(exc, "problem", None) or str(exc)
            where = "" if mark is None else (f" (at character {mark.column + 1} of the value"
                                             + (f"'s line {mark.line + 1})" if mark.line else ")"))
            raise ScenarioError(f"--set '{text}': the value is not valid YAML: {problem}{where}", key=key,
                                file=file) from None
        node = data
        for i, part in enumerate(path[:-1]):
            if isinstance(node, list):
                if not isinstance(part, int) or not -len(node) <= part < len(node):
                    raise ScenarioError(f"--set '{text}': no list item {part} (the list has {len(node)})",
                                        key=_format(path[: i + 1]), file=file)
                node = node[part]
            elif isinstance(node, dict):
                following = path[i + 1]
                if part not in node and isinstance(following, int):  # (not a mapping {0: ...})
                    where = _format(path[: i + 1])
                    raise ScenarioError(f"--set '{text}': the scenario has no list '{where}' to take item "
                                        f"{following} of; set the whole list: --set '{where}=[...]'",
                                        key=where, file=file)
                node = node.setdefault(part, {})
            else:
                raise ScenarioError(f"--set '{text}': '{_format(path[:i])}' is not a mapping or list",
                                    key=_format(path[: i + 1]), file=file)
        last = path[-1]
        if isinstance(node, list):
            if not isinstance(last, int) or not -len(node) <= last < len(node):
                raise ScenarioError(f"--set '{text}': no list item {last} (the list has {len(node)})",
                                    key=_format(path), file=file)
            node[last] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ScenarioError(f"--set '{text}': cannot set a key inside a {type(node).__name__}",
                                key=_format(path), file=file)
        paths.append(path)
    return paths


def scenario_folder(scenario):
    """The scenario's name as an output folder's (``runs/<name>``, ``compare``'s
    ``OUT/<name>``); a ScenarioError when it cannot be one (empty, a leading ``.``, a
    ``/`` or ``\\``: it would write elsewhere)."""
    name = scenario.name
    if _file_name_ok(name):
        return name
    given = "name" in scenario.data
    where = f"scenario name {name!r}" if given else f"the file's name {name!r} (the scenario has no 'name')"
    line, note = scenario.where_given(("name",)) if given else (None, "")
    raise ScenarioError(f"{where} is the output folder (runs/<name>): it must not be empty, start with '.' or "
                        f"hold '/' or '\\'; give another name, or --out{note}", file=scenario.path,
                        line=line, key="name" if given else None)


def _file_name_ok(name):
    """Whether a name can be a file or folder name inside the output folder (no path)."""
    return bool(name) and not name.startswith(".") and not any(c in name for c in "/\\\0")


def load_scenario(path, overrides=(), check_fmus=True):
    """Read, override and validate a scenario file.

    Parameters
    ----------
    path : str or pathlib.Path
        The YAML file.
    overrides : sequence of str, optional
        ``key.path=value`` strings (``--set``).
    check_fmus : bool, optional
        Check mappings and parameters against the FMUs (default True).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Missing file, malformed YAML, unknown key, wrong type or value; the message
        names the file, the line and the key path.
    """
    path = pathlib.Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"cannot read the scenario: {exc.strerror}", file=path) from None
    try:
        text = decode_utf8(raw)
    except ValueError as exc:
        raise ScenarioError(str(exc), file=path) from None
    try:
        node = yaml.compose(text, Loader=_Loader)
        data = _yaml_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError(f"malformed YAML: {problem}", file=path,
                            line=None if mark is None else mark.line + 1) from None
    lines = {}
    if node is not None:
        _collect_lines(node, (), lines, path)
    if not isinstance(data, dict):
        raise ScenarioError("a scenario is a YAML mapping (key: value lines)", file=path, line=1)
    data = copy.deepcopy(data)
    overridden = apply_overrides(data, overrides, path)
    scenario = parse_scenario(data, lines, path, overridden, check_fmus)
    scenario.text = text
    scenario.overrides = list(overrides)
    return scenario
