r"""Scripted human motions as functions of time (the paper's experiments, §VI).

A motion gives, at any time t [s], the person's :class:`~hrica.scene.human.HumanPose`, the
ground-truth body capsules and their end-point velocities. Walking motions follow keyframes
(t_i, x_i, y_i) on the floor; between two keyframes the position moves along the straight
segment with the smoothstep profile s(τ) = 3τ² − 2τ³ (zero speed at each keyframe, so the
person starts and stops smoothly) and a person walking faces the travel direction, a person
standing faces the robot (the base origin), the heading turning with the same profile. The
gait is a sinusoid of the walked distance (stride 1.3 m): hips ±0.35 rad, knees up to
0.6 rad, arms ±0.3 rad in counter-phase; it fades out as the speed drops to zero.

* :class:`WalkToward` — walk from ≈ 3 m to the robot's working area in front
  (x ≈ 1.0–1.3 m, near p0 = [0.816, 0.656, 1.337] m), stand, walk back.
* :class:`ReachArm` — a person standing in front of the robot reaching an arm toward it.
* :class:`~hrica.scene.WalkAndReach` — the experiments' operator (walk up, reach, walk away);
  the soak's random walks are drawn by :func:`hrica.scenarios.soak_scenario`.

Segment velocities are the central difference of the exact capsule end points,
v(t) ≈ (p(t + h) − p(t − h)) / 2h with h = 1 ms.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError
from ..robots.capsules import Capsule
from .human import HumanModel, HumanPose, human_model, standing_placement

__all__ = [
    "HumanMotion",
    "Keyframe",
    "KeyframedWalk",
    "ReachArm",
    "SegmentVelocities",
    "WalkToward",
]

_STRIDE = 1.3
_HIP, _KNEE, _ARM = 0.35, 0.6, 0.3
_WALK_SPEED_REF = 1.0  # gait amplitude reaches its full value at this speed [m/s]
_H = 1e-3


class SegmentVelocities(NamedTuple):
    """Velocities of the body capsules' end points at one time.

    Attributes:
        a: Velocity of each segment's start point, shape (n_seg, 3) [m/s].
        b: Velocity of each segment's end point, shape (n_seg, 3) [m/s].
    """

    a: NDArray[np.float64]
    b: NDArray[np.float64]


class HumanMotion:
    """A person's motion: :meth:`pose` as a function of time; capsules and velocities follow."""

    def __init__(self, model: HumanModel | None = None) -> None:
        self.model = human_model() if model is None else model

    def pose(self, t: float) -> HumanPose:
        """The pose at time ``t`` [s]."""
        raise NotImplementedError

    def capsules(self, t: float) -> list[Capsule]:
        """Ground-truth body capsules at time ``t`` in the base frame."""
        return self.model.capsules(self.pose(t))

    def velocities(self, t: float) -> SegmentVelocities:
        """End-point velocities of the body capsules at ``t`` (central difference, h = 1 ms)."""
        a1, b1 = self.model.segments(self.pose(t + _H))
        a0, b0 = self.model.segments(self.pose(t - _H))
        return SegmentVelocities((a1 - a0) / (2 * _H), (b1 - b0) / (2 * _H))

    def centre_velocity(self, t: float) -> NDArray[np.float64]:
        """Velocity of the mean of all capsule end points at ``t``, shape (3,) [m/s]."""
        v = self.velocities(t)
        return (v.a.mean(axis=0) + v.b.mean(axis=0)) / 2


class Keyframe(NamedTuple):
    """A person at a floor position at a time.

    Attributes:
        t: Time [s].
        x: Floor position x [m].
        y: Floor position y [m].
    """

    t: float
    x: float
    y: float


def _smooth(tau: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
    return tau * tau * (3.0 - 2.0 * tau)


def _smooth_rate(tau: float) -> float:
    return 6.0 * tau * (1.0 - tau)


def _facing_robot(x: float, y: float) -> float:
    return float(np.arctan2(-y, -x))


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _check_arm(arm: str) -> str:
    if arm not in ("right", "left"):
        raise InvalidParameterError(f"arm must be 'right' or 'left', got {arm!r}")
    return arm


def _reach_profile(ph: float, hold_until: float, retracted_at: float) -> float:
    """Reach fraction in [0, 1] at phase ``ph`` of one reach: smoothstep up in [0, 0.3),
    held until ``hold_until``, smoothstep down until ``retracted_at``, then at rest."""
    if ph < 0.3:
        return float(_smooth(ph / 0.3))
    if ph < hold_until:
        return 1.0
    if ph < retracted_at:
        return float(_smooth(1.0 - (ph - hold_until) / 0.3))
    return 0.0


def _reaching(model: HumanModel, arm: str, shoulder: float, elbow: float) -> NDArray[np.float64]:
    """Standing (knees 0.05 rad), ``arm`` at shoulder flexion and elbow angles [rad]."""
    arm_q = {f"{arm}_shoulder_Z": shoulder, f"{arm}_elbow_Z": elbow}
    return model.configuration(**arm_q, left_knee_Z=0.05, right_knee_Z=0.05)


class KeyframedWalk(HumanMotion):
    """Walk through keyframes; stand (facing the robot) where two keyframes share a position.

    Args:
        keyframes: (t, x, y) with strictly increasing t; before the first and after the last
            the person stands at that keyframe.
        model: Human model (default the shared one).

    Raises:
        InvalidParameterError: fewer than one keyframe or times not increasing.
    """

    def __init__(self, keyframes: Sequence[Keyframe | tuple], model: HumanModel | None = None):
        super().__init__(model)
        kf = np.array([tuple(k) for k in keyframes], dtype=float)
        if kf.ndim != 2 or kf.shape[1] != 3 or len(kf) < 1 or not np.all(np.isfinite(kf)):
            raise InvalidParameterError("keyframes must be a non-empty list of (t, x, y)")
        if np.any(np.diff(kf[:, 0]) <= 0):
            raise InvalidParameterError(f"keyframe times must increase, got {kf[:, 0].tolist()}")
        self.keyframes = [Keyframe(*k) for k in kf]
        self._kf = kf
        seg = np.linalg.norm(np.diff(kf[:, 1:], axis=0), axis=1)
        self._seg_len = seg
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        # heading held in each segment: travel direction, or facing the robot when standing
        self._seg_yaw = [
            float(np.arctan2(kf[i + 1, 2] - kf[i, 2], kf[i + 1, 1] - kf[i, 1]))
            if seg[i] > 1e-9 else _facing_robot(kf[i, 1], kf[i, 2])
            for i in range(len(seg))
        ]  # fmt: skip

    @property
    def duration(self) -> float:
        """Time of the last keyframe [s]."""
        return float(self._kf[-1, 0])

    def floor_state(self, t: float) -> tuple[float, float, float, float, float]:
        """(x, y, yaw, speed, walked distance) at time ``t``."""
        kf = self._kf
        if len(kf) == 1 or t <= kf[0, 0]:
            x, y = kf[0, 1:]
            yaw = self._seg_yaw[0] if len(kf) > 1 and self._seg_len[0] < 1e-9 else None
            return x, y, _facing_robot(x, y) if yaw is None else yaw, 0.0, 0.0
        if t >= kf[-1, 0]:
            x, y = kf[-1, 1:]
            return x, y, _facing_robot(x, y), 0.0, float(self._cum[-1])
        i = int(np.searchsorted(kf[:, 0], t, side="right") - 1)
        T = kf[i + 1, 0] - kf[i, 0]
        tau = (t - kf[i, 0]) / T
        s = float(_smooth(tau))
        p = kf[i, 1:] + s * (kf[i + 1, 1:] - kf[i, 1:])
        speed = self._seg_len[i] * _smooth_rate(tau) / T
        # heading: blend from the previous segment's heading over the first 40 % of this one
        yaw_here = self._seg_yaw[i]
        yaw_prev = self._seg_yaw[i - 1] if i > 0 else _facing_robot(kf[0, 1], kf[0, 2])
        blend = float(_smooth(min(tau / 0.4, 1.0)))
        yaw = yaw_prev + blend * _wrap(yaw_here - yaw_prev)
        return float(p[0]), float(p[1]), yaw, speed, float(self._cum[i] + s * self._seg_len[i])

    def gait(self, speed: float, distance: float) -> NDArray[np.float64]:
        """Joint angles of the walking gait at ``speed`` [m/s] after ``distance`` [m]."""
        amp = min(speed / _WALK_SPEED_REF, 1.0)
        phi = 2 * np.pi * distance / _STRIDE
        s = np.sin(phi)
        m = self.model
        return m.configuration(
            left_hip_Z=amp * _HIP * s,
            right_hip_Z=-amp * _HIP * s,
            left_knee_Z=amp * _KNEE * max(0.0, np.sin(phi + np.pi / 2)) ** 2 + 0.05,
            right_knee_Z=amp * _KNEE * max(0.0, np.sin(phi - np.pi / 2)) ** 2 + 0.05,
            left_shoulder_Z=-amp * _ARM * s,
            right_shoulder_Z=amp * _ARM * s,
            left_elbow_Z=0.2 + 0.2 * amp,
            right_elbow_Z=0.2 + 0.2 * amp,
        )

    def pose(self, t: float) -> HumanPose:
        x, y, yaw, speed, dist = self.floor_state(float(t))
        return HumanPose(standing_placement(x, y, yaw), self.gait(speed, dist))


class WalkToward(KeyframedWalk):
    """Experiment 1: walk from ``start`` to ``stop`` in front of the robot, stand, walk back.

    Args:
        start: Floor position where the person starts [m] (default ≈ 3 m from the base,
            to the side of the camera at x = 2.25 m).
        stop: Where the person stands, in the working area in front of the robot [m].
        speed: Mean walking speed [m/s].
        dwell: Time standing at ``stop`` [s].
        t0: Start time [s].
    """

    def __init__(
        self,
        start: ArrayLike = (2.2, 2.0),
        stop: ArrayLike = (1.1, 0.35),
        speed: float = 0.8,
        dwell: float = 3.0,
        t0: float = 0.0,
        model: HumanModel | None = None,
    ) -> None:
        a, b = np.asarray(start, float), np.asarray(stop, float)
        speed = positive(speed, "speed")
        dwell = positive(dwell, "dwell", allow_zero=True)
        T = float(np.linalg.norm(b - a)) / speed
        kf = [(t0, *a), (t0 + T, *b)]
        if dwell > 0:
            kf.append((t0 + T + dwell, *b))
        kf.append((kf[-1][0] + T, *a))
        super().__init__(kf, model)


class ReachArm(HumanMotion):
    """A person standing at ``position`` facing ``target`` and reaching one arm toward it.

    The shoulder flexion goes 0 → ``elevation`` and the elbow 0.3 → 0.1 rad with the
    smoothstep profile in the first ``0.3·period``, holds for ``0.2·period``, retracts in
    ``0.3·period`` and rests; repeated.

    Args:
        position: Floor position [m].
        arm: ``"right"`` or ``"left"``.
        target: Floor point (x, y) the person faces [m]; default the robot's base origin.
        period: Duration of one reach [s].
        elevation: Shoulder flexion at full reach [rad] (π/2 is horizontal).
        t0: Start time [s].
    """

    def __init__(
        self,
        position: ArrayLike = (1.25, 0.45),
        arm: str = "right",
        period: float = 4.0,
        elevation: float = 1.45,
        t0: float = 0.0,
        model: HumanModel | None = None,
        target: ArrayLike = (0.0, 0.0),
    ) -> None:
        super().__init__(model)
        self.target = np.asarray(target, float)
        self.arm = _check_arm(arm)
        self.position = np.asarray(position, float)
        self.period = positive(period, "period")
        self.elevation = float(elevation)
        self.t0 = float(t0)

    def reach(self, t: float) -> float:
        """Reach fraction in [0, 1] at time ``t``."""
        ph = ((t - self.t0) / self.period) % 1.0 if t >= self.t0 else 0.0
        return _reach_profile(ph, 0.5, 0.8)

    def pose(self, t: float) -> HumanPose:
        r = self.reach(float(t))
        x, y = self.position
        q = _reaching(self.model, self.arm, r * self.elevation, 0.3 - 0.2 * r)
        tx, ty = self.target
        return HumanPose(standing_placement(x, y, _facing_robot(x - tx, y - ty)), q)
