r"""The ``human_description`` STL meshes, posed by the joints of :class:`~hrica.scene.HumanModel`.

example-robot-data's ``human.urdf`` carries a visual mesh per body part
(``human_description/meshes/*.STL``, 23 visuals, ≈ 3.5 MB). A person is a
:class:`~hrica.scene.HumanPose` (standing frame S in the world, joint angles q); the world
placement of visual g, attached to joint j with the URDF's visual origin ⁱM_g, is

    ʷM_g = ʷM_S · ˢM_U · ᵁM_j(q) · ʲM_g,

with ˢM_U = (Rx(+90°), (0, 0, :data:`~hrica.scene.PELVIS_HEIGHT`)) taking the URDF's y-up
root to the standing frame (the same map as the body capsules of ``HumanModel.segments``) and
ᵁM_j(q) the joint placement from forward kinematics. The mesh scale of the URDF is applied to
the rotation columns, as for the robot visuals.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from .._validation import as_vector
from ..exceptions import ConfigurationError, InvalidParameterError, ModelLoadError
from ..robots.example_robot_data import example_robot_data_share
from ..scene.human import PELVIS_HEIGHT, HumanModel, human_model

__all__ = ["URDF_TO_STANDING", "HumanMeshes"]

#: ˢM_U: URDF frame (x forward, y up, z right) → standing frame (x forward, y left, z up).
URDF_TO_STANDING = pin.SE3(pin.utils.rotate("x", np.pi / 2), np.array([0.0, 0.0, PELVIS_HEIGHT]))


class HumanMeshes:
    """The visual meshes of a :class:`~hrica.scene.HumanModel` and their world placements.

    Args:
        human: The human model (default the shared :func:`~hrica.scene.human_model`).

    Raises:
        ModelLoadError: The URDF's visuals or their mesh files cannot be loaded.
    """

    def __init__(self, human: HumanModel | None = None) -> None:
        self.human = human if human is not None else human_model()
        try:
            self.visual_model: pin.GeometryModel = pin.buildGeomFromUrdf(
                self.human.model,
                str(self.human.urdf),
                pin.GeometryType.VISUAL,
                package_dirs=[str(example_robot_data_share())],
            )
        except (RuntimeError, ValueError) as exc:
            raise ModelLoadError(f"cannot load the visuals of {self.human.urdf}: {exc}") from exc
        gos = list(self.visual_model.geometryObjects)
        missing = [go.meshPath for go in gos if not Path(go.meshPath).is_file()]
        if not gos or missing:
            raise ModelLoadError(
                f"{self.human.urdf}: no visual meshes, or missing mesh files {missing}"
            )
        self.names: list[str] = [go.name for go in gos]
        """Names of the visuals (one per mesh)."""
        self.mesh_paths: list[Path] = [Path(go.meshPath) for go in gos]
        """The mesh file of each visual."""
        self._scales = [np.asarray(go.meshScale, dtype=float) for go in gos]
        self._data = self.human.model.createData()
        self._gdata = pin.GeometryData(self.visual_model)

    def __len__(self) -> int:
        return len(self.names)

    def placements(self, pose: Any) -> list[pin.SE3]:
        """ʷM_g of every visual for ``pose`` = (standing placement (pin.SE3), q (36,) [rad])."""
        try:
            placement, q = pose
        except (TypeError, ValueError) as exc:
            raise InvalidParameterError(
                f"a human pose is (placement: pin.SE3, q: (36,)), got {pose!r}"
            ) from exc
        if not isinstance(placement, pin.SE3):
            raise InvalidParameterError(
                f"a human pose's placement must be a pinocchio.SE3, got {type(placement).__name__}"
            )
        q = as_vector(q, self.human.nq, "human q", ConfigurationError)
        pin.forwardKinematics(self.human.model, self._data, q)
        pin.updateGeometryPlacements(self.human.model, self._data, self.visual_model, self._gdata)
        root = placement * URDF_TO_STANDING
        return [root * m for m in self._gdata.oMg]

    def transforms(self, pose: Any) -> list[NDArray[np.float64]]:
        """Homogeneous (4, 4) placements of every visual with its mesh scale applied."""
        out = []
        for m, scale in zip(self.placements(pose), self._scales, strict=True):
            t = m.homogeneous.copy()
            t[:3, :3] *= scale[None, :]
            out.append(t)
        return out
