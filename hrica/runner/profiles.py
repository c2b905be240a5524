"""The safety profiles a run can use, built in one place for every command."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..control.avoidance import AvoidanceController
from ..exceptions import InvalidParameterError

__all__ = ["SAFETY_PROFILES", "safety_profile"]

SAFETY_PROFILES = ("off", "ssm", "evade")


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
