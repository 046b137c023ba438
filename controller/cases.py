"""Registration of the controller cases with the runner's case registry.

Imported by :mod:`cmmvib.cosim.cases` on the first registry lookup
(``CASE_PROVIDERS``). Case types and their scenario parameters:

``adaptive``
    The supervisory adaptive controller. ``preset``: ``paper`` (default) or
    ``tuned``; any other key is a field of
    :class:`~cmmvib.controller.settings.ControllerSettings` overriding the preset
    (e.g. ``prediction_horizon: 6``, ``use_cusum: false``).
``adaptive_no_supervision``
    The same with every supervisory rule off (the paper's ablation); same keys.
``fixed_model``
    Predictive control with one ARX model: ``a`` and ``b`` (lists of equal
    length, project sign convention; required), ``noise_mean_v`` (default 0),
    plus ``preset`` and settings fields as above.
``zv``, ``zvd``
    Input shaping of the reference: ``frequency_hz`` and ``damping_ratio`` of
    the mode the shaper is tuned at (both required).

The sample rate and the D/A range always come from the run (the scenario's
controller step and converters), not from the preset.
"""

import dataclasses

from cmmvib.controller.adaptive import AdaptiveController, FixedModelController
from cmmvib.controller.settings import ControllerSettings, _is_finite, preset
from cmmvib.controller.shaping import ShaperFilter, zv_shaper, zvd_shaper
from cmmvib.controller.slave import AdaptiveSlave, FixedModelSlave, ShaperSlave
from cmmvib.cosim.cases import register_case

__all__ = ["settings_from_parameters"]

_FIELDS = {f.name: f for f in dataclasses.fields(ControllerSettings)}
_RUN_FIELDS = ("sample_rate_hz", "dac_limit_v", "measurement_limit_v")


def settings_from_parameters(parameters, context, allowed_extra=()):
    """Controller settings from a case's scenario parameters.

    Parameters
    ----------
    parameters : dict
        ``preset`` and settings fields (see the module docstring).
    context : cmmvib.cosim.cases.CaseContext
        Supplies the sample rate and the D/A and A/D ranges.
    allowed_extra : sequence of str
        Further keys the caller handles itself (left out of the settings).

    Returns
    -------
    ControllerSettings

    Raises
    ------
    ValueError
        Unknown key (the message lists the known ones), a run-defined field, or
        a bad value (names the field).
    TypeError
        A value of the wrong type (names the field).
    """
    values = dict(parameters)
    base = preset(values.pop("preset", "paper"))
    changes = {}
    for key, value in values.items():
        if key in allowed_extra:
            continue
        if key in _RUN_FIELDS:
            raise ValueError(f"controller parameter '{key}' is set by the run (controller step, "
                             "D/A and A/D ranges), not by the case")
        if key not in _FIELDS:
            known = ", ".join(["preset", *allowed_extra, *sorted(set(_FIELDS) - set(_RUN_FIELDS))])
            raise ValueError(f"unknown controller parameter '{key}'; known parameters: {known}")
        expected = type(getattr(base, key))
        if expected is bool and not isinstance(value, bool):
            raise TypeError(f"controller parameter '{key}' must be true or false, got {value!r}")
        if expected in (int, float) and not _is_number(value):
            raise TypeError(f"controller parameter '{key}' must be a number, got {value!r}")
        if expected in (int, float) and not _is_finite(value):  # (10**400: not a float)
            raise ValueError(f"controller parameter '{key}' must be a finite number, got {value!r}")
        if expected is int and value != int(value):
            raise TypeError(f"controller parameter '{key}' must be an integer, got {value!r}")
        if expected is str and not isinstance(value, str):
            raise TypeError(f"controller parameter '{key}' must be a string, got {value!r}")
        changes[key] = expected(value)
    changes["sample_rate_hz"] = 1e9 / context.step_ns
    changes["dac_limit_v"] = float(context.dac_range_v)
    changes["measurement_limit_v"] = float(context.adc_range_v)
    return dataclasses.replace(base, **changes)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _build_adaptive(name, parameters, context):
    settings = settings_from_parameters(parameters, context)
    return AdaptiveSlave(name, context, AdaptiveController(settings))


def _build_adaptive_no_supervision(name, parameters, context):
    settings = settings_from_parameters(parameters, context).without_supervision()
    return AdaptiveSlave(name, context, AdaptiveController(settings))


def _build_fixed_model(name, parameters, context):
    missing = [key for key in ("a", "b") if key not in parameters]
    if missing:
        raise ValueError(f"case type 'fixed_model' needs the model: missing {', '.join(missing)} "
                         "(lists of ARX coefficients a_1..a_n and b_1..b_n)")
    settings = settings_from_parameters(parameters, context, allowed_extra=("a", "b", "noise_mean_v"))
    for key in ("a", "b"):
        value = parameters[key]
        # (_is_finite: an integer too large for a float, a 400-digit YAML literal, raised
        # OverflowError naming no key)
        if not (isinstance(value, (list, tuple)) and all(_is_number(x) and _is_finite(x) for x in value)):
            raise ValueError(f"case type 'fixed_model': '{key}' must be a list of numbers (ARX "
                             f"coefficients {key}_1..{key}_n, finite), got {value!r}")
    noise_mean = parameters.get("noise_mean_v", 0.0)
    # (nan was taken: every state estimate then nan, every sample command_not_finite)
    if not (_is_number(noise_mean) and _is_finite(noise_mean)):
        raise ValueError("case type 'fixed_model': 'noise_mean_v' must be a finite number [V], "
                         f"got {noise_mean!r}")
    controller = FixedModelController(parameters["a"], parameters["b"], settings,
                                      noise_mean_v=float(noise_mean))
    return FixedModelSlave(name, context, controller)


#: The longest delay a shaper case may add to a move [controller samples]: its filter holds
#: as many (1e7: 80 MB, 7 h at 400 Hz).
MAX_SHAPER_SAMPLES = 10_000_000


def _shaper_builder(type_name, make):
    def build(name, parameters, context):
        unknown = set(parameters) - {"frequency_hz", "damping_ratio"}
        missing = {"frequency_hz", "damping_ratio"} - set(parameters)
        if unknown or missing:
            raise ValueError(f"case type '{type_name}' takes frequency_hz and damping_ratio "
                             f"(the mode it is tuned at); "
                             + (f"unknown: {', '.join(sorted(unknown))}" if unknown
                                else f"missing: {', '.join(sorted(missing))}"))
        for key, unit in (("frequency_hz", "Hz"), ("damping_ratio", "")):
            value = parameters[key]
            if not (_is_number(value) and _is_finite(value)):  # ('x', '17', nan, true)
                raise ValueError(f"case type '{type_name}': '{key}' must be a finite number"
                                 f"{f' [{unit}]' if unit else ''}, got {value!r}")
        step_s = context.step_ns * 1e-9
        frequency = float(parameters["frequency_hz"])
        if frequency > 0.5 / step_s:
            raise ValueError(f"case type '{type_name}': 'frequency_hz' {frequency:g} Hz is above the "
                             f"controller's Nyquist frequency, {0.5 / step_s:g} Hz: a shaper tuned there "
                             "shapes nothing the controller samples (a frequency in rad/s?)")
        shaper = make(frequency, float(parameters["damping_ratio"]))
        if shaper.duration_s > MAX_SHAPER_SAMPLES * step_s:  # (1e-300 Hz: a buffer of 1e302)
            # (the delay is half a damped period: a damping_ratio next to 1, 1 - 1e-16 at 10 Hz,
            # gives it as well as a tiny frequency, so both keys are named)
            raise ValueError(f"case type '{type_name}': 'frequency_hz' {frequency:g} Hz with "
                             f"'damping_ratio' {float(parameters['damping_ratio'])!r} delays a move "
                             f"by {shaper.duration_s:.3g} s, more than {MAX_SHAPER_SAMPLES:g} "
                             f"controller samples ({MAX_SHAPER_SAMPLES * step_s:.3g} s); a shaper is "
                             "tuned at a structural mode, a few tenths of a Hz or more, with a "
                             "damping ratio below 1")
        return ShaperSlave(name, context, ShaperFilter(shaper, step_s))
    return build


register_case("adaptive", _build_adaptive,
              description="supervisory adaptive control (preset paper or tuned)")
register_case("adaptive_no_supervision", _build_adaptive_no_supervision,
              description="adaptive control with every supervisory rule off (ablation)")
register_case("fixed_model", _build_fixed_model,
              description="predictive control with one given ARX model (a, b)")
register_case("zv", _shaper_builder("zv", zv_shaper),
              description="ZV input shaping of the reference (frequency_hz, damping_ratio)")
register_case("zvd", _shaper_builder("zvd", zvd_shaper),
              description="ZVD input shaping of the reference (frequency_hz, damping_ratio)")
