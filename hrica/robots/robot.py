"""The :class:`Robot` description: a Pinocchio model with its collision and visual geometry."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import InvalidFrameError
from .capsules import CapsuleFit

__all__ = ["Robot"]


@dataclass(frozen=True)
class Robot:
    """A loaded robot: what :func:`hrica.load_robot` returns.

    The model is immutable in use: state lives in :class:`hrica.RobotState`, which owns its
    own ``pin.Data`` and ``pin.GeometryData``, so one ``Robot`` serves several states.

    Attributes:
        name: Registry name (``"dia10_left"``, ``"panda"``, ...).
        model: Kinematic model (revolute/prismatic joints, ``nq == nv`` for all robots here).
        collision_model: Collision geometry: capsules, spheres, boxes; never meshes.
        visual_model: Visual geometry (primitives for the DIA10, meshes for the others).
        ee_frame: Name of the end-effector frame the controller drives.
        q_home: A natural configuration inside the limits, shape (n,) [rad].
        collision_pairs: Pairs of collision-object indices that may collide (SRDF applied).
        source: Where the model came from (a path or ``"generated"``).
        capsule_fits: How each collision mesh was replaced by a capsule (empty without meshes).
        notes: Decisions taken while loading (continuous joints, mimic joints locked, ...).
    """

    name: str
    model: pin.Model
    collision_model: pin.GeometryModel
    visual_model: pin.GeometryModel
    ee_frame: str
    q_home: NDArray[np.float64]
    collision_pairs: tuple[tuple[int, int], ...] = field(default=())
    source: str = "generated"
    capsule_fits: tuple[CapsuleFit, ...] = field(default=())
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not self.model.existFrame(self.ee_frame):
            raise InvalidFrameError(self.ee_frame, self.frame_names(), self.name)
        self.q_home.setflags(write=False)

    @property
    def nq(self) -> int:
        """Number of configuration variables n."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Number of joint velocities (equals ``nq`` for the robots here)."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> list[str]:
        """Joint names in configuration order (the universe excluded)."""
        return list(self.model.names)[1:]

    @property
    def lower(self) -> NDArray[np.float64]:
        """Lower joint position limits θ_min, shape (n,) [rad]."""
        return np.array(self.model.lowerPositionLimit, dtype=float)

    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper joint position limits θ_max, shape (n,) [rad]."""
        return np.array(self.model.upperPositionLimit, dtype=float)

    @property
    def velocity_limit(self) -> NDArray[np.float64]:
        """Joint velocity limits u_max, shape (n,) [rad/s]."""
        return np.array(self.model.velocityLimit, dtype=float)

    def frame_names(self) -> list[str]:
        """All frame names of the model."""
        return [f.name for f in self.model.frames]

    def frame_id(self, name: str) -> int:
        """Index of frame ``name``; raises :class:`InvalidFrameError` listing valid names."""
        if not self.model.existFrame(name):
            raise InvalidFrameError(name, self.frame_names(), self.name)
        return int(self.model.getFrameId(name))

    def random_configuration(
        self, rng: np.random.Generator, margin: float = 0.0
    ) -> NDArray[np.float64]:
        """A uniformly random configuration ``margin`` [rad] inside the limits, shape (n,)."""
        lo, hi = self.lower, self.upper
        lo = np.maximum(lo, -np.pi)  # continuous-like ±2π joints: sample one turn
        hi = np.minimum(hi, np.pi)
        return rng.uniform(lo + margin, hi - margin)
