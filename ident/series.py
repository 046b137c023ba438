"""Run the on-line identifier over a recorded series (what ``cmmvib identify`` does).

The two-step-ahead prediction (the paper's Fig. 6) made at sample k for sample
k + 2 uses the model selected after sample k, the mean estimate M(k), the
measured outputs up to k and the recorded inputs up to k + 1:

    yhat(k+1) = M + sum_i a_i (y(k+1-i) - M) + sum_i b_i u(k+1-i)
    yhat(k+2) = M + a_1 (yhat(k+1) - M) + sum_{i>=2} a_i (y(k+2-i) - M) + sum_i b_i u(k+2-i)

Its normalised RMS error is RMS(y - yhat) / std(y) over the predicted samples
from ``settings.order_window`` on (the warm-up of the first window is left out).
"""

from dataclasses import dataclass, field

import numpy as np

from cmmvib.ident.online import OnlineIdentifier
from cmmvib.ident.settings import DEFAULT_SETTINGS

__all__ = ["SeriesResult", "identify_series", "two_step_nrmse"]


@dataclass(frozen=True)
class SeriesResult:
    """Identification of a whole recorded series.

    Parameters
    ----------
    time_s : numpy.ndarray
        Sample times, s.
    orders : numpy.ndarray
        Selected order after each sample.
    predictions : numpy.ndarray
        ``predictions[k]`` is the two-step-ahead prediction of ``y[k]`` made at
        k - 2 (NaN for k < 2), output units.
    models : list of ARXModel
        Final models of every order.
    final_order : int
    order_changes : list of dict
        ``{"time": t_s, "order": k}`` for every accepted order change.
    two_step_nrmse : float
        Normalised RMS error of ``predictions`` (dimensionless), see module docs.
    events : list of IdentificationEvent
        Every event of the run.
    selected_a, selected_b : list of numpy.ndarray
        The selected model after each sample (for plots and checks).
    mean_estimates : numpy.ndarray
        M(k) after each sample.
    frozen : numpy.ndarray of bool
        Whether each sample's update was rejected.
    """

    time_s: np.ndarray
    orders: np.ndarray
    predictions: np.ndarray
    models: list
    final_order: int
    order_changes: list
    two_step_nrmse: float
    events: list = field(default_factory=list)
    selected_a: list = field(default_factory=list, repr=False)
    selected_b: list = field(default_factory=list, repr=False)
    mean_estimates: np.ndarray = field(default=None, repr=False)
    frozen: np.ndarray = field(default=None, repr=False)

    def as_dict(self):
        """Return the JSON document of ``cmmvib identify --json``."""
        return {
            "final_order": int(self.final_order),
            "models": [model.as_dict() for model in self.models],
            "order_changes": [
                {"time": float(change["time"]), "order": int(change["order"])}
                for change in self.order_changes
            ],
            "two_step_nrmse": float(self.two_step_nrmse),
        }


def two_step_nrmse(y, predictions, start):
    """RMS(y[k] - predictions[k]) / std(y[k]) over k >= max(start, 2).

    Parameters
    ----------
    y, predictions : array_like
    start : int

    Returns
    -------
    float
        NaN when fewer than two samples are predicted or y is constant.
    """
    y = np.asarray(y, dtype=float)
    predictions = np.asarray(predictions, dtype=float)
    first = max(int(start), 2)
    if y.size - first < 2:
        return float("nan")
    actual = y[first:]
    error = actual - predictions[first:]
    spread = float(np.std(actual))
    if spread == 0.0:
        return float("nan")
    return float(np.sqrt(np.mean(error * error)) / spread)


def identify_series(time_s, y, u, settings=None):
    """Identify a recorded series sample by sample.

    Parameters
    ----------
    time_s, y, u : array_like
        Equal-length time (s), output and input; ``u[k]`` is the input applied
        from ``time_s[k]`` to ``time_s[k+1]`` (zero-order hold), so sample k is
        identified with ``update(y[k], u[k-1])`` (u[-1] taken as 0).
    settings : IdentifierSettings, optional

    Returns
    -------
    SeriesResult

    Raises
    ------
    ValueError
        If the arrays have different lengths.
    """
    settings = DEFAULT_SETTINGS if settings is None else settings
    time_s = np.asarray(time_s, dtype=float)
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    if not (time_s.shape == y.shape == u.shape) or y.ndim != 1:
        raise ValueError(
            f"identify_series: time_s, y and u must be 1-D of equal length, got "
            f"{time_s.shape}, {y.shape}, {u.shape}"
        )
    count = y.size
    identifier = OnlineIdentifier(settings)
    orders = np.zeros(count, dtype=int)
    predictions = np.full(count, np.nan)
    means = np.zeros(count)
    frozen = np.zeros(count, dtype=bool)
    selected_a, selected_b, events, changes = [], [], [], []
    y_list = y.tolist()
    u_list = u.tolist()
    previous_input = 0.0
    for k in range(count):
        step = identifier.update(y_list[k], previous_input)
        previous_input = u_list[k]
        orders[k] = step.order
        means[k] = step.mean_estimate
        frozen[k] = step.frozen
        selected_a.append(step.a)
        selected_b.append(step.b)
        for event in step.events:
            events.append(event)
            if event.kind == "order_change":
                changes.append({"time": float(time_s[k]), "order": int(event.order)})
        if k + 2 < count:
            predictions[k + 2] = _predict_two_steps(y_list, u_list, k, step.a, step.b, step.mean_estimate)
    nrmse = two_step_nrmse(y, predictions, settings.order_window)
    return SeriesResult(
        time_s=time_s,
        orders=orders,
        predictions=predictions,
        models=identifier.models(),
        final_order=identifier.order,
        order_changes=changes,
        two_step_nrmse=nrmse,
        events=events,
        selected_a=selected_a,
        selected_b=selected_b,
        mean_estimates=means,
        frozen=frozen,
    )


def _past(values, index, mean):
    return values[index] - mean if index >= 0 else 0.0


def _predict_two_steps(y, u, k, a, b, mean):
    order = len(a)
    one = 0.0
    for lag in range(1, order + 1):
        one += a[lag - 1] * _past(y, k + 1 - lag, mean)
        index = k + 1 - lag
        one += b[lag - 1] * (u[index] if index >= 0 else 0.0)
    two = a[0] * one
    for lag in range(2, order + 1):
        two += a[lag - 1] * _past(y, k + 2 - lag, mean)
    for lag in range(1, order + 1):
        index = k + 2 - lag
        two += b[lag - 1] * (u[index] if index >= 0 else 0.0)
    return two + mean
