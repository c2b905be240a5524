r"""The full controller of the paper: kinematic control plus both repulsive fields (§III–IV).

One call per control cycle::

    state.update(q_measured)
    step = controller.step(state, reference.sample(t), obstacles)
    robot.send(step.u)

with

.. math::
    u = J_w^\dagger \begin{bmatrix} K_p e_p + \dot p_d + f_r \\ v_o \end{bmatrix}
        + \alpha (I - J_w^\dagger J) W^{-1} \sigma,
    \qquad \sigma = \sum_k \sum_L \nabla U_{L,O_k}

(eqs 14, 16, 22): σ from :class:`~hrica.avoidance.LinkPotentialField`, f_r from
:class:`~hrica.avoidance.EndEffectorRepulsion`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .avoidance import EERepulsionResult, EndEffectorRepulsion, LinkFieldResult, LinkPotentialField
from .avoidance.link_distances import DistanceMethod
from .control import ControlResult, KinematicController
from .obstacles import Obstacle
from .references.sample import ReferenceSample
from .robots.robot import Robot
from .state import RobotState

__all__ = ["AvoidanceController", "AvoidanceStep"]


class AvoidanceStep(NamedTuple):
    """The result of one :meth:`AvoidanceController.step`.

    Attributes:
        u: Joint velocity command, finite and within the limits, shape (n,) [rad/s].
        control: The kinematic controller's terms (errors, weights, scaling).
        field: The link potential terms (σ, distances, witness points), or ``None`` when
            avoidance is off.
        repulsion: The end-effector repulsion terms (f_r, ...), or ``None``.
    """

    u: NDArray[np.float64]
    control: ControlResult
    field: LinkFieldResult | None
    repulsion: EERepulsionResult | None

    @property
    def min_distance(self) -> float:
        """Smallest link–obstacle distance of this cycle [m] (inf when nothing is in range)."""
        if self.field is None:
            return float("inf")
        return float(self.field.distances.nearest_in_range().min(initial=np.inf))


class AvoidanceController:
    """The paper's controller with collision avoidance; defaults are the paper's (§VI).

    Args:
        robot: The robot.
        avoidance: Use the repulsive fields (``False``: the paper's "without avoidance" runs).
        distance: ``"exact"`` (Coal, default) or ``"spheres"`` (the paper's method).
        kp, ko, alpha: Gains of the kinematic controller (70, 70, −10⁻²).
        k: k_{L,O} of the link potential (5).
        eta_lim: η_lim, range of influence of the link potential [m] (0.6).
        v_max, rho, b: Parameters of the end-effector repulsion (0.35 m/s, 0.6 m, 9).
        velocity_aware: Use the velocity-aware escape direction (V̇_r,max = 1 m/s, c = 9).
        dt: Control period [s] (1/500).
    """

    def __init__(
        self,
        robot: Robot,
        *,
        avoidance: bool = True,
        distance: DistanceMethod = "exact",
        kp: float = 70.0,
        ko: float = 70.0,
        alpha: float = -1e-2,
        k: float = 5.0,
        eta_lim: float = 0.6,
        v_max: float = 0.35,
        rho: float = 0.6,
        b: float = 9.0,
        velocity_aware: bool = False,
        vdot_max: float = 1.0,
        c: float = 9.0,
        dt: float = 1.0 / 500.0,
    ) -> None:
        self.robot = robot
        self.avoidance = bool(avoidance)
        self.kinematic = KinematicController(robot, kp=kp, ko=ko, alpha=alpha, dt=dt)
        self.field = LinkPotentialField(k, eta_lim, distance=distance)
        self.repulsion = EndEffectorRepulsion(
            v_max, rho, b, velocity_aware=velocity_aware, vdot_max=vdot_max, c=c
        )

    def step(
        self,
        state: RobotState,
        reference: ReferenceSample,
        obstacles: Sequence[Obstacle] = (),
    ) -> AvoidanceStep:
        """One control cycle at the state's configuration (call ``state.update`` first)."""
        if not self.avoidance:
            res = self.kinematic.step(state, reference)
            return AvoidanceStep(res.u, res, None, None)
        field = self.field.compute(state, obstacles)
        rep = self.repulsion.compute(state, obstacles, field.distances)
        res = self.kinematic.step(state, reference, field.sigma, rep.f_r)
        return AvoidanceStep(res.u, res, field, rep)
