"""The safety profiles a run can use, built in one place for every command."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

from ..control.avoidance import AvoidanceController
from ..exceptions import InvalidParameterError
from ..perception.coverage import UNSEEN_OPTIONS

__all__ = [
    "NEAR_RADIUS_M",
    "OCCLUSION_BY_DEFAULT",
    "SAFETY_PROFILES",
    "UNSEEN_BY_DEFAULT",
    "PerceptionSettings",
    "near_radius",
    "perception_settings",
    "resolve_background",
    "resolve_occlusion",
    "resolve_unseen",
    "safety_profile",
]

SAFETY_PROFILES = ("off", "ssm", "evade")
#: The profiles whose depth-camera perception is occlusion-aware unless told otherwise (issue
#: #13: what the camera cannot see is not free); ``off`` (and ``watchdog``) keep the paper's.
OCCLUSION_BY_DEFAULT = frozenset({"ssm", "evade"})
#: The near-part radius [m] of the ssm/evade profiles' cluster velocities (issue #12): about a
#: hand's breadth around its front; chosen on Experiment 1 alone among 0.10 / 0.15 / 0.25 m
#: (min distance 10.2 / 9.7 / 9.3 cm with a 3-frame baseline).
NEAR_RADIUS_M = 0.10
#: What no camera sees, per profile, unless told otherwise (issue #13): "free" for every
#: profile. "occupied" stops the arm in the paper's one-camera layout (the DIA10's right arm
#: is out of the front camera's view: an intrusion from the first frame); with front + side
#: it keeps the walk-across's task and meets #13's error target, but costs ×2.0–2.9 of the
#: evade cycle, beyond #12's budget (README, "What no camera sees").
UNSEEN_BY_DEFAULT = {"off": "free", "ssm": "free", "evade": "free"}


def resolve_occlusion(profile: str, occlusion: bool | None = None) -> bool:
    """The occlusion setting a run with safety ``profile`` uses: ``occlusion`` if given, else
    the profile's default — on for ``ssm`` and ``evade``, off (the paper's perception) for
    ``off`` (the one place this default is decided, for every command and config).

    Raises:
        InvalidParameterError: ``occlusion`` is not None (the profile's default), True or False.
    """
    return _profile_default("occlusion", profile, occlusion)


def resolve_background(profile: str, background: bool | None = None) -> bool:
    """The static-background setting (:class:`~hrica.perception.Background`, learned at
    start-up per simulated depth camera) of a run with safety ``profile``: ``background`` if
    given, else the profile's default — on for ``ssm`` and ``evade`` (room surfaces in the
    workspace are no obstacles; the minimum-range rule), off (the paper's perception) for the
    others (the one place this default is decided).

    Raises:
        InvalidParameterError: ``background`` is not None, True or False.
    """
    return _profile_default("background", profile, background)


def _profile_default(name: str, profile: str, value: bool | None) -> bool:
    """``value``, or for None whether ``profile`` is one of :data:`OCCLUSION_BY_DEFAULT`."""
    if value is None:
        return profile in OCCLUSION_BY_DEFAULT
    if not isinstance(value, bool):
        raise InvalidParameterError(
            f"{name} must be None (the safety profile's default), True or False, got {value!r}"
        )
    return value


def resolve_unseen(profile: str, unseen: str | None = None) -> str:
    """What no camera sees in a run with safety ``profile``: ``unseen`` if given, else the
    profile's :data:`UNSEEN_BY_DEFAULT` (the one place this default is decided).

    Raises:
        InvalidParameterError: ``unseen`` is not None, ``"free"`` or ``"occupied"``.
    """
    if unseen is None:
        return UNSEEN_BY_DEFAULT.get(profile, "free")
    if unseen not in UNSEEN_OPTIONS:
        raise InvalidParameterError(
            f"unseen must be None (the safety profile's default), 'free' or 'occupied', "
            f"got {unseen!r}"
        )
    return unseen


def near_radius(profile: str) -> float | None:
    """The near-part radius [m] of the depth-camera perception of a run with safety
    ``profile`` (:class:`~hrica.perception.Perception`, ``near_radius``): :data:`NEAR_RADIUS_M`
    for ``ssm`` and ``evade`` — a cluster's velocity is that of its part closest to the arm,
    the one the dampers and the monitor must outrun — None (the centroid's, the paper's) for
    the others (the one place this is decided)."""
    return NEAR_RADIUS_M if profile in OCCLUSION_BY_DEFAULT else None  # the safe perception


class PerceptionSettings(NamedTuple):
    """The depth-camera perception settings of a run, as
    :class:`~hrica.runner.KinectSensing` takes them (keywords: ``**settings._asdict()``)."""

    occlusion: bool
    near_radius: float | None
    background: bool
    unseen: str


def perception_settings(
    profile: str,
    occlusion: bool | None = None,
    background: bool | None = None,
    unseen: str | None = None,
) -> PerceptionSettings:
    """The perception settings of a run with safety ``profile``: each given value, else the
    profile's default (:func:`resolve_occlusion`, :func:`near_radius`,
    :func:`resolve_background`, :func:`resolve_unseen`), for every command and config.

    Raises:
        InvalidParameterError: a value that is neither None nor valid.
    """
    return PerceptionSettings(
        resolve_occlusion(profile, occlusion),
        near_radius(profile),
        resolve_background(profile, background),
        resolve_unseen(profile, unseen),
    )


def safety_profile(
    profile: str,
    controller: AvoidanceController,
    *,
    fixtures: Sequence[Any] = (),
    watchdog: Any = None,
    ssm_parameters: Any = None,
) -> Any:
    """The :class:`~hrica.safety.SafetyLayer` of ``profile`` around ``controller``.

    ``"off"``: None (the paper's controller alone). ``"ssm"``: ``watchdog`` + the ISO/TS 15066
    speed-and-separation monitor (terms ``ssm_parameters``, :class:`~hrica.safety.SSMParameters`)
    + the stop ramp. ``"evade"``: ``"ssm"`` + the velocity dampers of
    :class:`~hrica.safety.EvasionLayer` with the boxes of ``fixtures`` (scene primitives).
    ``"watchdog"``: the watchdog alone.

    Raises:
        InvalidParameterError: an unknown profile.
    """
    if profile not in (*SAFETY_PROFILES, "watchdog"):
        raise InvalidParameterError(
            f"safety profile must be one of {(*SAFETY_PROFILES, 'watchdog')}, got {profile!r}"
        )
    if profile == "off":
        return None
    from ..safety import EvasionLayer, SafetyLayer, SpeedSeparationMonitor
    from ..safety.evasion import scene_fixtures

    robot, kin = controller.robot, controller.kinematic
    monitor = SpeedSeparationMonitor(robot, ssm_parameters) if profile in ("ssm", "evade") else None
    evasion = None
    if profile == "evade":
        evasion = EvasionLayer(robot, fixtures=scene_fixtures(fixtures), dt=kin.dt,
                               limit_margin=kin.limit_margin)  # fmt: skip
    return SafetyLayer(controller, ssm=monitor, watchdog=watchdog, evasion=evasion)
