"""A model-exchange FMU (FMI 3.0 or 2.0) wrapped as a co-simulation :class:`~cmmvib.cosim.slave.Slave`.

A model-exchange FMU gives derivatives, not steps: the importer integrates. This
slave does it with a documented, fixed method so that a run is reproducible and its
accuracy can be stated (details and figures: ``docs/fmi.md``).

Integrator
----------
The classical fourth-order Runge-Kutta method (RK4) at a fixed substep: a
communication step ``H`` is split into ``n = ceil(H / max_substep)`` equal substeps
``h = H / n``, with the inputs held over the communication step (zero-order hold, as
in co-simulation). The global error is O(h^4): halving ``h`` divides it by 16. The
default ``max_substep`` is :data:`DEFAULT_SUBSTEP_S` = 62.5 us, the fixed step the
project's CmmPlant co-simulation FMU uses internally: for its stiffest mode, the belt
(3e6 N/m between the 15 kg carriage and the 0.5 kg reflected rotor inertia,
w = 2490 rad/s, damping ratio 0.12), ``h w = 0.16``, far inside RK4's stability
region (|h w| < 2.8 on the imaginary axis), and the ME-wrapped plant reproduces the
co-simulation FMU to round-off. Why not an implicit or adaptive method: the belt mode
is stiff only relative to the 2.5 ms controller sample, not to the 250 us
communication step; an explicit fixed-step method needs no Jacobian, costs four
derivative calls per substep, and makes the result independent of tolerances.

So that a too-coarse substep cannot silently diverge, the first step of each step
size (or :meth:`stepper`) estimates the Jacobian of the derivatives at the current
point by finite differences (one call per state) and refuses to run, naming the substep to use, when ``h`` times its spectral
radius exceeds :data:`STABILITY_LIMIT` (a local, linearised check: a strongly
nonlinear model can still need a smaller substep).

FMI 3.0 model exchange, as this wrapper follows it
---------------------------------------------------
(FMI 2.0 model exchange, :class:`Fmi2ModelExchangeSlave`, is the same sequence with the
FMI 2.0 names: ``fmi2Instantiate(fmi2ModelExchange)``, ``fmi2SetupExperiment``,
``fmi2NewDiscreteStates`` for the event iteration, ``fmi2GetDerivatives``.)

* ``fmi3InstantiateModelExchange``; parameters and start inputs in the Instantiated
  state; ``fmi3EnterInitializationMode`` / ``fmi3ExitInitializationMode``; then the
  event iteration the standard requires after initialisation (``fmi3UpdateDiscreteStates``
  until ``discreteStatesNeedUpdate`` is false) and ``fmi3EnterContinuousTimeMode``.
* Each RK4 stage: ``fmi3SetTime``, ``fmi3SetContinuousStates``,
  ``fmi3GetContinuousStateDerivatives``. After each substep: the new time and states,
  then ``fmi3CompletedIntegratorStep``; when it asks for Event Mode (a step event),
  ``fmi3EnterEventMode``, the event iteration (states re-read if the FMU says their
  values changed) and back to Continuous-Time Mode.
* Refused, with an :class:`~cmmvib.cosim.errors.FmuError` saying so: event indicators
  (state events need root finding, which a fixed-step RK4 does not do), time events
  (``nextEventTimeDefined``), discrete or clocked inputs (FMI lets them change only in
  Event Mode), ``terminateSimulation``, and an event iteration that does not converge.
"""

import ctypes
import math

import numpy as np

from cmmvib.cosim.errors import FmuError
from cmmvib.cosim.fmu3_slave import Fmu3Slave, _raw
from cmmvib.cosim.fmu_slave import REAL_TYPES, STATUS_NAMES, FmuSlave
from cmmvib.cosim.slave import Slave

__all__ = ["DEFAULT_SUBSTEP_S", "STABILITY_LIMIT", "MAX_EVENT_ITERATIONS", "ModelExchangeSlave",
           "Fmi2ModelExchangeSlave"]

#: The model-exchange entry points by FMI version.
_FUNCTIONS = {
    3: {"set_time": "fmi3SetTime", "set_states": "fmi3SetContinuousStates",
        "get_derivatives": "fmi3GetContinuousStateDerivatives", "get_states": "fmi3GetContinuousStates",
        "completed": "fmi3CompletedIntegratorStep", "update": "fmi3UpdateDiscreteStates",
        "enter_event": "fmi3EnterEventMode", "enter_continuous": "fmi3EnterContinuousTimeMode",
        "exit_initialization": "fmi3ExitInitializationMode"},
    2: {"set_time": "fmi2SetTime", "set_states": "fmi2SetContinuousStates",
        "get_derivatives": "fmi2GetDerivatives", "get_states": "fmi2GetContinuousStates",
        "completed": "fmi2CompletedIntegratorStep", "update": "fmi2NewDiscreteStates",
        "enter_event": "fmi2EnterEventMode", "enter_continuous": "fmi2EnterContinuousTimeMode",
        "exit_initialization": "fmi2ExitInitializationMode"},
}

#: Default longest RK4 substep [s] (see the module docstring for why).
DEFAULT_SUBSTEP_S = 6.25e-5
#: Largest h * spectral radius of the Jacobian accepted at start (RK4 is stable up to
#: 2.78 on the negative real axis and 2.83 on the imaginary axis; the margin keeps
#: the per-step error small as well).
STABILITY_LIMIT = 2.0
#: Longest event iteration (fmi3UpdateDiscreteStates calls) before giving up.
MAX_EVENT_ITERATIONS = 100


class ModelExchangeSlave(Fmu3Slave):
    """An FMI 3.0 model-exchange FMU stepped as a co-simulation slave by fixed-step RK4.

    Construct it as :class:`~cmmvib.cosim.fmu_slave.FmuSlave` (which returns this
    class for an FMU that has only the model-exchange interface, or for
    ``interface="me"``).

    Parameters
    ----------
    name, path, parameters, interface :
        As for :class:`~cmmvib.cosim.fmu_slave.FmuSlave`.
    me_substep_s : float, optional
        Longest RK4 substep [s]; :data:`DEFAULT_SUBSTEP_S` when omitted.

    Raises
    ------
    FmuError
        As :class:`FmuSlave`, and for what the wrapper does not support (event
        indicators, discrete inputs; see the module docstring).
    """

    _interface_name = "model exchange (fixed-step RK4)"
    #: Entry point names and the C type of a boolean flag (fmi3Boolean is a bool).
    _names = _FUNCTIONS[3]
    _flag = ctypes.c_bool

    def __init__(self, name, path, parameters=None, *, interface=None, me_substep_s=None):
        super().__init__(name, path, parameters, interface=interface)
        md = self.model_description
        substep = DEFAULT_SUBSTEP_S if me_substep_s is None else float(me_substep_s)
        if not (substep > 0.0 and math.isfinite(substep)):
            raise FmuError(f"slave '{name}': me_substep_s must be a positive number of seconds, got "
                           f"{me_substep_s!r}", fmu=name)
        self.max_substep_s = substep
        if md.numberOfEventIndicators:
            raise FmuError(
                f"FMU '{name}' ({self.path.name}) declares {md.numberOfEventIndicators} event indicator(s): "
                "state events are not supported by the model-exchange wrapper (fixed-step RK4 without "
                "root finding); use a co-simulation export of the model",
                fmu=name)
        discrete = [v.name for v in md.modelVariables
                    if v.causality == "input" and (v.variability != "continuous" or v.type not in REAL_TYPES)]
        if discrete:
            raise FmuError(
                f"FMU '{name}' ({self.path.name}): input(s) {', '.join(discrete)} are not continuous reals; "
                "the model-exchange wrapper sets inputs in Continuous-Time Mode only, where FMI allows "
                "continuous inputs alone",
                fmu=name)
        self.n_states = int(md.numberOfContinuousStates)
        self.substeps = None

    # -- loading -------------------------------------------------------------------------
    def _instantiate(self):
        from fmpy.fmi3 import FMU3Model

        md = self.model_description
        self._fmu = self._load(FMU3Model, md.modelExchange.modelIdentifier)
        log_message = self._log_callback()
        try:
            self._fmu.instantiate(visible=False, loggingOn=False, logMessage=log_message)
        except Exception as exc:  # noqa: BLE001 - fmpy raises bare exceptions
            last = f"; the FMU said: {self._log[-1]}" if self._log else ""
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): fmi3InstantiateModelExchange failed: {exc}{last}",
                fmu=self.name, function="fmi3InstantiateModelExchange",
            ) from exc

    def _bind_step(self, dll):
        names, flag_type = self._names, self._flag
        double_array = ctypes.POINTER(ctypes.c_double)
        flag = ctypes.POINTER(flag_type)
        self._set_time = getattr(dll, names["set_time"])
        self._set_time.argtypes = [ctypes.c_void_p, ctypes.c_double]
        self._set_time.restype = ctypes.c_int
        raw = ctypes.CFUNCTYPE(ctypes.c_int)
        for attribute, function in (("_set_states_raw", names["set_states"]),
                                    ("_get_derivatives_raw", names["get_derivatives"]),
                                    ("_get_states_raw", names["get_states"])):
            bound = getattr(dll, function)
            bound.argtypes = [ctypes.c_void_p, double_array, ctypes.c_size_t]
            bound.restype = ctypes.c_int
            fast = raw(ctypes.cast(bound, ctypes.c_void_p).value)
            fast.argtypes = None
            setattr(self, attribute, fast)
        self._completed = getattr(dll, names["completed"])
        self._completed.argtypes = [ctypes.c_void_p, flag_type, flag, flag]
        self._completed.restype = ctypes.c_int
        # Unconverted prototypes for the integrator loop (times in a c_double object).
        self._set_time_raw = _raw(self._set_time)
        self._completed_raw = _raw(self._completed)
        self._time_arg = ctypes.c_double(0.0)
        self._true = flag_type(True)
        n = self.n_states
        self._count = ctypes.c_size_t(n)
        # State, stage and the four slopes live in numpy arrays the C functions write into.
        self._x = np.zeros(n)
        self._stage = np.zeros(n)
        self._k = [np.zeros(n) for _ in range(4)]
        self._acc = np.zeros(n)
        pointer = lambda array: ctypes.c_void_p(array.ctypes.data)  # noqa: E731
        self._x_ptr, self._stage_ptr = pointer(self._x), pointer(self._stage)
        self._k_ptr = [pointer(k) for k in self._k]
        self._enter_event = flag_type(False)
        self._terminate = flag_type(False)
        self._completed_refs = (ctypes.byref(self._enter_event), ctypes.byref(self._terminate))
        self._bind_update(dll)

    def _bind_update(self, dll):
        """fmi3UpdateDiscreteStates and its six result flags."""
        flag = ctypes.POINTER(ctypes.c_bool)
        self._update = dll.fmi3UpdateDiscreteStates
        self._update.argtypes = [ctypes.c_void_p, flag, flag, flag, flag, flag, ctypes.POINTER(ctypes.c_double)]
        self._update.restype = ctypes.c_int
        self._flags = [ctypes.c_bool(False) for _ in range(5)]
        self._next_event_time = ctypes.c_double(0.0)
        self._update_refs = tuple(ctypes.byref(f) for f in self._flags) + (ctypes.byref(self._next_event_time),)

    def _update_discrete_states(self):
        """One update call: (needs another, terminate, state values changed, time event, its time)."""
        self._check("fmi3UpdateDiscreteStates", self._update(self._component, *self._update_refs))
        need, terminate, _nominals, values_changed, time_defined = (f.value for f in self._flags)
        return need, terminate, values_changed, time_defined, self._next_event_time.value

    # -- FMI calls with checks -------------------------------------------------------------
    def _states_call(self, function, raw, pointer):
        status = raw(self._component, pointer, self._count)
        if status > 1:
            self._raise(function, status)

    def _event_iteration(self):
        """Update the discrete states until the FMU needs no more (the FMU is in Event Mode)."""
        function = self._names["update"]
        for _ in range(MAX_EVENT_ITERATIONS):
            need, terminate, values_changed, time_defined, next_time = self._update_discrete_states()
            if terminate:
                raise FmuError(
                    f"FMU '{self.name}' ({self.path.name}): {function} asked to terminate the "
                    f"simulation at t = {self.time_s():.6f} s", fmu=self.name,
                    function=function, status="terminateSimulation", time=self.time_s())
            if time_defined:
                raise FmuError(
                    f"FMU '{self.name}' ({self.path.name}) defines a time event at "
                    f"{next_time:.9g} s: time events are not supported by the "
                    "model-exchange wrapper; use a co-simulation export of the model", fmu=self.name,
                    function=function, status="nextEventTimeDefined", time=self.time_s())
            if values_changed:
                self._states_call(self._names["get_states"], self._get_states_raw, self._x_ptr)
            if not need:
                return
        raise FmuError(
            f"FMU '{self.name}' ({self.path.name}): the event iteration did not converge in "
            f"{MAX_EVENT_ITERATIONS} {function} calls at t = {self.time_s():.6f} s",
            fmu=self.name, function=function, time=self.time_s())

    def _derivatives_at(self, time_s, states, slope):
        """Slope at (time, states) into the float64 array ``slope``; leaves the FMU there."""
        names = self._names
        self._check(names["set_time"], self._set_time(self._component, time_s))
        self._stage[:] = states
        self._states_call(names["set_states"], self._set_states_raw, self._stage_ptr)
        self._states_call(names["get_derivatives"], self._get_derivatives_raw, ctypes.c_void_p(slope.ctypes.data))

    def _check_stability(self, step_ns):
        """Refuse a substep that RK4 cannot integrate stably at the initial point."""
        n = self.n_states
        if n == 0:
            return
        h = step_ns * 1e-9 / self.substeps
        t = self._time_ns * 1e-9
        x0 = self._x.copy()
        f0, slope = np.zeros(n), np.zeros(n)
        self._derivatives_at(t, x0, f0)
        jacobian = np.zeros((n, n))
        for j in range(n):
            delta = 1e-7 * max(1.0, abs(x0[j]))
            x = x0.copy()
            x[j] += delta
            self._derivatives_at(t, x, slope)
            jacobian[:, j] = (slope - f0) / delta
        self._derivatives_at(t, x0, slope)  # the FMU back at the initial state
        radius = float(np.max(np.abs(np.linalg.eigvals(jacobian))))
        self.spectral_radius = radius
        if h * radius > STABILITY_LIMIT:
            advised = STABILITY_LIMIT / radius
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): the RK4 substep {h:.3g} s is too long for this model "
                f"(spectral radius of the Jacobian at start {radius:.4g} 1/s, h*radius = {h * radius:.3g} > "
                f"{STABILITY_LIMIT}); set me_substep_s to at most {advised:.3g} s",
                fmu=self.name, function=self._names["get_derivatives"], time=self.time_s())

    # -- lifecycle -----------------------------------------------------------------------
    def start(self):
        dll, names = self._fmu.dll, self._names
        self._check(names["exit_initialization"], getattr(dll, names["exit_initialization"])(self._component))
        self._started = True
        self._states_call(names["get_states"], self._get_states_raw, self._x_ptr)
        self._event_iteration()
        self._check(names["enter_continuous"], getattr(dll, names["enter_continuous"])(self._component))
        self._states_call(names["set_states"], self._set_states_raw, self._x_ptr)
        self._checked_steps = set()

    def _prepare(self, step_ns):
        """Substep count for a communication step (and the stability check, once per step size)."""
        self.substeps = max(1, math.ceil(step_ns * 1e-9 / self.max_substep_s - 1e-9))
        if step_ns not in self._checked_steps:
            self._check_stability(step_ns)
            self._checked_steps.add(step_ns)

    def do_step(self, current_time_ns, step_ns):
        self._prepare(step_ns)
        self._integrate(current_time_ns, step_ns, self.substeps)

    def native_stepper(self, step_ns):
        """None: the integration between communication points is Python's."""
        return None

    def stepper(self, step_ns):
        self._prepare(step_ns)
        substeps = self.substeps
        integrate = self._integrate

        def step(current_time_ns):
            integrate(current_time_ns, step_ns, substeps)

        return step

    def _integrate(self, current_time_ns, step_ns, substeps):
        """RK4 over one communication step; the FMU ends at the new time and states."""
        if current_time_ns != self._time_ns:
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): a step from t = {current_time_ns * 1e-9:.9f} s, but the "
                f"model-exchange slave is at t = {self.time_s():.9f} s (steps must follow each other)",
                fmu=self.name, function="do_step", status="wrong communication point", time=self.time_s())
        component, count = self._component, self._count
        set_time_raw, set_states, get_slope = self._set_time_raw, self._set_states_raw, self._get_derivatives_raw
        time_arg, completed, true = self._time_arg, self._completed_raw, self._true
        enter_event, terminate = self._enter_event, self._terminate
        enter_ref, terminate_ref = self._completed_refs

        def set_time(component, time_s):
            time_arg.value = time_s
            return set_time_raw(component, time_arg)

        x, stage, acc = self._x, self._stage, self._acc
        k1, k2, k3, k4 = self._k
        p1, p2, p3, p4 = self._k_ptr
        x_ptr, stage_ptr = self._x_ptr, self._stage_ptr
        t0 = current_time_ns * 1e-9
        h = step_ns * 1e-9 / substeps
        half = 0.5 * h
        sixth = h / 6.0
        for i in range(substeps):
            t = t0 + i * h
            # Stage 1 at (t, x): the FMU is there already (end of the last substep or
            # start), with the inputs the master has just set.
            if get_slope(component, p1, count) > 1:
                self._fail(self._names["get_derivatives"], t)
            np.multiply(k1, half, out=stage)
            stage += x
            if set_time(component, t + half) > 1 or set_states(component, stage_ptr, count) > 1 \
                    or get_slope(component, p2, count) > 1:
                self._fail("RK4 stage 2", t)
            np.multiply(k2, half, out=stage)
            stage += x
            if set_states(component, stage_ptr, count) > 1 or get_slope(component, p3, count) > 1:
                self._fail("RK4 stage 3", t)
            np.multiply(k3, h, out=stage)
            stage += x
            t_end = (current_time_ns + step_ns) * 1e-9 if i == substeps - 1 else t0 + (i + 1) * h
            if set_time(component, t_end) > 1 or set_states(component, stage_ptr, count) > 1 \
                    or get_slope(component, p4, count) > 1:
                self._fail("RK4 stage 4", t)
            # x += h/6 (k1 + 2 k2 + 2 k3 + k4), summed in that order
            np.multiply(k2, 2.0, out=acc)
            acc += k1
            np.multiply(k3, 2.0, out=stage)
            acc += stage
            acc += k4
            acc *= sixth
            x += acc
            if not math.isfinite(x.dot(x)):
                self._time_ns = int(round(t_end * 1e9))
                raise FmuError(
                    f"FMU '{self.name}' ({self.path.name}): the RK4 integration diverged (a state became NaN "
                    f"or infinite) at t = {t_end:.6f} s; reduce me_substep_s (now {self.max_substep_s:g} s)",
                    fmu=self.name, function=self._names["set_states"], status="non-finite", time=t_end)
            if set_states(component, x_ptr, count) > 1:
                self._fail(self._names["set_states"], t_end)
            if completed(component, true, enter_ref, terminate_ref) > 1:
                self._fail(self._names["completed"], t_end)
            if enter_event.value or terminate.value:
                self._step_event(t_end)
        self._time_ns = current_time_ns + step_ns

    def _step_event(self, time_s):
        """Handle what fmi3CompletedIntegratorStep asked for at ``time_s``."""
        self._time_ns = int(round(time_s * 1e9))
        if self._terminate.value:
            raise FmuError(
                f"FMU '{self.name}' ({self.path.name}): {self._names['completed']} asked to terminate the "
                f"simulation at t = {time_s:.6f} s", fmu=self.name, function=self._names["completed"],
                status="terminateSimulation", time=time_s)
        dll, names = self._fmu.dll, self._names
        self._check(names["enter_event"], getattr(dll, names["enter_event"])(self._component))
        self._event_iteration()
        self._check(names["enter_continuous"], getattr(dll, names["enter_continuous"])(self._component))
        self._states_call(names["set_states"], self._set_states_raw, self._x_ptr)

    def _fail(self, what, time_s):
        """Raise for an error status inside the integrator (the status is in the FMU's log)."""
        self._time_ns = int(round(time_s * 1e9))
        last = f"; the FMU said: {self._log[-1]}" if self._log else ""
        raise FmuError(
            f"FMU '{self.name}' ({self.path.name}): {what} returned an error at t = {time_s:.6f} s "
            f"(model exchange, RK4 substep {self.max_substep_s:g} s){last}",
            fmu=self.name, function=what, status="error", time=time_s)

    def metadata(self):
        data = super().metadata()
        data["integrator"] = {"method": "RK4 (classical, fixed step)", "max_substep_s": self.max_substep_s,
                              "substeps_per_step": self.substeps}
        return data


class Fmi2ModelExchangeSlave(ModelExchangeSlave):
    """An FMI 2.0 model-exchange FMU stepped as a co-simulation slave by fixed-step RK4.

    The integrator, the checks and the refusals are those of :class:`ModelExchangeSlave`;
    loading, get/set and the event iteration use the FMI 2.0 entry points.
    ``FmuSlave(...)`` returns this class for an FMI 2.0 FMU with only the model-exchange
    interface (or ``interface="me"``).
    """

    status_names = STATUS_NAMES
    function_prefix = "fmi2"
    _names = _FUNCTIONS[2]
    _flag = ctypes.c_int  # fmi2Boolean

    real_port = FmuSlave.real_port

    def setup(self, start_time_ns, stop_time_ns):
        import tempfile

        from fmpy import extract
        from fmpy.fmi2 import FMU2Model

        Slave.setup(self, start_time_ns, stop_time_ns)
        self._time_ns = int(start_time_ns)
        self._unzip_dir = tempfile.mkdtemp(prefix=f"cmmvib-{self.name}-")
        extract(str(self.path), self._unzip_dir)
        self._instantiate_fmi2(FMU2Model, self.model_description.modelExchange.modelIdentifier)
        dll = self._bind_fmi2_real()
        self._enter_fmi2_initialization(dll, start_time_ns, stop_time_ns)
        self._bind_step(dll)

    def _bind_update(self, dll):
        """fmi2NewDiscreteStates and its fmi2EventInfo."""
        from fmpy.fmi2 import fmi2EventInfo

        self._update = dll.fmi2NewDiscreteStates
        self._update.argtypes = [ctypes.c_void_p, ctypes.POINTER(fmi2EventInfo)]
        self._update.restype = ctypes.c_int
        self._event_info = fmi2EventInfo()
        self._event_info_ref = ctypes.byref(self._event_info)

    def _update_discrete_states(self):
        self._check("fmi2NewDiscreteStates", self._update(self._component, self._event_info_ref))
        info = self._event_info
        return (bool(info.newDiscreteStatesNeeded), bool(info.terminateSimulation),
                bool(info.valuesOfContinuousStatesChanged), bool(info.nextEventTimeDefined), info.nextEventTime)
