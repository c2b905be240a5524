"""Fuzzing depth frames through the perception pipeline.

For every frame: a HricaError with a message (``DepthFrameError``), or a result whose
obstacles are finite and measurable and whose pixel counts add up — and a frame with
(almost) no pixel in the sensor's range never gives "no obstacles" silently: it warns.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from fuzz_support import emit, outcome
from hypothesis import given, settings
from hypothesis import strategies as st

from hrica.perception import DepthCamera, Perception
from hrica.perception.plausibility import DepthPlausibilityWarning
from hrica.scene import KinectNoise, Scene, SyntheticKinect, WalkToward

AREAS = ("depth frame",)
# a 64×48 Kinect: the paper's optics at a fifth of the resolution (frames cost ≈ 1 ms)
CAM = DepthCamera(64, 48, 57.0, 57.0, 31.5, 23.5, DepthCamera.paper_pose())

DTYPES = ["float64", "float32", "uint16", "int32", "int64", "uint8", "int8", "bool", "complex64"]
SPECIAL = [0.0, math.nan, math.inf, -math.inf, -1.0, 2000.0, 1.5, 0.79, 4.01, 1e30, 1e-30]


@pytest.fixture(scope="module", autouse=True)
def _tally(request):
    yield
    emit(request, AREAS)


@pytest.fixture(scope="module")
def scene(robot):
    w = WalkToward()
    kinect = SyntheticKinect(CAM, KinectNoise(), seed=1)
    frames = [kinect.render(Scene.paper(robot, [w]), t) for t in (0.0, w.keyframes[1].t + 1.0)]
    pipelines = {s: Perception(robot, CAM, depth_scale=s) for s in (None, 1.0, 1000.0)}
    return pipelines, [f.depth for f in frames], robot.q_home


FRAME = st.fixed_dictionaries(
    {
        "base": st.sampled_from(["scene", "walk", "constant", "uniform"]),
        "dtype": st.sampled_from(DTYPES[:4] * 3 + DTYPES),
        "scale": st.sampled_from([1.0, 1000.0, 5000.0, 1e-3]),  # what the values are multiplied by
        "special": st.sampled_from(SPECIAL),
        "fraction": st.sampled_from([0.0, 0.01, 0.3, 0.7, 1.0]),  # of pixels set to `special`
        "shape": st.sampled_from(["camera"] * 8 + ["transposed", "3-D", "flat"]),
        "seed": st.integers(0, 2**16),
        "depth_scale": st.sampled_from([None, None, 1000.0, 1.0]),
    }
)


def _make(spec, frames):
    rng = np.random.default_rng(spec["seed"])
    if spec["base"] == "scene":
        z = frames[0].copy()
    elif spec["base"] == "walk":
        z = frames[1].copy()
    elif spec["base"] == "constant":
        z = np.full(CAM.shape, spec["special"])
    else:
        z = rng.uniform(0.0, 6.0, CAM.shape)
    z = z * spec["scale"]
    mask = rng.random(CAM.shape) < spec["fraction"]
    z[mask] = spec["special"]
    shape = {"camera": CAM.shape, "transposed": CAM.shape[::-1], "3-D": (*CAM.shape, 1),
             "flat": (z.size,)}[spec["shape"]]  # fmt: skip
    z = z.reshape(shape)
    dt = np.dtype(spec["dtype"])
    if dt.kind in "ui":
        info = np.iinfo(dt)
        z = np.clip(np.nan_to_num(z, nan=0.0, posinf=info.max, neginf=info.min), info.min, info.max)
    with np.errstate(invalid="ignore", over="ignore"):
        return z.astype(dt)


@settings(max_examples=3 * settings().max_examples)
@given(FRAME)
def test_fuzz_frames_give_finite_obstacles_or_an_error_and_never_silently_nothing(scene, spec):
    pipelines, frames, q = scene
    per = pipelines[spec["depth_scale"]]
    depth = _make(spec, frames)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DepthPlausibilityWarning)
        kind, res = outcome("depth frame", lambda: per.process(depth, 0.0, q))
    warned = any(issubclass(w.category, DepthPlausibilityWarning) for w in caught)
    if kind != "ok":
        assert kind == "DepthFrameError", res
        return
    n = depth.size
    assert len(res.points) + res.n_invalid + res.n_no_measurement + res.n_out_of_range == n
    for o in res.obstacles:
        assert np.isfinite(o.centroid).all() and np.isfinite(o.velocity).all()
        assert len(o.geometry.toBoxes()) > 0
    # the exact fraction of pixels in range, by numpy (not by the pipeline's subsample)
    scale = spec["depth_scale"] or (1000.0 if depth.dtype.kind in "ui" else 1.0)
    with np.errstate(invalid="ignore", over="ignore"):
        z = depth.astype(np.float64) / scale
        inside = float(np.mean((z >= CAM.near) & (z <= CAM.far)))
        measured = float(np.mean(np.isfinite(z) & (z > 0)))  # only pixels that hit something
    if measured == 0.0 or (measured >= 0.01 and inside < 0.05 * measured):
        assert warned, f"{inside:.0%} of the pixels in range, {measured:.0%} measured, no warning"
    if inside > 0.3 and abs(np.median(z[np.isfinite(z) & (z > 0)]) - 2.4) < 1.5:
        assert not warned, [str(w.message) for w in caught]
