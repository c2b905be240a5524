"""Depth folders: 16-bit PNGs with a stamps file, joint states as CSV, the camera as JSON.

Layout (what :func:`write_folder` writes and :func:`read_folder` reads)::

    run/
      depth.txt            # TUM style: "<stamp [s]> <file>" per line, '#' comments
      depth/<stamp>.png    # 16-bit depth in mm (or .npy float metres)
      joint_states.csv     # "stamp,<joint name>,<joint name>,..." then one row per state
      camera_info.json     # {"width", "height", "fx", "fy", "cx", "cy", "distortion_model",
                           #  "distortion", "frame_id", "transforms": [{"parent", "child",
                           #  "pose" (4×4), "static"}]}

Stamps are decimal seconds (read exactly to the nanosecond). The depth files go through
:class:`~hrica.perception.DepthSequence` / :func:`~hrica.perception.load_depth`, the same
readers as any depth folder.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import overload

import numpy as np
import pinocchio as pin

from ..perception.depth_io import DepthSequence, save_depth
from .recording import BagError, CameraInfo, DepthImage, JointStates, Recording, Transform

__all__ = ["FolderFrames", "read_folder", "write_folder"]


def _seconds(ns: int) -> str:
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def _ns(text: str, where: str) -> int:
    try:
        return int(Decimal(text) * 1_000_000_000)
    except InvalidOperation as exc:
        raise BagError(f"{where}: {text!r} is not a stamp in seconds") from exc


def write_folder(folder: str | Path, recording: Recording) -> Path:
    """Write ``recording`` as a depth folder (see the module docstring).

    Raises:
        BagError: the folder exists and is not empty.
    """
    root = Path(folder)
    if root.exists() and any(root.iterdir()):
        raise BagError(f"{root} exists and is not empty")
    (root / "depth").mkdir(parents=True, exist_ok=True)
    lines = ["# stamp [s] file (written by hrica record-sim)"]
    for img in recording.frames:
        name = f"depth/{_seconds(img.stamp_ns)}"
        if img.encoding in ("16UC1", "mono16"):
            from PIL import Image

            Image.fromarray(np.asarray(img.depth, dtype=np.uint16)).save(root / f"{name}.png")
            name += ".png"
        else:
            save_depth(root / f"{name}.npy", np.asarray(img.depth, dtype=np.float64))
            name += ".npy"
        lines.append(f"{_seconds(img.stamp_ns)} {name}")
    (root / "depth.txt").write_text("\n".join(lines) + "\n")
    js = recording.joints
    with open(root / "joint_states.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["stamp", *js.names])
        for t, q in zip(js.stamps_ns, js.positions, strict=True):
            w.writerow([_seconds(int(t)), *(repr(float(x)) for x in q)])
    cam = recording.camera
    doc = {
        "width": cam.width, "height": cam.height, "fx": cam.fx, "fy": cam.fy, "cx": cam.cx,
        "cy": cam.cy, "distortion_model": cam.distortion_model,
        "distortion": list(cam.distortion), "frame_id": cam.frame_id,
        "transforms": [
            {"parent": t.parent, "child": t.child, "pose": t.pose.homogeneous.tolist(),
             "static": t.static, "stamp": _seconds(t.stamp_ns)}
            for t in recording.transforms
        ],
    }  # fmt: skip
    (root / "camera_info.json").write_text(json.dumps(doc, indent=1) + "\n")
    return root


class FolderFrames(Sequence[DepthImage]):
    """The frames of a depth folder, each read when asked for (float64 metres)."""

    def __init__(self, seq: DepthSequence, stamps_ns: list[int], frame_id: str) -> None:
        self.seq, self.stamps_ns, self.frame_id = seq, stamps_ns, frame_id

    def __len__(self) -> int:
        return len(self.seq)

    @overload
    def __getitem__(self, i: int) -> DepthImage: ...
    @overload
    def __getitem__(self, i: slice) -> list[DepthImage]: ...
    def __getitem__(self, i: int | slice) -> DepthImage | list[DepthImage]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        f = self.seq[i]
        return DepthImage(self.stamps_ns[i], f.depth, "64FC1", self.frame_id)


def read_folder(folder: str | Path, *, depth_scale: float | None = None) -> Recording:
    """Read a depth folder (see the module docstring).

    Args:
        folder: The folder.
        depth_scale: Units per metre of the PNGs (default 1000: mm).

    Raises:
        BagError: a missing ``joint_states.csv`` or ``camera_info.json`` (the message shows
            their format), unparsable rows.
        DepthFrameError: unreadable depth files (from the depth readers).
    """
    root = Path(folder)
    seq = DepthSequence(root, depth_scale=depth_scale)
    listing = root / "depth.txt"
    exact: dict[str, int] = {}
    if listing.is_file():  # stamps to the nanosecond (DepthSequence keeps float seconds)
        for n, line in enumerate(listing.read_text().splitlines(), 1):
            parts = line.split()
            if parts and not parts[0].startswith("#"):
                exact[str(root / parts[1])] = _ns(parts[0], f"{listing}:{n}")
    stamps_ns = [
        exact.get(str(f), round(s * 1e9)) for f, s in zip(seq.files, seq.stamps, strict=True)
    ]
    jpath = root / "joint_states.csv"
    if not jpath.is_file():
        raise BagError(f"{jpath}: missing; write 'stamp,<joint names>' then one row per state")
    with open(jpath, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][0] != "stamp" or len(rows) < 2:
        raise BagError(f"{jpath}: the first row must be 'stamp,<joint names>', then data rows")
    names = tuple(rows[0][1:])
    stamps, pos = [], []
    for n, row in enumerate(rows[1:], 2):
        if len(row) != len(names) + 1:
            raise BagError(f"{jpath}:{n}: {len(row)} fields, expected {len(names) + 1}")
        stamps.append(_ns(row[0], f"{jpath}:{n}"))
        try:
            pos.append([float(x) for x in row[1:]])
        except ValueError as exc:
            raise BagError(f"{jpath}:{n}: a position is not a number ({exc})") from exc
    cpath = root / "camera_info.json"
    if not cpath.is_file():
        raise BagError(
            f"{cpath}: missing; give {{'width', 'height', 'fx', 'fy', 'cx', 'cy'}} [px] and "
            "optionally 'frame_id', 'distortion_model', 'distortion', 'transforms'"
        )
    try:
        doc = json.loads(cpath.read_text())
        cam = CameraInfo(
            int(doc["width"]), int(doc["height"]), float(doc["fx"]), float(doc["fy"]),
            float(doc["cx"]), float(doc["cy"]), str(doc.get("distortion_model", "plumb_bob")),
            tuple(float(x) for x in doc.get("distortion", ())), str(doc.get("frame_id", "")),
        )  # fmt: skip
        transforms = [
            Transform(_ns(t.get("stamp", "0"), str(cpath)), t["parent"], t["child"],
                      pin.SE3(np.array(t["pose"], dtype=float)), bool(t.get("static", True)))
            for t in doc.get("transforms", [])
        ]  # fmt: skip
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(f"{cpath}: {exc!r}; see hrica.replay.folder for the format") from exc
    frames = FolderFrames(seq, stamps_ns, cam.frame_id)
    joints = JointStates(np.array(stamps, dtype=np.int64), names, np.array(pos, dtype=float))
    return Recording(frames, cam, joints, transforms, str(root))
