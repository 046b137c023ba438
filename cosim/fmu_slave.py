"""An FMU as a :class:`~cmmvib.cosim.slave.Slave`: FMI 2.0 and 3.0, co-simulation and model exchange.

``FmuSlave(name, path, parameters)`` is the one way to load any FMU: it reads the
model description and returns the slave for what the FMU is (the version is never
configured, it is read from the file):

* FMI 2.0 co-simulation: :class:`FmuSlave` itself (this module);
* FMI 3.0 co-simulation: :class:`~cmmvib.cosim.fmu3_slave.Fmu3Slave`;
* FMI 3.0 or 2.0 model exchange only (or ``interface="me"``):
  :class:`~cmmvib.cosim.me_slave.ModelExchangeSlave` or
  :class:`~cmmvib.cosim.me_slave.Fmi2ModelExchangeSlave`, which integrate the FMU's
  derivatives between communication points (documented there and in ``docs/fmi.md``).

fmpy loads the FMU and reads its ``modelDescription.xml`` (variables, units,
causality, ``ModelStructure`` output dependencies); the stepping loop then calls the
FMU's C functions (``fmi2SetReal``, ``fmi2GetReal``, ``fmi2DoStep`` or their FMI 3.0
counterparts) directly through ctypes with preallocated value-reference and value
arrays, because fmpy's per-call Python wrappers cost more than the FMU itself at 4000
steps per simulated second. Every status is checked inline: anything worse than a
warning raises :class:`~cmmvib.cosim.errors.FmuError` naming the FMU, the function,
the status, the time and the FMU's last log message; a NaN or infinite output raises
it too.
"""

import ctypes
import hashlib
import math
import pathlib
import shutil
import tempfile
import warnings

from cmmvib.cosim.errors import FmuError
from cmmvib.cosim.slave import RealPort, Slave, Variable

#: The FMU slaves check their values with one dot product (and the model-exchange slave its
#: RK4 arithmetic), which overflows for an absurd value: that is the check failing, and the
#: FmuError it raises says so; numpy's RuntimeWarning would only print internals before it.
warnings.filterwarnings("ignore", message=r"(overflow|invalid value) encountered in", category=RuntimeWarning,
                        module=r"cmmvib\.cosim\.(fmu_slave|fmu3_slave|me_slave)$")

__all__ = ["STATUS_NAMES", "REAL_TYPES", "INTEGER_RANGES", "read_fmu_variables", "undeclared_dependencies",
           "FmuSlave"]

#: Recent log lines of each FMI 2.0 instance, by instance name (see ``_instantiate_fmi2``).
_INSTANCE_LOGS = {}
#: The one FMI 2.0 logger callback of every FmuSlave, made on first use, kept for the process.
_FMI2_LOGGER = []


def _log_fmi2_message(env, instance, status, category, message):
    """File an FMI 2.0 log message under the instance that sent it; print one that is not
    an FmuSlave's (an FMU the user loaded with fmpy's default callbacks) as fmpy does."""
    sender = instance.decode("utf-8", "replace") if instance else ""
    log = _INSTANCE_LOGS.get(sender)
    if log is None:
        from fmpy.fmi1 import printLogMessage

        printLogMessage(env, instance, status, category, message)
        return
    log.append(message.decode("utf-8", "replace") if message else "")
    del log[:-20]


def _fmi2_logger():
    """The logger for fmpy's proxy. The proxy (which formats the variadic message) calls
    one global Python callback, the one last given to ``addLoggerProxy``, for every FMU of
    the process, fmpy's default callbacks included: that callback must live as long as the
    process, or the next message any FMU sends calls freed memory (a crash)."""
    if not _FMI2_LOGGER:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE

        _FMI2_LOGGER.append(fmi2CallbackLoggerTYPE(_log_fmi2_message))
    return _FMI2_LOGGER[0]

#: FMI 2.0 status codes by value.
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
#: Variable types exchanged as float64: FMI 2.0 ``Real``, FMI 3.0 ``Float64``.
REAL_TYPES = ("Real", "Float64")
#: The integer types a parameter can be set by name in, with their ranges: FMI 2.0
#: ``Integer``, FMI 3.0 ``Int8`` ... ``UInt64`` (each set by the ``fmi3Set<type>`` of its type).
INTEGER_RANGES = {
    "Integer": (-2**31, 2**31 - 1),
    "Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1),
    "Int16": (-2**15, 2**15 - 1), "UInt16": (0, 2**16 - 1),
    "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1),
    "Int64": (-2**63, 2**63 - 1), "UInt64": (0, 2**64 - 1),
}
#: Integer and Boolean parameter types that can be set by name before initialisation.
_DISCRETE_TYPES = tuple(INTEGER_RANGES) + ("Boolean",)

_CAUSALITY = {
    "input": "input",
    "output": "output",
    "parameter": "parameter",
    "calculatedParameter": "local",
    "local": "local",
}


def _exchanged(variable):
    """Whether a model variable is a float64 scalar (what the slaves exchange)."""
    return variable.type in REAL_TYPES and not getattr(variable, "dimensions", None)


def read_fmu_variables(model_description):
    """The real scalar variables of a model description as :class:`Variable` objects.

    Parameters
    ----------
    model_description : fmpy.model_description.ModelDescription
        As returned by ``fmpy.read_model_description``.

    Returns
    -------
    list of Variable
        Scalar inputs, outputs, parameters and locals of type Real (FMI 2.0) or Float64
        (FMI 3.0; arrays and Float32 are not exchanged), with unit, start value,
        value reference and, for outputs, the inputs they depend on directly (from
        ``ModelStructure``; an output listed without ``dependencies`` depends on every
        input, as FMI 2.0 says; an output not listed at all is treated the same way).
    """
    variables = []
    inputs = [v.name for v in model_description.modelVariables if _exchanged(v) and v.causality == "input"]
    dependencies = {}
    for unknown in model_description.outputs:
        if unknown.dependencies is None:
            dependencies[unknown.variable.name] = tuple(inputs)
        else:
            dependencies[unknown.variable.name] = tuple(
                d.name for d in unknown.dependencies if d.name in inputs
            )
    for v in model_description.modelVariables:
        if not _exchanged(v) or v.causality not in _CAUSALITY:
            continue
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None) or ""
        causality = _CAUSALITY[v.causality]
        variables.append(Variable(
            name=v.name,
            causality=causality,
            unit=unit,
            start=float(v.start) if v.start not in (None, "") else 0.0,
            description=v.description or "",
            depends_on=dependencies.get(v.name, tuple(inputs)) if causality == "output" else (),
            value_reference=int(v.valueReference),
        ))
    return variables


def undeclared_dependencies(model_description):
    """Names of the real outputs whose direct dependencies the model description does not
    declare (no ``dependencies`` attribute in ``ModelStructure``, or no entry at all): FMI
    then takes each to depend directly on every input (see :func:`read_fmu_variables`)."""
    declared = {unknown.variable.name for unknown in model_description.outputs
                if unknown.dependencies is not None}
    return tuple(v.name for v in model_description.modelVariables
                 if _exchanged(v) and v.causality == "output" and v.name not in declared)


class _FmuPort(RealPort):
    """Port writing/reading straight through the FMU's C functions.

    The C functions are called without ctypes argument conversion: every argument is
    a prebuilt ctypes object (component pointer, value-reference array, count, pointer
    to the numpy storage).
    """

    def __init__(self, slave, indices, values=None):
        super().__init__(slave, indices, values)
        count = len(self.indices)
        self._count = ctypes.c_size_t(count)
        self._vrs = (ctypes.c_uint * max(count, 1))(
            *[slave.variables[i].value_reference for i in self.indices]
        )
        self._pointer = ctypes.c_void_p(self.values.ctypes.data)
        self._names = [slave.variables[i].name for i in self.indices]

    def write(self):
        slave = self.slave
        status = slave._set_real_raw(slave._component, self._vrs, self._count, self._pointer)
        if status > 1:
            slave._raise("fmi2SetReal", status, self._names)

    def read(self, time_ns=None):
        slave = self.slave
        status = slave._get_real_raw(slave._component, self._vrs, self._count, self._pointer)
        if status > 1:
            slave._raise("fmi2GetReal", status, self._names)
        values = self.values
        # One dot product: NaN or inf if any value is (or absurdly large, |x| > 1e154).
        if not math.isfinite(values.dot(values)):
            _non_finite(slave, self._names, values, "fmi2GetReal")
        return values

    def native_call(self, direction):
        return _native_call(self, direction, _FmuPort, ("fmi2SetReal", "fmi2GetReal"), 2)


def _native_call(port, direction, port_class, functions, fmi):
    """The :class:`~cmmvib.cosim.native.NativeCall` of an FMU port (shared by FMI 2.0 and 3.0).

    None when the port is a subclass of `port_class` with its own write or read: only
    Python makes those calls. `functions` names the set and get functions for errors.
    """
    from cmmvib.cosim.native import NON_FINITE, NativeCall

    if type(port).write is not port_class.write or type(port).read is not port_class.read:
        return None
    slave = port.slave
    writing = direction == "write"
    function = functions[0] if writing else functions[1]

    def fail(status):
        if status == NON_FINITE:
            _non_finite(slave, port._names, port.values, function)
        slave._raise(function, status, port._names)

    raw = slave._set_real_raw if writing else slave._get_real_raw
    return NativeCall(
        function=ctypes.cast(raw, ctypes.c_void_p).value, component=slave._component.value,
        vrs=ctypes.addressof(port._vrs), count=port._count.value, values=port._pointer.value,
        fail=fail, fmi=fmi)


def _non_finite(slave, names, values, function):
    """Raise the error for a NaN or infinite output (shared by every FMU port)."""
    bad = [n for n, v in zip(names, values) if not math.isfinite(v)]
    what = "a non-finite value"
    if not bad:  # the ports' one-dot-product check also catches |x| > 1e154
        bad = [n for n, v in zip(names, values) if abs(v) > 1e154]
        what = "a value beyond 1e154 in magnitude"
    raise FmuError(
        f"FMU '{slave.name}' ({slave.path.name}) returned {what} for "
        f"{', '.join(bad) or 'a variable'} at t = {slave.time_s():.6f} s; the model "
        "diverged: check its parameters and the communication step",
        fmu=slave.name, function=function, status="non-finite", time=slave.time_s(),
    )


def _slave_class(name, path, md, interface):
    """The slave class for an FMU's model description (see the module docstring)."""
    version = str(md.fmiVersion)
    if interface not in (None, "cs", "me"):
        raise FmuError(f"slave '{name}': interface {interface!r} is not 'cs' or 'me'", fmu=name)
    if version.startswith("2"):
        if interface != "me" and md.coSimulation is not None:
            return FmuSlave
        if interface != "cs" and md.modelExchange is not None:
            from cmmvib.cosim.me_slave import Fmi2ModelExchangeSlave

            return Fmi2ModelExchangeSlave
        raise FmuError(
            f"'{path}' is FMI 2.0 without a {'model-exchange' if interface == 'me' else 'co-simulation'} "
            "interface; FMI 2.0 co-simulation and model-exchange FMUs can be used",
            fmu=name,
        )
    if version.startswith("3"):
        if interface != "me" and md.coSimulation is not None:
            from cmmvib.cosim.fmu3_slave import Fmu3Slave

            return Fmu3Slave
        if interface != "cs" and md.modelExchange is not None:
            from cmmvib.cosim.me_slave import ModelExchangeSlave

            return ModelExchangeSlave
        raise FmuError(
            f"'{path}' is FMI {version} without a {'model-exchange' if interface == 'me' else 'co-simulation'}"
            " interface; FMI 3.0 co-simulation and model-exchange FMUs can be used (not scheduled execution)",
            fmu=name,
        )
    raise FmuError(f"'{path}' is FMI {version}; only FMI 2.0 and 3.0 FMUs can be used", fmu=name)


#: Modules of the slave classes FmuSlave(...) dispatches between.
_OWN_MODULES = ("cmmvib.cosim.fmu_slave", "cmmvib.cosim.fmu3_slave", "cmmvib.cosim.me_slave")


def _read_description(name, path):
    import fmpy

    path = pathlib.Path(path)
    if not path.is_file():
        raise FmuError(f"FMU file '{path}' of slave '{name}' does not exist", fmu=name)
    try:
        return path, fmpy.read_model_description(str(path))
    except Exception as exc:  # noqa: BLE001 - fmpy raises bare exceptions
        raise FmuError(f"cannot read the model description of '{path}': {exc}", fmu=name) from exc


class FmuSlave(Slave):
    """A slave backed by an FMU; itself the FMI 2.0 co-simulation one.

    Constructing ``FmuSlave(...)`` returns the subclass that fits the FMU (FMI 3.0
    co-simulation, FMI 3.0 model exchange; see the module docstring), so callers need
    not know the FMU's version.

    Parameters
    ----------
    name : str
        Instance name (also the slave name in connections and logs).
    path : str or pathlib.Path
        The ``.fmu`` file.
    parameters : mapping of str to float, optional
        Start values by variable name for parameters and inputs, applied before
        initialisation.
    interface : {None, "cs", "me"}, optional
        Which interface to use when the FMU has both; ``None`` (default) prefers
        co-simulation.
    me_substep_s : float, optional
        Model exchange only: the longest integrator substep [s]
        (default :data:`cmmvib.cosim.me_slave.DEFAULT_SUBSTEP_S`).

    Raises
    ------
    FmuError
        The file is missing, is neither an FMI 2.0 nor an FMI 3.0 co-simulation or
        model-exchange FMU, or a parameter name is not one of its real
        parameters or inputs (the message lists them).
    """

    #: Status names by value, for messages.
    status_names = STATUS_NAMES
    #: Prefix of the C entry points, for messages ("fmi2" or "fmi3").
    function_prefix = "fmi2"

    def __new__(cls, name, path, parameters=None, *, interface=None, me_substep_s=None):
        resolved, md = _read_description(name, path)
        chosen = _slave_class(name, resolved, md, interface)
        if cls.__module__ in _OWN_MODULES:
            if not issubclass(chosen, cls):
                raise FmuError(f"'{resolved}' needs a {chosen.__name__}, not a {cls.__name__}", fmu=name)
        elif issubclass(cls, chosen):
            chosen = cls  # a subclass written elsewhere gets what it asked for, as before
        else:
            raise FmuError(f"'{resolved}' needs a {chosen.__name__}; {cls.__name__} derives from "
                           f"{', '.join(b.__name__ for b in cls.__bases__)}", fmu=name)
        instance = super().__new__(chosen)
        instance._preread = (resolved, md)
        return instance

    def __init__(self, name, path, parameters=None, *, interface=None, me_substep_s=None):
        preread = getattr(self, "_preread", None)
        self.path, self.model_description = preread if preread else _read_description(name, path)
        md = self.model_description
        variables = read_fmu_variables(md)
        parameters = dict(parameters or {})
        by_name = {v.name: v for v in variables}
        # Integer and Boolean parameters (and start values of such inputs) can be set by name
        # before initialisation (e.g. a noise seed); only reals are exchanged while stepping.
        self._discrete_parameters = {
            v.name: (v.type, int(v.valueReference))
            for v in md.modelVariables
            if v.type in _DISCRETE_TYPES and v.causality in ("parameter", "input")
        }
        self.discrete_parameters = {
            key: parameters.pop(key) for key in list(parameters) if key in self._discrete_parameters
        }
        settable = [v.name for v in variables if v.causality in ("parameter", "input")]
        settable += list(self._discrete_parameters)
        for key in parameters:
            if key not in by_name or by_name[key].causality not in ("parameter", "input"):
                raise FmuError(
                    f"FMU '{name}' ({self.path.name}) has no real parameter or input "
                    f"'{key}'; it has: {', '.join(settable)}",
                    fmu=name,
                )
        variables = [
            Variable(v.name, v.causality, v.unit, float(parameters[v.name]), v.description,
                     v.depends_on, v.value_reference) if v.name in parameters else v
            for v in variables
        ]
        super().__init__(name, variables)
        self.parameters = parameters
        self._fmu = None
        self._component = None
        self._unzip_dir = None
        self._time_ns = 0
        self._log = []
        self._started = False

    # -- helpers -------------------------------------------------------------------------
    def parameter_names(self):
        """Names of every parameter that can be set by name: real, integer and boolean."""
        return self.names_with("parameter") + [
            v.name for v in self.model_description.modelVariables
            if v.name in self._discrete_parameters and v.causality == "parameter"]

    def time_s(self):
        """The slave's current time in seconds (for messages)."""
        return self._time_ns * 1e-9

    def assumed_dependencies(self):
        """Outputs whose direct dependencies the model description does not declare (FMI:
        each then depends on every input); empty when the FMU has no real input."""
        if not self.names_with("input"):
            return ()
        return undeclared_dependencies(self.model_description)

    def _raise(self, function, status, names=()):
        names_by_value = self.status_names
        status_name = names_by_value[status] if 0 <= status < len(names_by_value) else str(status)
        last = f"; the FMU said: {self._log[-1]}" if self._log else ""
        which = f" for {', '.join(names)}" if names else ""
        raise FmuError(
            f"FMU '{self.name}' ({self.path.name}): {function}{which} returned {status_name} "
            f"at t = {self.time_s():.6f} s{last}",
            fmu=self.name, function=function, status=status_name, time=self.time_s(),
        )

    def _check(self, function, status):
        if status > 1:
            self._raise(function, status)

    def real_port(self, indices, values=None):
        return _FmuPort(self, indices, values)

    # -- lifecycle -----------------------------------------------------------------------
    def setup(self, start_time_ns, stop_time_ns):
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave

        super().setup(start_time_ns, stop_time_ns)
        self._time_ns = int(start_time_ns)
        self._unzip_dir = tempfile.mkdtemp(prefix=f"cmmvib-{self.name}-")
        extract(str(self.path), self._unzip_dir)
        self._instantiate_fmi2(FMU2Slave, self.model_description.coSimulation.modelIdentifier)
        dll = self._bind_fmi2_real()
        self._do_step = dll.fmi2DoStep
        self._do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        self._do_step.restype = ctypes.c_int
        self._enter_fmi2_initialization(dll, start_time_ns, stop_time_ns)

    # FMI 2.0 steps shared with the FMI 2.0 model-exchange slave (cosim/me_slave.py).
    def _instantiate_fmi2(self, fmu_class, model_identifier):
        """Load the binary with fmpy's ``fmu_class`` and instantiate it with a collecting logger."""
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
        )

        try:
            self._fmu = fmu_class(guid=self.model_description.guid, unzipDirectory=self._unzip_dir,
                                  modelIdentifier=model_identifier, instanceName=self.name)
        except Exception as exc:  # noqa: BLE001 - fmpy/ctypes raise OSError, AttributeError ...
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): cannot load its binary for the interface the model "
                f"description declares: {exc}", fmu=self.name, function="load") from exc

        # fmpy's logger proxy keeps one global Python callback for every FMU: one logger
        # for the process files each message under the instance that sent it.
        _INSTANCE_LOGS[self.name] = self._log
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _fmi2_logger()
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))
        except Exception:  # noqa: BLE001 - without the proxy messages stay unformatted
            pass
        self._callbacks = callbacks
        try:
            self._fmu.instantiate(callbacks=callbacks, loggingOn=False)
        except Exception as exc:  # noqa: BLE001 - fmpy raises bare exceptions
            last = f"; the FMU said: {self._log[-1]}" if self._log else ""
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): fmi2Instantiate failed: {exc}{last}",
                fmu=self.name, function="fmi2Instantiate",
            ) from exc
        self._component = ctypes.c_void_p(self._fmu.component)

    def _bind_fmi2_real(self):
        """``fmi2SetReal``/``fmi2GetReal`` for the ports, as prototypes without argument conversion."""
        dll = self._fmu.dll
        vr_array = ctypes.POINTER(ctypes.c_uint)
        real_array = ctypes.POINTER(ctypes.c_double)
        self._set_real = dll.fmi2SetReal
        self._set_real.argtypes = [ctypes.c_void_p, vr_array, ctypes.c_size_t, real_array]
        self._set_real.restype = ctypes.c_int
        self._get_real = dll.fmi2GetReal
        self._get_real.argtypes = [ctypes.c_void_p, vr_array, ctypes.c_size_t, real_array]
        self._get_real.restype = ctypes.c_int
        # Prototypes without argument conversion for the stepping loop.
        raw = ctypes.CFUNCTYPE(ctypes.c_int)
        self._set_real_raw = raw(ctypes.cast(self._set_real, ctypes.c_void_p).value)
        self._get_real_raw = raw(ctypes.cast(self._get_real, ctypes.c_void_p).value)
        self._set_real_raw.argtypes = None
        self._get_real_raw.argtypes = None
        return dll

    def _enter_fmi2_initialization(self, dll, start_time_ns, stop_time_ns):
        """fmi2SetupExperiment, parameters and start values by name, fmi2EnterInitializationMode."""
        setup_experiment = dll.fmi2SetupExperiment
        setup_experiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double,
                                     ctypes.c_double, ctypes.c_int, ctypes.c_double]
        setup_experiment.restype = ctypes.c_int
        self._check("fmi2SetupExperiment", setup_experiment(
            self._component, 0, 0.0, start_time_ns * 1e-9, 1, stop_time_ns * 1e-9))
        if self.parameters:
            indices = [self.index(n) for n in self.parameters]
            self.set_real(indices, [self.parameters[n] for n in self.parameters])
        for key, value in self.discrete_parameters.items():
            kind, reference = self._discrete_parameters[key]
            if int(value) != value:
                raise FmuError(
                    f"FMU '{self.name}' ({self.path.name}): parameter '{key}' is an "
                    f"{kind}, got {value!r}", fmu=self.name, function="fmi2Set" + kind)
            array = (ctypes.c_uint * 1)(reference)
            data = (ctypes.c_int * 1)(int(value))
            function = "fmi2SetInteger" if kind == "Integer" else "fmi2SetBoolean"
            self._check(function, getattr(dll, function)(self._component, array, 1, data))
        self._check("fmi2EnterInitializationMode",
                    dll.fmi2EnterInitializationMode(self._component))

    def start(self):
        self._check("fmi2ExitInitializationMode", self._fmu.dll.fmi2ExitInitializationMode(self._component))
        self._started = True

    def set_real(self, indices, values):
        port = self.real_port(indices)
        port.values[:] = values
        port.write()

    def get_real(self, indices):
        return self.real_port(indices).read().copy()

    def do_step(self, current_time_ns, step_ns):
        self._time_ns = current_time_ns
        status = self._do_step(self._component, current_time_ns * 1e-9, step_ns * 1e-9, 1)
        if status > 1:
            self._raise("fmi2DoStep", status)
        self._time_ns = current_time_ns + step_ns

    def stepper(self, step_ns):
        # A prototype without argument conversion, times in preallocated c_double objects.
        raw = ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(self._do_step, ctypes.c_void_p).value)
        raw.argtypes = None
        component, time_s = self._component, ctypes.c_double(0.0)
        step_s, no_set_prior = ctypes.c_double(step_ns * 1e-9), ctypes.c_int(1)

        def step(current_time_ns):
            time_s.value = current_time_ns * 1e-9
            status = raw(component, time_s, step_s, no_set_prior)
            if status > 1:
                self._time_ns = current_time_ns
                self._raise("fmi2DoStep", status)
            self._time_ns = current_time_ns + step_ns

        return step

    def native_stepper(self, step_ns):
        from cmmvib.cosim.native import NativeStep

        if type(self).stepper is not FmuSlave.stepper or type(self).do_step is not FmuSlave.do_step:
            return None  # a subclass's own step: only Python makes it

        def advanced(time_ns):
            self._time_ns = time_ns

        def fail(current_time_ns, status):
            self._time_ns = current_time_ns
            self._raise("fmi2DoStep", status)

        return NativeStep(function=ctypes.cast(self._do_step, ctypes.c_void_p).value,
                          component=self._component.value, step_ns=int(step_ns),
                          advanced=advanced, fail=fail)

    def end(self):
        fmu, self._fmu = self._fmu, None
        if fmu is not None:
            try:
                if self._started:
                    getattr(fmu.dll, f"{self.function_prefix}Terminate")(self._component)
                getattr(fmu.dll, f"{self.function_prefix}FreeInstance")(self._component)
            except Exception:  # noqa: BLE001 - end() must not raise
                pass
            try:
                fmu.freeLibrary()
            except Exception:  # noqa: BLE001
                pass
        self._started = False
        if self._unzip_dir is not None:
            shutil.rmtree(self._unzip_dir, ignore_errors=True)
            self._unzip_dir = None

    def metadata(self):
        md = self.model_description
        digest = hashlib.sha256(self.path.read_bytes()).hexdigest()
        return {
            "name": self.name,
            "kind": type(self).__name__,
            "fmu": str(self.path),
            "sha256": digest,
            "model_name": md.modelName,
            "guid": md.guid,
            "generation_tool": md.generationTool,
            "fmi_version": md.fmiVersion,
            "parameters": {**self.parameters, **self.discrete_parameters},
        }
