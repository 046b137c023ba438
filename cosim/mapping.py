"""Role mapping: which variable of a (third-party) FMU plays which role for the runner.

The runner needs a few signals from the plant and the servo, called *roles*
(``motor_torque``, ``motor_speed``, ``accelerometer``, ...; the contract of
``docs/third_party_fmus.md``, "Roles"). A scenario maps each role to a variable of its FMU::

    plant:
      fmu: vendor_plant.fmu
      mapping:
        motor_torque: tau_in                            # same unit: just a name
        motor_speed: {variable: omega_rpm, scale: 0.10471975511965977}
        accelerometer: {variable: acc_out, scale: 0.001}   # mV -> V
        arm_extension: null                             # optional role, not served

A value in the runner's unit is ``scale * fmu_value + offset`` (inputs go the other
way: ``fmu_value = (value - offset) / scale``). This module

* says what each role needs (:data:`ROLE_UNITS`, causality from the scenario's role
  tables) and checks a mapping against an FMU's model description
  (:func:`check_mapping`): the variable exists, is real-valued, has the role's
  causality, and its declared unit is the role's unit unless a ``scale`` is given
  (units are compared by name and, where the FMU defines them, by their SI base
  units; a unit the FMU does not declare is not checked), and that no variable plays
  two roles (an input takes one connection; an output is converted and logged once,
  in one role's unit);
* checks parameters set by name (:func:`check_parameters`): each exists, is a
  parameter (or an input, whose start value it sets), is not a constant and has a
  type the runner can set (Real, Float64; Integer, Int8 ... UInt64; Boolean), and its
  value suits that type and the declared range;
* converts values at run time (:class:`ScaledSlave`), a wrapper around any slave that
  exposes the FMU's variables under their own names with the mapped ones in the
  runner's units.

Every check returns :class:`MappingProblem` objects with the key path of the scenario
entry at fault, so the scenario loader can name file, line and key and ``cmmvib fmus
validate`` can list them all.
"""

import math
from dataclasses import dataclass

import numpy as np

from cmmvib.cosim.fmu_slave import INTEGER_RANGES
from cmmvib.cosim.slave import RealPort, Slave, Variable

__all__ = [
    "ROLE_UNITS",
    "ROLE_BASE_UNITS",
    "RoleMapping",
    "MappingProblem",
    "parse_mapping_entry",
    "is_real",
    "variable_unit",
    "check_mapping",
    "check_parameters",
    "check_event_targets",
    "converted_variables",
    "ScaledSlave",
    "fmu_slave_for",
]

#: The unit each role carries in the runner (the built-in FMUs' contract).
ROLE_UNITS = {
    "plant": {
        "motor_torque": "N.m",
        "motor_speed": "rad/s",
        "accelerometer": "V",
        "carriage_position": "m",
        "carriage_velocity": "m/s",
        "arm_extension": "1",
        "disturbance_force": "N",
    },
    "servo": {
        "velocity_command": "V",
        "motor_speed": "rad/s",
        "motor_torque": "N.m",
    },
}

#: SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) of the role units, as the
#: built-in model descriptions define them; an FMU unit with the same exponents,
#: factor 1 and offset 0 is the same unit under another name.
ROLE_BASE_UNITS = {
    "N.m": (1, 2, -2, 0, 0, 0, 0, 0),
    "rad/s": (0, 0, -1, 0, 0, 0, 0, 1),
    "V": (1, 2, -3, -1, 0, 0, 0, 0),
    "m": (0, 1, 0, 0, 0, 0, 0, 0),
    "m/s": (0, 1, -1, 0, 0, 0, 0, 0),
    "1": (0, 0, 0, 0, 0, 0, 0, 0),
    "N": (1, 1, -2, 0, 0, 0, 0, 0),
}

#: Real types the FMU slaves exchange (FMI 3.0 Float32 variables are not exchanged).
_REAL_TYPES = ("Real", "Float64")
#: The integer types the FMU slaves set by name (one table: cosim/fmu_slave.py).
_INTEGER_TYPES = tuple(INTEGER_RANGES)
_SETTABLE_TYPES = _REAL_TYPES + _INTEGER_TYPES + ("Boolean",)


@dataclass(frozen=True)
class RoleMapping:
    """One role's entry: the FMU ``variable`` (None: role not served), ``scale``, ``offset``.

    ``scale`` is None when the scenario gives none (then units must match); a value in
    the runner's unit is ``scale * fmu_value + offset``.
    """

    variable: str | None
    scale: float | None = None
    offset: float = 0.0

    @property
    def converts(self):
        """Whether values are converted (a scale other than 1 or an offset other than 0)."""
        return (self.scale is not None and self.scale != 1.0) or self.offset != 0.0


@dataclass(frozen=True)
class MappingProblem:
    """Something that keeps an FMU from playing its role.

    Attributes
    ----------
    key : tuple
        Key path of the scenario entry at fault, e.g. ``("plant", "mapping", "motor_speed")``.
    message : str
        What is wrong and what to do; names the FMU file and the variable.
    """

    key: tuple
    message: str


def parse_mapping_entry(value):
    """A :class:`RoleMapping` from a scenario value, or a str saying what is wrong.

    Parameters
    ----------
    value : str, None or mapping
        ``"name"``, ``None`` (role not served) or ``{variable, scale, offset}``.

    Returns
    -------
    RoleMapping or str
        The entry, or an error message (the caller knows file, line and key).
    """
    if value is None:
        return RoleMapping(None)
    if isinstance(value, str):
        return RoleMapping(value)
    if not isinstance(value, dict):
        return (f"expected a variable name, null or {{variable, scale, offset}}, got "
                f"{type(value).__name__} {value!r}")
    unknown = sorted(set(value) - {"variable", "scale", "offset"})
    if unknown:
        return f"unknown key '{unknown[0]}'; allowed here: offset, scale, variable"
    variable = value.get("variable")
    if not isinstance(variable, str):
        return "give the FMU variable as 'variable: name'"
    numbers = {}
    for key in ("scale", "offset"):
        if key in value:
            number = value[key]
            if isinstance(number, str):
                try:
                    number = float(number)  # YAML 1.1 reads 1e-3 as a string
                except ValueError:
                    pass
            if isinstance(number, bool) or not isinstance(number, (int, float)) or not math.isfinite(number):
                return f"'{key}' must be a finite number, got {value[key]!r}"
            numbers[key] = float(number)
    if numbers.get("scale") == 0.0:
        return "'scale' must not be 0"
    return RoleMapping(variable, numbers.get("scale"), numbers.get("offset", 0.0))


def is_real(variable):
    """Whether an fmpy model variable is a real the slaves exchange (FMI 2 Real, FMI 3 Float64)."""
    return variable.type in _REAL_TYPES


def variable_unit(variable):
    """The declared unit of an fmpy model variable ('' when none)."""
    unit = getattr(variable, "unit", None)
    if not unit and getattr(variable, "declaredType", None) is not None:
        unit = getattr(variable.declaredType, "unit", None)
    return unit or ""


def _a(word):
    # "an Int8", "an input", "a UInt8" (said "you-int")
    return ("an " if str(word)[:1] in "aeiouAEIO" else "a ") + str(word)


def _base_unit(model_description, name):
    for unit in getattr(model_description, "unitDefinitions", None) or []:
        if unit.name == name and unit.baseUnit is not None:
            b = unit.baseUnit
            exponents = (b.kg, b.m, b.s, b.A, b.K, b.mol, b.cd, b.rad)
            return tuple(int(e or 0) for e in exponents), float(b.factor or 1.0), float(b.offset or 0.0)
    return None


def _unit_problem(model_description, fmu_unit, role_unit):
    """None when ``fmu_unit`` is ``role_unit``; else a sentence, with a hint at the scale."""
    if not fmu_unit or fmu_unit == role_unit:
        return None
    base = _base_unit(model_description, fmu_unit)
    role_base = ROLE_BASE_UNITS.get(role_unit)
    if base is not None and role_base is not None and base[0] == role_base:
        exponents, factor, offset = base
        if factor == 1.0 and offset == 0.0:
            return None
        hint = f"scale: {factor!r}" + (f", offset: {offset!r}" if offset else "")
        return (f"its unit '{fmu_unit}' is {factor:g} {role_unit}"
                + (f" + {offset:g}" if offset else "") + f"; give {hint} in the mapping")
    return (f"its unit is '{fmu_unit}', the role needs '{role_unit}'; give a 'scale' (and "
            "'offset' if needed) that turns the FMU value into the role's unit")


def check_mapping(model_description, fmu_name, slave_role, roles, mapping, unmapped=()):
    """Check a role mapping against a model description.

    Parameters
    ----------
    model_description : fmpy.model_description.ModelDescription
    fmu_name : str
        The FMU file name, for messages.
    slave_role : {"plant", "servo"}
        Which slave (key prefix and unit table).
    roles : mapping of str to (causality, required)
        The roles of that slave (``scenario.PLANT_ROLES`` or ``SERVO_ROLES``); ``required``
        None: optional, and served by a variable of its name only if one can serve it.
    mapping : mapping of str to RoleMapping
        The scenario's entries, one per role.
    unmapped : collection of str, optional
        The roles the scenario does not map; those with ``required`` None are not
        checked (whether they are served is the loader's decision, not a problem).

    Returns
    -------
    list of MappingProblem
        Empty when the FMU can play the role: the problems of each role's variable, then
        one for each variable two roles would share.
    """
    problems = []
    variables = {v.name: v for v in model_description.modelVariables}
    units = ROLE_UNITS.get(slave_role, {})
    for role, (causality, required) in roles.items():
        if required is None and role in unmapped:
            continue
        key = (slave_role, "mapping", role)
        entry = mapping.get(role, RoleMapping(role))
        if entry.variable is None:
            if required:
                problems.append(MappingProblem(key, f"role '{role}' is required; map it to "
                                                    f"{_a(causality)} of the FMU '{fmu_name}'"))
            continue
        name = entry.variable
        variable = variables.get(name)
        candidates = ", ".join(v.name for v in model_description.modelVariables
                               if v.causality == causality and is_real(v)) or "none"
        if variable is None:
            optional = "" if required else f"; or '{role}: null' to leave this optional role unconnected"
            problems.append(MappingProblem(
                key, f"the FMU '{fmu_name}' has no real {causality} '{name}' for role '{role}'; its real "
                     f"{causality}s: {candidates}{optional}"))
            continue
        if variable.causality != causality:
            problems.append(MappingProblem(
                key, f"role '{role}' needs {_a(causality)}, but '{name}' is {_a(variable.causality)} of "
                     f"the FMU '{fmu_name}'; its real {causality}s: {candidates}"))
            continue
        if not is_real(variable):
            problems.append(MappingProblem(
                key, f"role '{role}' needs a real variable (FMI 2.0 Real or FMI 3.0 Float64), but "
                     f"'{name}' of the FMU '{fmu_name}' is {_a(variable.type)}"
                     + ("; 32-bit reals are not exchanged: export it as Float64" if variable.type == "Float32"
                        else "")))
            continue
        if entry.scale is None and role in units:
            unit_problem = _unit_problem(model_description, variable_unit(variable), units[role])
            if unit_problem:
                problems.append(MappingProblem(
                    key, f"'{name}' of the FMU '{fmu_name}' for role '{role}': {unit_problem}"))
    return problems + _shared_variables(fmu_name, slave_role, roles, mapping, unmapped)


def _shared_variables(fmu_name, slave_role, roles, mapping, unmapped=()):
    """Problems for FMU variables that play more than one role (part of :func:`check_mapping`).

    Two input roles on one variable would be two connections into one input; two output
    roles would share one conversion (the slave converts and logs a variable once, in
    one role's unit), so one of them would get the other's scale. Neither can be run
    correctly, so both are refused before anything is built.

    Returns one :class:`MappingProblem` per shared variable, keyed at the last role
    (in ``roles`` order) the scenario maps to it; a role in ``unmapped`` takes the
    variable of its own name, which the message says.
    """
    players = {}
    for role in roles:
        entry = mapping.get(role, RoleMapping(role))
        if entry.variable is not None:
            players.setdefault(entry.variable, []).append(role)
    problems = []
    for variable, shared in players.items():
        if len(shared) < 2:
            continue
        mapped = [role for role in shared if role not in unmapped]
        key_role = (mapped or shared)[-1]
        named = ", ".join(f"'{role}'" + (" (not mapped: its own name)" if role in unmapped else "")
                          for role in shared)
        problems.append(MappingProblem(
            (slave_role, "mapping", key_role),
            f"roles {named} map to one variable, '{variable}' of the FMU '{fmu_name}': a variable plays one role "
            "only (an input takes one connection; an output is converted and logged once, in one "
            "role's unit); map each role to a variable of its own (an optional role to null)"))
    return problems


def check_parameters(model_description, fmu_name, slave_role, parameters, exclusive_minimums=None):
    """Check parameters set by name against a model description.

    Parameters
    ----------
    model_description : fmpy.model_description.ModelDescription
    fmu_name : str
        The FMU file name, for messages.
    slave_role : str
        Key prefix (``"plant"`` or ``"servo"``).
    parameters : mapping of str to float
        Name -> value.
    exclusive_minimums : mapping of str to (float, float or None), optional
        Parameters whose model refuses their lower bound itself, which FMI 2.0's ``min``
        cannot say: name -> ``(low, high)``, the value must be in ``(low, high]``
        (:func:`cmmvib.fmus.build.exclusive_minimums` for the built-in FMUs).

    Returns
    -------
    list of MappingProblem
    """
    problems = []
    variables = {v.name: v for v in model_description.modelVariables}
    names = ", ".join(v.name for v in model_description.modelVariables
                      if v.causality == "parameter" and v.variability != "constant") or "none"
    for key in parameters:
        path = (slave_role, "parameters", key)
        variable = variables.get(key)
        if variable is None:
            problems.append(MappingProblem(
                path, f"the FMU '{fmu_name}' has no parameter '{key}'; its parameters: {names}"))
        elif variable.causality not in ("parameter", "input"):
            problems.append(MappingProblem(
                path, f"'{key}' of the FMU '{fmu_name}' is {_a(variable.causality)}, not a parameter: "
                      f"it cannot be set; its parameters: {names}"))
        elif variable.variability == "constant":
            problems.append(MappingProblem(
                path, f"'{key}' of the FMU '{fmu_name}' is a constant: it cannot be set"))
        elif variable.type not in _SETTABLE_TYPES:
            unsupported = " (FMI 3.0 Float32 is not supported)" if variable.type == "Float32" else ""
            problems.append(MappingProblem(
                path, f"'{key}' of the FMU '{fmu_name}' is {_a(variable.type)}: cmmvib sets parameters of "
                      "type Real, Float64, Integer, Int8 to Int64, UInt8 to UInt64 and Boolean" + unsupported))
        else:
            problem = _value_problem(variable, parameters[key], (exclusive_minimums or {}).get(key))
            if problem:
                problems.append(MappingProblem(path, f"'{key}' of the FMU '{fmu_name}': {problem}"))
    return problems


def _value_problem(variable, value, exclusive=None):
    """Why ``value`` cannot be set on ``variable`` (type, finiteness, declared range), or "".

    ``exclusive``: ``(low, high)`` of a parameter whose model refuses ``low`` itself (high
    None: no upper bound); the value must then be in ``(low, high]``."""
    if variable.type == "Boolean":
        return "" if isinstance(value, bool) else f"expects true or false, got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"expects a number, got {value!r}"
    if not math.isfinite(value):
        return f"expects a finite number, got {value!r}"
    if exclusive is not None:
        low, high = exclusive
        if not (value > low and (high is None or value <= high)):
            expected = f"greater than {low:g}" if high is None else f"in ({low:g}, {high:g}]"
            why = (f" (the model refuses {low:g} itself, which the min=\"{low:g}\" of its model "
                   "description cannot say)") if value <= low else ""
            return f"must be {expected}, got {value!r}{why}"
    if variable.type in _INTEGER_TYPES:
        if value != int(value):
            return f"is an integer, got {value!r}"
        low, high = INTEGER_RANGES[variable.type]
        if not low <= int(value) <= high:
            return f"is {_a(variable.type)}, from {low} to {high}, got {value!r}"
    for bound, text, fails in (("min", "at least", lambda b: value < b), ("max", "at most", lambda b: value > b)):
        limit = getattr(variable, bound, None)
        try:
            limit = None if limit in (None, "") else float(limit)
        except (TypeError, ValueError):
            limit = None
        if limit is not None and fails(limit):
            return f"the FMU declares it {text} {limit:g}, got {value!r}"
    return ""


def converted_variables(mapping):
    """The FMU variables whose values a role's scale or offset converts (``mapping``: role
    -> :class:`RoleMapping`): where an override is in the runner's unit, not the FMU's."""
    return {entry.variable for entry in mapping.values() if entry.variable is not None and entry.converts}


def check_event_targets(model_description, fmu_name, slave_role, events, converted=()):
    """Check that the scenario's events on this slave target variables they can change.

    An event can manipulate an input, or a parameter whose variability is ``tunable``:
    FMI forbids setting a ``fixed`` parameter after initialisation.

    Parameters
    ----------
    model_description : fmpy.model_description.ModelDescription
    fmu_name : str
        The FMU file name, for messages.
    slave_role : str
        ``"plant"`` or ``"servo"``; events on other slaves are ignored.
    events : sequence of EventSpec
        All the scenario's events, in file order (their position is the key index).
    converted : collection of str, optional
        FMU variables whose values a role's scale or offset converts: an override's value
        is in the runner's unit there, so the FMU's declared range is not checked.

    Returns
    -------
    list of MappingProblem
        Keyed ``("events", i, "variable")``, or ``("events", i, "value")`` for an override
        outside the variable's declared range (checked when the file loads, as a
        parameter's is, not when the run reaches the event).
    """
    problems = []
    variables = {v.name: v for v in model_description.modelVariables}
    for position, event in enumerate(events):
        if event.slave != slave_role:
            continue
        key = ("events", position, "variable")
        target = f"{slave_role}.{event.variable}"
        variable = variables.get(event.variable)
        changeable = ", ".join(v.name for v in model_description.modelVariables
                               if is_real(v) and (v.causality == "input"
                                                  or (v.causality == "parameter" and v.variability == "tunable")))
        if variable is None or not is_real(variable):
            problems.append(MappingProblem(
                key, f"the FMU '{fmu_name}' has no real variable '{event.variable}' for the event on "
                     f"'{target}'; it can change: {changeable or 'nothing'}"))
        elif variable.causality == "parameter" and variable.variability != "tunable":
            problems.append(MappingProblem(
                key, f"'{event.variable}' of the FMU '{fmu_name}' is a {variable.variability or 'fixed'} "
                     f"parameter: it can only be set before the run (under {slave_role}.parameters), not "
                     f"by an event; events can change its inputs and tunable parameters: "
                     f"{changeable or 'none'}"))
        elif variable.causality not in ("input", "parameter"):
            problems.append(MappingProblem(
                key, f"'{event.variable}' of the FMU '{fmu_name}' is {_a(variable.causality)}: events can "
                     f"change inputs and tunable parameters only: {changeable or 'none'}"))
        elif event.action == "override" and event.variable not in converted:
            problem = _value_problem(variable, event.value)
            if problem:
                problems.append(MappingProblem(("events", position, "value"),
                                               f"'{event.variable}' of the FMU '{fmu_name}': {problem}"))
    return problems


class _ScaledPort(RealPort):
    """A port converting between the runner's units (``values``) and the inner slave's."""

    def __init__(self, slave, indices, values=None):
        super().__init__(slave, indices, values)
        self._inner = slave.inner.real_port(self.indices)
        self._scale = slave._scale[self.indices].copy()
        self._offset = slave._offset[self.indices].copy()

    def write(self):
        inner = self._inner.values
        np.subtract(self.values, self._offset, out=inner)
        np.divide(inner, self._scale, out=inner)
        self._inner.write()

    def read(self, time_ns=None):
        np.multiply(self._inner.read(time_ns), self._scale, out=self.values)
        self.values += self._offset
        return self.values


class ScaledSlave(Slave):
    """A slave whose mapped variables are converted to the runner's units.

    The variables keep the inner slave's names and order; a converted one carries the
    role's unit. Everything else (lifecycle, stepping, metadata) is the inner slave's.

    Parameters
    ----------
    inner : Slave
        The FMU-backed slave (in-process or isolated).
    conversions : mapping of str to (float, float, str)
        Inner variable name -> ``(scale, offset, unit)``: a value in the runner's
        ``unit`` is ``scale * inner_value + offset``.

    Raises
    ------
    KeyError
        A converted name is not a variable of ``inner``.
    """

    def __init__(self, inner, conversions):
        self.inner = inner
        self.conversions = dict(conversions)
        variables = list(inner.variables)
        self._scale = np.ones(len(variables))
        self._offset = np.zeros(len(variables))
        for name, (scale, offset, unit) in self.conversions.items():
            index = inner.index(name)
            v = variables[index]
            self._scale[index], self._offset[index] = float(scale), float(offset)
            variables[index] = Variable(v.name, v.causality, unit, float(scale) * v.start + float(offset),
                                        v.description, v.depends_on, v.value_reference)
        super().__init__(inner.name, variables)

    def __getattr__(self, name):
        # parameter_names(), time_s(), path, model_description ...: the inner slave's.
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def assumed_dependencies(self):
        return self.inner.assumed_dependencies()

    def real_port(self, indices, values=None):
        indices = np.asarray(indices, dtype=np.intp)
        if not (self._scale[indices] != 1.0).any() and not (self._offset[indices] != 0.0).any():
            return self.inner.real_port(indices, values)
        return _ScaledPort(self, indices, values)

    def setup(self, start_time_ns, stop_time_ns):
        super().setup(start_time_ns, stop_time_ns)
        self.inner.setup(start_time_ns, stop_time_ns)

    def set_real(self, indices, values):
        indices = np.asarray(indices, dtype=np.intp)
        self.inner.set_real(indices, (np.asarray(values, dtype=float) - self._offset[indices])
                            / self._scale[indices])

    def get_real(self, indices):
        indices = np.asarray(indices, dtype=np.intp)
        return self.inner.get_real(indices) * self._scale[indices] + self._offset[indices]

    def start(self):
        self.inner.start()

    def do_step(self, current_time_ns, step_ns):
        self.inner.do_step(current_time_ns, step_ns)

    def stepper(self, step_ns):
        return self.inner.stepper(step_ns)

    def native_stepper(self, step_ns):
        return self.inner.native_stepper(step_ns)

    def end(self):
        self.inner.end()

    def metadata(self):
        data = dict(self.inner.metadata())
        data["unit_conversions"] = {name: {"scale": s, "offset": o, "unit": u}
                                    for name, (s, o, u) in self.conversions.items()}
        return data


def fmu_slave_for(spec, name, path, parameters):
    """The slave the runner steps for a plant or servo spec.

    An :class:`~cmmvib.cosim.isolation.IsolatedSlave` when ``spec.isolate``, else the
    in-process FMU slave; wrapped in a :class:`ScaledSlave` when a mapped role has a
    ``scale`` or ``offset`` (a scale of 1 only labels the variable with the role's unit).

    Parameters
    ----------
    spec : cmmvib.cosim.scenario.SlaveSpec
    name : str
        Instance name (``"plant"`` or ``"servo"``).
    path : pathlib.Path
        The ``.fmu`` file.
    parameters : mapping of str to float
        Parameters by name.

    Returns
    -------
    Slave
    """
    from cmmvib.cosim.isolation import IsolatedSlave, make_fmu_slave

    if spec.isolate:
        inner = IsolatedSlave(name, path, parameters, step_timeout_s=spec.step_timeout_s)
    else:
        inner = make_fmu_slave(name, path, parameters)
    units = ROLE_UNITS.get(spec.role, {})
    # Every entry that gives a scale or an offset: its values are in the role's unit, also
    # with scale 1 (relabelled, not converted: such a port costs nothing more).
    conversions = {
        entry.variable: (1.0 if entry.scale is None else entry.scale, entry.offset, units.get(role, ""))
        for role, entry in (spec.role_mappings or {}).items()
        if entry.variable is not None and (entry.scale is not None or entry.converts)
    }
    return ScaledSlave(inner, conversions) if conversions else inner
