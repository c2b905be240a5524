"""The occlusion setting each safety profile uses, decided in one place (issues #12, #13).

Proves: with no ``occlusion`` given, the paper's profile (``off``) keeps its published
perception and ``ssm`` / ``evade`` treat the shadow behind every depth point as occupied —
for :class:`ExperimentConfig`, :class:`SoakConfig`, the sweeps, ``hrica experiment``,
``hrica soak`` and ``hrica run``; an explicit ``--occlusion off|on`` wins over the default;
the perception a run builds has the setting its JSON reports.
"""

from __future__ import annotations

import json
from typing import ClassVar

import pytest

import hrica
from hrica.cli import _config, build_parser, main
from hrica.experiments.run import (
    ExperimentConfig,
    ExperimentResult,
    experiment_scenario,
    experiment_sensing,
    validate_config,
)
from hrica.runner import KinectSensing, resolve_occlusion
from hrica.runner.profiles import OCCLUSION_BY_DEFAULT
from hrica.safety.soak import SoakConfig

#: profile → the occlusion it uses when none is given
DEFAULTS = {"off": False, "watchdog": False, "ssm": True, "evade": True}


class _Spy(KinectSensing):
    """KinectSensing that records the occlusion setting of the perception it built."""

    used: ClassVar[list[bool]] = []

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        _Spy.used.append(self.perception.occlusion)


@pytest.fixture()
def spy(monkeypatch):
    import hrica.runner
    import hrica.safety.soak

    _Spy.used = []
    monkeypatch.setattr(hrica.safety.soak, "KinectSensing", _Spy)
    monkeypatch.setattr(hrica.runner, "KinectSensing", _Spy)  # hrica run imports it from here
    return _Spy.used


def test_the_paper_profile_keeps_its_perception_and_the_safe_profiles_see_shadows():
    assert set(OCCLUSION_BY_DEFAULT) == {"ssm", "evade"}
    for profile, expected in DEFAULTS.items():
        assert resolve_occlusion(profile) is expected
        assert SoakConfig(safety=profile).resolved_occlusion() is expected
        if profile != "watchdog":  # not an experiment profile
            assert ExperimentConfig(safety=profile).resolved_occlusion() is expected


@pytest.mark.parametrize("profile", sorted(DEFAULTS))
@pytest.mark.parametrize("explicit", [False, True])
def test_an_explicit_occlusion_setting_wins_over_the_profile_default(profile, explicit):
    assert resolve_occlusion(profile, explicit) is explicit
    assert SoakConfig(safety=profile, occlusion=explicit).resolved_occlusion() is explicit


@pytest.mark.parametrize("bad", ["on", 1, 0.0])
def test_an_occlusion_that_is_not_none_true_or_false_is_refused(bad):
    with pytest.raises(hrica.InvalidParameterError, match="occlusion must be None"):
        SoakConfig(occlusion=bad)
    with pytest.raises(hrica.InvalidParameterError, match="True or False"):
        validate_config(ExperimentConfig(safety="evade", occlusion=bad))


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        ([], False),
        (["--safety", "ssm"], True),
        (["--safety", "evade"], True),
        (["--safety", "evade", "--occlusion", "off"], False),
        (["--occlusion", "on"], True),
    ],
)
def test_the_experiment_perception_and_json_carry_the_setting_used(robot, argv, expected):
    args = build_parser().parse_args(["experiment", "3", *argv])
    config = _config(args, 3)
    assert config.resolved_occlusion() is expected
    sensing = experiment_sensing(config, experiment_scenario(config, robot))
    assert sensing.perception.occlusion is expected
    doc = ExperimentResult(config, {}, None).to_json_dict()
    if config.safety == "off" and not expected:  # the paper's document is unchanged
        assert "occlusion" not in doc
    else:
        assert doc["occlusion"] is expected


@pytest.mark.parametrize(
    ("argv", "expected"),
    [([], True), (["--occlusion", "off"], False), (["--safety", "off"], False),
     (["--safety", "evade"], True), (["--safety", "off", "--occlusion", "on"], True)],
)  # fmt: skip
def test_the_soak_command_runs_the_kinect_with_the_setting_its_json_reports(
    spy, tmp_path, argv, expected
):
    out = tmp_path / "soak.json"
    rc = main(["soak", "--scenarios", "1", "--kinect-every", "1", "--duration", "0.1",
               "--no-progress", "--json", str(out), *argv])  # fmt: skip
    assert rc in (0, 1)  # 1: a must-be-zero count (not this test's subject)
    assert spy == [expected]
    doc = json.loads(out.read_text())
    assert doc["details"]["parameters"]["occlusion"] is expected
    assert doc["details"]["kinect_scenarios"] == 1


SCENARIO = """
name = "occlusion default"
robot = "dia10_left"
duration_s = 0.1
seed = 2

[task]
kind = "pose"
frame = "tool"
position = [0.0, 0.0, 0.0]

[[person]]
kind = "walk"
frame = "tool"
keyframes = [[0.0, 0.8, 0.0], [1.0, 0.8, 0.0]]
"""


@pytest.mark.parametrize(
    ("argv", "expected"),
    [([], False), (["--safety", "evade"], True),
     (["--safety", "ssm", "--occlusion", "off"], False)],
)  # fmt: skip
def test_a_toml_scenario_through_hrica_run_uses_the_profile_default(
    spy, tmp_path, capsys, argv, expected
):
    path = tmp_path / "cell.toml"
    path.write_text(SCENARIO)
    assert main(["run", str(path), "--quiet", *argv]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert spy == [expected] and doc["occlusion"] is expected


def test_a_sweep_table_says_which_occlusion_each_row_used(tmp_path):
    from hrica.cluster import Sweep, read_table, run_sweep

    sweep = Sweep.from_dict({
        "sweep": {"scenarios": 1, "seed": 3},
        "base": {"duration_s": 0.1, "kinect_every": 0, "fault_probability": 0.0},
        "rows": [{"safety": "ssm"}, {"safety": "off"}, {"safety": "evade", "occlusion": False}],
    })  # fmt: skip
    run_sweep(sweep, tmp_path / "t.csv", progress=False)
    used = {(r["safety"], r["occlusion"]) for r in read_table(tmp_path / "t.csv")}
    assert used == {("ssm", True), ("off", False), ("evade", False)}
