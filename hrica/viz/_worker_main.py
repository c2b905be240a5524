"""The drawing worker started by :class:`hrica.viz.background.DrawingWorker`.

Run as ``python -m hrica.viz._worker_main FD`` with FD the worker's end of a socket pair; it
owns a synchronous :class:`~hrica.viz.LiveView` and draws what the caller hands over (the
protocol is in :mod:`hrica.viz.background`).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from multiprocessing.connection import Connection

from hrica.viz.background import _portable_error
from hrica.viz.live_view import LiveView

__all__ = ["serve"]


def _exit_with_parent(parent: int, period: float = 0.25) -> None:
    while os.getppid() == parent:
        time.sleep(period)
    os._exit(0)  # reparented: the caller died without closing us


def serve(fd: int) -> None:
    """The worker's main loop: build the view, then draw frames and run calls until closed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    conn = Connection(fd)
    try:
        robot, zmq_url, options = conn.recv()
        view = LiveView(robot, zmq_url=zmq_url, background=False, **options)
    except EOFError:
        return
    except Exception as exc:
        conn.send(("error", _portable_error(exc)))
        return
    try:
        conn.send(
            ("ready", {"url": view.url, "zmq_url": view.zmq_url, "visual_paths": view.visual_paths})
        )
        while True:
            try:
                kind, payload = conn.recv()
            except (EOFError, OSError):
                return  # the caller is gone
            if kind == "close":
                return
            try:
                if kind == "frame":
                    view._draw(**payload)
                    out = None
                else:
                    name, args, kwargs = payload
                    out = None if name == "_noop" else getattr(view, name)(*args, **kwargs)
                conn.send(("ok", out))
            except (EOFError, OSError, BrokenPipeError):
                return
            except Exception as exc:
                conn.send(("error", _portable_error(exc)))
    finally:
        view.close()
        conn.close()


if __name__ == "__main__":
    serve(int(sys.argv[1]))
