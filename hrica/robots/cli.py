"""``hrica robot NAME|PATH.urdf [--view]``: joints, limits, fitted capsules, collision pairs.

Wire it as a sub-command::

    p = sub.add_parser("robot", help="describe a robot: joints, capsules, collision pairs")
    add_robot_arguments(p)
    p.set_defaults(func=robot_main)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ConfigurationError
from .capsules import segment_of
from .registry import RobotSpec, load_robot
from .robot import Robot

__all__ = [
    "add_robot_arguments",
    "add_robot_options",
    "describe",
    "parse_locks",
    "robot_from_args",
    "robot_main",
    "robot_spec_from_args",
]


def parse_locks(items: list[str] | None) -> dict[str, float]:
    """``["joint=0.02", ...]`` → ``{"joint": 0.02}``.

    Raises:
        ConfigurationError: an item that is not ``NAME=VALUE`` with a number.
    """
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name:
                raise ValueError
            out[name] = float(value)
        except ValueError as exc:
            raise ConfigurationError(f"--lock expects NAME=VALUE, got {item!r}") from exc
    return out


def add_robot_options(parser: argparse.ArgumentParser, *, positional: bool = False) -> None:
    """The one definition of a command's robot: ``--robot NAME|PATH`` (the positional ``robot``
    with ``positional``) and the options that complete a URDF path (SRDF, frames, locks, home).
    Read them back with :func:`robot_spec_from_args` / :func:`robot_from_args`."""
    what = "a robot name, or the path of a .urdf file or a .json robot description"
    if positional:
        parser.add_argument("robot", help=what)
    else:
        parser.add_argument("--robot", default="dia10_left", help=f"{what} (default dia10_left)")
    parser.add_argument("--srdf", type=Path, default=None, help="SRDF disabling collision pairs")
    parser.add_argument("--ee-frame", default=None, help="end-effector frame")
    parser.add_argument("--package-dir", action="append", default=[], type=Path,
                        help="folder holding package:// meshes (repeatable)")  # fmt: skip
    parser.add_argument("--lock", action="append", default=[], metavar="JOINT=VALUE",
                        help="lock a joint at a value [rad or m] (repeatable)")  # fmt: skip
    parser.add_argument("--home", type=float, nargs="+", default=None, help="q_home [rad]")


def robot_spec_from_args(args: argparse.Namespace, spec: str | None = None) -> str | RobotSpec:
    """``--robot`` (or ``spec``) with the options of :func:`add_robot_options`: the name or
    path alone when no option is set (the result JSON is then unchanged), else a
    :class:`~hrica.robots.RobotSpec` (``load_robot`` refuses options a name or a .json
    description cannot take)."""
    name = str(args.robot if spec is None else spec)
    srdf, home = getattr(args, "srdf", None), getattr(args, "home", None)
    out = RobotSpec(
        name, getattr(args, "ee_frame", None), None if srdf is None else str(srdf),
        tuple(str(p) for p in getattr(args, "package_dir", None) or ()),
        tuple(parse_locks(getattr(args, "lock", None)).items()),
        None if home is None else tuple(float(x) for x in home),
    )  # fmt: skip
    return out if out.options() else name


def robot_from_args(spec: str, args: argparse.Namespace) -> Robot:
    """The one place the command line turns ``--robot NAME|PATH.urdf`` into a :class:`Robot`."""
    return load_robot(robot_spec_from_args(args, spec))


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``hrica robot`` arguments to ``parser``."""
    add_robot_options(parser, positional=True)
    parser.add_argument("--json", type=Path, default=None, help="write the description here")
    parser.add_argument("--view", action="store_true",
                        help="show meshes and capsules overlaid in MeshCat")  # fmt: skip
    parser.add_argument("--html", type=Path, default=None,
                        help="with --view: save the overlay as a standalone HTML page")  # fmt: skip


def _joint_rows(robot: Robot) -> list[dict[str, Any]]:
    m = robot.model
    rows = []
    for j in range(1, m.njoints):
        i = m.idx_qs[j]
        rows.append(
            {
                "name": m.names[j],
                "type": m.joints[j].shortname().replace("JointModel", ""),
                "lower": float(m.lowerPositionLimit[i]),
                "upper": float(m.upperPositionLimit[i]),
                "velocity": float(m.velocityLimit[i]),
                "home": float(robot.q_home[i]),
            }
        )
    return rows


def describe(robot: Robot) -> dict[str, Any]:
    """Everything ``hrica robot`` prints, as a JSON-ready dict."""
    geoms = robot.collision_model.geometryObjects
    fits = {f.name: f for f in robot.capsule_fits}
    shapes = []
    for go in geoms:
        g = go.geometry
        row: dict[str, Any] = {
            "name": go.name,
            "shape": type(g).__name__,
            "joint": robot.model.names[int(go.parentJoint)],
        }
        if hasattr(g, "radius"):
            row["radius_m"] = float(g.radius)
        if hasattr(g, "halfLength"):
            row["length_m"] = 2.0 * float(g.halfLength)
        if hasattr(g, "halfSide"):
            row["size_m"] = (2.0 * np.asarray(g.halfSide)).tolist()
        if go.name in fits:
            f = fits[go.name]
            row.update(
                fitted_from_mesh=True,
                volume_m3=f.volume,
                hull_volume_m3=f.hull_volume,
                volume_over_hull=None if not np.isfinite(f.volume_ratio) else f.volume_ratio,
                mesh_vertices=f.vertices,
            )
        shapes.append(row)
    return {
        "name": robot.name,
        "source": robot.source,
        "nq": robot.nq,
        "ee_frame": robot.ee_frame,
        "joints": _joint_rows(robot),
        "collision": shapes,
        "collision_pairs": [[geoms[a].name, geoms[b].name] for a, b in robot.collision_pairs],
        "notes": list(robot.notes),
    }


def format_description(doc: dict[str, Any]) -> str:
    """The text table of :func:`describe`."""
    out = [f"robot {doc['name']} ({doc['source']}): n = {doc['nq']}, ee frame {doc['ee_frame']}"]
    out.append(f"{'joint':<28} {'type':<6} {'lower':>9} {'upper':>9} {'vel':>7} {'home':>8}")
    for j in doc["joints"]:
        out.append(
            f"{j['name']:<28} {j['type']:<6} {j['lower']:9.4f} {j['upper']:9.4f} "
            f"{j['velocity']:7.3f} {j['home']:8.4f}"
        )
    out.append(f"{'collision object':<36} {'shape':<8} {'r [m]':>7} {'ℓ [m]':>7} {'vol/hull':>8}")
    for s in doc["collision"]:
        ratio = s.get("volume_over_hull")
        txt = f"{ratio:8.2f}" if ratio is not None else ("    flat" if "volume_m3" in s else "")
        if "size_m" in s:
            txt = "box " + " × ".join(f"{x:.3f}" for x in s["size_m"])
        out.append(
            f"{s['name']:<36} {s['shape']:<8} {s.get('radius_m', float('nan')):7.4f} "
            f"{s.get('length_m', float('nan')):7.4f} {txt}"
        )
    out.append(f"collision pairs: {len(doc['collision_pairs'])}")
    out += [f"  {a} — {b}" for a, b in doc["collision_pairs"]]
    out += [f"note: {n}" for n in doc["notes"]]
    return "\n".join(out)


def show_fit(robot: Robot, q: np.ndarray | None = None, **view_options: Any) -> Any:
    """A MeshCat :class:`~hrica.viz.LiveView` with the visual meshes (half transparent) and
    the collision capsules (orange, path ``fit_capsules/geom``) at ``q`` (default q_home)."""
    from ..state import RobotState
    from ..viz import LiveView, capsule_mesh
    from ..viz.shapes import merge_meshes

    q = robot.q_home if q is None else q
    view = LiveView(robot, background=False, robot_colour=(0.6, 0.6, 0.65, 0.5), **view_options)
    view.show_robot(q)
    state = RobotState(robot, q)
    meshes = []
    for i, go in enumerate(robot.collision_model.geometryObjects):
        seg = segment_of(go.geometry, state.geometry_placement(i))
        if seg is not None:
            meshes.append(capsule_mesh(seg[0], seg[1], seg[2], (1.0, 0.55, 0.1)))
    view._set_mesh("fit_capsules", merge_meshes(meshes), lit=True, opacity=0.45)
    return view


def robot_main(args: argparse.Namespace) -> int:
    """Print the description; with ``--view`` keep the MeshCat overlay open (Ctrl-C ends)."""
    from .._cli_checks import check_output_paths, write_json

    check_output_paths(args)  # a bad --json path fails before the work
    robot = robot_from_args(args.robot, args)
    doc = describe(robot)
    print(format_description(doc))
    if args.json is not None:
        write_json(args.json, doc)
    if args.view:
        view = show_fit(robot)
        try:
            if args.html is not None:
                args.html.write_text(view.static_html())
                print(f"overlay: {args.html}", file=sys.stderr)
                return 0
            print(f"MeshCat: {view.url} (Ctrl-C to quit)", file=sys.stderr, flush=True)
            while True:
                time.sleep(1.0)
        finally:
            view.close()
    return 0


def register(sub: Any) -> None:
    """Add ``hrica robot`` to the sub-command parsers ``sub`` of the ``hrica`` command."""
    p = sub.add_parser("robot", help="describe a robot (name or URDF path): joints, capsules")
    add_robot_arguments(p)
    p.set_defaults(func=robot_main)
