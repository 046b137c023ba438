"""The one place where the controller meets the on-line identifier.

The controller needs, every sample, the currently selected ARX(n, n-1) model,
the residual of the highest order and the identifier's detector events. This
module defines that protocol (:class:`IdentifierStep`, :class:`OnlineIdentifier`)
and :func:`make_identifier`, which builds it from the controller settings.

The identifier itself is :class:`cmmvib.ident.OnlineIdentifier` (the
multiple-model UD identifier of issue 4); :class:`IdentAdapter` maps its
steps and events to the protocol, so a change of the identifier's API touches
only this module.
"""

import dataclasses

import numpy as np

__all__ = [
    "DetectorEvent",
    "IdentifierStep",
    "OnlineIdentifier",
    "IdentAdapter",
    "IDENTIFIER_FIELDS",
    "identifier_settings",
    "make_identifier",
]


@dataclasses.dataclass(frozen=True)
class DetectorEvent:
    """An alarm of an abrupt-change detector.

    Attributes
    ----------
    name : str
        ``"variance_change"`` (the variance F-test, eqs. 12-13) or ``"mean_shift_up"`` /
        ``"mean_shift_down"`` (the CUSUM, eq. 14): the identifier's event kinds.
    statistic : float
        Value of the test statistic when it fired.
    threshold : float
        The threshold it exceeded.
    """

    name: str
    statistic: float
    threshold: float


@dataclasses.dataclass(slots=True)  # not frozen: 2x faster to build, once per sample
class IdentifierStep:
    """What the identifier reports after one sample.

    Attributes
    ----------
    order : int
        Selected model order n.
    a, b : ndarray, shape (n,)
        Parameters of the selected ARX(n, n-1) model (project sign convention).
    residual : float
        Residual of the highest-order model at this sample [V].
    noise_mean : float
        Estimate M(k) of the output mean (eq. 11) removed before identification [V].
    identifiable : bool
        False while estimation is frozen by the identifiability check.
    events : tuple of DetectorEvent
        Abrupt-change alarms raised at this sample.
    statistics : dict
        Detector statistics at this sample (name -> value), for the log.
    tested_order : int or None
        The order the F-test selected, before ``control_order_floor`` raised it to
        `order` (None: the identifier has no such test; then it is `order`).
    """

    order: int
    a: np.ndarray
    b: np.ndarray
    residual: float
    noise_mean: float
    identifiable: bool
    events: tuple
    statistics: dict
    tested_order: int | None = None


class OnlineIdentifier:
    """Protocol of the identifier the controller drives (duck-typed).

    ``update(u_previous, y)`` consumes the input applied over the last interval
    and the new output sample and returns an :class:`IdentifierStep`;
    ``reset()`` returns to cold start. With the excitation dead zone on, the
    controller calls ``update(u_previous, y, adapt)`` (``adapt=False``: keep the
    models), and with ``model_memory`` it also calls ``save_models()`` and
    ``restore_models(saved)``.
    """

    def update(self, u_previous, y):  # pragma: no cover - protocol
        raise NotImplementedError

    def reset(self):  # pragma: no cover - protocol
        raise NotImplementedError


class IdentAdapter(OnlineIdentifier):
    """:class:`cmmvib.ident.OnlineIdentifier` behind the controller's protocol.

    Parameters
    ----------
    identifier : cmmvib.ident.OnlineIdentifier
        The multiple-model UD identifier of issue 4.
    use_variance_test, use_cusum : bool
        Whether the variance F-test (eqs. 12-13) and the CUSUM (eq. 14) alarms
        reach the controller; switched off, their events are still computed by
        the identifier but ignored.
    control_order_floor : int
        The controller uses the model of order ``max(selected, floor)``: the
        identifier estimates every order at once, so a higher order than the
        F-test's is available in the same sample (the paper's "robust
        boundary" remark, section 3.3). 1 uses the F-test's order as is.
    """

    _DETECTOR_KINDS = {"variance_change": "use_variance_test",
                       "mean_shift_up": "use_cusum", "mean_shift_down": "use_cusum"}
    _CUSUM_SIDES = {"mean_shift_up": "cusum_high", "mean_shift_down": "cusum_low"}

    def __init__(self, identifier, use_variance_test=True, use_cusum=True,
                 control_order_floor=1):
        self.identifier = identifier
        self.control_order_floor = int(control_order_floor)
        self._enabled = {"use_variance_test": bool(use_variance_test),
                         "use_cusum": bool(use_cusum)}
        self._settings = identifier.settings

    def reset(self):
        """Cold start: a new identifier with the same settings."""
        self.identifier = type(self.identifier)(self._settings)

    def reset_covariance(self):
        """Raise the parameter uncertainty after an abrupt change (D = rho I)."""
        self.identifier.reset_covariance()

    def save_models(self):
        """An opaque copy of the current models (see ``OnlineIdentifier.parameter_state``)."""
        return self.identifier.parameter_state()

    def restore_models(self, saved):
        """Bring back models saved by :meth:`save_models`."""
        self.identifier.restore_parameter_state(saved)

    def update(self, u_previous, y, adapt=True):
        """Feed one sample; return an :class:`IdentifierStep` (``adapt=False``: keep the models)."""
        identifier = self.identifier
        # advance(), not update(): the controller reads one model (below), so the
        # selected order's parameters and the copy of U and D are not needed.
        residual, mean, events = identifier.advance(y, u_previous, adapt)
        alarms = []
        for event in events:
            switch = self._DETECTOR_KINDS.get(event.kind)
            if switch is not None and self._enabled[switch]:
                alarms.append(DetectorEvent(event.kind, float(event.statistic),
                                            float(event.threshold)))
        statistics = {
            "variance_ratio": float(identifier.variance_detector.statistic),
            "cusum_high": float(identifier.cusum.high),
            "cusum_low": float(identifier.cusum.low),
        }
        for event in events:  # the CUSUM restarts at its alarm: keep the value that fired
            side = self._CUSUM_SIDES.get(event.kind)
            if side is not None:
                statistics[side] = float(event.statistic)
        tested = identifier.order
        order = max(tested, self.control_order_floor)
        a, b = identifier.estimator.parameters(order)
        return IdentifierStep(order, a, b, float(residual), float(mean), not identifier.frozen,
                              tuple(alarms), statistics, tested)


#: The controller's identification fields and the :class:`cmmvib.ident.IdentifierSettings`
#: fields they set (one to one), so that an error of the latter names the former.
IDENTIFIER_FIELDS = {
    "max_order": "max_order",
    "forgetting_factor": "forgetting_factor",
    "identifier_initial_covariance": "initial_covariance",
    "identifier_covariance_limit": "covariance_limit",
    "initial_order": "initial_order",
    "order_window": "order_window",
    "order_confidence": "order_confidence",
    "order_change_count": "order_confirmations",
    "use_noise_mean": "remove_mean",
    "detector_window_before": "variance_window_old",
    "detector_window_after": "variance_window_new",
    "detector_f_threshold": "variance_threshold",
    "cusum_shift": "cusum_shift",
    "cusum_threshold": "cusum_threshold",
    "detector_warmup": "detector_warmup",
    "sample_rate_hz": "sample_time_s",
}


def identifier_settings(settings):
    """The :class:`cmmvib.ident.IdentifierSettings` of controller `settings`.

    Switching off the order rule sets N_f = 1 (every F-test decision is taken at once),
    switching off the identifiability check raises the covariance bound out of reach,
    switching off the noise-mean supervision identifies on the raw output.

    Raises
    ------
    ValueError
        A value the identifier refuses, named by the controller's field (e.g.
        ``detector_f_threshold``, not the identifier's ``variance_threshold``).
    """
    from cmmvib.ident import IdentifierSettings

    values = {target: getattr(settings, source) for source, target in IDENTIFIER_FIELDS.items()}
    values["sample_time_s"] = settings.sample_time_s
    if not settings.use_identifiability:
        values["covariance_limit"] = 1e300
    if not settings.use_order_rule:
        values["order_confirmations"] = 1
    try:
        return IdentifierSettings(**values)
    except ValueError as exc:
        message = str(exc)
        for source, target in IDENTIFIER_FIELDS.items():
            prefix = f"IdentifierSettings.{target} = "
            if message.startswith(prefix):
                value, _, why = message[len(prefix):].partition(": ")
                shown = getattr(settings, source)
                raise ValueError(f"controller setting '{source}' = {shown!r}: {why} (the identifier's "
                                 f"{target} = {value})") from None
        raise


def make_identifier(settings):
    """The identifier the controller uses, configured from `settings`.

    The identification fields of
    :class:`~cmmvib.controller.settings.ControllerSettings` map one to one to
    :class:`cmmvib.ident.IdentifierSettings` (:data:`IDENTIFIER_FIELDS`,
    :func:`identifier_settings`).

    Parameters
    ----------
    settings : cmmvib.controller.settings.ControllerSettings

    Returns
    -------
    IdentAdapter
    """
    from cmmvib.ident import OnlineIdentifier as UdIdentifier

    return IdentAdapter(UdIdentifier(identifier_settings(settings)),
                        use_variance_test=settings.use_variance_test,
                        use_cusum=settings.use_cusum,
                        control_order_floor=min(settings.control_order_floor, settings.max_order))
