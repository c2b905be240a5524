"""Camera extrinsics from a recording's transforms: T_base_camera through the tf tree."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from .recording import BagError, Transform

__all__ = ["MAX_CAMERA_MOTION", "lookup"]

#: How far the camera may move in ``/tf`` during a replay: (metres, radians).
MAX_CAMERA_MOTION = (1e-3, np.deg2rad(0.1))


def _edges(transforms: Sequence[Transform]) -> dict[tuple[str, str], list[Transform]]:
    out: dict[tuple[str, str], list[Transform]] = {}
    for t in transforms:
        out.setdefault((t.parent, t.child), []).append(t)
    return out


def lookup(transforms: Sequence[Transform], base: str, camera: str) -> pin.SE3:
    """T_base_camera: the pose of frame ``camera`` in frame ``base`` [m].

    The camera is taken as rigidly mounted: each edge of the path is its first transform
    (``/tf_static`` or ``/tf``); an edge of ``/tf`` that moves more than
    :data:`MAX_CAMERA_MOTION` over the recording is refused (a moving camera is not replayed).

    Raises:
        BagError: no path from ``base`` to ``camera`` (the message lists the known frames), or
            a moving camera.
    """
    if base == camera:
        return pin.SE3.Identity()
    edges = _edges(transforms)
    graph: dict[str, list[tuple[str, tuple[str, str], bool]]] = {}
    for parent, child in edges:
        graph.setdefault(parent, []).append((child, (parent, child), False))
        graph.setdefault(child, []).append((parent, (parent, child), True))
    prev: dict[str, tuple[str, tuple[str, str], bool]] = {}
    queue, seen = deque([base]), {base}
    while queue:
        f = queue.popleft()
        for g, edge, inverse in graph.get(f, []):
            if g not in seen:
                seen.add(g)
                prev[g] = (f, edge, inverse)
                queue.append(g)
    if camera not in seen:
        frames = ", ".join(sorted(graph)) or "none"
        raise BagError(
            f"no transform chain from {base!r} to camera frame {camera!r} in /tf_static or "
            f"/tf (frames: {frames}); give --camera-pose x y z qw qx qy qz or --base-frame"
        )
    pose = pin.SE3.Identity()
    f = camera
    while f != base:
        g, edge, inverse = prev[f]
        samples = edges[edge]
        first = samples[0].pose
        for s in samples[1:]:
            d = first.actInv(s.pose)
            if (np.linalg.norm(d.translation) > MAX_CAMERA_MOTION[0]
                    or np.linalg.norm(pin.log3(d.rotation)) > MAX_CAMERA_MOTION[1]):  # fmt: skip
                raise BagError(
                    f"transform {edge[0]!r} → {edge[1]!r} moves during the recording; hrica "
                    "replays a rigidly mounted camera only (give --camera-pose)"
                )
        pose = (first.inverse() if inverse else first) * pose
        f = g
    return pose
