r"""The robot's and the people's capsules of a synthetic depth frame, ray cast in one compiled pass.

The remote experiment's sensing worker must render 30 frames/s on what the real-time loop
and the robot leave of two cores; :func:`~hrica.scene.raycast` spends ≈ 1 ms of numpy
temporaries per capsule window (24 capsules, ≈ 12 ms a frame). :func:`cast_capsules` is the
same first hit per pixel — ray ``o + t d_k`` against the capsule ``{x : dist(x, [a, b]) ≤ r}``
(the two end spheres and the cylinder body, t > 0, the nearest wins, ties to the earlier
capsule), each capsule tested only in its :func:`~hrica.scene.pixel_window` — with the
surface normal's ``|cos|`` and the label of each pixel won, composited over ``behind`` (the
static room, cast once) exactly as ``raycast(camera, capsules, behind)`` does. Tested equal
to it (depth to 1e-12 m, labels and primitives exactly).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from ..scene import NONE, RayCast

__all__ = ["cast_capsules"]

_EPS = 1e-12  # hrica.scene.primitives: a capsule shorter than this is a sphere


@numba.njit(cache=True)
def _sphere(c: float, d_oc: float, dd: float) -> float:
    disc = d_oc * d_oc - dd * c
    if disc < 0.0:
        return np.inf
    t = (-d_oc - np.sqrt(disc)) / dd
    return t if t > 0.0 else np.inf


@numba.njit(cache=True)
def _windows(lo, hi, t, R, fx, fy, cx, cy, height, width):  # pragma: no cover - compiled
    """:func:`~hrica.scene.pixel_window` of every box [lo_k, hi_k]; (0, 0, 0, 0) if none."""
    win = np.zeros((lo.shape[0], 4), dtype=np.int64)
    for k in range(lo.shape[0]):
        umin = vmin = np.inf
        umax = vmax = -np.inf
        behind = near = 0
        for c in range(8):
            x = (hi[k, 0] if c & 4 else lo[k, 0]) - t[0]
            y = (hi[k, 1] if c & 2 else lo[k, 1]) - t[1]
            z = (hi[k, 2] if c & 1 else lo[k, 2]) - t[2]
            px = x * R[0, 0] + y * R[1, 0] + z * R[2, 0]
            py = x * R[0, 1] + y * R[1, 1] + z * R[2, 1]
            pz = x * R[0, 2] + y * R[1, 2] + z * R[2, 2]
            behind += pz <= 0.0
            near += pz <= 1e-3
            if pz > 0.0:
                u = fx * px / pz + cx
                v = fy * py / pz + cy
                umin, umax = min(umin, u), max(umax, u)
                vmin, vmax = min(vmin, v), max(vmax, v)
        if behind == 8:
            continue
        if near > 0:
            win[k, 1], win[k, 3] = height, width
            continue
        u0, u1 = max(int(np.floor(umin)), 0), min(int(np.ceil(umax)) + 1, width)
        v0, v1 = max(int(np.floor(vmin)), 0), min(int(np.ceil(vmax)) + 1, height)
        if u0 < u1 and v0 < v1:
            win[k, 0], win[k, 1], win[k, 2], win[k, 3] = v0, v1, u0, u1
    return win


@numba.njit(cache=True)
def _cast(rays, dd, o, a, b, r, win, width, depth, prim, cos):  # pragma: no cover - compiled
    for k in range(a.shape[0]):
        v0, v1, u0, u1 = win[k, 0], win[k, 1], win[k, 2], win[k, 3]
        oa = o - a[k]
        ba = b[k] - a[k]
        baba = ba @ ba
        baoa = ba @ oa
        oaoa = oa @ oa
        ob = oa - ba
        r2 = r[k] * r[k]
        c_a = oaoa - r2
        c_b = ob @ ob - r2
        c_body = baba * oaoa - baoa * baoa - r2 * baba
        for v in range(v0, v1):
            for i in range(v * width + u0, v * width + u1):
                d0, d1, d2 = rays[i, 0], rays[i, 1], rays[i, 2]
                ddi = dd[i]
                d_oa = d0 * oa[0] + d1 * oa[1] + d2 * oa[2]
                t = _sphere(c_a, d_oa, ddi)
                if baba >= _EPS:
                    d_ba = d0 * ba[0] + d1 * ba[1] + d2 * ba[2]
                    t = min(t, _sphere(c_b, d_oa - d_ba, ddi))
                    qa = baba * ddi - d_ba * d_ba
                    qb = baba * d_oa - baoa * d_ba
                    disc = qb * qb - qa * c_body
                    if disc >= 0.0 and qa > _EPS:
                        tc = (-qb - np.sqrt(disc)) / qa
                        y = baoa + tc * d_ba
                        if tc > 0.0 and y > 0.0 and y < baba:
                            t = min(t, tc)
                if t < depth[i]:
                    depth[i] = t
                    prim[i] = k
    for k in range(a.shape[0]):  # the normal at the hit of every pixel a capsule won
        v0, v1, u0, u1 = win[k, 0], win[k, 1], win[k, 2], win[k, 3]
        a0, a1, a2 = a[k, 0], a[k, 1], a[k, 2]
        e0, e1, e2 = b[k, 0] - a0, b[k, 1] - a1, b[k, 2] - a2
        baba = e0 * e0 + e1 * e1 + e2 * e2
        for v in range(v0, v1):
            for i in range(v * width + u0, v * width + u1):
                if prim[i] != k:
                    continue
                d0, d1, d2 = rays[i, 0], rays[i, 1], rays[i, 2]
                p0 = o[0] + d0 * depth[i] - a0
                p1 = o[1] + d1 * depth[i] - a1
                p2 = o[2] + d2 * depth[i] - a2
                s = 0.0
                if baba >= _EPS:
                    s = min(max((p0 * e0 + p1 * e1 + p2 * e2) / baba, 0.0), 1.0)
                n0, n1, n2 = p0 - s * e0, p1 - s * e1, p2 - s * e2
                norm = max(np.sqrt(n0 * n0 + n1 * n1 + n2 * n2), _EPS)
                cos[i] = abs(n0 * d0 + n1 * d1 + n2 * d2) / norm / np.sqrt(dd[i])


def cast_capsules(
    camera: Any,
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    radius: NDArray[np.float64],
    labels: NDArray[np.uint8],
    behind: RayCast,
) -> RayCast:
    """``raycast(camera, capsules, behind)`` for K capsules given as arrays, compiled.

    Args:
        camera: The :class:`~hrica.perception.DepthCamera`.
        a, b: Segment end points, shape (K, 3) [m] (capsule k is primitive k).
        radius: Radii, shape (K,) [m].
        labels: Label of each capsule's pixels, shape (K,) (:mod:`hrica.scene.labels`).
        behind: The image of the primitives listed after them (their indices shifted by K):
            a pixel takes it only where it is strictly nearer.
    """
    H, W = camera.shape
    a = np.ascontiguousarray(a, dtype=float).reshape(-1, 3)
    b = np.ascontiguousarray(b, dtype=float).reshape(-1, 3)
    r = np.ascontiguousarray(radius, dtype=float).reshape(-1)
    K = a.shape[0]
    pose = camera.pose
    win = _windows(np.minimum(a, b) - r[:, None], np.maximum(a, b) + r[:, None],
                   pose.translation, pose.rotation, camera.fx, camera.fy, camera.cx, camera.cy,
                   H, W)  # fmt: skip
    depth = np.full(H * W, np.inf)
    prim = np.full(H * W, -1, dtype=np.int32)
    cos = np.zeros(H * W)
    _cast(camera.rays_base, camera.ray_norms2, pose.translation.copy(), a, b, r, win, W,
          depth, prim, cos)  # fmt: skip
    depth, prim, cos = depth.reshape(H, W), prim.reshape(H, W), cos.reshape(H, W)
    out = np.full((H, W), NONE, dtype=np.uint8)
    mine = prim >= 0
    out[mine] = np.asarray(labels, dtype=np.uint8)[prim[mine]]
    far = behind.depth < depth
    np.copyto(depth, behind.depth, where=far)
    np.copyto(prim, behind.primitive + K, where=far)
    np.copyto(out, behind.labels, where=far)
    np.copyto(cos, behind.cos_incidence, where=far)
    return RayCast(depth, out, prim, cos)
