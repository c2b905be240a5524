r"""Fusion of several depth cameras: when one camera's free space clears another's shadow.

Each camera c contributes its measured points and their shadows (:mod:`.shadow`). The
measured points of every camera are kept (evidence of something is never overruled).

**The rule.** A cell is hidden (occupied) only if no camera that has it in its field of view
and range sees through it: a cell of camera a's shadow is **cleared** by another camera b
only when b *saw through* it,

    every pixel of b whose centre ray passes through the cell dilated by ρ_t has a valid
    depth beyond the dilated cell by more than the depth margin δ_z,

i.e. with the cube C of half side h = res/2 + ρ_t around the cell centre (which contains the
cell grown by ρ_t in every direction), its 8 corners projected into b's image (eqs 23–24
inverted), and the pixel rectangle [⌊u_min⌋, ⌈u_max⌉] × [⌊v_min⌋, ⌈v_max⌉] that contains
every pixel centre of the projection:

* every corner is in front of b beyond its near limit (z_d > near), and the rectangle is
  inside b's image (a cell outside b's field of view is never cleared by b);
* every pixel of the rectangle has a valid measurement z > max over the corners of z_d + δ_z.
  A zero pixel ("no measurement": a dropout, a black jumper, beyond the range) is unknown,
  not free, and keeps the cell.

ρ_t = v_h · |t_a − t_b|: whatever is hidden in the cell at a's capture time t_a can have moved
by at most v_h |t_a − t_b| (v_h = 1.6 m/s, the walking speed of ISO 13855) by b's capture
time, in any direction, so the cube grows in every direction. δ_z = ``noise_margin``: b's
depth may be too long by its noise (default 2 cm, ≈ 3σ of the Kinect's axial noise at 2.2 m);
the noise is along b's rays, so it only asks the measured surface to lie δ_z farther, it does
not widen the cube sideways. A pixel's depth can come from its neighbour (the Kinect v1
matches a correlation window: depth edges bleed by about a pixel), so the rectangle is grown
by ``pixel_margin`` (1 px) on every side. Cells farther in time than ``max_age`` are never
cleared. Between b's pixel rays (≈ 5 mm apart at 1.5 m at 320×240) nothing is sampled;
obstacles thinner than that are not protected (the same holds for a single camera).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import fast
from ..exceptions import InvalidParameterError
from . import _shadow_kernels
from .camera import DepthCamera

__all__ = ["seen_free"]

_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


def seen_free(
    centres: ArrayLike,
    half: float,
    camera: DepthCamera,
    depth: NDArray[np.float64],
    depth_margin: float = 0.0,
    pixel_margin: int = 1,
) -> NDArray[np.bool_]:
    """Whether ``camera`` saw each cube (``centres`` (N, 3) [m], half side ``half`` [m]) free.

    Args:
        centres: Cube centres, shape (N, 3) [m], base frame.
        half: Half side h of the cubes [m] (the cell's half side plus the dilation ρ_t).
        camera: The camera whose frame tells.
        depth: Its depth frame in metres, shape (H, W) (0 = no measurement).
        depth_margin: δ_z [m]: every pixel must measure farther than the cube by more.
        pixel_margin: Pixels added to the rectangle on every side (≥ 0).

    Returns:
        Mask (N,): True when every pixel ray through the cube measured a surface beyond it.
    """
    c = np.ascontiguousarray(np.asarray(centres, dtype=np.float64).reshape(-1, 3))
    z_img = np.ascontiguousarray(depth, dtype=np.float64)
    pad = int(pixel_margin)
    if pad != pixel_margin or pad < 0:
        raise InvalidParameterError(f"pixel_margin must be an integer ≥ 0, got {pixel_margin!r}")
    if fast.enabled() and len(c):
        return _shadow_kernels.depth_free_kernel(
            c, float(half), np.ascontiguousarray(camera.pose.rotation),
            np.ascontiguousarray(camera.pose.translation), camera.fx,
            camera.fy, camera.cx, camera.cy, camera.near, z_img, camera.width, camera.height,
            float(depth_margin), pad,
        )  # fmt: skip
    out = np.zeros(len(c), dtype=bool)
    for i in range(len(c)):
        u, v, z = camera.image_coordinates(c[i] + half * _SIGNS)
        if not z.min() > camera.near:
            continue
        u0, u1 = int(np.floor(u.min())) - pad, int(np.ceil(u.max())) + pad
        v0, v1 = int(np.floor(v.min())) - pad, int(np.ceil(v.max())) + pad
        if u0 < 0 or v0 < 0 or u1 >= camera.width or v1 >= camera.height:
            continue
        out[i] = bool(np.all(z_img[v0 : v1 + 1, u0 : u1 + 1] > z.max() + depth_margin))
    return out
