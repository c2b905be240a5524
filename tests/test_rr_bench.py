"""The Robot Raconteur benchmark runs end to end with consistent figures (no speed asserts)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("RobotRaconteur", reason="needs the rr extra (robotraconteur)")
pytest.importorskip("RobotRaconteurCompanion", reason="needs robotraconteurcompanion")

from hrica.bench.rr import format_rr_table, run_rr_bench


def test_rr_bench_reports_roundtrip_loop_rate_and_overruns_as_json():
    result = run_rr_bench(duration_s=0.5, rate_hz=500.0, roundtrip_samples=40)
    r = json.loads(json.dumps(result))["rr"]
    assert r["roundtrip_samples"] + r["roundtrip_lost"] == 40
    assert 0 < r["roundtrip_median_us"] <= r["roundtrip_p99_us"]
    assert r["cycles"] > 0 and r["loop_rate_hz"] > 0
    assert 0.0 <= r["overrun_fraction"] <= 1.0
    assert r["final_position_error_m"] < 0.07  # it regulated towards the 7 cm target
    table = format_rr_table(result)
    assert "round trip median" in table and "overrun fraction" in table
