"""A time-varying Kalman filter for the identified model, with covariance reset.

The filter estimates the state of :class:`~cmmvib.controller.state_space.ArxStateSpace`
models whose matrices may change every sample (the identifier updates them).
Each sample does a measurement update with ``y(k)`` (giving the filtered
estimate ``x(k|k)`` that equation 8 starts from) and, once the command ``u(k)``
is known, a time update to ``x(k+1|k)``. On an abrupt change the supervisor
resets the covariance, ``P = P_s I`` (section 3.2 of the paper), so that the
gain grows again and the estimate follows the new model quickly.

For models in observer canonical form both updates run in C
(:func:`cmmvib.controller.kernel.kalman_functions`; the time update by the structure of
A, in O(n^2)); the numpy code below is the reference and the path for other models or
without a C compiler.
"""

import dataclasses

import numpy as np

from cmmvib.controller.kernel import address, kalman_functions, new_array
from cmmvib.cosim.errors import BuildError

__all__ = ["KalmanFilter", "KalmanUpdate"]


@dataclasses.dataclass(slots=True)  # not frozen: 2x faster to build, once per sample
class KalmanUpdate:
    """Result of one measurement update.

    Attributes
    ----------
    state : ndarray
        Filtered state estimate x(k|k) (not modified by later updates: the
        filter replaces its state array rather than writing into it).
    gain : ndarray
        Filter gain K(k) (x(k|k) = x(k|k-1) + K(k) innovation).
    innovation : float
        y(k) - C x(k|k-1) [output units].
    """

    state: np.ndarray
    gain: np.ndarray
    innovation: float


class KalmanFilter:
    """Kalman filter with ``Q = process_noise I`` and scalar ``measurement_noise``.

    Parameters
    ----------
    order : int
        Initial state dimension n.
    process_noise : float
        Process-noise variance q (Q = q I).
    measurement_noise : float
        Measurement-noise variance r.
    initial_covariance : float
        P_s: initial covariance P(0) = P_s I, also used by :meth:`reset_covariance`.

    Raises
    ------
    ValueError
        If a variance is not positive.
    """

    def __init__(self, order, process_noise, measurement_noise, initial_covariance):
        for name, value in (("process_noise", process_noise),
                            ("measurement_noise", measurement_noise),
                            ("initial_covariance", initial_covariance)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"KalmanFilter: '{name}' must be positive, got {value!r}")
        self.process_noise = float(process_noise)
        self.measurement_noise = float(measurement_noise)
        self.initial_covariance = float(initial_covariance)
        try:
            self._measurement_c, self._time_c = kalman_functions()
        except BuildError:  # no C compiler: the numpy updates
            self._measurement_c = self._time_c = None
        self._model = None  # the last model of the C time update (its a, b: self._ab)
        self._work = self._pc = np.empty(0)  # scratch of the C updates (see _scratch)
        self._resize(int(order))

    def _resize(self, order):
        self.state = np.zeros(order)
        self.covariance = self.initial_covariance * np.eye(order)

    def _scratch(self, n):
        """Addresses of the C updates' scratch for order n: (n doubles, n * n doubles)."""
        if self._work.size < n * n:
            self._work = np.empty(n * n)
            self._pc = np.empty(n)
            self._scratch_addresses = (address(self._pc), address(self._work))
        return self._scratch_addresses

    @property
    def state(self):
        """The state estimate (an update replaces the array, it never writes into it)."""
        return self._state

    @state.setter
    def state(self, value):
        state = np.array(value, dtype=float)
        self._state, self._state_address = state, address(state)

    @property
    def covariance(self):
        """A copy of the covariance P (the C updates write the filter's own array)."""
        return self._covariance.copy()

    @covariance.setter
    def covariance(self, value):
        covariance = np.array(value, dtype=float)
        self._covariance, self._covariance_address = covariance, address(covariance)

    @property
    def order(self):
        """Current state dimension."""
        return self.state.size

    def reset_covariance(self, value=None):
        """Set ``P = P_s I`` (keeps the state estimate).

        Parameters
        ----------
        value : float, optional
            P_s; the filter's `initial_covariance` when omitted.
        """
        value = self.initial_covariance if value is None else float(value)
        self.covariance = value * np.eye(self.order)

    def reset(self, order=None):
        """Cold start: zero state and ``P = P_s I``, optionally with a new order."""
        self._resize(self.order if order is None else int(order))

    def change_order(self, order):
        """Change the state dimension, keeping the common leading part of the state.

        In observer canonical form the leading state is the output itself, so
        keeping it is the best guess; the covariance is reset to P_s I.
        """
        order = int(order)
        if order == self.order:
            return
        state = np.zeros(order)
        common = min(order, self.order)
        state[:common] = self.state[:common]
        self.state = state
        self.covariance = self.initial_covariance * np.eye(order)

    def measurement_update(self, model, y):
        """Correct the predicted state with the measurement `y`.

        Parameters
        ----------
        model : ArxStateSpace
            Model of the current sample (its order must equal the filter's).
        y : float
            Measured output.

        Returns
        -------
        KalmanUpdate

        Raises
        ------
        ValueError
            If the model order differs from the filter's.
        """
        if model.order != self.order:
            raise ValueError(f"KalmanFilter: model order {model.order} differs from the "
                             f"filter's {self.order}; call change_order first")
        if model.canonical and self._measurement_c is not None:
            n = self._state.size
            out, base = new_array(2 * n)  # the new state and the gain
            innovation = self._measurement_c(n, self._state_address, self._covariance_address,
                                             self.measurement_noise, float(y), base,
                                             base + 8 * n, self._scratch(n)[0])
            self._state, self._state_address = out[:n], base
            return KalmanUpdate(self._state, out[n:], innovation)
        C = model.C
        P = self._covariance
        if model.canonical:  # C = [1, 0, ..., 0]: C P is the first row of P
            PC = P[:, 0].copy()
            innovation_variance = PC[0] + self.measurement_noise
            innovation = float(y - self.state[0])
        else:
            PC = P @ C
            innovation_variance = float(C @ PC) + self.measurement_noise
            innovation = float(y - C @ self.state)
        gain = PC / innovation_variance
        self.state = self.state + gain * innovation
        # P+ = P - K C P; symmetrised (the time update adds q I > 0 each sample).
        P = P - np.outer(gain, PC)
        self.covariance = 0.5 * (P + P.T)
        return KalmanUpdate(self.state, gain, innovation)

    def time_update(self, model, u):
        """Propagate to the next sample with input `u`: x(k+1|k), P(k+1|k).

        Parameters
        ----------
        model : ArxStateSpace
        u : float
            Input applied at this sample (the total command to the plant).

        The C update reads a model's a and b once, at its first time update: a model's
        arrays are not to be changed in place (the controller makes a new model instead).
        """
        if model.canonical and self._time_c is not None and model.order == self._state.size:
            n = self._state.size
            if model is not self._model:  # its a and b, where the kernel reads them
                self._model = model
                self._ab, self._ab_address = new_array(2 * n)
                self._ab[:n] = model.A[:, 0]
                self._ab[n:] = model.B
            state, base = new_array(n)
            self._time_c(n, self._ab_address, self._ab_address + 8 * n, float(u),
                         self.process_noise, self._state_address, self._covariance_address, base,
                         self._scratch(n)[1])
            self._state, self._state_address = state, base
            return
        A = model.A
        self.state = A @ self._state + model.B * float(u)
        P = A @ self._covariance @ A.T  # symmetric when P is
        P.flat[::P.shape[0] + 1] += self.process_noise
        self.covariance = P
