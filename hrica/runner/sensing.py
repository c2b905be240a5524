r"""Sensing strategies of :func:`hrica.runner.run`: where the controller's obstacles come from.

A strategy implements :class:`Sensing`: every control cycle the runner calls
``poll(t, q)`` with the time t [s] and the true θ(t) [rad], shape (n,), and gets back the
frames whose obstacles have *become available* at t (oldest first; usually none). A frame
captured at t_c becomes available at t_c + latency. Simulated strategies capture on the
sensor clock k/f_s of simulated time (never the wall clock), so a run is reproducible.

* :class:`CapsuleSensing` — the people's ground-truth body capsules as obstacles
  (``Obstacle.from_shape(coal.Capsule)``): the timing of the real pipeline without rendering.
* :class:`KinectSensing` — the synthetic Kinect renders the scene (people, fixtures, the robot
  at θ(t_c)) and the perception pipeline turns the depth image into obstacles.
* a recorded bag or a live camera implements the same two methods.

Faults of the scenario's :class:`~hrica.safety.faults.FaultPlan` that concern sensing are
applied here: ``stale`` (no capture), ``frozen`` (the previous image again), ``invalid``
(30 % NaN pixels), ``phantom`` and ``coal`` (applied by the runner to the frame's obstacles).
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple, Protocol, runtime_checkable

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..geometry import capsule_distances
from ..obstacles import Obstacle
from ..safety.faults import INVALID_FRACTION, FaultPlan
from ..scenarios.scenario import Scenario

__all__ = [
    "BACKGROUND_FRAMES",
    "CapsuleSensing",
    "Frame",
    "KinectSensing",
    "Sensing",
    "capsule_obstacle",
]


#: K, the start-up frames a simulated camera's static background is learned from (1/3 s).
BACKGROUND_FRAMES = 10


class Frame(NamedTuple):
    """One sensor frame as it becomes available to the controller.

    Attributes:
        stamp: Capture time [s].
        obstacles: The obstacles it yields.
        digest: Fingerprint of the raw data (the watchdog's frozen-frame check), or None.
        n_pixels, n_invalid, n_blank, n_out_of_range: Pixel counts (0 when not an image).
        result: The perception result (:class:`~hrica.perception.PerceptionResult`) or None.
    """

    stamp: float
    obstacles: list[Obstacle]
    digest: bytes | None = None
    n_pixels: int = 0
    n_invalid: int = 0
    n_blank: int = 0
    result: Any = None
    n_out_of_range: int = 0


@runtime_checkable
class Sensing(Protocol):
    """A sensing strategy (see the module docstring).

    ``poll`` is the whole contract; ``idle(t)`` (work in a real-time cycle's slack after the
    command is sent), ``metrics()`` (extra JSON metrics) and ``close()`` are optional.
    """

    def poll(self, t: float, q: NDArray[np.float64]) -> list[Frame]: ...


def capsule_obstacle(
    a: np.ndarray, b: np.ndarray, radius: float, velocity: np.ndarray | None = None, label=""
) -> Obstacle:
    """A person's body capsule a–b of ``radius`` as a known obstacle (Coal's capsule axis is
    local z), declared human (the SSM applies v_h, C and Z_d to it)."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.column_stack((x, np.cross(z, x), z))
    M = pin.SE3(R, (a + b) / 2)
    return Obstacle.from_shape(
        coal.Capsule(radius, length), M, velocity=velocity, label=label, human=True
    )


class _Clocked:
    """Capture every 1/f_s of simulated time; deliver each frame ``latency`` later."""

    def __init__(self, scenario: Scenario) -> None:
        self.period = 1.0 / scenario.sensor_rate_hz
        self.latency = scenario.perception_latency_s
        self.faults: FaultPlan = scenario.faults
        self.next_capture = 0.0
        self.pending: list[tuple[float, Frame]] = []
        self.process_s: list[float] = []

    def capture(self, t: float, q: NDArray[np.float64]) -> Frame:
        raise NotImplementedError

    def poll(self, t: float, q: NDArray[np.float64]) -> list[Frame]:
        if t + 1e-12 >= self.next_capture:
            self.next_capture += self.period
            if not self.faults.active("stale", t):
                self.pending.append((t + self.latency, self.capture(t, q)))
        out = []
        while self.pending and self.pending[0][0] <= t + 1e-12:
            out.append(self.pending.pop(0)[1])
        return out

    def metrics(self) -> dict[str, float | int]:
        return {}


class CapsuleSensing(_Clocked):
    """The people's ground-truth capsules near the robot, as obstacles (no rendering).

    Only capsules within η_lim + 0.15 m of the robot's capsules at capture are kept (both move
    less than 0.15 m in a frame plus the latency). Each frame carries a digest that changes
    from frame to frame (a real image is never bit-identical to the previous one), repeated
    under a ``frozen`` fault; an ``invalid`` fault reports 30 % of 320 × 240 pixels invalid.
    """

    def __init__(self, scenario: Scenario, eta_lim: float = 0.6) -> None:
        super().__init__(scenario)
        from ..state import RobotState

        self.people = scenario.people
        self.state = RobotState(scenario.robot)
        self.keep = eta_lim + 0.15
        self._last_digest: bytes | None = None
        self._noise = np.random.default_rng(0)

    def capture(self, t: float, q: NDArray[np.float64]) -> Frame:
        self.state.update(q)
        caps = self.state.capsules()
        ra = np.array([c.a for c in caps])[:, None]
        rb = np.array([c.b for c in caps])[:, None]
        rr = np.array([c.radius for c in caps])[:, None]
        obstacles, parts = [], []
        for i, person in enumerate(self.people):
            ha, hb = person.model.segments(person.pose(t))
            hr = person.model.radii
            d = capsule_distances(ra, rb, rr, ha[None], hb[None], hr[None])
            near = np.flatnonzero(d.min(axis=0) < self.keep)
            v = person.centre_velocity(t)
            label = "human" if len(self.people) == 1 else f"human{i}"
            obstacles += [capsule_obstacle(ha[k], hb[k], float(hr[k]), v, f"{label} {k}")
                          for k in near]  # fmt: skip
            parts += [ha.ravel(), hb.ravel()]
        raw = np.concatenate([*parts, self._noise.normal(size=4)])
        digest = _fingerprint(raw)
        if self.faults.active("frozen", t) and self._last_digest is not None:
            digest = self._last_digest  # the stuck driver repeats the last data
        self._last_digest = digest
        n = 320 * 240
        n_invalid = int(INVALID_FRACTION * n) if self.faults.active("invalid", t) else 0
        return Frame(t, obstacles, digest, n, n_invalid, 0)


class KinectSensing(_Clocked):
    """The synthetic Kinect v1 and the perception pipeline (the paper's §III–IV).

    Every camera of the scenario renders its frame (camera k's noise seeded with
    ``scenario.seed + k``, all captured at the sensor clock's time) and the pipeline fuses them
    (:meth:`~hrica.perception.Perception.process_views`); faults hit every camera's frame.

    Args:
        scenario: People, fixtures and the cameras; ``scenario.seed`` seeds the noise.
        filter: Robot-body filter (``spheres``, ``capsules``, ``cylinders``, ``exact``).
        noise: Kinect v1 depth noise on or off.
        occlusion: The shadow behind every point is occupied (off: the paper's perception).
        near_radius: The clusters' velocities are those of their near parts within this
            radius [m] (:class:`~hrica.perception.Perception`; None: the paper's centroids).
        background: Learn each camera's static :class:`~hrica.perception.Background` at the
            first capture, from :data:`BACKGROUND_FRAMES` frames of the scene without its
            people rendered through the same sensor (own noise stream, seed + 7919), the
            robot's pixels found by the body filter at θ of that time (off: the paper's).
        unseen: What no camera sees is ``"free"`` (the paper's) or ``"occupied"``; either
            way the metrics report its coverage (:class:`~hrica.perception.UnseenCoverage`).
    """

    def __init__(
        self,
        scenario: Scenario,
        filter: str = "exact",
        noise: bool = True,
        occlusion: bool = False,
        near_radius: float | None = None,
        background: bool = False,
        unseen: str = "free",
    ) -> None:
        super().__init__(scenario)
        from ..perception.joint_history import JointHistory
        from ..perception.pipeline import Perception
        from ..scene import KinectNoise, Scene, SyntheticCameras

        robot = scenario.robot
        cameras = list(scenario.cameras) or [scenario.camera()]
        self.scene = Scene(robot, scenario.fixtures, scenario.people)
        self.rig = SyntheticCameras(
            cameras, KinectNoise() if noise else KinectNoise.off(), seed=scenario.seed
        )
        self.kinect = self.rig.kinects[0]
        self.perception = Perception(
            robot, cameras, method=filter, occlusion=occlusion, near_radius=near_radius,
            unseen=unseen,
        )  # fmt: skip
        self.history = JointHistory(robot.nq, capacity=512)
        self.rng = np.random.default_rng(scenario.seed + 1)
        self.learn_background = background
        if background:  # the empty cell through the same sensor, its own noise
            self.empty = Scene(robot, scenario.fixtures, ())
            self.empty_rig = SyntheticCameras(
                cameras, KinectNoise() if noise else KinectNoise.off(), seed=scenario.seed + 7919
            )
        self._last: list[np.ndarray] | None = None
        from ..perception.coverage import UnseenCoverage

        self.coverage = UnseenCoverage(self.perception, scenario.q0)  # warns at start-up

    def poll(self, t: float, q: NDArray[np.float64]) -> list[Frame]:
        self.history.append(t, q)
        return super().poll(t, q)

    def _learn_background(self, t: float, q: NDArray[np.float64]) -> None:
        from ..perception import Background

        p, self.learn_background = self.perception, False
        frames = [self.empty_rig.render(self.empty, t, q) for _ in range(BACKGROUND_FRAMES)]
        depths = [[f[k].depth for f in frames] for k in range(len(p.cameras))]
        p.background = tuple(
            Background.learn(cam, d, p.body, q) for cam, d in zip(p.cameras, depths, strict=True)
        )

    def capture(self, t: float, q: NDArray[np.float64]) -> Frame:
        if self.learn_background:  # at start-up: the cell is empty
            self._learn_background(t, q)
        self.coverage.record(q)
        frames = self.rig.render(self.scene, t, q)
        depths = [f.depth for f in frames]
        if self.faults.active("frozen", t) and self._last is not None:
            depths = self._last
        elif self.faults.active("invalid", t):
            depths = [d.copy() for d in depths]
            for d in depths:
                d[self.rng.uniform(size=d.shape) < INVALID_FRACTION] = np.nan
        self._last = depths
        digest = _fingerprint(depths[0] if len(depths) == 1 else np.concatenate(depths))
        t0 = time.perf_counter()
        views = [(d, f.stamp) for d, f in zip(depths, frames, strict=True)]
        res = self.perception.process_views(views, self.history)
        self.process_s.append(time.perf_counter() - t0)
        return Frame(
            frames[0].stamp, list(res.obstacles), digest, sum(d.size for d in depths),
            res.n_invalid, res.n_no_measurement, res, res.n_out_of_range,
        )  # fmt: skip

    def metrics(self) -> dict[str, float | int]:
        ft = np.array(self.process_s)
        return {
            "perception_frames": len(ft),
            "perception_time_median_ms": float(np.median(ft) * 1e3) if ft.size else float("nan"),
            **self.coverage.metrics(),
        }


def _fingerprint(a: np.ndarray) -> bytes:
    from ..safety import PerceptionWatchdog

    return PerceptionWatchdog.fingerprint(a)
