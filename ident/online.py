"""The on-line identifier the controller calls once per sample.

Example
-------
>>> from cmmvib.ident import OnlineIdentifier, IdentifierSettings
>>> identifier = OnlineIdentifier(IdentifierSettings(max_order=4))
>>> step = identifier.update(0.0, 0.0)   # y(t), u(t-1)
>>> step.order
2

One :meth:`OnlineIdentifier.update` does, in this order: the noise-mean
estimate of equation (11) and its removal from y; the multiple-model UDU^T
update of every order (or, if the identifiability check fails, no update:
frozen); the windowed residual sums and the order F-test with the N_f rule;
the two abrupt-change detectors on the highest order's residual.
"""

import math

from cmmvib.cosim.errors import DataError
from cmmvib.ident.order import OrderSelector
from cmmvib.ident.results import IdentificationEvent, IdentificationStep
from cmmvib.ident.settings import DEFAULT_SETTINGS
from cmmvib.ident.supervision import CusumDetector, NoiseMeanEstimator, VarianceChangeDetector
from cmmvib.ident.udls import MultipleModelLeastSquares

__all__ = ["OnlineIdentifier"]


class OnlineIdentifier:
    """Identify ARX(n, n-1) models of all orders 1..n_max on line, and pick one.

    Parameters
    ----------
    settings : IdentifierSettings, optional
        Defaults are the paper's (:data:`cmmvib.ident.settings.DEFAULT_SETTINGS`).

    Attributes
    ----------
    settings : IdentifierSettings
    sample : int
        Number of updates done.
    order : int
        Currently selected order.
    frozen : bool
        True while the identifiability check rejects updates.
    """

    def __init__(self, settings=None):
        self.settings = DEFAULT_SETTINGS if settings is None else settings
        s = self.settings
        self.estimator = MultipleModelLeastSquares(
            s.max_order, s.forgetting_factor, s.initial_covariance, s.covariance_limit
        )
        self.selector = OrderSelector(
            s.max_order, s.order_window, s.order_confidence, s.initial_order,
            s.order_confirmations, s.sample_time_s,
        )
        self.mean_estimator = NoiseMeanEstimator()
        self.variance_detector = VarianceChangeDetector(
            s.variance_window_old, s.variance_window_new, s.variance_threshold, s.sample_time_s
        )
        self.cusum = CusumDetector(s.cusum_shift, s.cusum_threshold, s.sample_time_s)
        self.sample = 0
        self.frozen = False
        self._armed_from = s.detector_warmup + 1
        self._highest_column = 2 * s.max_order
        # [y(t-n), u(t-n), ..., y(t-1), u(t-1)] before centring; 1.0 marks outputs.
        self._raw_history = [0.0] * (2 * s.max_order)
        self._output_mask = [1.0, 0.0] * s.max_order

    @property
    def order(self):
        """The currently selected model order."""
        return self.selector.order

    def model(self, order=None):
        """Return the current :class:`~cmmvib.ident.results.ARXModel` of ``order``.

        Parameters
        ----------
        order : int, optional
            1..max_order; the selected order when omitted.

        Raises
        ------
        ValueError
            If ``order`` is outside 1..max_order.
        """
        return self.estimator.model(self.selector.order if order is None else order)

    def models(self):
        """Return the current models of all orders 1..max_order (list of ARXModel)."""
        return [self.estimator.model(order) for order in range(1, self.settings.max_order + 1)]

    def parameter_state(self):
        """A copy of what the models are made of: U, D and the selected order.

        The regressor history, the noise mean and the detectors are not part of
        it: they describe the signal, which goes on, not the model. Use with
        :meth:`restore_parameter_state` to keep one model per operating regime
        (e.g. per direction of motion).

        Returns
        -------
        tuple
            An opaque value for :meth:`restore_parameter_state`.
        """
        unit, diagonal = self.estimator.snapshot()
        return unit, diagonal, self.selector.order

    def restore_parameter_state(self, state):
        """Bring back the models saved by :meth:`parameter_state`.

        The order selector continues from the saved order (pending order
        changes are dropped) and the freeze is lifted.
        """
        unit, diagonal, order = state
        self.estimator.unit[...] = unit
        self.estimator.diagonal = diagonal
        self.selector.order = order
        self.selector.pending = None
        self.selector.pending_count = 0
        self.frozen = False

    def reset_covariance(self, covariance=None):
        """Re-open the estimation after an abrupt change: D = covariance * I.

        The parameter estimates (U) are kept; their uncertainty is raised so that
        the next samples move them quickly. The detectors restart their warm-up
        and the freeze is lifted.

        Parameters
        ----------
        covariance : float, optional
            New diagonal of D; ``settings.initial_covariance`` when omitted.

        Returns
        -------
        IdentificationEvent
            A ``covariance_reset`` event (also useful for a log).

        Raises
        ------
        ValueError
            If ``covariance`` is not positive or not below ``covariance_limit``.
        """
        value = self.settings.initial_covariance if covariance is None else float(covariance)
        if not (0.0 < value < self.settings.covariance_limit):
            raise ValueError(
                f"reset_covariance: covariance = {value!r} must be in "
                f"(0, covariance_limit = {self.settings.covariance_limit!r})"
            )
        self.estimator.reset_covariance(value)
        self.frozen = False
        self.cusum.reset()
        self._armed_from = self.sample + self.settings.detector_warmup + 1
        return IdentificationEvent(
            kind="covariance_reset",
            sample=self.sample,
            time_s=self.sample * self.settings.sample_time_s,
            statistic=value,
            threshold=self.settings.covariance_limit,
            message=f"D reset to {value:.4g} I",
        )

    def update(self, y, u_previous, adapt=True):
        """Process one sample.

        Parameters
        ----------
        y : float
            The output y(t) measured at this sample (output units, e.g. V).
        u_previous : float
            The input u(t-1) applied during the interval that ends at this sample
            (a controller passes the command it sent at the previous sample).
        adapt : bool, optional
            False keeps every model as it is at this sample (a dead zone:
            the sample is not informative); the regressors still shift, the
            residuals and detectors still run, the order test does not count it.

        Returns
        -------
        IdentificationStep

        Raises
        ------
        DataError
            If ``y`` or ``u_previous`` is not a finite number (names the sample).
        """
        residual, mean, events = self.advance(y, u_previous, adapt)
        order = self.selector.order
        a, b = self.estimator.parameters(order)
        unit, diagonal = self.estimator.snapshot()
        return IdentificationStep(
            sample=self.sample,
            order=order,
            a=a,
            b=b,
            residual=residual,
            frozen=self.frozen,
            events=events,
            mean_estimate=mean,
            _unit=unit,
            _diagonal=diagonal,
        )

    def advance(self, y, u_previous, adapt=True):
        """Process one sample as :meth:`update` does, without building its step.

        For a caller that reads only the model it needs afterwards, with
        ``estimator.parameters(order)``, :attr:`order` and :attr:`frozen` (the
        controller, at every sample): :meth:`update` also reads the selected order's
        parameters and copies U and D for :attr:`IdentificationStep.models`.
        Parameters and errors: as :meth:`update`.

        Returns
        -------
        tuple
            (residual, mean_estimate, events): the fields of the same names of
            :class:`IdentificationStep` (events a list).
        """
        y = float(y)
        u_previous = float(u_previous)
        sample = self.sample + 1
        if not (math.isfinite(y) and math.isfinite(u_previous)):
            column = "y" if not math.isfinite(y) else "u_previous"
            raise DataError(
                f"non-finite value {y if column == 'y' else u_previous!r} passed to "
                "OnlineIdentifier.update/advance; clean or drop the sample before identifying",
                row=sample, column=column,
            )
        self.sample = sample
        settings = self.settings
        events = []
        if settings.remove_mean:
            mean = self.mean_estimator.update(y)
            centred = y - mean
        else:
            mean = 0.0
            centred = y
        estimator = self.estimator
        # phi(t) from the raw history: u(t-1) joins it now; every y entry of the row
        # is centred with the same M(t), so that the row is one consistent equation.
        history = self._raw_history
        history[-1] = u_previous
        phi = [value - mean * is_output for value, is_output in zip(history, self._output_mask)]
        phi.append(centred)
        outcome = estimator.update(phi, adapt)
        if adapt and outcome.accepted == self.frozen:  # state change
            self.frozen = not outcome.accepted
            kind = "identifiability_lost" if self.frozen else "identifiability_restored"
            events.append(IdentificationEvent(
                kind=kind, sample=sample, time_s=sample * settings.sample_time_s,
                statistic=outcome.largest_covariance, threshold=settings.covariance_limit,
                message=(
                    f"largest D entry {outcome.largest_covariance:.4g} "
                    f"{'exceeds' if self.frozen else 'is within'} the limit "
                    f"{settings.covariance_limit:.4g}: estimation "
                    f"{'frozen' if self.frozen else 'resumed'}"
                ),
            ))
        # Shift the raw y(t) in; u(t) is not known yet and is written at the next update.
        del history[:2]
        history.append(y)
        history.append(0.0)
        selector = self.selector
        if adapt:
            selector.add(outcome.loss_increments)
            change = selector.decide(sample)
            if change is not None:
                events.append(change)
        residual = outcome.prediction_errors[self._highest_column]
        armed = sample >= self._armed_from
        event = self.variance_detector.update(residual, sample, armed)
        if event is not None:
            events.append(event)
        event = self.cusum.update(residual, sample, armed)
        if event is not None:
            events.append(event)
        return residual, mean, events
