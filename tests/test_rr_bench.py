"""The Robot Raconteur benchmark runs end to end with consistent figures (no speed asserts)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

pytest.importorskip("RobotRaconteur", reason="needs the rr extra (robotraconteur)")
pytest.importorskip("RobotRaconteurCompanion", reason="needs robotraconteurcompanion")

from hrica.bench.rr import format_rr_table, run_rr_bench
from hrica.rr import GapHistogram


def _children() -> set[int]:
    """Pids of the live (not zombie) child processes of this process (not the mp tracker)."""
    me, out = os.getpid(), set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            if int(fields[1]) == me and fields[0] != "Z" and b"resource_tracker" not in cmd:
                out.add(int(d.name))
    return out


def test_rr_bench_reports_roundtrip_loop_rate_and_overruns_as_json():
    result = run_rr_bench(duration_s=0.5, rate_hz=500.0, roundtrip_samples=40)
    r = json.loads(json.dumps(result))["rr"]
    assert r["roundtrip_samples"] + r["roundtrip_lost"] == 40
    assert 0 < r["roundtrip_median_us"] <= r["roundtrip_p99_us"]
    assert r["cycles"] > 0 and r["loop_rate_hz"] > 0
    assert 0.0 <= r["overrun_fraction"] <= 1.0
    assert r["final_position_error_m"] < 0.07  # it regulated towards the 7 cm target
    assert r["aborted"] is None and isinstance(r["targets_met"], bool)
    table = format_rr_table(result)
    assert "round trip median" in table and "overrun fraction" in table


def test_loaded_rr_bench_with_the_operator_reports_both_sides_gaps_and_leaves_no_process():
    before = _children()
    result = run_rr_bench(duration_s=0.5, roundtrip_samples=20, load=1, with_operator=True)
    assert _children() <= before  # load, perception and service processes are all reaped
    r = json.loads(json.dumps(result))["rr"]
    assert r["load_processes"] == 1 and r["with_operator"]
    assert r["perception_scheduling"].startswith("SCHED_OTHER")  # never real-time
    client = GapHistogram.from_dict(r["state_gaps"])
    service = GapHistogram.from_dict(r["service_tick_gaps"])
    assert 0 < client.count <= r["cycles"]  # gaps between new states (+ the final read)
    assert service.count == r["service_ticks"] - 1  # one gap between each pair of ticks
    assert client.count <= r["service_ticks"]  # the loop cannot see more states than ticked
    assert r["service_late_ticks"] <= service.at_least(3.0)
    assert r["longest_state_gap_ms"] == pytest.approx(client.longest_s * 1e3)
    table = format_rr_table(result)
    assert "service tick gaps" in table and "1 CPU-bound processes + the perception" in table
