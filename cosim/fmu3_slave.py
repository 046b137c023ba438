"""An FMI 3.0 co-simulation FMU as a :class:`~cmmvib.cosim.slave.Slave`.

The same design as the FMI 2.0 :class:`~cmmvib.cosim.fmu_slave.FmuSlave` (which
returns this class for an FMI 3.0 co-simulation FMU): fmpy extracts the archive,
loads the binary and instantiates it (``fmi3InstantiateCoSimulation``, without event
mode, early return or intermediate update), then the stepping loop calls
``fmi3SetFloat64``, ``fmi3GetFloat64`` and ``fmi3DoStep`` through ctypes with
preallocated arrays. What FMI 3.0 changes for a slave without clocks:

* ``fmi3EnterInitializationMode`` carries the experiment (start and stop time);
  parameters are set before it, in the Instantiated state;
* get/set calls pass the number of values as well as the number of value references;
* ``fmi3DoStep`` returns flags: ``terminateSimulation`` raises
  :class:`~cmmvib.cosim.errors.FmuError` (the FMU asked to stop), and so does
  ``earlyReturn`` (early return was not allowed, so an FMU returning early breaks the
  contract); ``eventHandlingNeeded`` is meaningless without event mode and ignored, as
  the standard says;
* integer parameters are any of ``Int8`` ... ``UInt64`` (set by ``fmi3Set<type>``), reals
  ``Float64`` (``Float32`` is not supported), and the independent variable ``time`` is
  not exchanged.
"""

import ctypes
import math
import tempfile

from cmmvib.cosim.errors import FmuError
from cmmvib.cosim.fmu_slave import FmuSlave, _native_call, _non_finite
from cmmvib.cosim.slave import RealPort

__all__ = ["STATUS_NAMES_3", "Fmu3Slave"]

#: FMI 3.0 status codes by value.
STATUS_NAMES_3 = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")
#: The C type of each FMI 3.0 integer type (``fmi3Set<type>`` takes an array of it).
_INTEGER_CTYPES = {
    "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8, "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16,
    "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32, "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64,
}


def _raw(function):
    """A ctypes prototype of ``function`` that passes its arguments unconverted."""
    fast = ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(function, ctypes.c_void_p).value)
    fast.argtypes = None
    return fast


class _Fmu3Port(RealPort):
    """Port writing/reading through ``fmi3SetFloat64``/``fmi3GetFloat64`` on shared storage."""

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
        count = self._count
        status = slave._set_real_raw(slave._component, self._vrs, count, self._pointer, count)
        if status > 1:
            slave._raise("fmi3SetFloat64", status, self._names)

    def read(self, time_ns=None):
        slave = self.slave
        count = self._count
        status = slave._get_real_raw(slave._component, self._vrs, count, self._pointer, count)
        if status > 1:
            slave._raise("fmi3GetFloat64", status, self._names)
        values = self.values
        if not math.isfinite(values.dot(values)):
            _non_finite(slave, self._names, values, "fmi3GetFloat64")
        return values

    def native_call(self, direction):
        return _native_call(self, direction, _Fmu3Port, ("fmi3SetFloat64", "fmi3GetFloat64"), 3)


class _StepFlags(ctypes.Structure):
    """The output arguments of ``fmi3DoStep`` in one block (``struct step_flags`` of
    ``native_loop.c``)."""

    _fields_ = [("event_handling_needed", ctypes.c_bool), ("terminate_simulation", ctypes.c_bool),
                ("early_return", ctypes.c_bool), ("last_successful_time", ctypes.c_double)]


class Fmu3Slave(FmuSlave):
    """A slave backed by an FMI 3.0 co-simulation FMU.

    Construct it as :class:`~cmmvib.cosim.fmu_slave.FmuSlave` (same parameters);
    ``FmuSlave(...)`` returns an ``Fmu3Slave`` for an FMI 3.0 co-simulation FMU.
    """

    status_names = STATUS_NAMES_3
    function_prefix = "fmi3"
    #: Which FMI interface the slave drives (log metadata).
    _interface_name = "co-simulation"

    def real_port(self, indices, values=None):
        return _Fmu3Port(self, indices, values)

    # -- loading -------------------------------------------------------------------------
    def _log_callback(self):
        from fmpy.fmi3 import fmi3LogMessageCallback

        def log_message(env, status, category, message):
            text = message.decode("utf-8", "replace") if message else ""
            self._log.append(text)
            del self._log[:-20]

        self._log_function = fmi3LogMessageCallback(log_message)
        return log_message

    def _load(self, fmu_class, model_identifier):
        """fmpy's ``fmu_class`` on the extracted archive: a binary that is missing for this
        platform, or lacks an FMI 3.0 function (fmpy binds them all), is an ``FmuError``
        naming it, as for FMI 2.0 (``FmuSlave._instantiate_fmi2``)."""
        try:
            return fmu_class(guid=self.model_description.guid, unzipDirectory=self._unzip_dir,
                             modelIdentifier=model_identifier, instanceName=self.name)
        except Exception as exc:  # noqa: BLE001 - fmpy/ctypes raise Exception, OSError, AttributeError ...
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): cannot load its binary for the interface the model "
                f"description declares: {exc}", fmu=self.name, function="load") from exc

    def _instantiate(self):
        """Load and instantiate the FMU (co-simulation); sets ``_fmu``."""
        from fmpy.fmi3 import FMU3Slave

        md = self.model_description
        self._fmu = self._load(FMU3Slave, md.coSimulation.modelIdentifier)
        log_message = self._log_callback()
        try:
            self._fmu.instantiate(visible=False, loggingOn=False, eventModeUsed=False,
                                  earlyReturnAllowed=False, logMessage=log_message)
        except Exception as exc:  # noqa: BLE001 - fmpy raises bare exceptions
            last = f"; the FMU said: {self._log[-1]}" if self._log else ""
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): fmi3InstantiateCoSimulation failed: {exc}{last}",
                fmu=self.name, function="fmi3InstantiateCoSimulation",
            ) from exc

    def _bind_functions(self):
        dll = self._fmu.dll
        vr_array = ctypes.POINTER(ctypes.c_uint)
        real_array = ctypes.POINTER(ctypes.c_double)
        set_real = dll.fmi3SetFloat64
        set_real.argtypes = [ctypes.c_void_p, vr_array, ctypes.c_size_t, real_array, ctypes.c_size_t]
        set_real.restype = ctypes.c_int
        get_real = dll.fmi3GetFloat64
        get_real.argtypes = [ctypes.c_void_p, vr_array, ctypes.c_size_t, real_array, ctypes.c_size_t]
        get_real.restype = ctypes.c_int
        # Prototypes without argument conversion for the stepping loop.
        raw = ctypes.CFUNCTYPE(ctypes.c_int)
        self._set_real_raw = raw(ctypes.cast(set_real, ctypes.c_void_p).value)
        self._get_real_raw = raw(ctypes.cast(get_real, ctypes.c_void_p).value)
        self._set_real_raw.argtypes = None
        self._get_real_raw.argtypes = None
        return dll

    def _set_start_values(self, dll):
        """Parameters and start inputs by name, in the Instantiated state."""
        if self.parameters:
            indices = [self.index(n) for n in self.parameters]
            self.set_real(indices, [self.parameters[n] for n in self.parameters])
        for key, value in self.discrete_parameters.items():
            kind, reference = self._discrete_parameters[key]
            if int(value) != value:
                raise FmuError(
                    f"FMU '{self.name}' ({self.path.name}): parameter '{key}' is an "
                    f"{kind}, got {value!r}", fmu=self.name, function="fmi3Set" + kind)
            array = (ctypes.c_uint * 1)(reference)
            if kind == "Boolean":
                data = (ctypes.c_bool * 1)(bool(value))
            else:
                data = (_INTEGER_CTYPES[kind] * 1)(int(value))
            function = f"fmi3Set{kind}"
            call = getattr(dll, function)
            call.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                             ctypes.c_void_p, ctypes.c_size_t]
            call.restype = ctypes.c_int
            self._check(function, call(self._component, array, 1, ctypes.cast(data, ctypes.c_void_p), 1))

    def _enter_initialization(self, dll, start_time_ns, stop_time_ns):
        enter = dll.fmi3EnterInitializationMode
        enter.argtypes = [ctypes.c_void_p, ctypes.c_bool, ctypes.c_double, ctypes.c_double,
                          ctypes.c_bool, ctypes.c_double]
        enter.restype = ctypes.c_int
        self._check("fmi3EnterInitializationMode", enter(
            self._component, False, 0.0, start_time_ns * 1e-9, True, stop_time_ns * 1e-9))

    # -- lifecycle -----------------------------------------------------------------------
    def setup(self, start_time_ns, stop_time_ns):
        from fmpy import extract

        super(FmuSlave, self).setup(start_time_ns, stop_time_ns)
        self._time_ns = int(start_time_ns)
        self._unzip_dir = tempfile.mkdtemp(prefix=f"cmmvib-{self.name}-")
        extract(str(self.path), self._unzip_dir)
        self._instantiate()
        self._component = ctypes.c_void_p(self._fmu.component)
        dll = self._bind_functions()
        self._set_start_values(dll)
        self._enter_initialization(dll, start_time_ns, stop_time_ns)
        self._bind_step(dll)

    def _bind_step(self, dll):
        do_step = dll.fmi3DoStep
        flag = ctypes.POINTER(ctypes.c_bool)
        do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                            flag, flag, flag, ctypes.POINTER(ctypes.c_double)]
        do_step.restype = ctypes.c_int
        self._do_step = do_step
        self._event_needed = ctypes.c_bool(False)
        self._terminate = ctypes.c_bool(False)
        self._early_return = ctypes.c_bool(False)
        self._last_time = ctypes.c_double(0.0)
        self._step_refs = (ctypes.byref(self._event_needed), ctypes.byref(self._terminate),
                           ctypes.byref(self._early_return), ctypes.byref(self._last_time))
        # The stepping loop's prototype without argument conversion: the times go in
        # preallocated c_double objects (ctypes cannot pass a Python float unconverted).
        self._do_step_raw = _raw(do_step)
        self._step_time = ctypes.c_double(0.0)
        self._step_size = ctypes.c_double(0.0)
        self._true = ctypes.c_bool(True)

    def start(self):
        dll = self._fmu.dll
        self._check("fmi3ExitInitializationMode", dll.fmi3ExitInitializationMode(self._component))
        self._started = True

    def _step_flags(self, current_time_ns):
        """Raise if fmi3DoStep asked to terminate or returned early."""
        if self._terminate.value:
            self._time_ns = current_time_ns
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): fmi3DoStep asked to terminate the simulation "
                f"(terminateSimulation) at t = {self.time_s():.6f} s"
                + (f"; the FMU said: {self._log[-1]}" if self._log else ""),
                fmu=self.name, function="fmi3DoStep", status="terminateSimulation", time=self.time_s())
        if self._early_return.value:
            self._time_ns = current_time_ns
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): fmi3DoStep returned early at "
                f"{self._last_time.value:.9f} s although early return was not allowed "
                f"(step from t = {self.time_s():.6f} s)",
                fmu=self.name, function="fmi3DoStep", status="earlyReturn", time=self.time_s())

    def do_step(self, current_time_ns, step_ns):
        self._time_ns = current_time_ns
        status = self._do_step(self._component, current_time_ns * 1e-9, step_ns * 1e-9, True, *self._step_refs)
        if status > 1:
            self._raise("fmi3DoStep", status)
        if self._terminate.value or self._early_return.value:
            self._step_flags(current_time_ns)
        self._time_ns = current_time_ns + step_ns

    def native_stepper(self, step_ns):
        from cmmvib.cosim.native import FLAGGED, NativeStep

        if type(self).stepper is not Fmu3Slave.stepper or type(self).do_step is not Fmu3Slave.do_step:
            return None  # a subclass's own step (model exchange's integration, for one)
        flags = _StepFlags()  # the native loop's own output arguments of fmi3DoStep

        def advanced(time_ns):
            self._time_ns = time_ns

        def fail(current_time_ns, status):
            self._time_ns = current_time_ns
            if status == FLAGGED:
                self._terminate.value = flags.terminate_simulation
                self._early_return.value = flags.early_return
                self._last_time.value = flags.last_successful_time
                self._step_flags(current_time_ns)
            self._raise("fmi3DoStep", status)

        step = NativeStep(function=ctypes.cast(self._do_step, ctypes.c_void_p).value,
                          component=self._component.value, step_ns=int(step_ns),
                          advanced=advanced, fail=fail, fmi=3, flags=ctypes.addressof(flags))
        self._native_flags = flags  # the latest run's (the closures keep each alive)
        return step

    def stepper(self, step_ns):
        raw, component = self._do_step_raw, self._component
        time_s, step_s, true = self._step_time, self._step_size, self._true
        step_s.value = step_ns * 1e-9
        event, terminate, early, last = self._step_refs
        terminate_flag, early_flag = self._terminate, self._early_return

        def step(current_time_ns):
            time_s.value = current_time_ns * 1e-9
            status = raw(component, time_s, step_s, true, event, terminate, early, last)
            if status > 1:
                self._time_ns = current_time_ns
                self._raise("fmi3DoStep", status)
            if terminate_flag.value or early_flag.value:
                self._step_flags(current_time_ns)
            self._time_ns = current_time_ns + step_ns

        return step

    def metadata(self):
        data = super().metadata()
        data["interface"] = self._interface_name
        return data
