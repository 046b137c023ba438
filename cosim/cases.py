"""Controller cases: the Python slave between the motion program and the servo.

Every case is a :class:`SampledController` (or any :class:`~cmmvib.cosim.slave.Slave`
with the same variables) stepped at the controller rate (2.5 ms, the paper's 400 Hz).
The runner connects it like the DSP of the paper (Fig. 1)::

    motion.reference_command -> controller.reference_command   [V]
    motion.direction         -> controller.direction           [1]  +1, -1, 0
    motion.move_index        -> controller.move_index          [1]
    motion.event_index       -> controller.event_index         [1]
    motion.arm_extension     -> controller.arm_extension       [1]  of the current or last move
    plant.accelerometer      -> controller.accelerometer       [V]  (raw, before the A/D)
    controller.velocity_command -> servo.velocity_command      [V]  (after the D/A)

:class:`SampledController` does the A/D (12 bit over +-10 V by default: the measurement
is rounded to the nearest code and clipped to the range) and the D/A (clipped to
+-10 V, held between samples by the master's zero-order hold), so every case has the
same converters and sample timing. Case ``none`` passes the reference through.

Registering a case is one call, from any module::

    from cmmvib.cosim.cases import register_case
    register_case("adaptive", build_adaptive, description="supervisory adaptive control")

where ``build_adaptive(name, parameters, context)`` returns the slave; ``parameters`` is
the case's mapping from the scenario, ``context`` a :class:`CaseContext`. A factory
raises ``ValueError`` (or ``KeyError``/``TypeError``) for bad parameters; the runner turns
that into a :class:`~cmmvib.cosim.errors.ScenarioError` naming the scenario line. The
registry imports :data:`CASE_PROVIDERS` (``cmmvib.controller.cases``) on first lookup,
so cases registered there are always available to ``cmmvib run``.
"""

import importlib
import math
from dataclasses import dataclass
from typing import NamedTuple

from cmmvib.cosim.slave import PythonSlave, Variable

__all__ = [
    "CASE_PROVIDERS",
    "ADC_BITS",
    "ADC_RANGE_V",
    "DAC_RANGE_V",
    "CaseContext",
    "ControllerSample",
    "SampledController",
    "PassThrough",
    "register_case",
    "case_types",
    "build_case",
    "quantize",
]

#: Modules imported on first registry lookup; they register their cases.
CASE_PROVIDERS = ("cmmvib.controller.cases",)
#: A/D resolution [bit] (paper: 12-bit DSP board).
ADC_BITS = 12
#: A/D input range [V], symmetric.
ADC_RANGE_V = 10.0
#: D/A output range [V], symmetric (the servo's command range).
DAC_RANGE_V = 10.0


@dataclass(frozen=True)
class CaseContext:
    """What a case factory may need to know about the run.

    Attributes
    ----------
    step_ns : int
        Controller sample period [ns].
    adc_bits : int
        A/D resolution [bit].
    adc_range_v : float
        A/D range [V] (+-).
    dac_range_v : float
        D/A range [V] (+-).
    speed_per_volt : float
        Carriage speed per volt of command [m/s per V].
    seed : int
        The scenario's seed (for cases that need randomness).
    scenario_dir : str
        Folder of the scenario file (to resolve paths in case parameters).
    """

    step_ns: int = 2_500_000
    adc_bits: int = ADC_BITS
    adc_range_v: float = ADC_RANGE_V
    dac_range_v: float = DAC_RANGE_V
    speed_per_volt: float = 0.05
    seed: int = 1
    scenario_dir: str = "."


class ControllerSample(NamedTuple):
    """The inputs of one controller sample, after the A/D."""

    time_ns: int
    reference_v: float
    direction: float
    move_index: float
    event_index: float
    measurement_v: float
    arm_extension: float = float("nan")


def quantize(value_v, bits, range_v):
    """A/D conversion: round to the nearest of ``2**bits`` codes over ``[-range_v, range_v)``.

    Parameters
    ----------
    value_v : float
        Analog input [V].
    bits : int
        Resolution.
    range_v : float
        Half range [V].

    Returns
    -------
    float
        ``code * lsb`` with ``lsb = 2 * range_v / 2**bits`` and the code clipped to
        ``[-2**(bits-1), 2**(bits-1) - 1]`` (an infinite input saturates as a large one
        does; NaN stays NaN, a sample the controller then does not use).
    """
    lsb = 2.0 * range_v / (1 << bits)
    half = 1 << (bits - 1)
    scaled = value_v / lsb
    if math.isnan(scaled):
        return math.nan
    code = round(min(max(scaled, -half), half - 1))  # (clipped first: inf saturates)
    return code * lsb


class SampledController(PythonSlave):
    """Base class of controller cases: A/D in, D/A out, two hooks in between.

    Subclasses override :meth:`command` (pure: the command for this sample from the
    state and the sample) and :meth:`update` (the state update after the command went
    out). Extra logged internals are declared with ``extra_locals`` and written to
    ``self.values[self.index(name)]``.

    Parameters
    ----------
    name : str
        Slave name (``"controller"`` in a run).
    context : CaseContext
        Converter settings.
    extra_variables : sequence of Variable, optional
        Additional parameters or locals of the case (logged).

    Notes
    -----
    Outputs: ``velocity_command`` [V] (after the D/A clip; depends directly on every
    input). Locals: ``measurement`` [V] (the A/D value of the accelerometer, the ``y``
    of the metrics) and ``control_correction`` [V] (command minus reference, before the
    clip).
    """

    INPUTS = (
        ("reference_command", "V", "Velocity reference of the motion program"),
        ("direction", "1", "Direction of the move from the motion program: +1, -1, 0 at rest"),
        ("move_index", "1", "Index of the current or last move of the motion program"),
        ("event_index", "1", "Number of motion events (starts and stops) so far"),
        ("accelerometer", "V", "Accelerometer signal of the plant, before the A/D"),
        ("arm_extension", "1", "Arm extension from the motion program (nan: not known)"),
    )

    def __init__(self, name, context, extra_variables=()):
        # An unconnected arm_extension is not known (nan), not extension 0.
        inputs = [Variable(n, "input", unit=u, start=float("nan") if n == "arm_extension" else 0.0,
                           description=text)
                  for n, u, text in self.INPUTS]
        variables = inputs + [
            Variable("velocity_command", "output", unit="V",
                     depends_on=tuple(n for n, _, _ in self.INPUTS),
                     description="Command to the servo after the D/A"),
            Variable("measurement", "local", unit="V",
                     description="Accelerometer after the A/D"),
            Variable("control_correction", "local", unit="V",
                     description="Command minus reference, before the D/A clip"),
        ] + list(extra_variables)
        super().__init__(name, variables)
        self.context = context
        (self._ref, self._dir, self._move, self._event, self._accel, self._arm, self._out,
         self._meas, self._corr) = self.index("reference_command", "direction", "move_index",
                                              "event_index", "accelerometer", "arm_extension",
                                              "velocity_command", "measurement",
                                              "control_correction")
        self._sample = None
        self._command = 0.0

    def _make_sample(self, time_ns):
        v = self.values
        measurement = quantize(float(v[self._accel]), self.context.adc_bits, self.context.adc_range_v)
        return ControllerSample(time_ns, float(v[self._ref]), float(v[self._dir]),
                                float(v[self._move]), float(v[self._event]), measurement,
                                float(v[self._arm]))

    def calculate_outputs(self, current_time_ns):
        sample = self._make_sample(current_time_ns)
        command = float(self.command(sample))
        limit = self.context.dac_range_v
        self.values[self._meas] = sample.measurement_v
        self.values[self._corr] = command - sample.reference_v
        self.values[self._out] = min(max(command, -limit), limit)
        self._sample = sample

    def step(self, current_time_ns, step_ns):
        self.update(self._sample, float(self.values[self._out]))

    # -- hooks -----------------------------------------------------------------------
    def command(self, sample):
        """The command [V] for this sample, before the D/A clip. Must not change state.

        Parameters
        ----------
        sample : ControllerSample
            Time, reference, direction, move and event index, A/D measurement, arm
            extension.

        Returns
        -------
        float
        """
        return sample.reference_v

    def update(self, sample, command_v):
        """Update the state after ``command_v`` (clipped, as sent) went out at ``sample``."""


class PassThrough(SampledController):
    """Case ``none``: the reference goes straight to the D/A (no control)."""


_REGISTRY = {}
_providers_loaded = False


def register_case(type_name, factory, *, description=""):
    """Register a controller case type.

    Parameters
    ----------
    type_name : str
        The ``type`` a scenario's case names, e.g. ``"adaptive"``.
    factory : callable
        ``factory(name, parameters, context)`` -> Slave; ``parameters`` is a dict,
        ``context`` a :class:`CaseContext`.
    description : str, optional
        One line shown in error messages listing the types.

    Raises
    ------
    ValueError
        ``type_name`` is already registered with another factory.
    """
    existing = _REGISTRY.get(type_name)
    if existing is not None and existing[0] is not factory:
        raise ValueError(f"controller case type '{type_name}' is already registered")
    _REGISTRY[type_name] = (factory, description)


def _load_providers():
    global _providers_loaded
    if _providers_loaded:
        return
    _providers_loaded = True
    for module in CASE_PROVIDERS:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise


def case_types():
    """Registered case types: dict of type name to description."""
    _load_providers()
    return {name: description for name, (_, description) in sorted(_REGISTRY.items())}


def build_case(type_name, name, parameters, context):
    """Build the slave of a case.

    Parameters
    ----------
    type_name : str
        Registered type.
    name : str
        Slave name.
    parameters : dict
        Case parameters from the scenario.
    context : CaseContext
        Run settings.

    Returns
    -------
    Slave

    Raises
    ------
    KeyError
        Unknown type (the message lists the registered ones).
    """
    _load_providers()
    if type_name not in _REGISTRY:
        raise KeyError(
            f"unknown controller case type '{type_name}'; registered types: "
            f"{', '.join(sorted(_REGISTRY))}"
        )
    return _REGISTRY[type_name][0](name, dict(parameters), context)


def _build_none(name, parameters, context):
    if parameters:
        raise ValueError(f"case type 'none' takes no parameters, got {', '.join(parameters)}")
    return PassThrough(name, context)


register_case("none", _build_none, description="no control: the reference passes through")
