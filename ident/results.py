"""Result objects of the on-line modelling: models, events and one update's step.

All are dataclasses with named fields. The sign convention of every model is

    y(t) = a_1 y(t-1) + ... + a_n y(t-n) + b_1 u(t-1) + ... + b_n u(t-n) + e(t).
"""

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = ["ARXModel", "IdentificationEvent", "IdentificationStep", "EVENT_KINDS"]

#: Every ``IdentificationEvent.kind`` the identifier emits.
EVENT_KINDS = (
    "order_change",
    "variance_change",
    "mean_shift_up",
    "mean_shift_down",
    "identifiability_lost",
    "identifiability_restored",
    "covariance_reset",
)


@dataclass(frozen=True)
class ARXModel:
    """One ARX(n, n-1) model of the candidate set.

    Parameters
    ----------
    order : int
        Model order n.
    a : numpy.ndarray
        Autoregressive parameters a_1..a_n (sign convention of the module).
    b : numpy.ndarray
        Input parameters b_1..b_n (b_1 multiplies u(t-1)).
    loss : float
        J_n: the forgetting-weighted sum of squared residuals of this order,
        including the prior term lambda^t / rho * (|theta|^2 + 1); output units^2.
    """

    order: int
    a: np.ndarray
    b: np.ndarray
    loss: float

    def as_dict(self):
        """Return ``{"order", "a", "b", "loss"}`` with plain Python numbers (for JSON)."""
        return {
            "order": int(self.order),
            "a": [float(value) for value in self.a],
            "b": [float(value) for value in self.b],
            "loss": float(self.loss),
        }


@dataclass(frozen=True)
class IdentificationEvent:
    """A decision or detection, with the statistic that caused it.

    Parameters
    ----------
    kind : str
        One of :data:`EVENT_KINDS`.
    sample : int
        Sample index (1 for the first update).
    time_s : float
        ``sample * sample_time_s`` in seconds.
    statistic : float
        The value that was tested (F statistic, CUSUM sum, largest D entry ...).
    threshold : float
        The value it was compared with.
    order : int or None
        For ``order_change``: the newly accepted order.
    message : str
        One human-readable line.
    """

    kind: str
    sample: int
    time_s: float
    statistic: float
    threshold: float
    order: int | None = None
    message: str = ""


@dataclass(frozen=True)
class IdentificationStep:
    """What one call of :meth:`OnlineIdentifier.update` returns.

    Parameters
    ----------
    sample : int
        Index of this sample (1 for the first update).
    order : int
        Selected model order after this sample.
    a, b : numpy.ndarray
        Parameters of the selected model (see :class:`ARXModel`).
    residual : float
        A-priori residual (one-step prediction error) of the highest-order model,
        in output units: the signal of the abrupt-change detectors.
    frozen : bool
        True when the identifiability check rejected this sample's update.
    events : list of IdentificationEvent
        Events raised during this update (usually empty).
    mean_estimate : float
        M(t) of equation (11), removed from y before identification.
    """

    sample: int
    order: int
    a: np.ndarray
    b: np.ndarray
    residual: float
    frozen: bool
    events: list = field(default_factory=list)
    mean_estimate: float = 0.0
    _unit: np.ndarray = field(default=None, repr=False, compare=False)
    _diagonal: np.ndarray = field(default=None, repr=False, compare=False)

    @cached_property
    def models(self):
        """All orders' models 1..n_max at this sample, as a list of :class:`ARXModel`."""
        from cmmvib.ident.udls import models_from_factors

        return models_from_factors(self._unit, self._diagonal)
