"""A MeshCat server subprocess that listens on loopback unless told otherwise."""

from __future__ import annotations

import atexit
import ipaddress
import select
import subprocess
import sys
import time
from pathlib import Path

from .._closing import ClosesOnExit
from ..exceptions import HricaError, InvalidParameterError

__all__ = ["MeshcatServer", "ViewerError"]

_MAIN = Path(__file__).with_name("_server_main.py")


class ViewerError(HricaError, RuntimeError):
    """The MeshCat server or the browser could not be started or reached."""


class ChildProcess(ClosesOnExit):
    """A process of the viewer (``self._proc``): its id, whether it is alive, its stop."""

    _proc: subprocess.Popen

    @property
    def pid(self) -> int:
        """Process id."""
        return int(self._proc.pid)

    def _wait_or_kill(self, timeout: float) -> None:
        try:
            self._proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()


class MeshcatServer(ChildProcess):
    """The MeshCat ZeroMQ ↔ websocket bridge, run in its own process.

    Unlike ``meshcat.Visualizer()`` (whose web server in meshcat 0.3.2 listens on every
    interface), both the ZeroMQ socket and the web server listen on ``host`` only; the
    default is loopback, any other address is an explicit choice of the caller. The server
    stops with :meth:`close`, at interpreter exit, or when this process dies (it watches a
    pipe from us).

    Args:
        host: IP address to bind (``"127.0.0.1"``; ``"0.0.0.0"`` exposes the viewer to the
            network).
        timeout: Seconds to wait for the server to report its URLs.

    Raises:
        InvalidParameterError: ``host`` is not an IP address.
        ViewerError: The server process exited or did not report its URLs in time.
    """

    def __init__(self, host: str = "127.0.0.1", *, timeout: float = 20.0) -> None:
        try:
            ipaddress.ip_address(host)
        except ValueError as exc:
            raise InvalidParameterError(
                f"host must be an IP address such as '127.0.0.1' (loopback) or '0.0.0.0' "
                f"(all interfaces), got {host!r}"
            ) from exc
        self.host = host
        self._proc = subprocess.Popen(
            [sys.executable, "-u", str(_MAIN), "--host", host],
            stdin=subprocess.PIPE,  # the server exits when this pipe closes (we die)
            stdout=subprocess.PIPE,
            bufsize=0,  # unbuffered, so that select() sees every line
            stderr=subprocess.DEVNULL,  # it logs every websocket open/close: never let it block
            start_new_session=True,
        )
        atexit.register(self.close)
        urls: dict[str, str] = {}
        deadline = time.monotonic() + timeout
        assert self._proc.stdout is not None
        while len(urls) < 2:
            ready, _, _ = select.select([self._proc.stdout], [], [], 0.1)
            line = ""
            if ready:
                line = self._proc.stdout.readline().decode("utf-8", "replace").strip()
            if "=" in line:
                key, _, value = line.partition("=")
                urls[key] = value
            elif self._proc.poll() is not None:
                raise ViewerError(
                    f"the MeshCat server exited with code {self._proc.returncode} before "
                    f"reporting its URLs (is the port range 6000/7000 on {host} usable?)"
                )
            if time.monotonic() > deadline:
                self.close()
                raise ViewerError(f"the MeshCat server did not start within {timeout} s")
        self.zmq_url: str = urls["zmq_url"]
        """ZeroMQ URL the visualizer connects to, e.g. ``tcp://127.0.0.1:6000``."""
        self.web_url: str = urls["web_url"]
        """Page to open in a browser, e.g. ``http://127.0.0.1:7000/static/``."""

    def close(self) -> None:
        """Stop the server process (idempotent)."""
        if self._proc.poll() is None:
            self._proc.terminate()
            self._wait_or_kill(5)
        for pipe in (self._proc.stdin, self._proc.stdout):
            if pipe is not None:
                pipe.close()
        atexit.unregister(self.close)
