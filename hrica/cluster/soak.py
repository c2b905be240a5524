"""The soak on many workers: the scenarios of :func:`hrica.safety.soak.run_soak` as tasks.

``run_soak_parallel(cfg, ray=True)`` returns the same JSON document as the serial
:func:`~hrica.safety.soak.run_soak` for the same ``cfg`` (scenario ``i`` is seeded by
``(cfg.seed, i)`` alone), plus ``details.scenario_results`` (every scenario's counts, in
index order) and ``details.backend``: which engine ran it, the workers, the retried and
failed scenarios, and whether it was interrupted.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

from ..robots.registry import load_robot
from ..safety.soak import MUST_BE_ZERO, ScenarioResult, SoakConfig, run_scenario, summarise
from .engine import run_tasks

__all__ = ["run_soak_parallel", "soak_scenario"]

_robot = functools.cache(lambda: load_robot("dia10_left"))  # once per worker process


def soak_scenario(cfg: SoakConfig, index: int) -> ScenarioResult:
    """Scenario ``index`` of ``cfg`` on the soak's robot (the paper's DIA10, n = 8)."""
    return run_scenario(_robot(), cfg, index)


def run_soak_parallel(
    cfg: SoakConfig,
    *,
    ray: bool | str = True,
    workers: int | None = None,
    first: int = 0,
    progress: bool | None = None,
    partial: str | Path | None = None,
) -> dict[str, Any]:
    """Run the soak of ``cfg`` on Ray (or serially with ``ray=False``); return its JSON.

    Args:
        cfg: The soak parameters.
        ray: True / ``"local"``: a local Ray for this run; an address: that cluster;
            False: serially (the same engine, no Ray).
        workers: Workers of a local Ray (default: the cores).
        first: Index of the first scenario.
        progress: Progress bar (default: on a terminal).
        partial: Rewrite the JSON document there after every finished scenario.
    """
    calls = [(first + i, (cfg, first + i)) for i in range(cfg.scenarios)]
    done: dict[int, ScenarioResult] = {}

    def keep(key: int, result: ScenarioResult) -> None:
        done[key] = result
        if partial is not None:
            doc = summarise([done[k] for k in sorted(done)], cfg, 0.0)
            Path(partial).write_text(json.dumps(doc, indent=2, default=str) + "\n")

    batch = run_tasks(
        soak_scenario, calls, ray=ray, workers=workers, progress=progress, label="soak",
        on_result=keep,
    )  # fmt: skip
    results = [batch.results[k] for k in sorted(batch.results)]
    if results:
        doc = summarise(results, cfg, batch.wall_time_s)
    else:  # interrupted before the first scenario finished: nothing to count
        doc = {"scenarios": 0, **dict.fromkeys(MUST_BE_ZERO, 0), "min_distance_m": None}
        doc["details"] = {"wall_time_s": batch.wall_time_s}
    doc["details"]["scenario_results"] = [r._asdict() for r in results]
    doc["details"]["backend"] = {
        "engine": batch.backend,
        "workers": batch.workers,
        "retried_scenarios": sorted(batch.retried),
        "failed_scenarios": {str(k): v for k, v in sorted(batch.failed.items())},
        "interrupted": batch.interrupted,
        "scenarios_per_s": len(results) / batch.wall_time_s if batch.wall_time_s > 0 else None,
    }
    return doc
