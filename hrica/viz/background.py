r"""Drawing a :class:`~hrica.viz.LiveView` in a separate process, off the control loop.

A drawn MeshCat frame costs milliseconds in the thread that draws it (numpy meshes, msgpack,
one ZeroMQ round trip per robot visual and per layer), and Coal and numpy hold the GIL, so a
drawing *thread* would still stall a 500 Hz loop. Here the drawing happens in a worker
process that owns its own synchronous ``LiveView`` connected to the same MeshCat server; the
caller only hands frames over.

Protocol (one :class:`multiprocessing.connection.Connection` over a socket pair):

- :meth:`DrawingWorker.submit` copies the frame's arrays and stores it as *the pending
  frame* (under a lock; no I/O, no waiting). A sender thread in the caller's process sends
  the pending frame when the worker has acknowledged the previous one, so at most one frame is
  in flight and the worker always draws the latest data: a frame that is superseded before it
  is sent is dropped, its layers merged into the newer frame (a layer the newer frame leaves
  out, e.g. the cloud between two camera frames, is kept from the older one).
- :meth:`DrawingWorker.call` runs a ``LiveView`` method in the worker and waits for its
  result; it is queued behind the pending frame, so calls and frames keep their order.
- An error raised while drawing a submitted frame is kept and raised by the next
  :meth:`DrawingWorker.submit`, :meth:`~DrawingWorker.call` or :meth:`~DrawingWorker.flush`.

The worker is a plain ``python -m hrica.viz._worker_main`` subprocess (not
``multiprocessing``'s spawn, which re-imports the caller's ``__main__`` script); its loop
lives there, so this module does not import :mod:`~hrica.viz.live_view`. It ignores
SIGINT (Ctrl-C stops the caller, whose ``close()`` stops the worker) and exits when its
connection closes or when its parent process is gone (a watchdog thread: the parent's death
may find the worker blocked in a ZeroMQ round trip to the server, which dies with the parent
too), so it does not outlive its parent even when the parent is killed.
"""

from __future__ import annotations

import atexit
import collections
import dataclasses
import os
import pickle
import socket
import subprocess
import sys
import threading
import traceback
from collections.abc import Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from ..robots.robot import Robot
from .server import ChildProcess, ViewerError

__all__ = ["DrawingWorker", "FrameCounts", "portable_robot"]

_PACKAGE_ROOT = Path(__file__).resolve().parents[2]


class FrameCounts(NamedTuple):
    """Frames handed to a background worker.

    Attributes:
        submitted: Frames handed over by ``update()``.
        drawn: Frames the worker has drawn (each possibly merging several submitted ones).
        merged: Submitted frames superseded before they were sent (their layers merged
            into the next frame).
        failed: Frames whose drawing raised (the error is raised by the next ``update()``).
    """

    submitted: int
    drawn: int
    merged: int
    failed: int


def portable_robot(robot: Robot) -> Robot:
    """A copy of ``robot`` that pickles small: mesh visuals keep their file, not their BVH.

    Pinocchio's MeshCat loader reads a visual whose ``meshPath`` is a ``.dae``/``.obj``/
    ``.stl`` file from that file, so the worker does not need the triangles (the Panda's
    pickle shrinks from 250 MB to 54 kB).
    """
    import coal
    from pinocchio.visualize.meshcat_visualizer import hasMeshFileInfo

    visual = robot.visual_model.copy()
    for go in visual.geometryObjects:
        if isinstance(go.geometry, coal.BVHModelBase) and hasMeshFileInfo(go):
            go.geometry = coal.BVHModelOBBRSS()
    return dataclasses.replace(robot, visual_model=visual)


def _snapshot(x: Any) -> Any:
    """A deep copy of a frame's data that later mutation by the caller cannot change."""
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    if isinstance(x, np.ndarray):
        return x.copy()
    if isinstance(x, pin.SE3):
        return pin.SE3(x)
    if isinstance(x, Mapping):
        return {k: _snapshot(v) for k, v in x.items()}
    if hasattr(x, "radius") and hasattr(x, "a") and hasattr(x, "b"):  # a capsule
        return (_snapshot(x.a), _snapshot(x.b), float(x.radius))
    if isinstance(x, list):
        return [_snapshot(v) for v in x]
    if isinstance(x, tuple):
        return tuple(_snapshot(v) for v in x)
    return np.array(x, copy=True)


def _portable_error(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a :class:`ViewerError` with its text."""
    text = "".join(traceback.format_exception(exc)).rstrip()
    try:
        out = pickle.loads(pickle.dumps(exc))
    except Exception:
        out = ViewerError(f"{type(exc).__name__}: {exc}")
    out.add_note(f"raised in the MeshCat drawing worker:\n{text}")
    return out


class _Reply:
    def __init__(self) -> None:
        self.done = threading.Event()
        self.value: Any = None
        self.error: BaseException | None = None


class DrawingWorker(ChildProcess):
    """The caller's handle on a drawing worker process (see the module docstring).

    Args:
        robot: The robot the worker draws.
        zmq_url: The MeshCat server the worker connects to.
        options: Keyword arguments of the worker's synchronous ``LiveView``.
        timeout: Seconds to wait for the worker to start [s].

    Raises:
        ViewerError: The worker did not start, or failed to create its view (its error
            is chained).
    """

    def __init__(
        self, robot: Robot, zmq_url: str, options: dict[str, Any], *, timeout: float = 60.0
    ) -> None:
        ours, theirs = socket.socketpair()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(_PACKAGE_ROOT), env.get("PYTHONPATH")) if p
        )
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "hrica.viz._worker_main", str(theirs.fileno())],
                pass_fds=[theirs.fileno()],
                env=env,
                stdin=subprocess.DEVNULL,
            )
        finally:
            theirs.close()
        self._conn = Connection(ours.detach())
        self._cond = threading.Condition()
        self._pending: dict[str, Any] | None = None
        self._calls: collections.deque[tuple[str, tuple, dict, _Reply]] = collections.deque()
        self._error: BaseException | None = None
        self._closing = False
        self._dead = False
        self._submitted = self._drawn = self._merged = self._failed = 0
        atexit.register(self.close)
        try:
            self._conn.send((portable_robot(robot), zmq_url, options))
            if not self._conn.poll(timeout):
                raise ViewerError(f"the MeshCat drawing worker did not start within {timeout} s")
            kind, payload = self._conn.recv()
        except (OSError, EOFError) as exc:
            self.close()
            raise ViewerError(f"the MeshCat drawing worker exited while starting: {exc}") from exc
        except ViewerError:
            self.close()
            raise
        if kind != "ready":
            self.close()
            raise ViewerError("the MeshCat drawing worker could not create its view") from payload
        self.info: dict[str, Any] = payload
        """What the worker's view reported: ``url``, ``zmq_url``, ``visual_paths``."""
        self._thread = threading.Thread(target=self._send_loop, name="hrica-viz-sender")
        self._thread.daemon = True
        self._thread.start()

    # ------------------------------------------------------------------ caller side
    @property
    def counts(self) -> FrameCounts:
        """Frames submitted, drawn and merged so far."""
        with self._cond:
            return FrameCounts(self._submitted, self._drawn, self._merged, self._failed)

    def _raise_pending_error(self) -> None:
        with self._cond:
            err, self._error = self._error, None
        if err is not None:
            raise err

    def submit(self, frame: dict[str, Any]) -> None:
        """Hand a frame over (its arrays are copied); never waits for the worker.

        Args:
            frame: Keyword arguments of ``LiveView._draw`` (None values: layer unchanged).

        Raises:
            Exception: The error of an earlier frame that failed to draw.
            ViewerError: The worker has exited or the view is closed.
        """
        self._raise_pending_error()
        if self._dead or self._closing:
            raise ViewerError("the MeshCat drawing worker is not running (view closed?)")
        snap = {k: _snapshot(v) for k, v in frame.items() if v is not None}
        with self._cond:
            self._submitted += 1
            if self._pending is not None:
                self._merged += 1
                self._pending.update(snap)
            else:
                self._pending = snap
            self._cond.notify()

    def call(self, name: str, *args: Any, timeout: float = 60.0, **kwargs: Any) -> Any:
        """Run ``LiveView.<name>(*args, **kwargs)`` in the worker (after the pending frame).

        Raises:
            Exception: What the method raised in the worker, or the error of an earlier frame.
            ViewerError: The worker has exited, or did not answer within ``timeout`` [s].
        """
        self._raise_pending_error()
        if self._dead or self._closing:
            raise ViewerError("the MeshCat drawing worker is not running (view closed?)")
        reply = _Reply()
        with self._cond:
            self._calls.append((name, args, kwargs, reply))
            self._cond.notify()
        if not reply.done.wait(timeout):
            raise ViewerError(f"the MeshCat drawing worker did not answer {name}() in {timeout} s")
        if reply.error is not None:
            raise reply.error
        return reply.value

    def flush(self, timeout: float = 60.0) -> None:
        """Wait until every frame handed over so far is drawn.

        Raises:
            Exception: The error of a frame that failed to draw.
            ViewerError: The worker has exited or did not answer within ``timeout`` [s].
        """
        self.call("_noop", timeout=timeout)
        self._raise_pending_error()

    def close(self, timeout: float = 5.0) -> None:
        """Draw the pending frame, stop the sender thread and the worker (idempotent)."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        thread = getattr(self, "_thread", None)
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
        if self._proc.poll() is None:
            try:
                self._conn.send(("close", None))
            except OSError:
                pass
            self._wait_or_kill(timeout)
        self._conn.close()
        atexit.unregister(self.close)

    # ------------------------------------------------------------------ sender thread
    def _send_loop(self) -> None:
        while True:
            with self._cond:
                while not self._closing and self._pending is None and not self._calls:
                    self._cond.wait()
                reply: _Reply | None = None
                if self._pending is not None:
                    message: tuple[str, Any] = ("frame", self._pending)
                    self._pending = None
                elif self._calls:
                    name, args, kwargs, reply = self._calls.popleft()
                    message = ("call", (name, args, kwargs))
                else:  # closing, nothing left to send
                    return
            try:
                self._conn.send(message)
                kind, payload = self._conn.recv()
            except (OSError, EOFError, pickle.PicklingError, TypeError, AttributeError) as exc:
                broken = isinstance(exc, (OSError, EOFError))
                err = ViewerError(
                    "the MeshCat drawing worker exited"
                    if broken
                    else f"cannot send {message[0]} to the MeshCat drawing worker: {exc}"
                )
                err.__cause__ = exc
                self._finish(reply, None, err, frame=message[0] == "frame")
                if broken:
                    self._fail_all(err)
                    return
                continue
            error = payload if kind == "error" else None
            self._finish(reply, None if error else payload, error, frame=message[0] == "frame")

    def _finish(
        self, reply: _Reply | None, value: Any, error: BaseException | None, *, frame: bool
    ) -> None:
        with self._cond:
            if frame:
                self._drawn += error is None
                if error is not None:
                    self._failed += 1
                    self._error = error
        if reply is not None:
            reply.value, reply.error = value, error
            reply.done.set()

    def _fail_all(self, err: ViewerError) -> None:
        with self._cond:
            self._dead = True
            calls, self._calls = list(self._calls), collections.deque()
            self._pending = None
        for *_, reply in calls:
            reply.error = err
            reply.done.set()
