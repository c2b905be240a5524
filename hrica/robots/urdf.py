"""Any fixed-base arm from its URDF: :func:`load_urdf` (``hrica.load_robot("arm.urdf")``).

The URDF is checked before Pinocchio sees it, so a bad file fails with a
:class:`~hrica.ModelLoadError` that names the joint, link or mesh at fault and what is valid:

* Joint types: ``revolute``, ``prismatic`` and ``fixed`` as they are. A ``continuous`` joint
  is loaded as a revolute joint over [−2π, 2π] (two turns): hrica's controller works in
  coordinates with n_q = n_v, which Pinocchio's (cos, sin) continuous joint is not. The
  decision is listed in :attr:`Robot.notes`. ``floating`` and ``planar`` joints are refused
  (hrica drives fixed-base arms).
* Limits: a revolute or prismatic joint needs ``lower < upper`` and ``velocity > 0`` in its
  ``<limit>`` (the command is bounded by u_max), unless it is locked.
* Mimic joints: supported when locked. A mimic joint whose master is in ``locked_joints`` is
  locked at θ = multiplier · θ_master + offset; a mimic joint whose master is free is refused
  (the controller treats joints as independent).
* Meshes: ``package://pkg/...`` is looked up in ``package_dirs``, ``ROS_PACKAGE_PATH`` and the
  URDF's own ancestors (a folder named ``pkg``); relative paths from the URDF's folder. A
  missing collision mesh is an error; a missing visual mesh is dropped (noted).
* Collision geometry: every mesh becomes the capsule that encloses it
  (:func:`~hrica.robots.capsules.mesh_to_capsules`); cylinder + end-sphere triples become
  capsules (:func:`~hrica.robots.capsules.capsulize`); boxes, spheres, cylinders are kept.
* Self-collision pairs: all pairs of objects on different joints, minus those an SRDF
  disables.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._validation import as_vector
from ..exceptions import ConfigurationError, ModelLoadError
from .capsules import capsulize, mesh_to_capsules
from .robot import Robot

__all__ = ["CONTINUOUS_RANGE", "JOINT_TYPES", "load_robot_file", "load_urdf", "resolve_mesh"]

#: Position range a continuous joint is given [rad].
CONTINUOUS_RANGE = (-2.0 * math.pi, 2.0 * math.pi)
#: URDF joint types hrica loads.
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
#: Words that mark an end-effector frame, most telling first (the first that names one frame wins).
_EE_WORDS = ("tcp", "tool", "end_effector", "eef", "ee", "flange", "grasp")


def _search_dirs(package_dirs: Sequence[str | Path]) -> list[Path]:
    dirs = [Path(d) for d in package_dirs]
    dirs += [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    return dirs


def resolve_mesh(
    filename: str, urdf: Path, package_dirs: Sequence[str | Path] = ()
) -> tuple[Path | None, list[str]]:
    """Where a URDF mesh ``filename`` is on disk, and the places looked at.

    ``package://pkg/rest`` is looked up as ``D/pkg/rest`` for every folder D of
    ``package_dirs`` and ``ROS_PACKAGE_PATH``, then as ``A/rest`` for the ancestors A of the
    URDF named ``pkg``; ``file://`` and absolute paths as they are; relative paths from the
    URDF's folder.
    """
    tried: list[str] = []
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        cands = [d / pkg / rest for d in _search_dirs(package_dirs)]
        cands += [a / rest for a in urdf.resolve().parents if a.name == pkg]
        if not cands:
            tried.append(f"no folder {pkg!r} in package_dirs, ROS_PACKAGE_PATH or the URDF's path")
    elif filename.startswith("file://"):
        cands = [Path(filename[len("file://") :])]
    else:
        p = Path(filename)
        cands = [p if p.is_absolute() else urdf.resolve().parent / p]
    for c in cands:
        tried.append(str(c))
        if c.is_file():
            return c, tried
    return None, tried


def _limit(joint: ET.Element) -> tuple[float | None, float | None, float | None]:
    lim = joint.find("limit")
    if lim is None:
        return None, None, None

    def num(key: str) -> float | None:
        v = lim.get(key)
        if v is None:
            return None
        try:
            return float(v)
        except ValueError as exc:
            raise ModelLoadError(
                f"joint {joint.get('name')!r}: <limit {key}={v!r}> is not a number"
            ) from exc

    return num("lower"), num("upper"), num("velocity")


def _prepare(
    path: Path,
    package_dirs: Sequence[str | Path],
    locked: dict[str, float],
) -> tuple[str, list[str]]:
    """Check the URDF and rewrite it for Pinocchio: absolute mesh paths, continuous joints
    as revolute, mimic joints locked. Fills ``locked`` with the implied mimic values."""
    try:
        tree = ET.parse(path)
    except ET.ParseError as exc:
        raise ModelLoadError(f"{path}: not well-formed XML ({exc})") from exc
    root = tree.getroot()
    if root.tag != "robot":
        raise ModelLoadError(f"{path}: the root element is <{root.tag}>, a URDF has <robot>")
    notes: list[str] = []
    links = {link.get("name") for link in root.findall("link")}
    if not links:
        raise ModelLoadError(f"{path}: the URDF has no <link>")
    joints = root.findall("joint")
    names = [j.get("name") for j in joints]
    children: dict[str, str] = {}
    for j in joints:
        name, kind = j.get("name"), j.get("type")
        if not name:
            raise ModelLoadError(f"{path}: a <joint> has no name")
        if kind in ("floating", "planar"):
            raise ModelLoadError(
                f"{path}: joint {name!r} is {kind}; hrica drives fixed-base arms, valid joint "
                f"types: {', '.join(JOINT_TYPES)}"
            )
        if kind not in JOINT_TYPES:
            raise ModelLoadError(
                f"{path}: joint {name!r} has type {kind!r}; valid: {', '.join(JOINT_TYPES)}"
            )
        for role in ("parent", "child"):
            el = j.find(role)
            link = None if el is None else el.get("link")
            if link not in links:
                raise ModelLoadError(
                    f"{path}: joint {name!r} has {role} link {link!r}, which is not a <link> of "
                    f"the URDF (links: {', '.join(sorted(str(x) for x in links))})"
                )
        child = j.find("child").get("link")  # type: ignore[union-attr]
        if child in children:
            raise ModelLoadError(
                f"{path}: link {child!r} is the child of two joints, {children[child]!r} and "
                f"{name!r}; a URDF is a tree"
            )
        children[str(child)] = name
    unknown = sorted(set(locked) - set(names))
    if unknown:
        raise ConfigurationError(
            f"locked_joints names {unknown}, not joints of {path.name}; joints: {', '.join(names)}"
        )
    for j in joints:  # mimic joints: locked with their master, or refused
        m = j.find("mimic")
        if m is None:
            continue
        name, master = str(j.get("name")), m.get("joint")
        if j.get("type") != "fixed" and name not in locked:
            if master not in locked:
                raise ModelLoadError(
                    f"{path}: joint {name!r} mimics {master!r}; hrica controls independent joints "
                    f"only, so lock the master: locked_joints={{{master!r}: value}} (the mimic "
                    "joint follows it)"
                )
            mult, off = float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0))
            locked[name] = mult * locked[str(master)] + off
            notes.append(f"mimic joint {name!r} locked at {locked[name]:.6g} with {master!r}")
        j.remove(m)
    for j in joints:
        name, kind = str(j.get("name")), j.get("type")
        if kind == "fixed":
            continue
        lo, hi, vel = _limit(j)
        lim = j.find("limit")
        if lim is not None and lim.get("effort") is None:
            lim.set("effort", "0")  # urdfdom wants one; hrica commands velocities, not torques
        if kind == "continuous":
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit", effort="0")
            j.set("type", "revolute")
            lim.set("lower", repr(CONTINUOUS_RANGE[0]))
            lim.set("upper", repr(CONTINUOUS_RANGE[1]))
            lo, hi = CONTINUOUS_RANGE
            notes.append(f"continuous joint {name!r} loaded as revolute over [-2π, 2π]")
        if name in locked:
            if j.find("limit") is None:  # urdfdom insists on one; the value is fixed anyway
                v = repr(locked[name])
                ET.SubElement(j, "limit", lower=v, upper=v, velocity="0", effort="0")
            continue
        lo = 0.0 if lo is None else lo
        hi = 0.0 if hi is None else hi
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ModelLoadError(
                f"{path}: joint {name!r} ({kind}) has position range [{lo}, {hi}]; give "
                "<limit lower=... upper=...> with lower < upper, or lock it (locked_joints)"
            )
        if vel is None or not (np.isfinite(vel) and vel > 0):
            raise ModelLoadError(
                f"{path}: joint {name!r} has velocity limit {vel}; hrica bounds every command "
                "by u_max, give <limit velocity=...> > 0 [rad/s or m/s], or lock it"
            )
    for link in root.findall("link"):
        for kind in ("collision", "visual"):
            for el in list(link.findall(kind)):
                for mesh in el.iter("mesh"):
                    fn = mesh.get("filename", "")
                    found, tried = resolve_mesh(fn, path, package_dirs)
                    if found is not None:
                        mesh.set("filename", str(found))
                    elif kind == "collision":
                        raise ModelLoadError(
                            f"{path}: collision mesh {fn!r} of link {link.get('name')!r} not "
                            f"found; looked at: {', '.join(tried) or 'nowhere'} (give "
                            "package_dirs=[...] with the folder that holds the package)"
                        )
                    else:
                        link.remove(el)
                        notes.append(f"visual mesh {fn!r} of {link.get('name')!r} not found")
    return ET.tostring(root, encoding="unicode"), notes


def _default_ee(model: pin.Model, path: Path) -> str:
    """The end-effector frame when none is given: the one leaf frame at the chain's tip."""
    movable = [j for j in range(1, model.njoints) if model.joints[j].nv > 0]
    if not movable:
        raise ModelLoadError(f"{path}: the model has no movable joint")
    parents = [int(model.parents[j]) for j in movable]
    tips = [j for j in movable if j not in parents]
    if len(tips) != 1:
        names = ", ".join(model.names[j] for j in tips)
        raise ModelLoadError(
            f"{path}: the movable joints branch into {len(tips)} tips ({names}); give ee_frame="
        )
    parent_frames = {int(f.parentFrame) for f in model.frames}
    leaves = [
        f.name
        for i, f in enumerate(model.frames)
        if f.parentJoint == tips[0] and i not in parent_frames
        and f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)
    ]  # fmt: skip
    leaves = list(dict.fromkeys(leaves))
    for word in _EE_WORDS if len(leaves) > 1 else ():
        named = [n for n in leaves if word in n.lower()]
        if len(named) == 1:
            leaves = named
            break
    if len(leaves) != 1:
        raise ModelLoadError(
            f"{path}: no unique end-effector frame at the tip joint "
            f"{model.names[tips[0]]!r} (leaf frames: {', '.join(leaves) or 'none'}); give ee_frame="
        )
    return leaves[0]


def load_urdf(
    path: str | Path,
    *,
    srdf: str | Path | None = None,
    ee_frame: str | None = None,
    package_dirs: Sequence[str | Path] = (),
    locked_joints: Mapping[str, float] | None = None,
    home: ArrayLike | None = None,
    name: str | None = None,
) -> Robot:
    """Load a fixed-base arm from a URDF file (see the module docstring for the rules).

    Args:
        path: The ``.urdf`` file.
        srdf: An SRDF file whose ``<disable_collisions>`` remove self-collision pairs.
        ee_frame: End-effector frame; default the one leaf frame at the tip of the chain.
        package_dirs: Folders holding the packages of ``package://`` mesh URIs.
        locked_joints: Joints fixed at a value [rad or m] (grippers, a second arm, ...).
        home: q_home, shape (n,) [rad], inside the limits; default 0 clipped into the limits.
        name: Name of the robot (default the URDF's ``<robot name>``, else the file stem).

    Raises:
        ModelLoadError: unreadable or malformed URDF/SRDF, a missing collision mesh, an
            unsupported joint, no collision geometry, no unique end-effector frame.
        InvalidFrameError: ``ee_frame`` is not a frame of the model.
        ConfigurationError: ``locked_joints`` or ``home`` that do not fit the model.
    """
    p = Path(path)
    if not p.is_file():
        raise ModelLoadError(f"{p}: no such URDF file")
    locked = {str(k): float(v) for k, v in (locked_joints or {}).items()}
    for k, v in locked.items():
        if not np.isfinite(v):
            raise ConfigurationError(f"locked_joints[{k!r}] must be finite, got {v}")
    xml, notes = _prepare(p, package_dirs, locked)
    try:
        model = pin.buildModelFromXML(xml)
        loader = coal.CachedMeshLoader()  # a mesh both visual and collision is read once
        collision = pin.buildGeomFromUrdfString(model, xml, pin.COLLISION, mesh_loader=loader)
        visual = pin.buildGeomFromUrdfString(model, xml, pin.VISUAL, mesh_loader=loader)
    except (RuntimeError, ValueError) as exc:
        raise ModelLoadError(f"{p}: Pinocchio cannot build the model: {exc}") from exc
    collision, fits = mesh_to_capsules(capsulize(collision))
    if locked:
        q_ref = pin.neutral(model)
        for j, v in locked.items():
            if not model.existJointName(j):
                raise ConfigurationError(f"locked_joints: {j!r} is a fixed joint, nothing to lock")
            jid = model.getJointId(j)
            q_ref[model.idx_qs[jid]] = v
        ids = [model.getJointId(j) for j in locked]
        model, (collision, visual) = pin.buildReducedModel(model, [collision, visual], ids, q_ref)
    if model.nq != model.nv:  # cannot happen after _prepare; a guard for Pinocchio changes
        raise ModelLoadError(f"{p}: n_q = {model.nq} ≠ n_v = {model.nv}; unsupported joints")
    if model.nq == 0:
        raise ModelLoadError(f"{p}: no movable joint is left (all fixed or locked)")
    if not any(go.parentJoint > 0 for go in collision.geometryObjects):
        raise ModelLoadError(
            f"{p}: no <collision> geometry on a moving link; hrica measures distances from it"
        )
    from .registry import _pairs  # the same SRDF handling as the named robots

    srdf_text = None
    if srdf is not None:
        sp = Path(srdf)
        if not sp.is_file():
            raise ModelLoadError(f"{sp}: no such SRDF file")
        srdf_text = sp.read_text()
    pairs = _pairs(collision, model, srdf_text, True)
    ee = ee_frame or _default_ee(model, p)
    lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    if home is None:
        q_home = np.clip(np.zeros(model.nq), lo, hi)
    else:
        q_home = as_vector(home, model.nq, "home").copy()
        if np.any(q_home < lo) or np.any(q_home > hi):
            raise ConfigurationError(
                f"home {q_home.tolist()} is outside the joint limits [{lo.tolist()}, {hi.tolist()}]"
            )
    robot_name = name or ET.fromstring(xml).get("name") or p.stem
    return Robot(
        robot_name, model, collision, visual, ee, q_home, pairs, str(p),
        capsule_fits=fits, notes=tuple(notes),
    )  # fmt: skip


#: Keys of a robot description file (:func:`load_robot_file`).
ROBOT_FILE_KEYS = ("urdf", "srdf", "ee_frame", "package_dirs", "locked_joints", "home", "name")


def load_robot_file(path: str | Path) -> Robot:
    """Load the robot a JSON description file names, so that one path carries everything::

        {"urdf": "urdf/arm.urdf", "srdf": "srdf/arm.srdf", "ee_frame": "tool0",
         "package_dirs": [".."], "locked_joints": {"finger": 0.02}, "home": [0, -1.2, ...]}

    Relative paths are taken from the file's folder. Wherever a robot name is accepted
    (``--robot``, ``ExperimentConfig.robot``) such a file's path is accepted too.

    Raises:
        ModelLoadError: unreadable JSON, unknown keys, no ``urdf``; and what :func:`load_urdf`
            raises.
    """
    import json

    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise ModelLoadError(f"{p}: not a readable robot description ({exc})") from exc
    if not isinstance(doc, dict) or "urdf" not in doc:
        raise ModelLoadError(f"{p}: a robot description is a JSON object with a 'urdf' path")
    unknown = sorted(set(doc) - set(ROBOT_FILE_KEYS))
    if unknown:
        raise ModelLoadError(f"{p}: unknown keys {unknown}; valid: {', '.join(ROBOT_FILE_KEYS)}")
    here = p.resolve().parent

    def rel(x: str) -> Path:
        return Path(x) if Path(x).is_absolute() else here / x

    return load_urdf(
        rel(doc["urdf"]),
        srdf=rel(doc["srdf"]) if doc.get("srdf") else None,
        ee_frame=doc.get("ee_frame"),
        package_dirs=[rel(d) for d in doc.get("package_dirs", [])],
        locked_joints=doc.get("locked_joints"),
        home=doc.get("home"),
        name=doc.get("name"),
    )
