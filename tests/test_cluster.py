"""Soak scenarios and sweeps on Ray, the results table and the report.

Proves: the Clopper–Pearson bound equals scipy's exact binomial interval and a published
table value; Ray with 2 local workers returns the same per-scenario results as the serial run;
a worker that dies is retried once and reported; a resumed sweep skips finished rows; sweep
files with unknown settings are refused with the valid names; the report page names the
envelope and renders non-blank in headless Chromium.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

import hrica
from hrica.cluster import (
    Sweep,
    clopper_pearson,
    read_table,
    run_soak_parallel,
    run_sweep,
    run_tasks,
    speed_envelope,
    write_report,
)
from hrica.safety.soak import SoakConfig, run_scenario

ray = pytest.importorskip("ray", reason="the Ray tests need the `cluster` extra")

#: Measured (machine-dependent) fields, left out of the equality checks.
MEASURED = ("compute_time_ms_median", "compute_time_ms_p99")
#: Short scenarios with the person close to the arm (fast, and contacts are possible).
SMALL = dict(duration_s=0.5, kinect_every=0, fault_probability=0.5)


# ------------------------------------------------------------------ Clopper–Pearson
@pytest.mark.parametrize(("k", "n"), [(0, 1), (0, 10), (1, 10), (3, 17), (10, 10), (0, 400)])
def test_clopper_pearson_equals_scipys_exact_binomial_interval(k, n):
    b = clopper_pearson(k, n)
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    assert b.lower == pytest.approx(ref.low, abs=1e-12)
    assert b.upper == pytest.approx(ref.high, abs=1e-12)
    assert b.rate == k / n


def test_clopper_pearson_matches_the_published_table_and_the_zero_event_formula():
    # Clopper & Pearson (1934) / standard tables: 0 of 10 → upper 0.3085; 1 of 10 → 0.4450
    assert clopper_pearson(0, 10).upper == pytest.approx(0.30850, abs=5e-5)
    assert clopper_pearson(1, 10).upper == pytest.approx(0.44502, abs=5e-5)
    # k = 0: the upper bound is 1 − (α/2)^{1/n}
    assert clopper_pearson(0, 100).upper == pytest.approx(1 - 0.025 ** (1 / 100), rel=1e-10)


@pytest.mark.parametrize(("k", "n", "c"), [(-1, 5, 0.95), (6, 5, 0.95), (0, 0, 0.95), (1, 5, 1.0)])
def test_clopper_pearson_refuses_impossible_counts(k, n, c):
    with pytest.raises(hrica.InvalidParameterError):
        clopper_pearson(k, n, c)


# ------------------------------------------------------------------ engine
def _square(x):
    return x * x


def _die_once(marker: str, x: int) -> int:
    """Kills its own worker process the first time it runs for ``x == 1``."""
    path = Path(marker)
    if x == 1 and not path.exists():
        path.write_text("died")
        os._exit(3)
    return x * 10


@pytest.fixture(scope="module")
def local_ray():
    # the workers import this test module by name (for _die_once): put its folder on their path
    here = str(Path(__file__).resolve().parent)
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (here, old) if p)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()
    if old is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old


def test_a_worker_that_dies_is_retried_once_and_reported(local_ray, tmp_path):
    marker = str(tmp_path / "marker")
    batch = run_tasks(_die_once, [(i, (marker, i)) for i in range(3)], ray=True)
    assert batch.results == {0: 0, 1: 10, 2: 20}
    assert batch.retried == [1] and not batch.failed
    assert batch.backend == "ray"


def test_an_exception_of_the_task_itself_propagates_as_it_does_serially(local_ray):
    with pytest.raises(TypeError):
        run_tasks(_square, [(0, (1,)), (1, (None,))], ray=False)
    with pytest.raises(TypeError):
        run_tasks(_square, [(0, ("a",))], ray=True)


def test_ray_with_two_workers_returns_the_serial_results_scenario_by_scenario(local_ray):
    cfg = SoakConfig(scenarios=4, seed=12, **SMALL)
    robot = hrica.load_robot("dia10_left")
    serial = [run_scenario(robot, cfg, i) for i in range(4)]
    doc = run_soak_parallel(cfg, ray=True)
    assert doc["details"]["backend"]["engine"] == "ray"
    assert doc["details"]["backend"]["workers"] == 2
    assert doc["scenarios"] == 4
    rows = doc["details"]["scenario_results"]
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    for r, s in zip(rows, serial, strict=True):
        ref = s._asdict()
        for k in MEASURED:  # measured compute times: machine-dependent, reported beside
            r.pop(k), ref.pop(k)
        assert r == ref  # every other field, bit for bit (deterministic clock)


# ------------------------------------------------------------------ sweeps
def _sweep(**over) -> Sweep:
    doc = {
        "sweep": {"scenarios": 3, "seed": 5},
        "base": {**SMALL},
        "grid": {"safety": ["ssm", "off"]},
    }
    doc.update(over)
    return Sweep.from_dict(doc)


def test_sweep_files_with_unknown_settings_are_refused_with_the_valid_names(tmp_path):
    with pytest.raises(hrica.ConfigurationError, match=r"valid: .*human_speed"):
        Sweep.from_dict({"sweep": {"scenarios": 2}, "grid": {"sefety": ["ssm"]}})
    with pytest.raises(hrica.ConfigurationError, match="scenarios"):
        Sweep.from_dict({"sweep": {}, "grid": {"safety": ["ssm"]}})
    with pytest.raises(hrica.InvalidParameterError):
        Sweep.from_dict({"sweep": {"scenarios": 2}, "grid": {"safety": ["fast"]}})
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\nscenarios = 2")
    with pytest.raises(hrica.ConfigurationError, match="TOML"):
        Sweep.from_toml(bad)


def test_a_sweep_file_expands_its_grid_and_rows(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        "[sweep]\nscenarios = 2\nseed = 1\n[base]\nduration_s = 0.5\n"
        '[grid]\nsafety = ["ssm", "off"]\nhuman_speed = [[0.5, 1.0], [1.0, 1.6]]\n'
        '[[rows]]\nsafety = "watchdog"\n'
    )
    sweep = Sweep.from_toml(path)
    assert len(sweep.rows) == 5
    assert {r["safety"] for r in sweep.rows} == {"ssm", "off", "watchdog"}
    assert sweep.config(sweep.rows[1]).human_speed == (1.0, 1.6)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_resumed_sweep_skips_the_rows_it_has_and_gives_the_same_table(tmp_path, suffix):
    sweep = _sweep()
    table = tmp_path / f"results{suffix}"
    whole = run_sweep(_sweep(), tmp_path / f"whole{suffix}")
    assert whole.rows == 6 and whole.ran == 6
    # a sweep stopped after the first row: rerun the whole thing
    first = Sweep(sweep.rows[:1], sweep.scenarios, sweep.seed)
    assert run_sweep(first, table).rows == 3
    resumed = run_sweep(sweep, table)
    assert resumed.skipped == 3 and resumed.ran == 3 and resumed.rows == 6
    again = run_sweep(sweep, table)
    assert again.ran == 0 and again.rows == 6

    def rows(path):
        out = sorted(read_table(path), key=lambda r: (r["settings_id"], r["index"]))
        return [{k: v for k, v in r.items() if k not in MEASURED} for r in out]

    assert rows(table) == rows(whole.table)


def test_a_row_left_to_the_profile_default_does_not_resume_rows_run_with_another_occlusion(
    tmp_path,
):
    table = tmp_path / "results.csv"
    base = {"sweep": {"scenarios": 2, "seed": 5}, "base": {**SMALL}}
    old = Sweep.from_dict({**base, "rows": [{"safety": "ssm", "occlusion": False}]})
    assert run_sweep(old, table).ran == 2
    # the table as a sweep of the row {"safety": "ssm"} wrote it when the default was off
    from hrica.cluster.sweep import settings_id, write_table

    now = Sweep.from_dict({**base, "rows": [{"safety": "ssm"}]})  # the default: occlusion on
    stale = [{**r, "settings_id": settings_id(now.rows[0])} for r in read_table(table)]
    write_table(table, stale)
    result = run_sweep(now, table)
    assert result.ran == 2 and result.rows == 4  # the stale rows stay, under their own id
    assert run_sweep(now, table).ran == 0  # and it resumes its own rows


def test_the_envelope_is_the_highest_speed_below_the_slowest_contact():
    rows = [
        {"human_speed_m_s": v, "contact": c}
        for v, c in [(0.5, False), (0.8, False), (1.1, True), (0.9, False), (1.4, False)]
    ]
    env = speed_envelope(rows, "ssm")
    assert env.max_safe_speed == 0.9 and env.first_contact_speed == 1.1 and env.n == 3
    assert env.bound.upper == pytest.approx(clopper_pearson(0, 3).upper)
    calm = speed_envelope([r for r in rows if not r["contact"]], "evade")
    assert calm.max_safe_speed == 1.4 and calm.first_contact_speed is None


def test_the_report_page_names_the_bounds_and_renders_in_headless_chromium(tmp_path):
    from hrica.viz.browser import BrowserNotFoundError, screenshot

    result = run_sweep(_sweep(), tmp_path / "r.csv")
    page = write_report(result.table, tmp_path / "report")
    text = page.read_text()
    assert "Clopper–Pearson" in text and "envelope" in text
    assert "safety=ssm" in text and "safety=off" in text
    assert (tmp_path / "report" / "envelope.png").stat().st_size > 1000
    try:
        png = screenshot(page, tmp_path / "page.png", width=900, height=700, settle=0.3)
    except BrowserNotFoundError:
        pytest.skip("no Chromium installed")
    from PIL import Image

    img = np.asarray(Image.open(png).convert("L"), dtype=float)
    assert img.std() > 10  # text, tables and figures, not a blank page


def test_the_report_refuses_a_table_that_is_not_a_sweep_result(tmp_path):
    with pytest.raises(hrica.ConfigurationError, match="no results"):
        write_report(tmp_path / "missing.csv", tmp_path / "out")
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(hrica.ConfigurationError, match="not a sweep results table"):
        write_report(other, tmp_path / "out")


def test_the_command_line_runs_a_sweep_its_report_and_a_soak_on_ray(local_ray, tmp_path, capsys):
    import json

    from hrica.cli import main

    config = tmp_path / "sweep.toml"
    config.write_text(
        "[sweep]\nscenarios = 2\nseed = 9\n"
        "[base]\nduration_s = 0.4\nkinect_every = 0\n"
        '[grid]\nsafety = ["ssm", "off"]\n'
    )
    table = tmp_path / "results.csv"
    assert main(["sweep", str(config), "--out", str(table), "--ray", "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rows"] == 4 and summary["engine"] == "ray" and not summary["failed"]
    assert main(["report", str(table), "--out", str(tmp_path / "rep")]) == 0
    assert Path(capsys.readouterr().out.strip()).name == "report.html"
    out = tmp_path / "soak.json"
    code = main(["soak", "--scenarios", "2", "--duration", "0.4", "--kinect-every", "0",
                 "--ray", "--json", str(out), "--no-progress"])  # fmt: skip
    doc = json.loads(out.read_text())
    assert doc["scenarios"] == 2 and doc["details"]["backend"]["engine"] == "ray"
    assert code == (1 if any(doc[k] for k in ("collisions", "nonfinite_commands")) else 0)


def test_a_sweep_sets_the_ssm_terms_from_a_table_and_refuses_unknown_ones():
    sweep = Sweep.from_dict(
        {"sweep": {"scenarios": 1}, "base": {"ssm": {"human_speed": 2.0}}, "grid": {}}
    )
    assert sweep.config(sweep.rows[0]).ssm.human_speed == 2.0
    with pytest.raises(hrica.ConfigurationError, match="valid: human_speed"):
        Sweep.from_dict({"sweep": {"scenarios": 1}, "base": {"ssm": {"speed": 2.0}}})
