r"""Scenarios from TOML files (``hrica run SCENARIO.toml``).

All lengths [m], angles [rad], times [s], base frame of the robot. ``frame = "tool"`` in a
``[task]`` or ``[[person]]`` table makes its points offsets from the tool position at θ(0)
(floor points: from its (x, y)), so one file suits any robot::

    name = "my cell"
    robot = "panda"              # a hrica.load_robot name
    duration_s = 6.0
    seed = 1                     # optional: start = [...] θ(0), control_rate_hz, sensor_rate_hz,
                                 # perception_latency_s, fixtures = "paper" | "none"
    [task]
    kind = "pose"                # position = [x, y, z]; or "waypoints": points = [[x, y, z], ...],
    frame = "tool"               # segment_time = 1.0, loop = true
    position = [0.0, 0.0, 0.05]

    [[person]]
    kind = "walk"                # keyframes = [[t, x, y], ...]; or "walk_and_reach" (far, near,
    frame = "tool"               # walk_time, reach_time, reaches, cycles, arm, elevation, pause)
    keyframes = [[0.0, 1.8, 0.6], [2.0, 0.5, 0.3], [4.0, 0.5, 0.3], [6.0, 1.8, 0.6]]

    [[camera]]                   # default: the Kinect v1 in its default pose
    eye = [2.25, 0.0, 0.96]
    target = [0.3, 0.0, 0.5]
    resolution = "320x240"

    [[fixture]]                  # in addition to the room of fixtures = "paper"
    kind = "box"                 # lo = [x, y, z], hi = [x, y, z]; or "plane": normal, offset
    lo = [0.4, -0.6, 0.0]
    hi = [0.8, -0.3, 0.7]
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InvalidParameterError
from .scenario import Scenario

__all__ = ["load_scenario", "scenario_from_dict"]

_TOP = {
    "name", "robot", "duration_s", "seed", "start", "control_rate_hz", "sensor_rate_hz",
    "perception_latency_s", "fixtures", "task", "person", "camera", "fixture",
}  # fmt: skip


def _toml():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib  # type: ignore[no-redef]
        except ModuleNotFoundError as exc:
            raise InvalidParameterError(
                "reading TOML on Python 3.10 needs tomli: pip install tomli"
            ) from exc
    return tomllib


def read_toml(path: str | Path, what: str, error: type[Exception] = InvalidParameterError) -> dict:
    """The parsed TOML file ``path`` (a ``what`` file); ``error`` names what cannot be read."""
    tomllib = _toml()
    try:
        return tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise error(f"cannot read the {what} file {path}: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path} is not valid TOML: {exc}") from exc


def load_scenario(path: str | Path) -> Scenario:
    """The scenario of the TOML file ``path`` (format: the module docstring)."""
    doc = read_toml(path, "scenario")
    doc.setdefault("name", Path(path).stem)
    return scenario_from_dict(doc)


def _vec(table: dict, key: str, n: int, where: str) -> np.ndarray:
    v = np.asarray(table.get(key), dtype=float) if key in table else None
    if v is None or v.shape != (n,) or not np.isfinite(v).all():
        raise InvalidParameterError(f"{where}.{key} must be a list of {n} numbers, got {v!r}")
    return v


def _points(table: dict, key: str, cols: int, where: str) -> np.ndarray:
    try:
        a = np.asarray(table[key], dtype=float)
    except (KeyError, ValueError, TypeError) as exc:
        raise InvalidParameterError(f"{where}.{key} must be a list of [{cols} numbers]") from exc
    if a.ndim != 2 or a.shape[1] != cols or not np.isfinite(a).all():
        raise InvalidParameterError(f"{where}.{key} must be a list of [{cols} numbers]")
    return a


def _origin(table: dict, tool: np.ndarray, where: str) -> np.ndarray:
    frame = table.get("frame", "base")
    if frame not in ("base", "tool"):
        raise InvalidParameterError(f"{where}.frame must be 'base' or 'tool', got {frame!r}")
    return tool.copy() if frame == "tool" else np.zeros(3)


def _task(t: dict, tool: np.ndarray, R: np.ndarray) -> Any:
    from ..references import ConstantPose, WaypointPath

    o = _origin(t, tool, "task")
    kind = t.get("kind", "pose")
    if kind == "pose":
        return ConstantPose(o + _vec(t, "position", 3, "task"), R)
    if kind == "waypoints":
        pts = o + _points(t, "points", 3, "task")
        return WaypointPath(
            pts, float(t.get("segment_time", 1.0)), R, loop=bool(t.get("loop", True))
        )
    raise InvalidParameterError(f"task.kind must be 'pose' or 'waypoints', got {kind!r}")


def _person(p: dict, tool: np.ndarray, i: int) -> Any:
    from ..scene import KeyframedWalk, ReachArm, WalkAndReach

    where = f"person[{i}]"
    o = _origin(p, tool, where)[:2]
    kind = p.get("kind", "walk")
    if kind == "walk":
        kf = _points(p, "keyframes", 3, where)
        kf[:, 1:] += o
        return KeyframedWalk([tuple(k) for k in kf])
    if kind == "walk_and_reach":
        kw = {k: p[k] for k in ("walk_time", "reach_time", "reaches", "cycles", "arm",
                                "elevation", "pause") if k in p}  # fmt: skip
        far, near = o + _vec(p, "far", 2, where), o + _vec(p, "near", 2, where)
        return WalkAndReach(far=far, near=near, **kw)
    if kind == "reach":
        kw = {k: p[k] for k in ("arm", "period", "elevation") if k in p}
        return ReachArm(position=o + _vec(p, "position", 2, where), **kw)
    raise InvalidParameterError(
        f"{where}.kind must be 'walk', 'walk_and_reach' or 'reach', got {kind!r}"
    )


def _fixtures(doc: dict) -> tuple[Any, ...]:
    from ..scene import Box, Plane, paper_environment

    base = doc.get("fixtures", "paper")
    if base not in ("paper", "none"):
        raise InvalidParameterError(f"fixtures must be 'paper' or 'none', got {base!r}")
    out: list[Any] = list(paper_environment()) if base == "paper" else []
    for i, f in enumerate(doc.get("fixture", [])):
        where = f"fixture[{i}]"
        kind = f.get("kind", "box")
        if kind == "box":
            out.append(Box.from_bounds(_vec(f, "lo", 3, where), _vec(f, "hi", 3, where),
                                       str(f.get("name", f"box {i}"))))  # fmt: skip
        elif kind == "plane":
            n = _vec(f, "normal", 3, where)
            out.append(Plane(n / np.linalg.norm(n), float(f.get("offset", 0.0)),
                             str(f.get("name", f"plane {i}"))))  # fmt: skip
        else:
            raise InvalidParameterError(f"{where}.kind must be 'box' or 'plane', got {kind!r}")
    return tuple(out)


def _camera(c: dict, i: int) -> Any:
    from ..perception import DepthCamera

    cam = DepthCamera.kinect_v1(str(c.get("resolution", "320x240")))
    if "eye" in c or "target" in c:
        where = f"camera[{i}]"
        cam = cam.aimed(_vec(c, "eye", 3, where), _vec(c, "target", 3, where))
    return cam


def scenario_from_dict(doc: dict[str, Any]) -> Scenario:
    """The scenario described by a parsed TOML document (see the module docstring)."""
    from ..robots.registry import load_robot
    from ..state import RobotState

    unknown = set(doc) - _TOP
    if unknown:
        raise InvalidParameterError(
            f"unknown scenario keys {sorted(unknown)}; valid: {sorted(_TOP)}"
        )
    if "task" not in doc:
        raise InvalidParameterError("a scenario needs a [task] table")
    robot = load_robot(str(doc.get("robot", "dia10_left")))
    start = None if "start" not in doc else _vec(doc, "start", robot.nq, "scenario")
    s0 = RobotState(robot, robot.q_home if start is None else start)
    tool, R = s0.ee_position.copy(), s0.ee_rotation.copy()
    timing = {k: float(doc[k]) for k in ("control_rate_hz", "sensor_rate_hz",
                                          "perception_latency_s") if k in doc}  # fmt: skip
    return Scenario(
        robot,
        _task(doc["task"], tool, R),
        start=start,
        people=tuple(_person(p, tool, i) for i, p in enumerate(doc.get("person", []))),
        fixtures=_fixtures(doc),
        cameras=tuple(_camera(c, i) for i, c in enumerate(doc.get("camera", []))),
        duration_s=float(doc.get("duration_s", 10.0)),
        seed=int(doc.get("seed", 0)),
        name=str(doc.get("name", "")),
        **timing,
    )
