"""The controller cases as co-simulation slaves (issue 5).

Each class is a :class:`cmmvib.cosim.cases.SampledController`: the runner's
A/D (12 bit) and D/A (+-10 V, zero-order hold) wrap it, so every case shares
the converters and the 400 Hz sample timing.

* :class:`AdaptiveSlave` - :class:`~cmmvib.controller.adaptive.AdaptiveController`
  (cases ``adaptive`` and ``adaptive_no_supervision``). Everything it decides
  at a sample is exposed as ``local`` variables, so the runner logs it to the
  MCAP: order, parameters ``a_1..a_n``, ``b_1..b_n``, state ``x_1..x_n`` (n = n_max),
  predictions ``y_pred_1..y_pred_N``, residual, noise mean, detector
  statistics and alarms, abrupt change, covariance reset, transient, model
  stability, closed-loop spectral radius, fallback code and the law output.
* :class:`FixedModelSlave` - :class:`~cmmvib.controller.adaptive.FixedModelController`
  (case ``fixed_model``).
* :class:`ShaperSlave` - a ZV or ZVD input shaper of the reference (cases
  ``zv`` and ``zvd``).

The controller does identification, filtering and the law in one pass per
sample, so :meth:`SampledController.command` runs that pass once per sample
and caches the result: calling it again for the same sample returns the same
command without touching the state (the idempotence the slave lifecycle
asks of ``calculate_outputs``).
"""

import math

from cmmvib.controller.adaptive import FALLBACK_REASONS
from cmmvib.cosim.cases import SampledController
from cmmvib.cosim.slave import Variable

__all__ = ["FALLBACK_CODES", "AdaptiveSlave", "FixedModelSlave", "ShaperSlave"]

#: Code logged in ``fallback_code`` for each fallback reason (0: control active).
FALLBACK_CODES = {reason: code for code, reason in enumerate(FALLBACK_REASONS)}

#: Bit of each detector in ``detector_alarm`` (the sum of those that fired at a sample).
_DETECTOR_BITS = {"variance_change": 1, "mean_shift_up": 2, "mean_shift_down": 4}

_SCALARS = (
    ("model_order", "1", "Model order in use"),
    ("law_output", "V", "Output v of the predictive law, before the washout"),
    ("washout_correction", "V", "Correction u_c after the washout"),
    ("smoothed_reference", "V", "u_s after the reference smoothing of eq. 15"),
    ("residual", "V", "Residual of the highest-order model"),
    ("noise_mean", "V", "Output mean removed before estimation (eq. 11)"),
    ("identifiable", "1", "1 while the identifier estimates, 0 while frozen"),
    ("variance_ratio", "1", "Statistic S_2^2 / S_1^2 of the variance F-test (eq. 13)"),
    ("cusum_high", "V", "Upper CUSUM S_H (eq. 14); at its alarm the value that fired, before the restart"),
    ("cusum_low", "V", "Lower CUSUM S_L (eq. 14); at its alarm the value that fired, before the restart"),
    ("detector_alarm", "1", "Detectors that raised an alarm at this sample: 1 variance F-test + 2 CUSUM up "
     "+ 4 CUSUM down (0: none)"),
    ("direction_change", "1", "1 when the motion direction reversed at this sample"),
    ("abrupt_change", "1", "1 when an abrupt change was acted on"),
    ("covariance_reset", "1", "1 when the Kalman covariance was reset to P_s I"),
    ("in_transient", "1", "1 inside a model transient"),
    ("model_stable", "1", "1 stable, 0 unstable identified model, -1 not checked"),
    ("closed_loop_spectral_radius", "1", "Spectral radius of the predicted closed loop"),
    ("fallback_code", "1", "0 control active, else the index of the reason in FALLBACK_REASONS"),
    ("excited", "1", "1 while the identifier adapts, 0 inside the excitation dead zone"),
    ("speed_guard", "1", "Time-to-speed guard: 0 idle, 1 plan bounded by it, 2 correction clipped"),
    ("carriage_direction", "1", "Carriage direction estimated from the commands sent (+1, -1, 0)"),
    ("model_regime", "1", "Direction whose models are in use (+1, -1; 0 before any)"),
    ("models_restored", "1", "1 when saved models were restored at this sample"),
    ("model_projected", "1", "1 while the model in use has its unstable poles projected"),
    ("control_weight", "1", "R of the law (scaled by the model's authority with weight_scaling_gain)"),
    ("tested_order", "1", "Model order the F-test selected, before control_order_floor"),
    ("model_position", "1", "Arm position whose models are in use (position_memory_step bins)"),
)


def _record_variables(max_order, horizon):
    variables = [Variable(name, "local", unit=unit, description=text) for name, unit, text in _SCALARS]
    variables += [Variable(f"a_{i}", "local", unit="1", description=f"ARX parameter a_{i} (0 above the order)")
                  for i in range(1, max_order + 1)]
    variables += [Variable(f"b_{i}", "local", unit="1", description=f"ARX parameter b_{i} (0 above the order)")
                  for i in range(1, max_order + 1)]
    variables += [Variable(f"x_{i}", "local", unit="V",
                           description=f"Kalman state estimate x_{i}: x(k|k), or x(k|k-1) when the sample "
                                       "was not used")
                  for i in range(1, max_order + 1)]
    variables += [Variable(f"y_pred_{i}", "local", unit="V",
                           description=f"Predicted output y(k+{i}|k) (nan: no prediction at this sample)")
                  for i in range(1, horizon + 1)]
    return variables


def _same(key, other):
    """Whether two input keys are equal, nan equal to nan (an input not known)."""
    return other is not None and all(a == b or (a != a and b != b) for a, b in zip(key, other))


class _CachedSample:
    """Runs a controller's one-pass step once per sample (see module docstring)."""

    def __init__(self):
        self._key = None
        self._command = 0.0

    def command(self, sample, step):
        key = (sample.time_ns, sample.measurement_v, sample.reference_v, sample.direction,
               sample.arm_extension)
        if not _same(key, self._key):
            if self._key is not None and self._key[0] == sample.time_ns:
                raise RuntimeError(
                    f"controller inputs changed at t = {sample.time_ns} ns after its command "
                    "was computed; the controller is sampled once per point (set every input "
                    "before reading velocity_command)")
            self._command = float(step(sample.measurement_v, sample.reference_v, sample.direction,
                                       sample.arm_extension))
            self._key = key
        return self._command


class _RecordingSlave(SampledController):
    """Shared part of the predictive slaves: caches the step and logs the record."""

    def __init__(self, name, context, controller, max_order, horizon):
        super().__init__(name, context, _record_variables(max_order, horizon))
        self.controller = controller
        self._cache = _CachedSample()
        orders = range(1, max_order + 1)
        # The record's locals (_record_variables: the scalars, then a, b, x and y_pred) are
        # consecutive: a sample's record goes in with one slice assignment of one list.
        names = [n for n, _, _ in _SCALARS] + [
            f"{prefix}_{i}" for prefix, numbers in (("a", orders), ("b", orders), ("x", orders),
                                                    ("y_pred", range(1, horizon + 1)))
            for i in numbers]
        first = self.index(names[0])
        if [self.index(n) for n in names] != list(range(first, first + len(names))):
            raise RuntimeError(f"slave '{name}': the record's locals are not consecutive")
        self._block = slice(first, first + len(names))
        self._sizes = (max_order, max_order, max_order, horizon)  # a, b, x, y_pred

    def command(self, sample):
        return self._cache.command(sample, self.controller.step)

    def calculate_outputs(self, current_time_ns):
        # The record of this sample goes into the locals with the command, so that the
        # log shows what was decided at a sample at that sample's time.
        super().calculate_outputs(current_time_ns)
        self._write_record()

    def _write_record(self):
        record = self.controller.last_record
        if record is None:
            return
        statistics = record.detector_statistics
        scalars = (
            record.order, record.law_output_v, record.correction_v, record.smoothed_reference_v,
            record.residual, record.noise_mean, float(record.identifiable),
            statistics.get("variance_ratio", math.nan), statistics.get("cusum_high", math.nan),
            statistics.get("cusum_low", math.nan),
            float(sum(_DETECTOR_BITS.get(name, 0) for name in set(record.detector_events))),
            float(record.direction_change), float(record.abrupt_change),
            float(record.covariance_reset), float(record.in_transient),
            -1.0 if record.model_stable is None else float(record.model_stable),
            record.closed_loop_spectral_radius, FALLBACK_CODES[record.fallback_reason],
            float(record.excited), float(record.speed_guard), record.carriage_direction,
            record.model_regime, float(record.models_restored), float(record.model_projected),
            record.control_weight, record.tested_order, record.model_position,
        )
        row = list(scalars)
        for size, values, pad in zip(self._sizes, (record.a, record.b, record.state,
                                                   record.predicted_outputs), (0.0, 0.0, 0.0, math.nan)):
            values = values.tolist()[:size]  # a lower order: zeros after; no prediction: nan
            row += values
            if len(values) < size:
                row += [pad] * (size - len(values))
        self.values[self._block] = row

    def metadata(self):
        data = super().metadata()
        data["settings"] = {key: getattr(self.controller.settings, key)
                            for key in self.controller.settings.__dataclass_fields__}
        data["fallback_codes"] = FALLBACK_CODES
        return data


class AdaptiveSlave(_RecordingSlave):
    """The supervisory adaptive controller as a slave.

    Parameters
    ----------
    name : str
        Slave name.
    context : cmmvib.cosim.cases.CaseContext
        Converter settings and sample period.
    controller : AdaptiveController
    """

    def __init__(self, name, context, controller):
        settings = controller.settings
        super().__init__(name, context, controller, settings.max_order,
                         settings.prediction_horizon)


class FixedModelSlave(_RecordingSlave):
    """The fixed-model predictive controller as a slave (parameters as AdaptiveSlave)."""

    def __init__(self, name, context, controller):
        super().__init__(name, context, controller, controller.model.order,
                         controller.settings.prediction_horizon)


class ShaperSlave(SampledController):
    """An input shaper of the reference (no feedback).

    Parameters
    ----------
    name : str
    context : cmmvib.cosim.cases.CaseContext
    shaper_filter : cmmvib.controller.shaping.ShaperFilter
    """

    def __init__(self, name, context, shaper_filter):
        super().__init__(name, context)
        self.shaper_filter = shaper_filter
        self._cache = _CachedSample()

    def command(self, sample):
        return self._cache.command(sample, lambda y, reference, direction, arm_extension:
                                   self.shaper_filter.step(reference))

    def metadata(self):
        data = super().metadata()
        shaper = self.shaper_filter.shaper
        data["shaper"] = {"name": shaper.name, "frequency_hz": shaper.frequency_hz,
                          "damping_ratio": shaper.damping_ratio,
                          "times_s": [float(t) for t in shaper.times_s],
                          "amplitudes": [float(a) for a in shaper.amplitudes]}
        return data
