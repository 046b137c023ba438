"""A first-order discrete washout (high-pass) for the control correction.

The correction ``v`` computed by the predictive law reaches the velocity
command only through ``W(z)``, a discretised ``s / (s + w_c)``::

    x_w(k+1) = a_w x_w(k) + (1 - a_w) v(k),   a_w = exp(-w_c T)
    u_c(k)   = v(k) - x_w(k)

Its DC gain is zero, so the sum of ``u_c`` over a transient is zero: whatever
velocity the correction takes away from the carriage it gives back, and the
travel of a move is the commanded one (docs/controller.md).
"""

import dataclasses
import math

__all__ = ["Washout"]


@dataclasses.dataclass
class Washout:
    """First-order washout with corner `corner_hz` at `sample_time_s`.

    Parameters
    ----------
    corner_hz : float
        Corner frequency [Hz]; 0 makes the washout a pass-through.
    sample_time_s : float
        Sampling interval [s].

    Attributes
    ----------
    pole : float
        a_w (0 for a pass-through).
    state : float
        x_w, the low-passed correction.
    """

    corner_hz: float
    sample_time_s: float
    state: float = 0.0

    def __post_init__(self):
        if self.corner_hz < 0 or self.sample_time_s <= 0:
            raise ValueError("Washout: 'corner_hz' must be >= 0 and 'sample_time_s' > 0, "
                             f"got {self.corner_hz!r}, {self.sample_time_s!r}")
        self.pole = math.exp(-2.0 * math.pi * self.corner_hz * self.sample_time_s) \
            if self.corner_hz > 0 else 0.0

    @property
    def enabled(self):
        """Whether the washout filters at all."""
        return self.corner_hz > 0

    def output(self, correction):
        """u_c(k) = v(k) - x_w(k) for the correction v(k) (no state change)."""
        return correction - self.state if self.enabled else correction

    def update(self, correction):
        """Advance the state with v(k)."""
        if self.enabled:
            self.state = self.pole * self.state + (1.0 - self.pole) * correction

    def update_sent(self, sent):
        """Advance the state with the correction actually sent, u_c(k), when it is not
        ``output(v)`` (it was clipped): ``x_w += (1 - a_w) u_c``, as :meth:`update` does
        for ``u_c = v - x_w``. The state then holds the integral of what was sent, so what
        the washout returns later is what was withheld."""
        if self.enabled:
            self.state += (1.0 - self.pole) * sent

    def reset(self):
        """Zero the state."""
        self.state = 0.0
