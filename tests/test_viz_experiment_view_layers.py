"""The experiment viewer hands the live view the shadow cells and the evasion constraints."""

from __future__ import annotations

import numpy as np

from hrica.experiments import ExperimentConfig, run_experiment
from hrica.viz import ExperimentView
from hrica.viz.constraints import ConstraintPicture


class _Recording:
    """Stands in for a LiveView: keeps the keyword layers of every update."""

    def __init__(self) -> None:
        self.frames: list[dict] = []

    def due(self) -> bool:
        return True

    def update(self, q, **layers) -> bool:
        self.frames.append(layers)
        return True

    def close(self) -> None:
        pass


def test_live_view_gets_the_shadow_and_the_evasion_constraints_of_the_run():
    from hrica.robots import load_robot

    view = ExperimentView(load_robot("dia10_left"), live=False)
    view.view = _Recording()
    cfg = ExperimentConfig(
        number=3,
        duration_s=0.8,
        safety="evade",
        occlusion=True,
        noise=False,
        seed=3,
        human_speed=1.6,
    )
    run_experiment(cfg, progress=False, observer=view)
    frames = view.view.frames
    assert len(frames) == 400  # one update per 500 Hz cycle (the stub is always due)
    shadows = [f["shadow"] for f in frames if "shadow" in f]
    assert shadows, "occlusion on: the live view must receive the shadow cells"
    centres, res = shadows[-1]
    assert centres.ndim == 2 and centres.shape[1] == 3 and np.isfinite(centres).all()
    assert res == 0.02
    pictures = [f["constraints"] for f in frames if "constraints" in f]
    assert len(pictures) == len(frames)  # the evade profile has a result every cycle
    assert all(isinstance(p, ConstraintPicture) for p in pictures)
    # the tool's deviation is that of the state and the reference of the cycle
    assert all(np.isfinite(p.deviation) and p.deviation >= 0 for p in pictures)


def test_paper_profile_sends_no_constraints_and_no_shadow():
    from hrica.robots import load_robot

    view = ExperimentView(load_robot("dia10_left"), live=False)
    view.view = _Recording()
    run_experiment(
        ExperimentConfig(number=1, duration_s=0.2, noise=False), progress=False, observer=view
    )
    assert view.view.frames
    assert not any("constraints" in f or "shadow" in f for f in view.view.frames)
