"""The perception benchmark returns the JSON contract (a tiny run; no timing asserts)."""

from __future__ import annotations

import json

import pytest

from hrica.bench.perception import format_perception_table, run_perception_bench
from hrica.exceptions import InvalidParameterError


def test_bench_returns_the_contract():
    res = run_perception_bench(resolutions=("320x240",), repeats=2, accuracy_frames=1)
    d = res["perception"]["320x240"]
    assert d["total_median_ms"] > 0
    assert set(d["stages_median_ms"]) == {
        "back_project", "workspace_crop", "self_filter", "influence_crop", "clustering", "octree"
    }  # fmt: skip
    for m in ("spheres", "capsules", "exact"):
        f = d["filters"][m]
        for key in ("robot_points_leaked_fraction", "human_points_removed_fraction"):
            assert 0.0 <= f[key] <= 1.0
            assert 0.0 <= f["moving_1rad_s_aligned"][key] <= 1.0
            assert 0.0 <= f["moving_1rad_s_latest"][key] <= 1.0
            assert 0.0 <= f["reach"][key] <= 1.0
        assert f["robot_points"] > 1000
    assert res["blas"] in ("OpenBLAS: 1 thread", "OpenBLAS: not found")  # set at run time
    json.dumps(res)  # serialisable
    table = format_perception_table(res)
    assert "320x240" in table and "spheres" in table


def test_bench_rejects_bad_arguments():
    with pytest.raises(InvalidParameterError, match="resolution"):
        run_perception_bench(resolutions=("1x1",))
    with pytest.raises(InvalidParameterError):
        run_perception_bench(repeats=0)
