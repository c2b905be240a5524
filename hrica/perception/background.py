r"""The static background of one depth camera: the depth of the empty cell, per pixel.

Learning (:meth:`Background.learn`, at start-up, with nobody in the cell): over K frames
z⁽¹⁾ … z⁽ᴷ⁾, the background of pixel p is the farthest valid reading,
b_p = max_k z_p⁽ᵏ⁾ [m] (valid: within the camera's [near, far]). Unknown (NaN) are

* the robot's own pixels in any of the frames (the points the body filter removes at the
  configuration of the capture, c ≤ margin): a person may later stand between where the
  robot was and the wall behind it, so what the robot hid is never background;
* pixels without a valid reading in every frame.

A pixel is *stable* when it read valid in all K frames, is not the robot's, and its
background is within the range with the tolerance to spare, b_p + τ(b_p) ≤ far (beyond, noise
alone gates readings out to 0).

Rule 1, background: a reading z_p with z_p ≥ b_p − τ(b_p) (at or behind the empty cell's
surface) is background: not an obstacle point, it casts no shadow, but the frame still says
the ray is free up to z_p (it stays in the depth image the multi-camera clearing reads,
:func:`~hrica.perception.fusion.seen_free`). The tolerance follows the Kinect v1 noise model
(:class:`~hrica.scene.KinectNoise`): σ_z = 1.425·10⁻³ z² and a disparity step
Δz = z² Δδ/(f b) = 2.87·10⁻³ z² [m], so τ(z) = τ₀ + κ z² with κ = 4σ_z/z² + Δz/z² =
8.6·10⁻³ /m and τ₀ = 1 cm: 1.9 cm at 1 m, 4.4 cm at 2 m, 8.7 cm at 3 m, 12 cm at 3.6 m (the
table seen by the side camera). b_p is a maximum over K noisy frames (about +1.5 σ for
K = 10), so 4 σ leave ≈ 2.5 σ below it; the rare reading that leaks is an isolated point,
which the clustering drops as noise.

Soundness limits of rule 1: anything within τ of the background surface is background — a
person flat against a wall at 3 m (8.7 cm), a hand lying on the table; something present at
start-up is background for ever (learn with the cell empty); the pixels the robot hid at
start-up are never background, so the wall behind the robot's start pose becomes an obstacle
when the robot moves away (conservative, a phantom); a background that moved nearer (a new
fixture) is an obstacle, one that moved away is background.

Rule 2, the minimum range: a stable pixel that reads no measurement (0, NaN) now had a valid
background, so either something is nearer than the camera's minimum range (the Kinect v1
reads 0 below 0.8 m) or the pixel dropped out. Where at least half of the stable pixels of
its ``tile`` × ``tile`` image tile (8 px: 1.4 cm at 0.5 m for the 320 × 240 Kinect) read
nothing, the pixel is given the reading z_p = near (the minimum range): an obstacle point
there, and with occlusion its shadow behind it; sparser holes are dropouts and stay "no
measurement". The object is somewhere on the segment [0, near) of the ray, so this covers it
only beyond near (and the shadow, for an object up to ``shadow_depth_m`` thick); the part of
the ray nearer than the minimum range is not represented: sound where the camera is farther
than near + η_lim from every link (the paper's front Kinect: 2.25 m from the base). Pixels
that dropped out during learning (grazing surfaces) are not stable and keep "no measurement
= free", and so does whatever nearer than the minimum range covers less than half a tile; a
burst of invalid pixels over half of the image (a fault) becomes a curtain at the minimum
range (the soak's invalid-frame fault, 30 % of the pixels, fills almost no tile). A filled
reading clears no other camera's shadow: the clearing (:func:`~hrica.perception.seen_free`)
never counts a pixel for a cell nearer than the camera's minimum range, and the filled depth
is that range. The pixel
counts of the frame (invalid, no measurement) are those of the raw frame, so the watchdog sees
a burst as before.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError
from .body_filter import BodyFilter
from .camera import DepthCamera

__all__ = ["KINECT_TOLERANCE", "Background", "Filled"]

#: κ of τ(z) = τ₀ + κ z² [1/m]: 4 σ_z of the Kinect v1 axial noise (1.425·10⁻³ z²) and one
#: disparity step (Δδ/(f b) = 0.125/(580 · 0.075) z²).
KINECT_TOLERANCE = 4 * 1.425e-3 + 0.125 / (580.0 * 0.075)


class Filled(NamedTuple):
    """A frame with rule 2 applied: ``depth`` (H, W) [m]; ``n_invalid`` and ``n_zero``: how
    many of the filled pixels were NaN / inf / negative and 0 in the raw frame."""

    depth: NDArray[np.float64]
    n_invalid: int
    n_zero: int


@dataclass(frozen=True)
class Background:
    """The empty cell's depth per pixel of one camera (see the module docstring).

    Attributes:
        depth: b_p, shape (H·W,) [m]; NaN where unknown.
        stable: Pixels valid in every learning frame (rule 2 applies to them), shape (H·W,).
        tolerance_m: τ₀ [m].
        kappa: κ [1/m].
        min_range: Apply rule 2 (the minimum range).
        tile: Side of rule 2's image tiles [px].
    """

    depth: NDArray[np.float64]
    stable: NDArray[np.bool_]
    tolerance_m: float = 0.01
    kappa: float = KINECT_TOLERANCE
    min_range: bool = True
    tile: int = 8

    def __post_init__(self) -> None:
        positive(self.tolerance_m, "tolerance_m", allow_zero=True)
        positive(self.kappa, "kappa", allow_zero=True)
        d = np.asarray(self.depth, dtype=np.float64).reshape(-1)
        s = np.asarray(self.stable, dtype=bool).reshape(-1)
        if s.shape != d.shape:
            raise InvalidParameterError(
                f"depth and stable must have the same size, got {d.size} and {s.size}"
            )
        if isinstance(self.tile, bool) or int(self.tile) != self.tile or self.tile < 1:
            raise InvalidParameterError(f"tile must be an integer ≥ 1 [px], got {self.tile!r}")
        object.__setattr__(self, "depth", d)
        object.__setattr__(self, "stable", s & np.isfinite(d))
        # the smallest reading that is background: b − τ(b) (NaN where unknown)
        object.__setattr__(self, "_limit", d - (self.tolerance_m + self.kappa * d * d))

    @classmethod
    def learn(
        cls,
        camera: DepthCamera,
        frames: Sequence[ArrayLike],
        body: BodyFilter | None = None,
        q: ArrayLike | None = None,
        depth_scale: float | None = None,
        **options,
    ) -> Background:
        """The background of ``camera`` from start-up frames of the empty cell.

        Args:
            camera: The depth camera.
            frames: K ≥ 1 depth frames (H, W) (``uint16`` scaled or float metres).
            body: The body filter; its robot points (c ≤ margin at θ = ``q``) in any frame
                make their pixels unknown (None: no robot in view).
            q: The configuration of the capture, shape (n,) [rad].
            depth_scale: Units per metre of integer frames.
            **options: ``tolerance_m``, ``kappa``, ``min_range``, ``tile``.

        Raises:
            InvalidParameterError: no frame, or a body filter without q.
            DepthFrameError: a frame of the wrong shape or dtype.
        """
        if not len(frames) or (body is not None and q is None):
            raise InvalidParameterError(
                f"give K ≥ 1 frames (got {len(frames)}) and, with a body filter, the "
                "configuration q of the capture"
            )
        n = camera.width * camera.height
        far = np.full(n, -np.inf)
        stable = np.ones(n, dtype=bool)
        hidden = np.zeros(n, dtype=bool)
        for frame in frames:
            z = camera.depth_in_metres(frame, depth_scale).reshape(-1)
            with np.errstate(invalid="ignore"):
                valid = (z >= camera.near) & (z <= camera.far)
            if body is not None:  # the robot's pixels: c ≤ margin
                bp = camera.back_project(z.reshape(camera.shape))
                hidden[bp.pixels[body.classify(bp.points, q, body.margin)[0]]] = True
            stable &= valid
            np.maximum(far, z, out=far, where=valid)
        far[hidden | ~np.isfinite(far)] = np.nan
        bg = cls(far, stable, **options)
        with np.errstate(invalid="ignore"):  # noise alone gates a reading beyond far out
            bg.stable[far + (far - bg._limit) > camera.far] = False
        return bg

    def fill(self, camera: DepthCamera, depth: ArrayLike, depth_scale: float | None) -> Filled:
        """Rule 2: the frame in metres with every stable pixel without a measurement set to
        the minimum range ``camera.near`` (a copy; the frame itself without ``min_range``).

        Raises:
            InvalidParameterError: the background is not of this camera's size.
            DepthFrameError: a frame of the wrong shape or dtype.
        """
        z = camera.depth_in_metres(depth, depth_scale)
        if z.size != self.depth.size:
            raise InvalidParameterError(
                f"this background has {self.depth.size} pixels, the camera {z.size}: learn it "
                "with this camera (Background.learn)"
            )
        if not self.min_range:
            return Filled(z, 0, 0)
        flat = z.reshape(-1)
        with np.errstate(invalid="ignore"):
            hole = self.stable & ~((flat > 0) & (flat < np.inf))  # 0, NaN, inf, negative
        if not hole.any():
            return Filled(z, 0, 0)
        hole &= _tile_share(hole, self.stable, z.shape, self.tile) >= 0.5
        n_zero = int(np.count_nonzero(hole & (flat == 0)))
        out = flat.copy()
        out[hole] = camera.near
        return Filled(out.reshape(z.shape), int(np.count_nonzero(hole)) - n_zero, n_zero)

    def matches(self, z: NDArray[np.float64], pixels: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Rule 1: which readings z (N,) [m] of ``pixels`` (N,) are background,
        z ≥ b − τ(b) (False where b is unknown)."""
        with np.errstate(invalid="ignore"):
            return z >= np.take(self._limit, pixels)


def _tile_share(hole, stable, shape, tile):
    """Per pixel, the share of its tile's stable pixels that are holes, shape (H·W,)."""
    h, w = shape
    ph, pw = -h % tile, -w % tile
    counts = []
    for m in (hole, stable):
        g = np.pad(m.reshape(h, w), ((0, ph), (0, pw))).reshape(
            (h + ph) // tile, tile, (w + pw) // tile, tile
        )
        counts.append(g.sum(axis=(1, 3)))
    share = counts[0] / np.maximum(counts[1], 1)
    return np.repeat(np.repeat(share, tile, axis=0), tile, axis=1)[:h, :w].reshape(-1)
