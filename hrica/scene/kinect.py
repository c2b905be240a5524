r"""A synthetic Kinect v1: ray-cast depth with the sensor's noise and per-pixel truth.

Noise model (each part can be switched off, all of it with ``KinectNoise.off()``):

* **Axial noise** growing with the square of the depth (Khoshelham & Elberink 2012,
  *Accuracy and resolution of Kinect depth data for indoor mapping applications*, Sensors
  12(2)): z ← z + N(0, σ_z²), σ_z = 1.425·10⁻³ z² [m] (1.4 mm at 1 m, 5.7 mm at 2 m).
* **Disparity quantisation**: the sensor measures disparity δ = f b / z in steps of 1/8 px
  (f = 580 px, baseline b = 7.5 cm), so depth comes in steps Δz ≈ z² Δδ / (f b):
  2.9 mm at 1 m, 11.5 mm at 2 m, 46 mm at 4 m, close to the ≈ 7 cm at 5 m that Khoshelham &
  Elberink report.
* **Dropouts on grazing surfaces**: a pixel whose ray meets the surface at an incidence
  angle θ beyond ``grazing_start`` is lost with probability rising linearly to 1 at
  ``grazing_end``, and lost pixels read 0 (the sensor's "no measurement").
* **Range gating**: depths outside the camera's [near, far] read 0.

Random draws come from ``numpy.random.default_rng(seed)``: the same seed gives the same
frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import InvalidParameterError
from ..perception.camera import DepthCamera
from .primitives import Primitive
from .raycast import RayCast, raycast
from .scene import Scene

__all__ = ["KinectNoise", "SyntheticCameras", "SyntheticFrame", "SyntheticKinect"]


@dataclass(frozen=True)
class KinectNoise:
    """Parameters of the Kinect v1 noise model (see the module docstring).

    Attributes:
        axial: k in σ_z = k z² [1/m].
        focal: Focal length of the disparity computation f [px].
        baseline: Projector–camera baseline b [m].
        disparity_step: Disparity resolution Δδ [px]; 0 disables quantisation.
        grazing_start: Incidence angle where dropouts begin [rad].
        grazing_end: Incidence angle where every pixel is lost [rad].
        enabled: False for exact (noise-free) depth; range gating still applies.
    """

    axial: float = 1.425e-3
    focal: float = 580.0
    baseline: float = 0.075
    disparity_step: float = 0.125
    grazing_start: float = np.deg2rad(70.0)
    grazing_end: float = np.deg2rad(85.0)
    enabled: bool = True

    def __post_init__(self) -> None:
        if self.axial < 0 or self.disparity_step < 0 or self.focal <= 0 or self.baseline <= 0:
            raise InvalidParameterError(
                "axial and disparity_step must be ≥ 0, focal and baseline > 0"
            )
        if not 0 <= self.grazing_start < self.grazing_end <= np.pi / 2:
            raise InvalidParameterError(
                "need 0 ≤ grazing_start < grazing_end ≤ π/2, got "
                f"{self.grazing_start}, {self.grazing_end}"
            )

    @classmethod
    def off(cls) -> KinectNoise:
        """No noise, no quantisation, no dropouts."""
        return cls(enabled=False)

    def apply(
        self,
        depth: NDArray[np.float64],
        cos_incidence: NDArray[np.float64],
        rng: np.random.Generator,
    ) -> NDArray[np.float64]:
        """Noisy depth from the true depth (``inf`` = no hit → 0), same shape [m]."""
        hit = np.isfinite(depth)
        z = np.where(hit, depth, 0.0)
        if not self.enabled:
            return z
        keep = hit.copy()
        grazing = hit & (cos_incidence < np.cos(self.grazing_start))
        theta = np.arccos(np.clip(cos_incidence[grazing], 0.0, 1.0))
        p_drop = (theta - self.grazing_start) / (self.grazing_end - self.grazing_start)
        keep[grazing] = rng.random(theta.shape) >= p_drop
        # zn = z + N(0, 1) · (k z) z, in place (the same operations on the same values)
        zn = rng.standard_normal(depth.shape)
        sigma = np.multiply(self.axial, z)
        sigma *= z
        zn *= sigma
        zn += z
        if self.disparity_step > 0:
            fb = self.focal * self.baseline
            disp = np.zeros_like(zn)
            np.divide(fb, zn, out=disp, where=zn > 0)
            disp /= self.disparity_step
            np.round(disp, out=disp)
            disp *= self.disparity_step
            zn = np.zeros_like(disp)
            np.divide(fb, disp, out=zn, where=disp > 0)
        keep &= zn > 0
        return np.where(keep, zn, 0.0)


class SyntheticFrame(NamedTuple):
    """One synthetic depth frame with its ground truth.

    Attributes:
        depth: Measured depth z_p, shape (H, W) [m]; 0 = no measurement.
        depth_true: Noiseless depth of the first hit, shape (H, W) [m]; ``inf`` = no hit.
        labels: Label of the surface each pixel sees, shape (H, W) uint8
            (:mod:`hrica.scene.labels`); also for pixels the sensor lost (depth 0).
        stamp: Capture time t [s].
        q: Robot configuration at capture, shape (n,) [rad] (empty without a robot).
    """

    depth: NDArray[np.float64]
    depth_true: NDArray[np.float64]
    labels: NDArray[np.uint8]
    stamp: float
    q: NDArray[np.float64]


class SyntheticKinect:
    """Render :class:`~hrica.scene.Scene` frames as a Kinect v1 would see them.

    Args:
        camera: The depth camera (default ``DepthCamera.kinect_v1("320x240")`` at the
            paper's placement).
        noise: Noise model (``KinectNoise.off()`` for exact depth).
        seed: Seed of the noise.
    """

    def __init__(
        self,
        camera: DepthCamera | None = None,
        noise: KinectNoise | None = None,
        seed: int | None = 0,
    ) -> None:
        self.camera = DepthCamera.kinect_v1() if camera is None else camera
        self.noise = KinectNoise() if noise is None else noise
        self.rng = np.random.default_rng(seed)
        self._static: tuple[tuple[Primitive, ...], bytes, RayCast] | None = None

    def _environment(self, environment: Sequence[Primitive]) -> RayCast:
        """The image of the static ``environment`` alone, cast once per environment and pose."""
        env = tuple(environment)
        pose = self.camera.pose.homogeneous.tobytes()
        c = self._static
        if (
            c is None
            or c[1] != pose
            or len(c[0]) != len(env)
            or any(a is not b for a, b in zip(c[0], env, strict=True))
        ):
            c = self._static = (env, pose, raycast(self.camera, env))
        return c[2]

    def render(self, scene: Scene, t: float, q: ArrayLike | None = None) -> SyntheticFrame:
        """The frame captured at time ``t`` [s] with the robot at ``q`` (default its q_home).

        The static environment (last in :meth:`Scene.primitives`) is cast once and reused
        (:func:`raycast` with ``behind``: the same image bit for bit); only the robot and
        the people are cast per frame.
        """
        prims, qq = scene.primitives(t, q)
        n = len(prims) - len(scene.environment)
        if scene.environment and all(
            a is b for a, b in zip(prims[n:], scene.environment, strict=True)
        ):
            rc = raycast(self.camera, prims[:n], self._environment(scene.environment))
        else:
            rc = raycast(self.camera, prims)
        z = self.noise.apply(rc.depth, rc.cos_incidence, self.rng)
        cam = self.camera
        z[(z < cam.near) | (z > cam.far)] = 0.0
        return SyntheticFrame(z, rc.depth, rc.labels, float(t), qq)


class SyntheticCameras:
    """Several synthetic Kinects looking at one scene (each with its own noise stream).

    Args:
        cameras: The depth cameras (e.g. :func:`~hrica.scene.camera_presets`).
        noise: Noise model of all of them (``KinectNoise.off()`` for exact depth).
        seed: Seed of the first camera's noise; camera k uses ``seed + k``.
        offsets: Capture time of camera k relative to the rig's time [s], shape (N,)
            (default all 0: synchronised cameras).

    Raises:
        InvalidParameterError: no camera, or not one offset per camera.
    """

    def __init__(
        self,
        cameras: Sequence[DepthCamera],
        noise: KinectNoise | None = None,
        seed: int | None = 0,
        offsets: Sequence[float] | None = None,
    ) -> None:
        cams = list(cameras)
        if not cams or not all(isinstance(c, DepthCamera) for c in cams):
            raise InvalidParameterError("cameras must be a non-empty sequence of DepthCameras")
        self.kinects = [
            SyntheticKinect(c, noise, None if seed is None else seed + k)
            for k, c in enumerate(cams)
        ]
        off = [0.0] * len(cams) if offsets is None else [float(o) for o in offsets]
        if len(off) != len(cams) or not all(np.isfinite(off)):
            raise InvalidParameterError(
                f"give one finite capture-time offset per camera ({len(cams)}), got {offsets!r}"
            )
        self.offsets = off

    @property
    def cameras(self) -> list[DepthCamera]:
        """The cameras, in order."""
        return [k.camera for k in self.kinects]

    def render(self, scene: Scene, t: float, q: ArrayLike | None = None) -> list[SyntheticFrame]:
        """One frame per camera, camera k captured at ``t + offsets[k]`` with the robot at
        ``q`` (default its q_home)."""
        return [k.render(scene, t + o, q) for k, o in zip(self.kinects, self.offsets, strict=True)]
