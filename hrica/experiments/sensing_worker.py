r"""The operator, the synthetic Kinect and the perception in a separate process.

Against a remote robot the control loop must keep its 500 Hz deadlines: a 30 Hz frame costs
≈ 5 ms of rendering (:class:`WorkerRig`) and ≈ 6 ms of perception, and Coal holds the GIL, so
neither may run in the control process (a thread would still stall the loop past the robot's
20 ms command timeout). The split:

- The control loop writes every measured sample (t, θ) into a shared-memory ring
  (:class:`JointRing`, no pickling, no lock: the row first, then the count).
- The worker process (``spawn`` context) runs the runner's sensing strategy,
  :class:`hrica.runner.KinectSensing` of the experiment's scenario (:func:`worker_sensing`:
  one sensing implementation for local and remote runs). It feeds every new sample to
  ``poll(t, θ)`` in order, so a frame is captured at the first sample at or after each slot
  of the 30 Hz grid k/f_s of the loop's time — the local run's grid — with the operator at
  t, the robot at θ(t) and the joint history up to t; it sends the clusters back
  (:class:`FrameClusters`: point arrays, velocities, capture stamp), not the octrees. Slots
  the worker could not serve (busy with a frame) are skipped, not queued.
- A receiver thread in the control process blocks on the pipe (the GIL is released while
  it waits), so the loop only ever picks up complete frames (:meth:`SensingWorker.latest`).
  The loop builds the :class:`~hrica.obstacles.Obstacle` octrees itself.

**Priority.** The worker must not take the control loop's core: it starts as a normal
process (``SCHED_OTHER``, even when spawned from a real-time thread), ``nice`` steps lower if
asked. When the loop can run in the real-time class it preempts the worker at once on any
core, so the worker may use every core's idle time; otherwise the worker is pinned to the
CPUs of :func:`hrica._realtime.perception_cpus` (all but the control loop's). What was applied
is in :attr:`SensingWorker.scheduling`. On a busy 2-core PC the perception (≈ 38 ms of work
per 33 ms frame) gets what the real-time loop and robot leave: fewer frames, never a late
control cycle.

The worker exits when asked (:meth:`SensingWorker.close`), when its parent dies, or on an
error, which it reports as text; it ignores SIGINT (Ctrl-C is handled by the control process,
which then closes the worker).
"""

from __future__ import annotations

import collections
import multiprocessing as mp
import os
import signal
import threading
import time
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._closing import ClosesOnExit
from ..exceptions import HricaError

__all__ = [
    "FrameClusters",
    "JointRing",
    "SensingWorker",
    "SensingWorkerError",
    "WorkerRig",
    "worker_sensing",
]


_THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


class SensingWorkerError(HricaError, RuntimeError):
    """The sensing worker process failed to start, raised an error, or died."""


class FrameClusters(NamedTuple):
    """The obstacles of one depth frame, as plain arrays (what crosses the process boundary).

    Attributes:
        stamp: Capture time t of the frame, on the control loop's clock [s].
        q: θ(t) the scene was rendered with, shape (n,) [rad].
        points: Points of each cluster, a list of arrays (N_k, 3) [m], base frame.
        velocities: Estimated velocity of each cluster, shape (K, 3) [m/s].
        labels: Tracker label of each cluster (``"cluster 3"``).
        resolution: Octree cell size to build the obstacles with [m].
        render_ms: Time to render the frame [ms].
        process_ms: Time of the perception pipeline [ms].
        picked_up: ``time.perf_counter()`` when the worker took the capturing sample [s].
        sent: ``time.perf_counter()`` when the worker sent the frame [s].
        received: ``time.perf_counter()`` when the control process received it [s].
    """

    stamp: float
    q: NDArray[np.float64]
    points: list[NDArray[np.float64]]
    velocities: NDArray[np.float64]
    labels: list[str]
    resolution: float
    render_ms: float
    process_ms: float
    picked_up: float = float("nan")
    sent: float = float("nan")
    received: float = float("nan")


class JointRing:
    """A single-writer ring of samples (t, θ) in shared memory.

    Layout of the shared ``float64`` array: ``[count, t_0, θ_0…, t_1, θ_1…, …]``; sample
    ``i`` lives in row ``i mod capacity``. :meth:`write` stores the row and then the count,
    so a reader that reads the count first never sees a half-written row (x86-64 keeps the
    order of stores; rows about to be overwritten are not read, see :meth:`read_since`).

    Args:
        raw: The shared array, of ``1 + capacity · (1 + n)`` doubles (``ctx.RawArray('d', …)``).
        n: Number of joints.
        capacity: Rows.
    """

    def __init__(self, raw: Any, n: int, capacity: int) -> None:
        self.raw = raw
        self.n = int(n)
        self.capacity = int(capacity)
        buf = np.frombuffer(raw, dtype=np.float64)
        if buf.size != 1 + self.capacity * (1 + self.n):
            raise SensingWorkerError(
                f"shared ring has {buf.size} doubles, {1 + self.capacity * (1 + self.n)} expected"
            )
        self._count = buf[:1]
        self._rows = buf[1:].reshape(self.capacity, 1 + self.n)

    @classmethod
    def create(cls, ctx: Any, n: int, capacity: int = 1024) -> JointRing:
        """A new zeroed ring in ``ctx``'s shared memory."""
        return cls(ctx.RawArray("d", 1 + int(capacity) * (1 + int(n))), n, capacity)

    @property
    def count(self) -> int:
        """Samples written so far."""
        return int(self._count[0])

    def write(self, t: float, q: ArrayLike) -> None:
        """Append (t [s], θ [rad] of shape (n,))."""
        c = int(self._count[0])
        row = self._rows[c % self.capacity]
        row[0] = t
        row[1:] = q
        self._count[0] = c + 1

    def read_since(self, last: int) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
        """Samples ``last … count-1`` as ``(t (m,), θ (m, n), count)``.

        When the reader fell more than ``capacity - 8`` samples behind, the oldest are
        skipped (the 8 rows next in line to be overwritten are never read).
        """
        c = int(self._count[0])
        first = max(int(last), c - self.capacity + 8, 0)
        if first >= c:
            return np.empty(0), np.empty((0, self.n)), c
        idx = np.arange(first, c) % self.capacity
        rows = self._rows[idx].copy()
        return rows[:, 0], rows[:, 1:], c


class WorkerRig:
    """The synthetic cameras of a remote run, rendering the capsules compiled.

    The same frames as the sensing's :class:`~hrica.scene.SyntheticCameras` (its cameras,
    offsets and noise streams): the robot's capsules at θ and the people's at the capture
    time are cast in one compiled pass (:func:`~._capsule_cast.cast_capsules`, ≈ 1.5 ms
    instead of ≈ 12 ms of numpy) in front of the room, cast once per camera; then the
    Kinect's noise and range gating, as :meth:`~hrica.scene.SyntheticKinect.render` does.

    Args:
        rig: The sensing's :class:`~hrica.scene.SyntheticCameras`.
    """

    def __init__(self, rig: Any) -> None:
        self.kinects, self.offsets = rig.kinects, rig.offsets
        self._rooms: dict[int, tuple[Any, Any]] = {}

    def _room(self, kinect: Any, environment: list[Any]) -> Any:
        from ..scene import raycast

        key = id(kinect)
        env = tuple(environment)
        c = self._rooms.get(key)
        if (
            c is None
            or len(c[0]) != len(env)
            or any(x is not y for x, y in zip(c[0], env, strict=True))
        ):
            c = self._rooms[key] = (env, raycast(kinect.camera, env))
        return c[1]

    def render(self, scene: Any, t: float, q: ArrayLike) -> list[Any]:
        """One :class:`~hrica.scene.SyntheticFrame` per camera, camera k at t + offset_k."""
        from ..scene import HUMAN, ROBOT, SyntheticFrame
        from ._capsule_cast import cast_capsules

        robot = scene.robot_capsules(q)
        qq = scene.state.q.copy() if scene.state is not None else np.zeros(0)
        frames = []
        for k, offset in zip(self.kinects, self.offsets, strict=True):
            caps = robot + [c for person in scene.human_capsules(t + offset) for c in person]
            labels = np.array([ROBOT] * len(robot) + [HUMAN] * (len(caps) - len(robot)))
            rc = cast_capsules(
                k.camera,
                np.array([c.a for c in caps]),
                np.array([c.b for c in caps]),
                np.array([c.radius for c in caps]),
                labels,
                self._room(k, scene.environment),
            )
            z = k.noise.apply(rc.depth, rc.cos_incidence, k.rng)
            z[(z < k.camera.near) | (z > k.camera.far)] = 0.0
            frames.append(SyntheticFrame(z, rc.depth, rc.labels, float(t + offset), qq))
        return frames


def worker_sensing(config: Any, robot: Any) -> Any:
    """The runner's sensing strategy of ``config`` as the worker runs it.

    :class:`hrica.runner.KinectSensing` of the experiment's scenario — the same scene,
    cameras, noise seeds, perception and 30 Hz capture grid as a local run — with no simulated
    latency (the worker's latency is real: it sends each frame as soon as it is processed),
    rendering through a :class:`WorkerRig` (``sensing.rig``).
    """
    from ..runner.profiles import near_radius
    from ..runner.sensing import KinectSensing
    from .run import experiment_scenario

    scenario = experiment_scenario(config, robot).with_(perception_latency_s=0.0)
    sensing = KinectSensing(scenario, config.filter, config.noise, config.resolved_occlusion(),
                            near_radius(config.safety), config.resolved_background(),
                            config.resolved_unseen())  # fmt: skip
    sensing.rig = WorkerRig(sensing.rig)
    return sensing


def _warm_up(config: Any, robot: Any) -> None:
    """One frame through a throwaway copy of the sensing, before the worker reports ready.

    The first frame of a fresh process costs ≈ 1.8 s (lazy initialisation, compiled kernels
    loaded) on the loaded 2-core machine: without this, a short run against a remote robot saw
    its first obstacles after 2.3 s. The copy has its own noise generator, history and
    tracker, so the run's frames are unchanged.
    """
    worker_sensing(config, robot).poll(0.0, robot.q_home)


def _catch_up(sensing: Any, t_newest: float) -> int:
    """Skip the capture slots that a busy worker can no longer serve; return how many.

    Captures stay on the sensor grid k/f_s of the loop's time (the local run's grid): when
    the newest sample is a full period past the next slot, the next slot becomes the last one
    at or before it, so the next frame is at most one period old instead of a backlog.
    """
    skipped = 0
    while sensing.next_capture + sensing.period <= t_newest + 1e-12:
        sensing.next_capture += sensing.period
        skipped += 1
    return skipped


def _worker_main(
    config: Any,
    raw: Any,
    n: int,
    capacity: int,
    conn: Any,
    stop: Any,
    nice: int,
    cpus: Any,
    share: bool = False,
) -> None:
    """Body of the worker process (module level so that ``spawn`` can import it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from .._realtime import reset_to_normal

    scheduling = reset_to_normal(cpus, nice)
    if share:
        from .._realtime import own_cpu_share

        scheduling += ", " + own_cpu_share()
    parent = mp.parent_process()
    try:
        from ..robots.registry import load_robot

        robot = load_robot(config.robot)
        sensing = worker_sensing(config, robot)
        _warm_up(config, robot)
        ring = JointRing(raw, n, capacity)
        resolution = float(sensing.perception.octree_resolution)
        conn.send(("ready", scheduling))
        last = 0
        while not stop.is_set():
            if parent is not None and not parent.is_alive():
                return
            ts, qs, last = ring.read_since(last)
            if not ts.size:
                time.sleep(0.001)
                continue
            _catch_up(sensing, float(ts[-1]))
            for t, q in zip(ts, qs, strict=True):
                w0 = time.perf_counter()
                frames = sensing.poll(float(t), q)  # captures on the first sample ≥ its slot
                if not frames:
                    continue
                total_ms = (time.perf_counter() - w0) * 1e3
                process_ms = sensing.process_s[-1] * 1e3
                for frame in frames:
                    obstacles = frame.obstacles
                    conn.send(
                        (
                            "frame",
                            FrameClusters(
                                stamp=float(frame.stamp),
                                q=np.asarray(q, dtype=float),
                                points=[np.asarray(o.points) for o in obstacles],
                                velocities=np.array([o.velocity for o in obstacles]).reshape(-1, 3),
                                labels=[o.label for o in obstacles],
                                resolution=resolution,
                                render_ms=total_ms - process_ms,
                                process_ms=process_ms,
                                picked_up=w0,
                                sent=time.perf_counter(),
                            ),
                        )
                    )
    except (BrokenPipeError, EOFError):  # the parent went away
        return
    except BaseException as exc:  # reported to the parent, which raises it as its own error
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        except Exception:
            pass
    finally:
        conn.close()


class SensingWorker(ClosesOnExit):
    """The sensing of one experiment run in a child process; a context manager.

    Starts the worker (``spawn``: a fresh interpreter, no forked Robot Raconteur or Coal
    state) and waits until it has built the scene and the perception.

    Args:
        config: The :class:`~hrica.experiments.ExperimentConfig` (human motion, Kinect,
            filter, seed).
        n: Number of joints of the robot.
        capacity: Rows of the joint ring (≥ 2 s at 500 Hz by default).
        start_timeout: Longest wait for the worker to be ready [s].
        nice: Priority decrement of the worker (os.nice; 0: the default priority).
        cpus: CPUs the worker may run on: ``"auto"`` (no pinning when real-time scheduling
            is permitted, else all CPUs but the control loop's,
            :func:`hrica._realtime.perception_cpus`), a set, or None (no pinning).

    Raises:
        SensingWorkerError: the worker failed or did not start within ``start_timeout``.
    """

    def __init__(
        self,
        config: Any,
        n: int,
        *,
        capacity: int = 1024,
        start_timeout: float = 120.0,
        nice: int = 0,
        cpus: str | set[int] | None = "auto",
        own_share: bool = True,
    ) -> None:
        if cpus == "auto":
            from .._realtime import perception_cpus, realtime_permitted

            cpus = None if realtime_permitted() else perception_cpus()
        ctx = mp.get_context("spawn")
        self.ring = JointRing.create(ctx, n, capacity)
        self._conn, send = ctx.Pipe(duplex=False)
        self._stop = ctx.Event()
        self._frames: collections.deque[FrameClusters] = collections.deque(maxlen=8)
        self._error: str | None = None
        self._closing = False
        self.scheduling = ""
        """How the worker runs, e.g. ``"SCHED_OTHER nice 0 on CPUs [0]"``."""
        self._proc = ctx.Process(
            target=_worker_main,
            args=(config, self.ring.raw, n, capacity, send, self._stop, nice, cpus, own_share),
            name="hrica-sensing",
            daemon=True,
        )
        # One BLAS thread in the child: OpenBLAS's spinning helper threads, pinned to the same
        # CPU, starved the perception to 0 frames/s in a measurement (they are created when
        # numpy is imported, before the worker can be told anything).
        added = {k: "1" for k in _THREAD_ENV if k not in os.environ}
        os.environ.update(added)
        try:
            self._proc.start()
        finally:
            for k in added:
                os.environ.pop(k, None)
        self._pid = self._proc.pid
        self._closed = False
        send.close()  # the worker holds the only send end: its exit gives EOF here
        try:
            self._wait_ready(start_timeout)
        except BaseException:
            self.close()
            raise
        self._thread = threading.Thread(target=self._receive, name="hrica-sensing-rx", daemon=True)
        self._thread.start()

    def _wait_ready(self, timeout: float) -> None:
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            if self._conn.poll(0.05):
                try:
                    kind, payload = self._conn.recv()
                except EOFError:
                    break
                if kind == "ready":
                    self.scheduling = str(payload)
                    return
                raise SensingWorkerError(f"the sensing worker failed to start: {payload}")
            if not self._proc.is_alive():
                break
        code = self._proc.exitcode
        raise SensingWorkerError(
            f"the sensing worker did not start within {timeout} s (exit code {code})"
        )

    def _receive(self) -> None:
        while True:
            try:
                kind, payload = self._conn.recv()
            except (EOFError, OSError):
                if not self._closing and self._error is None:
                    self._proc.join(1.0)
                    self._error = f"the sensing worker exited (exit code {self._proc.exitcode})"
                return
            if kind == "frame":
                self._frames.append(payload._replace(received=time.perf_counter()))
            elif kind == "error":
                self._error = f"the sensing worker failed: {payload}"

    @property
    def pid(self) -> int | None:
        """Process id of the worker."""
        return self._pid

    def alive(self) -> bool:
        """The worker process is running."""
        return not self._closed and self._proc.is_alive()

    def push(self, t: float, q: ArrayLike) -> None:
        """Give the worker the sample (t [s], θ [rad]) of this cycle (times must not decrease)."""
        self.ring.write(t, q)

    def latest(self) -> FrameClusters | None:
        """The newest frame received since the last call (older ones are dropped), or None.

        Raises:
            SensingWorkerError: the worker reported an error or died.
        """
        if self._error is not None:
            raise SensingWorkerError(self._error)
        frame = None
        while self._frames:
            frame = self._frames.popleft()
        return frame

    def close(self, timeout: float = 5.0) -> None:
        """Stop the worker and reap it (SIGTERM, then SIGKILL, if it does not stop in time)."""
        if self._closed:
            return
        self._closing = True
        self._stop.set()
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout)
        thread = getattr(self, "_thread", None)
        if thread is not None:
            thread.join(timeout)  # the worker is gone: its end of the pipe is closed, EOF
        self._conn.close()
        self._proc.close()
        self._closed = True
