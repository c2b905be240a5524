"""The perception watchdog: stale, frozen or implausible obstacle data stops the robot.

The controller acts on the newest obstacle data it has. :class:`PerceptionWatchdog` decides
every cycle whether that data may still be trusted:

* **stale** — the newest *accepted* frame is older than ``max_age`` (default 0.1 s, three
  periods of a 30 Hz sensor: one frame period, one frame of processing latency and one frame
  of margin);
* **frozen** — a frame whose depth image is bit-identical to the previous one is not accepted
  (it does not refresh the age). A real depth camera never delivers two identical frames —
  its noise sees to that — so this check is for noisy sensors; switch it off
  (``detect_frozen=False``) for noise-free synthetic frames of a static scene;
* **invalid burst** — a frame with more than ``max_invalid_fraction`` NaN/inf/negative pixels,
  or more than ``max_blank_fraction`` zero ("no measurement") pixels (an all-zero frame), is not
  accepted;
* **intrusion** — an accepted frame that shows an obstacle in contact with a moving link
  (η ≤ 0: inside the arm, which the body filter should have made impossible) holds the robot
  until a frame without contact arrives.

While the state is not :attr:`WatchdogState.OK` the safety layer ramps the command to zero
at the joint deceleration limits (:class:`~hrica.safety.CommandRamp`): the robot is at rest at
most ``max_age + max_i θ̇_max,i / a_i`` after the last good frame (0.1 + 0.25 s with the
defaults). It resumes when fresh, valid data returns.
"""

from __future__ import annotations

import hashlib
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._validation import positive
from ..exceptions import InvalidParameterError
from ..perception.plausibility import MAX_OUT_OF_RANGE_FRACTION

__all__ = ["FrameVerdict", "PerceptionWatchdog", "WatchdogState", "WatchdogStatus"]


class WatchdogState(IntEnum):
    """Why the watchdog holds the robot (0: it does not)."""

    OK = 0
    NO_DATA = 1
    STALE = 2
    FROZEN = 3
    INVALID = 4
    INTRUSION = 5


class FrameVerdict(NamedTuple):
    """What :meth:`PerceptionWatchdog.observe` made of one frame.

    Attributes:
        accepted: The frame refreshes the data age.
        reason: :attr:`WatchdogState.OK` or why it was rejected / holds the robot.
    """

    accepted: bool
    reason: WatchdogState


class WatchdogStatus(NamedTuple):
    """The watchdog at one control cycle.

    Attributes:
        state: :attr:`WatchdogState.OK` or the reason to stop.
        age: Age of the newest accepted frame [s] (inf before the first).
        stop: True when the robot must ramp down to rest.
    """

    state: WatchdogState
    age: float
    stop: bool


class PerceptionWatchdog:
    """Track the age and plausibility of the obstacle data (see the module docstring).

    Args:
        max_age: Largest age of accepted data [s] (default 0.1 s ≈ 3 frames at 30 Hz).
        max_invalid_fraction: Largest fraction of NaN/inf/negative pixels of a good frame.
        max_blank_fraction: Largest fraction of zero (no measurement) pixels of a good frame.
        detect_frozen: Reject a frame identical to the previous one.

    Raises:
        InvalidParameterError: ``max_age`` ≤ 0 or a fraction outside [0, 1].
    """

    def __init__(
        self,
        max_age: float = 0.1,
        *,
        max_invalid_fraction: float = 0.05,
        max_blank_fraction: float = 0.6,
        detect_frozen: bool = True,
    ) -> None:
        self.max_age = positive(max_age, "max_age")
        for name, v in (
            ("max_invalid_fraction", max_invalid_fraction),
            ("max_blank_fraction", max_blank_fraction),
        ):
            if not 0.0 <= float(v) <= 1.0:
                raise InvalidParameterError(f"{name} must be in [0, 1], got {v!r}")
        self.max_invalid_fraction = float(max_invalid_fraction)
        self.max_blank_fraction = float(max_blank_fraction)
        self.detect_frozen = bool(detect_frozen)
        self.last_stamp = -np.inf
        self._digest: bytes | None = None
        self._intrusion = False
        self._last_reject = WatchdogState.NO_DATA
        self.rejected: dict[str, int] = {
            "frozen": 0, "invalid": 0, "intrusion": 0, "old": 0, "implausible": 0
        }  # fmt: skip

    @staticmethod
    def fingerprint(depth: ArrayLike) -> bytes:
        """A 16-byte digest of a depth image (equal images, equal digests)."""
        d = np.ascontiguousarray(depth)
        return hashlib.blake2b(d.tobytes(), digest_size=16).digest()

    def observe(
        self,
        stamp: float,
        *,
        depth: ArrayLike | None = None,
        digest: bytes | None = None,
        n_pixels: int = 0,
        n_invalid: int = 0,
        n_blank: int = 0,
        intrusion: bool = False,
        n_out_of_range: int = 0,
    ) -> FrameVerdict:
        """Take a frame captured at ``stamp`` [s] that has just become available.

        Args:
            stamp: Capture time [s].
            depth: The depth image (for the frozen-frame check), or None.
            digest: Its :meth:`fingerprint`, if computed already (instead of ``depth``).
            n_pixels, n_invalid, n_blank: Pixel counts of the frame (from the back-projection).
            n_out_of_range: Pixels outside the depth range: more than
                :data:`~hrica.perception.plausibility.MAX_OUT_OF_RANGE_FRACTION` of them
                (millimetres given as metres, a wrong depth scale) reject the frame.
            intrusion: The frame's obstacles touch a moving link (η ≤ 0).
        """
        stamp = float(stamp)
        if not np.isfinite(stamp) or stamp <= self.last_stamp:
            self.rejected["old"] += 1
            return FrameVerdict(False, WatchdogState.STALE)
        if (depth is not None or digest is not None) and self.detect_frozen:
            digest = self.fingerprint(depth) if digest is None else digest
            same = digest == self._digest
            self._digest = digest
            if same:
                self.rejected["frozen"] += 1
                self._last_reject = WatchdogState.FROZEN
                return FrameVerdict(False, WatchdogState.FROZEN)
        if n_pixels > 0 and (
            n_invalid > self.max_invalid_fraction * n_pixels
            or n_blank > self.max_blank_fraction * n_pixels
        ):
            self.rejected["invalid"] += 1
            self._last_reject = WatchdogState.INVALID
            return FrameVerdict(False, WatchdogState.INVALID)
        if n_pixels > 0 and n_out_of_range > MAX_OUT_OF_RANGE_FRACTION * n_pixels:
            self.rejected["implausible"] += 1
            self._last_reject = WatchdogState.INVALID
            return FrameVerdict(False, WatchdogState.INVALID)
        self.last_stamp = stamp
        self._last_reject = WatchdogState.STALE
        self._intrusion = bool(intrusion)
        if intrusion:
            self.rejected["intrusion"] += 1
            return FrameVerdict(True, WatchdogState.INTRUSION)
        return FrameVerdict(True, WatchdogState.OK)

    def status(self, t: float) -> WatchdogStatus:
        """The state at time ``t`` [s]: stop on stale data or an intrusion."""
        age = float(t) - self.last_stamp
        if not np.isfinite(age):
            return WatchdogStatus(WatchdogState.NO_DATA, np.inf, True)
        if age > self.max_age + 1e-12:
            return WatchdogStatus(self._last_reject, age, True)
        if self._intrusion:
            return WatchdogStatus(WatchdogState.INTRUSION, age, True)
        return WatchdogStatus(WatchdogState.OK, age, False)
