"""The safety profiles of every command are built in one place, from their parts."""

from __future__ import annotations

import pytest

import hrica


def test_safety_profile_builds_each_profile_from_its_parts():
    from hrica.control import AvoidanceController
    from hrica.runner import safety_profile
    from hrica.safety import PerceptionWatchdog, SSMParameters
    from hrica.scene import paper_environment

    robot = hrica.load_robot("dia10_left")
    ctrl = AvoidanceController(robot)
    wd = PerceptionWatchdog()
    assert safety_profile("off", ctrl, watchdog=wd) is None
    ssm = safety_profile("ssm", ctrl, watchdog=wd, ssm_parameters=SSMParameters(human_speed=1.0))
    assert ssm.watchdog is wd and ssm.evasion is None and ssm.ssm.params.human_speed == 1.0
    evade = safety_profile("evade", ctrl, fixtures=paper_environment(), watchdog=wd)
    assert evade.ssm is not None and evade.controller is ctrl
    assert sorted(f.label for f in evade.evasion.fixtures) == ["box on table", "table"]
    assert evade.evasion.limit_margin == ctrl.kinematic.limit_margin
    only = safety_profile("watchdog", ctrl, watchdog=wd)
    assert only.ssm is None and only.evasion is None and only.watchdog is wd
    with pytest.raises(hrica.InvalidParameterError, match="'dodge'"):
        safety_profile("dodge", ctrl)
