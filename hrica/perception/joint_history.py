"""A ring buffer of time-stamped joint configurations, interpolated at a capture time.

The self-filter must use the robot's configuration *when the depth frame was captured*,
not the latest one: an arm moving at 1 rad/s turns 33 mm per 30 Hz frame per metre of link,
and the latest configuration otherwise leaves ghost points of the arm in the cloud.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive_int
from ..exceptions import ConfigurationError, InvalidParameterError

__all__ = ["JointHistory"]


class JointHistory:
    """The last ``capacity`` samples (t, θ); :meth:`at` interpolates linearly in time.

    Args:
        n: Number of joints.
        capacity: Samples kept (the oldest are overwritten).

    Queries before the first sample or after the last one return the first / last sample
    (no extrapolation): a frame stamped in the future of the joint stream uses the newest
    configuration known.
    """

    def __init__(self, n: int, capacity: int = 256) -> None:
        self.n = positive_int(n, "n")
        if int(capacity) != capacity or capacity < 2:
            raise InvalidParameterError(f"capacity must be an integer ≥ 2, got {capacity!r}")
        self.capacity = int(capacity)
        self._t = np.empty(self.capacity)
        self._q = np.empty((self.capacity, self.n))
        self._count = 0
        self._head = 0  # next write position

    def __len__(self) -> int:
        return min(self._count, self.capacity)

    def append(self, t: float, q: ArrayLike) -> None:
        """Record θ = ``q`` [rad] at time ``t`` [s]; times must not decrease.

        Raises:
            ConfigurationError: wrong size or non-finite q.
            InvalidParameterError: t earlier than the last sample, or not finite.
        """
        qv = as_vector(q, self.n, "q")
        t = float(t)
        if not np.isfinite(t):
            raise InvalidParameterError(f"time must be finite, got {t}")
        if len(self) and t < self.latest_time:
            raise InvalidParameterError(
                f"joint samples must come in time order: {t} < last {self.latest_time}"
            )
        self._t[self._head] = t
        self._q[self._head] = qv
        self._head = (self._head + 1) % self.capacity
        self._count += 1

    @property
    def latest_time(self) -> float:
        """Time of the newest sample [s]."""
        if not len(self):
            raise ConfigurationError("the joint history is empty")
        return float(self._t[(self._head - 1) % self.capacity])

    def latest(self) -> NDArray[np.float64]:
        """The newest configuration, shape (n,) [rad]."""
        if not len(self):
            raise ConfigurationError("the joint history is empty")
        return self._q[(self._head - 1) % self.capacity].copy()

    def _ordered(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        m = len(self)
        idx = (np.arange(m) + (self._head - m)) % self.capacity
        return self._t[idx], self._q[idx]

    def at(self, t: float) -> NDArray[np.float64]:
        """θ(t) by linear interpolation between the two samples around ``t``, shape (n,).

        Raises:
            ConfigurationError: the history is empty.
        """
        if not len(self):
            raise ConfigurationError("the joint history is empty: append (t, q) samples first")
        ts, qs = self._ordered()
        t = float(t)
        if t <= ts[0]:
            return qs[0].copy()
        if t >= ts[-1]:
            return qs[-1].copy()
        i = int(np.searchsorted(ts, t, side="right")) - 1
        dt = ts[i + 1] - ts[i]
        w = 0.0 if dt <= 0 else (t - ts[i]) / dt
        return (1.0 - w) * qs[i] + w * qs[i + 1]
