"""An operator who walks up to the robot, reaches toward its arm, and walks away again."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from .._validation import positive, positive_int
from .human import HumanModel, HumanPose, standing_placement
from .motions import KeyframedWalk, _check_arm, _reach_profile, _reaching

__all__ = ["WalkAndReach"]


class WalkAndReach(KeyframedWalk):
    """Walk from ``far`` to ``near``, reach one arm toward the robot, retract, walk back.

    Repeated ``cycles`` times. Each visit: a walk of ``walk_time`` [s], then ``reaches``
    reaches of ``reach_time`` [s] each while standing at ``near`` facing the robot (shoulder
    flexion 0 → ``elevation`` and elbow 1.2 → 0.1 rad in the first 30 %, held for 30 %,
    retracted in 30 %, 10 % at rest), then the walk back.

    Args:
        far: Where the person starts and returns to, floor (x, y) [m].
        near: Where the person stands to reach, floor (x, y) [m].
        walk_time: Duration of one walk between ``far`` and ``near`` [s].
        reach_time: Duration of one reach [s].
        reaches: Reaches per visit.
        cycles: Visits.
        arm: ``"right"`` or ``"left"``.
        elevation: Shoulder flexion at full reach [rad] (π/2 is horizontal).
        pause: Standing time at ``far`` between visits [s].
        t0: Start time [s].
    """

    def __init__(
        self,
        far: ArrayLike = (2.0, 1.7),
        near: ArrayLike = (0.85, 1.05),
        walk_time: float = 2.5,
        reach_time: float = 4.0,
        reaches: int = 1,
        cycles: int = 1,
        arm: str = "right",
        elevation: float = 1.45,
        pause: float = 1.0,
        t0: float = 0.0,
        model: HumanModel | None = None,
    ) -> None:
        _check_arm(arm)
        reaches, cycles = positive_int(reaches, "reaches"), positive_int(cycles, "cycles")
        f, n = np.asarray(far, float), np.asarray(near, float)
        self.walk_time = positive(walk_time, "walk_time")
        self.reach_time = positive(reach_time, "reach_time")
        self.pause = positive(pause, "pause", allow_zero=True)
        self.arm, self.elevation = arm, float(elevation)
        kf: list[tuple[float, float, float]] = [(t0, *f)]
        self.reach_windows: list[tuple[float, float]] = []
        t = float(t0)
        for c in range(int(cycles)):
            if c > 0 and self.pause > 0:
                t += self.pause
                kf.append((t, *f))
            t += self.walk_time
            kf.append((t, *n))
            start = t
            t += int(reaches) * self.reach_time
            kf.append((t, *n))
            self.reach_windows.append((start, t))
            t += self.walk_time
            kf.append((t, *f))
        super().__init__(kf, model)

    def reach(self, t: float) -> float:
        """Reach fraction in [0, 1] at time ``t`` (0 while walking)."""
        for a, b in self.reach_windows:
            if a <= t < b:
                return _reach_profile(((t - a) / self.reach_time) % 1.0, 0.6, 0.9)
        return 0.0

    def pose(self, t: float) -> HumanPose:
        r = self.reach(float(t))
        if r <= 0.0:
            return super().pose(t)
        x, y, yaw, _, _ = self.floor_state(float(t))
        q = _reaching(self.model, self.arm, r * self.elevation, 1.2 - 1.1 * r)
        return HumanPose(standing_placement(x, y, yaw), q)

    @property
    def windows(self) -> Sequence[tuple[float, float]]:
        """(start, end) of each standing-and-reaching phase [s]."""
        return tuple(self.reach_windows)
