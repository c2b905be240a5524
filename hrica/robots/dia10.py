r"""Our own model of the Motoman DIA10 dual-arm robot, generated from parameters.

No public URDF of the DIA10 exists. The numbers come from the closest public geometry,
the SDA10 family (ROS-Industrial ``motoman_sda10f_support`` and the RPI
``matlab-rigid-body-viz`` SDA10D definition agree on them; see ``shared/notes/dia10.md``):
the shoulder 1.2 m up, 0.1 m forward and 0.265 m to the side; upper arm 0.36 m, forearm
0.36 m, wrist centre to flange 0.155 m. Every length, radius and limit lives in
:class:`Dia10Geometry`; change it there and regenerate ``robots/dia10/`` with
``python -m hrica.robots.dia10 robots/dia10``.

Frames (x forward, y to the robot's left, z up, origin on the floor under the waist axis):

* ``left_flange`` / ``right_flange``: at the tool flanges, z out of the flange. At the zero
  configuration the arms are stretched sideways and ``left_flange`` is at
  (0.100, 1.140, 1.200) m.
* ``left_ee``: the paper's end-effector frame. It is ``left_flange`` with its axes relabelled
  (x_ee = z_flange, the approach direction; y_ee = -x_flange; z_ee = -y_flange), so the paper's
  ``R0 = I`` means *tool pointing forward, away from the robot*, the natural pose for work on a
  table in front of it. With the flange convention itself ``R = I`` (tool up) is out of reach
  at ``p0``; with this frame the paper's ``p0 = [0.816, 0.656, 1.337]`` m, ``R0 = I`` is reached
  at :data:`DIA10_P0_CONFIGURATION` with the elbow bent and every joint well inside its limits.

URDF has no capsule primitive, so each link's collision capsule is written as a cylinder
plus its two end spheres (the exact union, for any URDF consumer); hrica merges them back
into one Coal capsule when it loads the model (:func:`hrica.robots.capsules.capsulize`).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "DIA10_ARM_JOINTS",
    "DIA10_P0_CONFIGURATION",
    "Dia10Geometry",
    "dia10_srdf",
    "dia10_urdf",
    "write_dia10_files",
]

#: The seven axes of one arm, shoulder to flange.
DIA10_ARM_JOINTS = ("s", "l", "e", "u", "r", "b", "t")

#: (waist, left_s, ..., left_t) [rad] reaching the paper's p0 with R0 = I in ``left_ee``.
#: Found by damped least squares with joint centring in the null space (best of 60 seeded
#: starts): every joint at least 89 deg from its limits, elbow bent below the wrist. Checked by
#: ``tests/test_dia10_model.py``.
DIA10_P0_CONFIGURATION = np.array(
    [-0.20706357, -0.57199377, 0.35541154, 0.46334009,
     -0.73448798, -0.46720556, -0.36574683, 0.56732887]
)  # fmt: skip


@dataclass(frozen=True)
class Dia10Geometry:
    """Every number of the DIA10 model, in one place.

    Attributes:
        waist_height: Height of the torso base on the waist axis [m].
        shoulder: Left shoulder centre (S and L axes) at the zero configuration [m].
        upper_arm: Shoulder to elbow (E and U axes) [m].
        forearm: Elbow to wrist centre (R and B axes) [m].
        wrist: Wrist centre to flange (T axis) [m].
        upper_arm_radius: Collision capsule radius of the upper arm [m].
        forearm_radius: Collision capsule radius of the forearm [m].
        wrist_radius: Collision capsule radius of the wrist [m].
        torso_segment: Torso capsule segment end points (turns with the waist) [m].
        torso_radius: Torso capsule radius [m].
        base_segment: Base column capsule segment end points [m].
        base_radius: Base column capsule radius [m].
        limits_deg: Joint position limits (symmetric) [deg].
        speeds_deg: Joint velocity limits [deg/s].
    """

    waist_height: float = 1.2
    shoulder: tuple[float, float, float] = (0.100, 0.265, 1.200)
    upper_arm: float = 0.36
    forearm: float = 0.36
    wrist: float = 0.155
    upper_arm_radius: float = 0.12
    forearm_radius: float = 0.085
    wrist_radius: float = 0.075
    torso_segment: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.05, 0.0, 1.05),
        (0.05, 0.0, 1.17),
    )
    torso_radius: float = 0.175
    base_segment: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (-0.093, 0.0, 0.25),
        (-0.093, 0.0, 0.64),
    )
    base_radius: float = 0.25
    limits_deg: dict[str, float] = field(
        default_factory=lambda: {
            "waist": 170.0, "s": 180.0, "l": 110.0, "e": 170.0,
            "u": 135.0, "r": 180.0, "b": 110.0, "t": 180.0,
        }
    )  # fmt: skip
    speeds_deg: dict[str, float] = field(
        default_factory=lambda: {
            "waist": 130.0, "s": 170.0, "l": 170.0, "e": 170.0,
            "u": 170.0, "r": 200.0, "b": 200.0, "t": 400.0,
        }
    )  # fmt: skip

    def left_axes(self) -> dict[str, tuple[float, float, float]]:
        """Joint axes of the left arm at zero, in the world frame (from the DIA10 note)."""
        return {
            "s": (0, 1, 0), "l": (0, 0, -1), "e": (0, 1, 0), "u": (0, 0, 1),
            "r": (0, -1, 0), "b": (0, 0, 1), "t": (0, -1, 0),
        }  # fmt: skip

    def left_offsets(self) -> dict[str, float]:
        """Distance along +y from the previous joint to each joint of the left arm [m]."""
        return {
            "s": 0.0, "l": 0.0, "e": self.upper_arm, "u": 0.0,
            "r": self.forearm, "b": 0.0, "t": self.wrist,
        }  # fmt: skip


_COLORS = {
    "base": "0.25 0.27 0.30 1",
    "torso": "0.85 0.86 0.88 1",
    "arm": "0.93 0.94 0.95 1",
    "joint": "0.12 0.33 0.64 1",
}


def _f(*v: float) -> str:
    return " ".join(f"{x:.12g}" for x in v)


def _capsule_xml(
    a: np.ndarray, b: np.ndarray, radius: float, color: str, visual_scale: float = 0.92
) -> str:
    """Collision capsule as cylinder + end spheres, and a slimmer visual of the same shape."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = b - a
    length = float(np.linalg.norm(d))
    mid = (a + b) / 2
    # rotation taking z to d (URDF cylinders lie along local z)
    if length < 1e-9:
        rpy = (0.0, 0.0, 0.0)
    else:
        u = d / length
        pitch = math.atan2(math.hypot(u[0], u[1]), u[2])
        yaw = math.atan2(u[1], u[0])
        rpy = (0.0, pitch, yaw)
    out = []
    for kind, r in (("collision", radius), ("visual", radius * visual_scale)):
        mat = f'<material name="c{color.replace(" ", "_")}"><color rgba="{color}"/></material>'
        extra = mat if kind == "visual" else ""
        if length > 1e-9:
            out.append(
                f'    <{kind}><origin xyz="{_f(*mid)}" rpy="{_f(*rpy)}"/>'
                f'<geometry><cylinder radius="{r:.6g}" length="{length:.6g}"/></geometry>'
                f"{extra}</{kind}>"
            )
        for p in (a, b) if length > 1e-9 else (a,):
            out.append(
                f'    <{kind}><origin xyz="{_f(*p)}"/>'
                f'<geometry><sphere radius="{r:.6g}"/></geometry>{extra}</{kind}>'
            )
    return "\n".join(out)


def dia10_urdf(geometry: Dia10Geometry | None = None) -> str:
    """Return the URDF of the 15-axis DIA10 for ``geometry`` (defaults: the SDA10 numbers).

    All link frames are parallel to the world frame at the zero configuration, so every joint
    origin is the difference of two axis points and every axis is the one in the note.
    """
    g = geometry or Dia10Geometry()
    deg = math.pi / 180
    lines = ['<?xml version="1.0"?>', '<robot name="dia10">']
    lines.append("  <!-- generated by hrica.robots.dia10 from Dia10Geometry; do not edit -->")
    waist_origin = np.array([0.0, 0.0, g.waist_height])
    wl = g.limits_deg["waist"] * deg

    base_a, base_b = (np.array(p) for p in g.base_segment)
    lines.append('  <link name="base_link">')
    lines.append(_capsule_xml(base_a, base_b, g.base_radius, _COLORS["base"]))
    lines.append("  </link>")
    lines.append(
        '  <joint name="waist" type="revolute"><parent link="base_link"/><child link="torso"/>'
        f'<origin xyz="{_f(*waist_origin)}"/><axis xyz="0 0 1"/>'
        f'<limit lower="{-wl:.9g}" upper="{wl:.9g}"'
        f' velocity="{g.speeds_deg["waist"] * deg:.9g}" effort="100"/></joint>'
    )
    ta, tb = (np.array(p) - waist_origin for p in g.torso_segment)
    lines.append('  <link name="torso">')
    lines.append(_capsule_xml(ta, tb, g.torso_radius, _COLORS["torso"]))
    lines.append("  </link>")

    ee_rpy = _f(math.pi / 2, -math.pi / 2, 0)
    radii = {"l": g.upper_arm_radius, "u": g.forearm_radius, "b": g.wrist_radius}
    lengths = {"l": g.upper_arm, "u": g.forearm, "b": g.wrist}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        parent = "torso"
        prev = waist_origin
        point = np.array(g.shoulder, float) * np.array([1.0, sign, 1.0])
        for j in DIA10_ARM_JOINTS:
            point = point + np.array([0.0, sign * g.left_offsets()[j], 0.0])
            ax = np.array(g.left_axes()[j], float)
            if sign < 0:  # mirror image: a rotation axis (pseudo-vector) maps to -M a
                ax = -ax * np.array([1.0, -1.0, 1.0])
            name = f"{side}_{j}"
            link = f"{side}_link_{j}"
            lines.append(
                f'  <joint name="{name}" type="revolute"><parent link="{parent}"/>'
                f'<child link="{link}"/><origin xyz="{_f(*(point - prev))}"/>'
                f'<axis xyz="{_f(*(ax + 0.0))}"/>'
                f'<limit lower="{-g.limits_deg[j] * deg:.9g}" upper="{g.limits_deg[j] * deg:.9g}"'
                f' velocity="{g.speeds_deg[j] * deg:.9g}" effort="100"/></joint>'
            )
            lines.append(f'  <link name="{link}">')
            if j in radii:  # capsule from this joint to the next joint group
                a = np.zeros(3)
                b = np.array([0.0, sign * lengths[j], 0.0])
                lines.append(_capsule_xml(a, b, radii[j], _COLORS["arm"]))
            lines.append("  </link>")
            parent, prev = link, point
        # flange: z out of the flange (along the arm), x forward
        flange_rpy = (-math.pi / 2, 0.0, 0.0) if sign > 0 else (math.pi / 2, 0.0, 0.0)
        lines.append(
            f'  <joint name="{side}_flange_joint" type="fixed"><parent link="{parent}"/>'
            f'<child link="{side}_flange"/><origin xyz="0 0 0" rpy="{_f(*flange_rpy)}"/></joint>'
        )
        lines.append(f'  <link name="{side}_flange"/>')
        # end-effector frame: x_ee = z_flange, y_ee = -x_flange, z_ee = -y_flange
        # (rotation matrix with columns [z, -x, -y] of the flange = rpy (pi/2, -pi/2, 0))
        lines.append(
            f'  <joint name="{side}_ee_joint" type="fixed"><parent link="{side}_flange"/>'
            f'<child link="{side}_ee"/><origin xyz="0 0 0" rpy="{ee_rpy}"/>'
            "</joint>"
        )
        lines.append(f'  <link name="{side}_ee"/>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def dia10_srdf(geometry: Dia10Geometry | None = None) -> str:
    """Return the SRDF: collision pairs disabled between links that always touch.

    Adjacent bodies share a joint and their capsules overlap there; bodies joined by a
    zero-length link (S-L, E-U, R-B) are adjacent too. The torso is disabled against the base
    column (they overlap by construction) and against both upper arms (they touch at the
    shoulder).
    """
    del geometry  # the pairs do not depend on lengths
    pairs = [("base_link", "torso")]
    for side in ("left", "right"):
        chain = ["torso"] + [f"{side}_link_{j}" for j in DIA10_ARM_JOINTS]
        for i in range(len(chain) - 1):
            for k in range(i + 1, min(i + 4, len(chain))):
                pairs.append((chain[i], chain[k]))
        pairs.append(("base_link", f"{side}_link_s"))
    lines = ['<?xml version="1.0"?>', '<robot name="dia10">']
    lines.append("  <!-- generated by hrica.robots.dia10; do not edit -->")
    lines.append(
        '  <group_state name="default" group="all">'
        + "".join(f'<joint name="{n}" value="0"/>' for n in ["waist"])
        + "</group_state>"
    )
    for a, b in pairs:
        lines.append(f'  <disable_collisions link1="{a}" link2="{b}" reason="Adjacent"/>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def write_dia10_files(folder: str | Path, geometry: Dia10Geometry | None = None) -> list[Path]:
    """Write ``dia10.urdf`` and ``dia10.srdf`` into ``folder``; return their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / "dia10.urdf", folder / "dia10.srdf"]
    paths[0].write_text(dia10_urdf(geometry))
    paths[1].write_text(dia10_srdf(geometry))
    return paths


if __name__ == "__main__":  # python -m hrica.robots.dia10 robots/dia10
    for p in write_dia10_files(sys.argv[1] if len(sys.argv) > 1 else "robots/dia10"):
        print(p)
