"""Run ``serve-sim`` in a child process (benchmarks, tests, and experiments on one machine)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

from .._closing import ClosesOnExit
from .errors import RobotConnectionError

_STATS_PREFIX = "hrica serve-sim stats: "  # hrica.rr.cli.STATS_PREFIX (not imported: no RR)

__all__ = ["SimServiceProcess"]

_CHILD = (
    "import argparse, sys\n"
    "sys.path.insert(0, sys.argv.pop(1))\n"  # this hrica, whatever the working directory holds
    "from hrica.rr.cli import add_serve_sim_arguments, serve_sim_main\n"
    "p = argparse.ArgumentParser()\n"
    "add_serve_sim_arguments(p)\n"
    "sys.exit(serve_sim_main(p.parse_args(sys.argv[1:])))\n"
)


class SimServiceProcess(ClosesOnExit):
    """``hrica serve-sim`` in a child Python process; a context manager.

    Waits until the child prints its URL (:attr:`url`). :meth:`kill` sends SIGKILL (a crash as
    far as clients can tell), :meth:`close` SIGTERM (a clean shutdown), after which
    :attr:`stats` holds the service clock's figures (ticks, late ticks, tick-gap histogram).

    Args:
        robot: Robot name to simulate.
        port: TCP port (0: any free port).
        password_file: Password file (authentication required).
        command_timeout: Velocity-command timeout [s].
        start_timeout: Longest wait for the child to serve [s] (120 s: at load 14–16 on the
            2-core machine a start took more than 30 s, failing tests that waited 30 s).
        realtime: Run the robot's threads in the real-time class where the OS permits it
            (``serve-sim`` without ``--no-realtime``; see :mod:`hrica._realtime`).

    Raises:
        RobotConnectionError: the child exited or did not serve within ``start_timeout``.
    """

    def __init__(
        self,
        robot: str = "dia10_left",
        *,
        port: int = 0,
        password_file: str | Path | None = None,
        command_timeout: float = 0.020,
        start_timeout: float = 120.0,
        realtime: bool = True,
    ) -> None:
        args = ["--robot", robot, "--port", str(port), "--command-timeout", str(command_timeout)]
        args.append("--exit-with-parent")
        if not realtime:
            args.append("--no-realtime")
        if password_file is not None:
            args += ["--password-file", str(password_file)]
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])  # the directory holding hrica/
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _CHILD, root, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        line: list[str] = []
        reader = threading.Thread(target=lambda: line.append(self._proc.stdout.readline()))
        reader.daemon = True
        reader.start()
        reader.join(start_timeout)
        if not line or " at rr+tcp://" not in line[0]:
            self._proc.kill()
            _, err = self._proc.communicate(timeout=5)
            raise RobotConnectionError(
                f"serve-sim did not start within {start_timeout} s: {(err or '').strip()}"
            )
        self.url = line[0].split(" at ", 1)[1].split()[0]
        """The service URL, ``rr+tcp://127.0.0.1:PORT/?service=robot``."""
        self.port = int(self.url.split(":")[2].split("/")[0])
        self.stats: dict | None = None
        """The service clock's figures, read when the child exits cleanly (:meth:`close`)."""

    @property
    def pid(self) -> int:
        """Process id of the child."""
        return self._proc.pid

    def alive(self) -> bool:
        """The child is running."""
        return self._proc.poll() is None

    def kill(self) -> None:
        """SIGKILL the child and reap it."""
        if self.alive():
            self._proc.kill()
        self._reap()

    def close(self) -> None:
        """SIGTERM the child (a clean shutdown) and reap it; SIGKILL if it hangs."""
        if self.alive():
            self._proc.terminate()
            try:
                self._reap()
            except subprocess.TimeoutExpired:
                self.kill()
        else:
            self._reap()

    def _reap(self) -> None:
        if self._proc.returncode is not None and self._proc.stdout.closed:
            return
        out, _ = self._proc.communicate(timeout=10)
        for line in (out or "").splitlines():
            if line.startswith(_STATS_PREFIX):
                self.stats = json.loads(line[len(_STATS_PREFIX) :])
