r"""Speed and separation monitoring (ISO/TS 15066:2016 §5.5.4) on top of the paper's controller.

For every link L and obstacle O with separation S = η_{L,O} (the **exact** Coal distance of
:class:`~hrica.avoidance.LinkDistances`) the protective separation distance is

.. math::
    S_p = \underbrace{v_h (T_r + T_s)}_{S_h} + \underbrace{v_r T_r}_{S_r}
          + \underbrace{v_r T_s / 2}_{S_s} + C + Z_d + Z_r

with v_r = −∇η·u = −nᵀ J_p(p_L) u the speed of the witness point p_L toward the obstacle
(n points from the obstacle to the link, so this is dη/dt with the sign flipped) and
T_s = max_i |u_i|/a_i the stop time of the uniform ramp of
:class:`~hrica.safety.CommandRamp` (its stopping distance is v_r T_s / 2 = v_r² / (2 a_r) with
a_r = v_r / T_s). The command is scaled, u ← s ū with s ∈ [0, 1]. With v̄_r = −∇η·ū and
τ̄ = max_i |ū_i|/a_i, S_p is a quadratic in s,

.. math::
    \tfrac12 \bar v_r \bar\tau\, s^2 + (v_h \bar\tau + \bar v_r T_r)\, s
    + (v_h T_r + C + Z_d + Z_r - S) \le 0,

and the largest admissible s is its positive root s* = −2c / (b + √(b² − 4ac)) (0 when
c ≥ 0: the separation is already below S_p at rest). The applied scale is the smallest s* over
the pairs, capped at 1.

Design choices (document, not ISO text):

* A pair whose witness moves **away** (v̄_r ≤ 0) does not constrain s: the robot may always
  retreat, which is what the paper's avoidance does; stopping it could only let the person
  close in.
* A *free* pair (nothing within the distance cutoff η_lim) is checked at S = η_lim, a lower
  bound, with the largest speed of any point of the link's capsule (endpoint speeds plus
  ‖ω‖ r — the speed of a rigid segment is largest at an end), a bound of v_r.
* v_h of an obstacle is max(``human_speed``, its tracked speed) (ISO/TS 15066 allows a
  measured speed where it is higher).

Defaults (:class:`SSMParameters`) and where they come from:

* v_h = 1.6 m/s — ISO 13855 walking approach speed.
* T_r = 0.104 s — the oldest obstacle data the controller acts on before the watchdog stops it
  (max age 0.1 s = 3 frames at 30 Hz: frame period + one frame of processing latency + margin)
  plus one control period (2 ms) and one period of command latency (2 ms).
* a_i = θ̇_max,i / 0.25 s — chosen (the DIA10 publishes no stopping data, see
  :mod:`hrica.safety.deceleration`).
* C = 0.075 m — intrusion distance: the self-filter margin (0.03 m: points closer to the robot
  are removed as robot) plus the detection capability of a depth camera cluster, √30 pixels of
  a 320×240 Kinect at 2.25 m (7.6 mm pitch) ≈ 0.042 m.
* Z_d = 0.036 m + √3 · 0.02 m = 0.071 m — 3σ of the Kinect v1 axial noise at 2.5 m
  (σ_z = 1.425·10⁻³ z², Khoshelham & Elberink 2012) plus half a disparity step (9 mm), plus the
  octree cell diagonal (2 cm cells, ``coal-facts.md``).
* Z_r = 0.02 m — robot position uncertainty: the DIA10 model is estimated from the SDA10's
  public geometry (encoder error is negligible next to it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive
from ..avoidance.link_distances import LinkDistances
from ..exceptions import InvalidParameterError
from ..obstacles import Obstacle
from ..robots.capsules import segment_of
from ..robots.robot import Robot
from ..state import RobotState
from .deceleration import DEFAULT_STOP_TIME_S, deceleration_limits

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

__all__ = ["SSMParameters", "SSMResult", "SpeedSeparationMonitor"]


@dataclass(frozen=True)
class SSMParameters:
    """Terms of S_p (see the module docstring for the source of each default).

    Attributes:
        human_speed: v_h [m/s] (ISO 13855: 1.6 walking, 2.0 for hands within 0.5 m).
        reaction_time: T_r [s]: data age + processing + command latency.
        intrusion: C [m].
        sensor_uncertainty: Sensor part of Z_d [m] (noise, quantisation).
        cell_size: Octree cell size [m]; adds √3 · cell_size to Z_d.
        robot_uncertainty: Z_r [m].
        stop_time: Stop time from full joint speed [s], sets a_i = θ̇_max,i / stop_time.
    """

    human_speed: float = 1.6
    reaction_time: float = 0.104
    intrusion: float = 0.075
    sensor_uncertainty: float = 0.036
    cell_size: float = 0.02
    robot_uncertainty: float = 0.02
    stop_time: float = DEFAULT_STOP_TIME_S

    def __post_init__(self) -> None:
        positive(self.human_speed, "human_speed")
        positive(self.stop_time, "stop_time")
        for name in (
            "reaction_time",
            "intrusion",
            "sensor_uncertainty",
            "cell_size",
            "robot_uncertainty",
        ):
            positive(getattr(self, name), name, allow_zero=True)

    @property
    def z_d(self) -> float:
        """Z_d = sensor uncertainty + √3 · cell size [m]."""
        return self.sensor_uncertainty + np.sqrt(3.0) * self.cell_size

    @property
    def margin(self) -> float:
        """C + Z_d + Z_r [m]: the part of S_p that does not depend on any speed."""
        return self.intrusion + self.z_d + self.robot_uncertainty

    def protective_distance(
        self, robot_speed: float, stop_time: float, human_speed: float | None = None
    ) -> float:
        """S_p [m] for a robot speed v_r [m/s] toward the person and a stop time T_s [s]."""
        v_h = self.human_speed if human_speed is None else human_speed
        v_r = max(float(robot_speed), 0.0)
        t_r = self.reaction_time
        return v_h * (t_r + stop_time) + v_r * t_r + 0.5 * v_r * stop_time + self.margin


class SSMResult(NamedTuple):
    """One :meth:`SpeedSeparationMonitor.compute` (n_l links × n_o obstacles).

    Attributes:
        scale: s ∈ [0, 1] applied to the command.
        u: The scaled command s ū, shape (n,) [rad/s].
        separation: Smallest separation S over the pairs [m] (inf without obstacles; a free
            pair counts as η_lim).
        protective_distance: S_p of the critical pair at the scaled command [m] (0 without
            obstacles).
        critical: (link, obstacle) index of the pair with the least S − S_p, or None.
        directed_speed: v_r of every pair at the scaled command, shape (n_l, n_o) [m/s].
        protective: S_p of every pair at the scaled command, shape (n_l, n_o) [m].
        allowed: s* of every pair, shape (n_l, n_o) (inf: the pair does not constrain).
        stop_time: T_s at the scaled command [s].
    """

    scale: float
    u: NDArray[np.float64]
    separation: float
    protective_distance: float
    critical: tuple[int, int] | None
    directed_speed: NDArray[np.float64]
    protective: NDArray[np.float64]
    allowed: NDArray[np.float64]
    stop_time: float

    @property
    def limited(self) -> bool:
        """True if the monitor slowed the command (s < 1)."""
        return self.scale < 1.0


class SpeedSeparationMonitor:
    """Scale a joint command so that every separation stays ≥ S_p (ISO/TS 15066 §5.5.4).

    Args:
        robot: The robot.
        params: The terms of S_p (default :class:`SSMParameters`).
        deceleration: a_i, shape (n,) [rad/s²] (default θ̇_max / ``params.stop_time``).
    """

    def __init__(
        self,
        robot: Robot,
        params: SSMParameters | None = None,
        deceleration: ArrayLike | None = None,
    ) -> None:
        self.robot = robot
        self.params = params or SSMParameters()
        if deceleration is None:
            self.deceleration = deceleration_limits(robot, self.params.stop_time)
        else:
            a = as_vector(deceleration, robot.nv, "deceleration", InvalidParameterError)
            if np.any(a <= 0):
                raise InvalidParameterError(f"deceleration limits must be > 0, got {a.tolist()}")
            self.deceleration = a

    def compute(
        self,
        state: RobotState,
        u: ArrayLike,
        distances: LinkDistances,
        obstacles: Sequence[Obstacle] = (),
    ) -> SSMResult:
        """The allowed scale of ``u`` given the link distances at the state's configuration.

        Args:
            state: Robot state (updated at θ).
            u: Nominal command ū, shape (n,) [rad/s].
            distances: The exact link–obstacle distances at θ (e.g. ``step.field.distances``).
            obstacles: The obstacles of ``distances`` (their tracked speeds raise v_h).
        """
        u = as_vector(u, state.n, "u")
        p = self.params
        n_l, n_o = distances.distances.shape
        tau = float(np.max(np.abs(u) / self.deceleration)) if u.size else 0.0
        if n_o == 0:
            empty = np.zeros((n_l, 0))
            return SSMResult(1.0, u.copy(), np.inf, 0.0, None, empty, empty, empty, tau)
        v_h = np.full(n_o, p.human_speed)
        for k, obs in enumerate(obstacles[:n_o]):
            v_h[k] = max(p.human_speed, float(np.linalg.norm(obs.velocity)))
        within = distances.within
        v_bar = -(distances.gradients @ u)  # (n_l, n_o): −dη/dt, speed toward the obstacle
        if not within.all():
            bound = self._link_speed_bounds(state, distances, u)
            v_bar = np.where(within, v_bar, bound[:, None])
        sep = np.where(within, distances.distances, distances.eta_lim)
        vp = np.maximum(v_bar, 0.0)
        t_r = p.reaction_time
        a2 = 0.5 * vp * tau
        a1 = v_h[None, :] * tau + vp * t_r
        a0 = v_h[None, :] * t_r + p.margin - sep
        disc = np.sqrt(np.maximum(a1 * a1 - 4.0 * a2 * a0, 0.0))
        den = a1 + disc
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.where(den > 0, -2.0 * a0 / np.where(den > 0, den, 1.0), np.inf)
        allowed = np.where(a0 >= 0, 0.0, root)
        allowed = np.where(vp > 0, allowed, np.inf)
        scale = float(min(1.0, allowed.min()))
        scale = max(scale, 0.0)
        v_s = scale * v_bar
        t_s = scale * tau
        vps = np.maximum(v_s, 0.0)
        protective = v_h[None, :] * (t_r + t_s) + vps * t_r + 0.5 * vps * t_s + p.margin
        slack = sep - protective
        i, k = np.unravel_index(int(np.argmin(slack)), slack.shape)
        return SSMResult(
            scale, scale * u, float(sep.min()), float(protective[i, k]), (int(i), int(k)),
            v_s, protective, allowed, t_s,
        )  # fmt: skip

    def _link_geometry(self, distances: LinkDistances):
        """Per link: joint, end points in the joint frame (2, 3) and radius (cached)."""
        key = distances.links
        if getattr(self, "_geom_key", None) is not key:
            gm, model = self.robot.collision_model, self.robot.model
            joints, ends, radii = [], [], []
            for link in distances.links:
                go = gm.geometryObjects[link.geometry]
                seg = segment_of(go.geometry, go.placement)  # in the joint frame
                if seg is None:  # another shape: its bounding sphere about its origin
                    go.geometry.computeLocalAABB()
                    c = go.placement.translation
                    seg = (c, c, float(go.geometry.aabb_radius))
                joints.append(link.joint)
                ends.append(np.stack(seg[:2]))
                radii.append(seg[2])
            del model
            self._geom_key = key
            self._geom = (joints, np.array(ends), np.array(radii))
        return self._geom

    def _link_speed_bounds(
        self, state: RobotState, distances: LinkDistances, u: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Largest speed of any point of each link's collision object, shape (n_l,) [m/s].

        The velocity of a body point x is v_o + ω × (x − o), affine in x, so over a segment its
        norm is largest at an end; a capsule's surface adds at most ‖ω‖ r.
        """
        joints, ends, radii = self._link_geometry(distances)
        n_l = len(joints)
        v = np.empty((n_l, 3))
        w = np.empty((n_l, 3))
        rel = np.empty((n_l, 2, 3))
        for i, j in enumerate(joints):
            tw = pin.getJointJacobian(state.model, state.data, j, _LWA) @ u
            v[i], w[i] = tw[:3], tw[3:]
            R = state.data.oMi[j].rotation
            rel[i] = ends[i] @ R.T  # x − o in the world frame
        wx, wy, wz = w[:, None, 0], w[:, None, 1], w[:, None, 2]
        rx, ry, rz = rel[..., 0], rel[..., 1], rel[..., 2]
        vel = v[:, None, :] + np.stack(
            (wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx), -1
        )
        return np.linalg.norm(vel, axis=2).max(axis=1) + np.linalg.norm(w, axis=1) * radii
