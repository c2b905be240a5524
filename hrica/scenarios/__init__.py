"""Scenarios: what a run simulates (robot, start, task, people, fixtures, cameras, time).

Factories: :func:`experiment` (the paper's Experiments 1–2 on any robot),
:func:`soak_scenario` (the soak's random ones), :func:`load_scenario` /
:meth:`Scenario.from_toml` (a TOML file). :data:`SCENARIOS` maps names to factories
``f(robot, **options) -> Scenario``; :func:`register` adds one.
"""

from collections.abc import Callable
from typing import Any

from .paper import experiment, workspace_placement
from .random import SoakDraw, soak_scenario
from .scenario import Scenario
from .timing import Timing
from .toml import load_scenario, scenario_from_dict
from .tool import TOOL_APPROACHES, tool_approach, tool_approach_duration, tool_point

__all__ = [
    "SCENARIOS",
    "TOOL_APPROACHES",
    "Scenario",
    "SoakDraw",
    "Timing",
    "experiment",
    "load_scenario",
    "register",
    "scenario_from_dict",
    "soak_scenario",
    "tool_approach",
    "tool_approach_duration",
    "tool_point",
    "workspace_placement",
]

#: Named scenario factories ``f(robot, **options) -> Scenario``.
SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "experiment1": lambda robot, **kw: experiment(1, robot, **kw),
    "experiment2": lambda robot, **kw: experiment(2, robot, **kw),
    "tool_walk_across": lambda robot, **kw: tool_approach(robot, "walk_across", **kw),
    "tool_walk_at": lambda robot, **kw: tool_approach(robot, "walk_at", **kw),
    "tool_reach": lambda robot, **kw: tool_approach(robot, "reach", **kw),
}


def register(name: str, factory: Callable[..., Any]) -> None:
    """Add a named factory to :data:`SCENARIOS` (another branch's walk-across operator, …)."""
    SCENARIOS[name] = factory
