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
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .. import fast
from .._validation import check_avoidance_step
from ..avoidance import EERepulsionResult, EndEffectorRepulsion, LinkFieldResult, LinkPotentialField
from ..exceptions import InvalidParameterError
from ..obstacles import Obstacle
from ..references.sample import ReferenceSample
from ..robots.robot import Robot
from ..state import RobotState
from ._cycle import FusedCycle
from .kinematic import ControlResult, KinematicController

__all__ = ["AvoidanceController", "AvoidanceStep"]

#: The paper's parameters accepted by name (hrica ≤ 0.1), and the part each one builds.
_PARAMETERS = {
    "kinematic": ("kp", "ko", "alpha", "dt"),
    "field": ("k", "eta_lim", "distance"),
    "repulsion": ("v_max", "rho", "b", "velocity_aware", "vdot_max", "c"),
}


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
    """The paper's controller with collision avoidance, composed of its three parts.

    ``AvoidanceController(robot)`` is the paper's controller (§VI: K_p = K_o = 70, α = −10⁻²,
    k = 5, η_lim = 0.6 m, v_max = 0.35 m/s, ρ = 0.6 m, b = 9, exact Coal distances). Other
    parts are passed as objects::

        AvoidanceController(
            robot,
            kinematic=KinematicController(robot, kp=50.0),
            field=LinkPotentialField(k=5.0, eta_lim=0.6, distance="spheres"),
            repulsion=EndEffectorRepulsion(v_max=0.35, rho=0.6, b=9.0),
        )

    and :meth:`with_spheres` gives the same controller with the paper's sphere distances.

    Args:
        robot: The robot.
        kinematic: u from v_c and σ (eqs 7–15; default :class:`KinematicController` (robot)).
        field: σ of the link potential (eqs 16–17; default :class:`LinkPotentialField` ()).
        repulsion: f_r of the end effector (eqs 18–22; default
            :class:`~hrica.avoidance.EndEffectorRepulsion` ()).
        avoidance: Use the repulsive fields (``False``: the paper's "without avoidance" runs).
        **parameters: The parts' parameters by name instead of a part (hrica ≤ 0.1):
            ``kp, ko, alpha, dt`` (kinematic), ``k, eta_lim, distance`` (field: ``"exact"``
            or ``"spheres"``), ``v_max, rho, b, velocity_aware, vdot_max, c`` (repulsion).

    Raises:
        InvalidParameterError: An unknown parameter, a parameter together with the part it
            would build, or a part of the wrong type or for another robot.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        kinematic: KinematicController | None = None,
        field: LinkPotentialField | None = None,
        repulsion: EndEffectorRepulsion | None = None,
        avoidance: bool = True,
        **parameters: Any,
    ) -> None:
        given = {"kinematic": kinematic, "field": field, "repulsion": repulsion}
        unknown = set(parameters) - {p for names in _PARAMETERS.values() for p in names}
        if unknown:
            raise InvalidParameterError(
                f"unknown AvoidanceController parameters {sorted(unknown)}; valid: "
                + "; ".join(f"{part}: {', '.join(names)}" for part, names in _PARAMETERS.items())
            )
        kw = {}
        for part, names in _PARAMETERS.items():
            kw[part] = {p: parameters[p] for p in names if p in parameters}
            if kw[part] and given[part] is not None:
                raise InvalidParameterError(
                    f"give {part}= or its parameters {sorted(kw[part])}, not both"
                )
        self.robot = robot
        self.avoidance = bool(avoidance)
        self.kinematic = (
            kinematic if kinematic is not None else KinematicController(robot, **kw["kinematic"])
        )
        self.field = field if field is not None else LinkPotentialField(**kw["field"])
        self.repulsion = (
            repulsion if repulsion is not None else EndEffectorRepulsion(**kw["repulsion"])
        )
        for name, obj, cls in (
            ("kinematic", self.kinematic, KinematicController),
            ("field", self.field, LinkPotentialField),
            ("repulsion", self.repulsion, EndEffectorRepulsion),
        ):
            if not isinstance(obj, cls):
                raise InvalidParameterError(
                    f"{name} must be a {cls.__name__}, got {type(obj).__name__}"
                )
        if self.kinematic.robot.nq != robot.nq:
            raise InvalidParameterError(
                f"kinematic controls {self.kinematic.robot.name!r} "
                f"({self.kinematic.robot.nq} joints), not {robot.name!r} ({robot.nq} joints)"
            )
        self._fused = FusedCycle()

    def with_spheres(self) -> AvoidanceController:
        """The same controller with the paper's sphere distances (§IV step 6) for the links.

        Same kinematic controller, same k, η_lim, η_min and end-effector repulsion; new field
        and repulsion objects (each keeps its own warm start), e.g. the fallback of
        :class:`~hrica.safety.SafetyLayer`.
        """
        f, r = self.field, self.repulsion
        field = LinkPotentialField(f.k, f.eta_lim, f.eta_min, **{**f._kw, "distance": "spheres"})
        repulsion = EndEffectorRepulsion(
            r.v_max, r.rho, r.b, r.velocity_aware, r.vdot_max, r.c,
            ee_radius=r.ee_radius, rho_bar=r.rho_bar,
        )  # fmt: skip
        return AvoidanceController(
            self.robot,
            kinematic=self.kinematic,
            field=field,
            repulsion=repulsion,
            avoidance=self.avoidance,
        )

    def step(
        self,
        state: RobotState,
        reference: ReferenceSample,
        obstacles: Sequence[Obstacle] = (),
    ) -> AvoidanceStep:
        """One control cycle at the state's configuration (call ``state.update`` first).

        With :mod:`hrica.fast` on, the cycle runs as one compiled call where it can
        (:mod:`hrica.control._cycle`: the same parts, equal to rounding); otherwise, and for
        what that call does not cover, as the composition below.
        """
        if self.avoidance and self._fused is not None and fast.enabled():
            parts = self._fused.step(self, state, reference, obstacles)
            if parts is not None:
                return tuple.__new__(AvoidanceStep, parts)
        obstacles = check_avoidance_step(self.robot, state, reference, obstacles)
        if not self.avoidance:
            res = self.kinematic.step(state, reference)
            return AvoidanceStep(res.u, res, None, None)
        field = self.field.compute(state, obstacles)
        rep = self.repulsion.compute(state, obstacles, field.distances)
        res = self.kinematic.step(state, reference, field.sigma, rep.f_r)
        return AvoidanceStep(res.u, res, field, rep)
