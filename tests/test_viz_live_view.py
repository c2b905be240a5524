"""The live view: a real MeshCat server, scripted frames, and headless-Chromium screenshots."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from PIL import Image

import hrica
from hrica.exceptions import ConfigurationError, InvalidParameterError
from hrica.perception import PointFate
from hrica.viz import (
    LiveView,
    find_chromium,
    meshcat_scene_ready_js,
    screenshot,
)

needs_chromium = pytest.mark.skipif(
    find_chromium() is None,
    reason="Chromium is not installed (Debian: apt-get install -y chromium)",
)

ETA_LIM = 0.5


@pytest.fixture(scope="module")
def view(robot):
    v = LiveView(robot, rate_hz=30.0)
    yield v
    v.close()


def scripted_run(view: LiveView, robot: hrica.Robot) -> dict:
    """A few robot poses with a cloud, link arrows (one link in contact) and f_r."""
    state = hrica.RobotState(robot)
    rng = np.random.default_rng(0)
    data = {}
    for k in range(4):
        q = robot.q_home.copy()
        q[0] += 0.05 * k  # waist turns
        state.update(q)
        caps = state.capsules()
        obstacle = state.ee_position + np.array([0.25, -0.1, -0.3])
        blob = obstacle + rng.normal(scale=0.06, size=(2000, 3))
        floor = rng.uniform([-0.5, -1.0, 0.0], [2.0, 1.5, 0.02], size=(1500, 3))
        body = np.array([0.5 * (c.a + c.b) for c in caps])
        far = rng.uniform([1.5, -1.0, 0.5], [2.0, 1.0, 1.5], size=(500, 3))
        points = np.vstack([blob, floor, body, far])
        labels = np.concatenate(
            [
                rng.integers(0, 2, 2000),
                np.full(1500, -PointFate.OUTSIDE_WORKSPACE),
                np.full(len(body), -PointFate.ROBOT_REMOVED),
                np.full(500, -PointFate.OUTSIDE_INFLUENCE),
            ]
        )
        wl = body
        wo = np.tile(obstacle, (len(caps), 1))
        dist = np.linalg.norm(wl - wo, axis=1) - 0.1
        dist[-1] = 0.0  # the last link touches: a pure red arrow
        mag = np.where(dist < ETA_LIM, 1.2, 0.0)
        directions = np.tile([0.0, 0.0, 1.0], (len(caps), 1))
        link = dict(
            witness_link=wl, witness_obstacle=wo, directions=directions,
            magnitudes=mag, distances=dist, eta_lim=ETA_LIM,
        )  # fmt: skip
        drawn = view.update(
            q, cloud=(points, labels), link_repulsion=link,
            ee_repulsion=(state.ee_position, np.array([0.0, -0.3, 0.0])), force=True,
        )  # fmt: skip
        assert drawn
        data = {"q": q, "link": link}
    goal = pin.SE3(np.eye(3), state.ee_position + np.array([0.0, -0.4, 0.2]))
    view.show_reference(np.linspace(state.ee_position, goal.translation, 20), goal)
    view.show_camera(
        pin.SE3(pin.rpy.rpyToMatrix(-np.pi / 2, 0, np.pi / 2), np.array([2.25, 0.3, 0.96])),
        525.0, 525.0, 640, 480, 3.0,
    )  # fmt: skip
    view.set_camera_view([2.4, -1.4, 2.0], [0.4, 0.3, 1.0])
    return data


def _pixels(png: Path) -> np.ndarray:
    return np.asarray(Image.open(png).convert("RGB"), dtype=np.int32)


def _robot_grey(img: np.ndarray) -> int:
    """Pixels of the light-grey DIA10 (bright, unsaturated; the background is saturated blue)."""
    lo, hi = img.min(axis=2), img.max(axis=2)
    return int(((lo > 150) & (hi - lo < 30)).sum())


def _near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> int:
    return int((np.abs(img - np.array(rgb)).max(axis=2) <= tol).sum())


READY = ["robot/visuals/torso_0", "repulsion/links/arrows/geom", "cloud/obstacle/points"]


def _check_scene(img: np.ndarray) -> dict:
    counts = {
        "unique_colours": len(np.unique(img.reshape(-1, 3), axis=0)),
        "robot_grey": _robot_grey(img),
        "arrow_red": _near(img, (255, 0, 0)),
        "ee_magenta": _near(img, (255, 0, 255)),
    }
    assert counts["unique_colours"] > 200, counts  # not a blank page
    assert counts["robot_grey"] > 2000, counts
    assert counts["arrow_red"] > 100, counts
    assert counts["ee_magenta"] > 50, counts
    return counts


# ------------------------------------------------------------------ without a browser
def test_server_listens_on_loopback_only(view):
    port = int(view.url.rsplit(":", 1)[1].split("/")[0])
    listening = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if state == "0A" and int(p, 16) == port:  # 0A = LISTEN
                listening.append(addr)
    assert listening == ["0100007F"], listening  # 127.0.0.1, nothing on 0.0.0.0 or ::


def test_robot_visuals_are_placed_where_the_kinematics_puts_the_capsules(view, robot):
    rng = np.random.default_rng(5)
    q = robot.random_configuration(rng, margin=0.1)
    transforms = view.visual_transforms(q)
    state = hrica.RobotState(robot, q)
    names = [go.name for go in robot.visual_model.geometryObjects]
    checked = 0
    for cap in state.capsules():
        if cap.name not in names:
            continue
        t = transforms[names.index(cap.name)]
        centre = 0.5 * (cap.a + cap.b)
        assert np.allclose(t[:3, 3], centre, atol=1e-12)
        if cap.length > 0:
            axis = (cap.b - cap.a) / cap.length
            assert abs(abs(t[:3, 2] @ axis) - 1.0) < 1e-12
        checked += 1
    assert checked >= 5


def test_update_draws_at_most_once_per_period_unless_forced(view, robot):
    other = LiveView(robot, zmq_url=view.zmq_url, rate_hz=5.0)  # a second client, same server
    try:
        assert other.url == view.url
        assert other.update(robot.q_home) is True
        assert other.update(robot.q_home) is False  # 200 ms have not passed
        assert other.due() is False
        assert other.update(robot.q_home, force=True) is True
        time.sleep(0.21)
        assert other.due() is True
        assert other.update(robot.q_home) is True
    finally:
        other.close()


def test_bad_input_raises_hrica_errors(view, robot):
    with pytest.raises(ConfigurationError):
        view.show_robot(np.zeros(robot.nq + 1))
    with pytest.raises(InvalidParameterError, match="layers"):
        view.set_visible("not-a-layer", False)
    ok = dict(
        witness_link=np.zeros((2, 3)), witness_obstacle=np.ones((2, 3)),
        directions=np.tile([0, 0, 1.0], (2, 1)), magnitudes=[0.1, 0.2],
        distances=[0.1, 0.2], eta_lim=ETA_LIM,
    )  # fmt: skip
    with pytest.raises(InvalidParameterError, match="NaN"):
        view.show_link_repulsion(**{**ok, "distances": [np.nan, 0.1]})
    with pytest.raises(InvalidParameterError, match="magnitudes"):
        view.show_link_repulsion(**{**ok, "magnitudes": [-1.0, 0.1]})
    with pytest.raises(InvalidParameterError, match="zero direction"):
        view.show_link_repulsion(**{**ok, "directions": np.zeros((2, 3))})
    with pytest.raises(InvalidParameterError, match="rate_hz"):
        LiveView(robot, zmq_url=view.zmq_url, rate_hz=0.0)
    # a free link (η = +inf) may carry NaN witness points: it is skipped, not an error
    view.show_link_repulsion(
        **{**ok, "distances": [np.inf, 0.1], "witness_link": [[np.nan] * 3, [0, 0, 0]]}
    )


def test_static_html_holds_the_scene(view, robot):
    scripted_run(view, robot)
    html = view.static_html()
    assert "MeshCat.Viewer" in html and len(html) > 100_000


# ------------------------------------------------------------------ in a real browser
@needs_chromium
def test_live_page_in_chromium_shows_robot_arrows_and_cloud(view, robot, tmp_path):
    scripted_run(view, robot)
    view.set_visible("repulsion/links", True)
    png = screenshot(view.url, tmp_path / "live.png", ready_js=meshcat_scene_ready_js(READY))
    counts = _check_scene(_pixels(png))
    # hiding the link-repulsion layer removes the red arrow: the red pixels were the arrow
    view.set_visible("repulsion/links", False)
    hidden = _pixels(
        screenshot(view.url, tmp_path / "hidden.png", ready_js=meshcat_scene_ready_js(READY))
    )
    view.set_visible("repulsion/links", True)
    assert _near(hidden, (255, 0, 0)) < 0.2 * counts["arrow_red"]
    assert _robot_grey(hidden) > 2000


@needs_chromium
def test_saved_static_html_renders_offline_in_chromium(view, robot, tmp_path):
    scripted_run(view, robot)
    page = tmp_path / "scene.html"
    page.write_text(view.static_html())
    png = screenshot(page, tmp_path / "static.png", ready_js=meshcat_scene_ready_js(READY))
    _check_scene(_pixels(png))


# ------------------------------------------------------------------ recordings
def test_recording_keeps_one_frame_per_drawn_update_and_subsamples_clouds(view, robot, tmp_path):
    rec = view.record(max_cloud_points=500, cloud_every=2)
    try:
        scripted_run(view, robot)  # 4 forced frames, each with a 4000+-point cloud
    finally:
        assert view.stop_recording() is rec
    assert len(rec) == 4
    info = rec.save_html(tmp_path / "run.html")
    assert info.frames == 4 and info.clouds == 2 and info.cloud_points == 2 * 500
    html = info.path.read_text()
    assert "MeshCat.Viewer" in html and info.size == info.path.stat().st_size
    assert info.size < 3_000_000, info  # the subsampled clouds keep it small
    with pytest.raises(InvalidParameterError, match="not recording"):
        view.save_html(tmp_path / "none.html")


@needs_chromium
def test_recorded_html_plays_offline_in_chromium(view, robot, tmp_path):
    rec = view.record(max_cloud_points=1500, cloud_every=2)
    try:
        scripted_run(view, robot)
    finally:
        view.stop_recording()
    info = rec.save_html(tmp_path / "run.html")
    ready = meshcat_scene_ready_js(["robot/visuals/torso_0", "repulsion/links/0/shaft", "cloud/0"])
    png = screenshot(info.path, tmp_path / "recording.png", ready_js=ready, settle=1.5)
    img = _pixels(png)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    assert _robot_grey(img) > 2000
    assert _near(img, (255, 0, 0)) > 100  # the contact arrow, coloured by the animation
    assert _near(img, (255, 0, 255)) > 50  # f_r


def test_viewer_overhead_benchmark_reports_both_loops():
    from hrica.viz import measure_viewer_overhead

    r = measure_viewer_overhead(cycles=40, n_points=500)
    for prefix in ("baseline_", "background_", "sync_"):
        for key in ("cycle_median_ms", "cycle_p99_ms", "busy_median_ms", "overruns"):
            assert np.isfinite(r[prefix + key])
    assert r["sync_frames_drawn"] >= 1  # the first update always draws
    # every frame handed to the worker was drawn or merged into a later one
    assert r["background_frames_submitted"] >= 1
    assert (
        r["background_frames_drawn"] + r["background_frames_merged"]
        == r["background_frames_submitted"]
    )
    assert r["baseline_busy_median_ms"] >= 0.2  # the 0.2 ms of dummy work is really done
