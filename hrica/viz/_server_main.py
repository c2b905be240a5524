"""Entry point of the MeshCat server subprocess started by :class:`hrica.viz.MeshcatServer`.

Run as a script (``python _server_main.py --host 127.0.0.1``); it imports only meshcat, so it
starts fast. meshcat 0.3.2's own ``meshcat.servers.zmqserver`` binds its ZeroMQ socket to
127.0.0.1 but calls ``Application.listen(port)`` without an address, so the web server
listens on **all interfaces** (0.0.0.0 and ::, checked with ``ss -ltn``). Here the web server
listens on ``--host`` only.

The server exits when its standard input closes: :class:`hrica.viz.MeshcatServer` keeps the
other end of that pipe, so the server does not outlive the process that started it, even
when that process is killed.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading

import tornado.web
from meshcat.servers import zmqserver


class _BoundApplication(tornado.web.Application):
    """A tornado application whose ``listen`` binds to one address."""

    bind_address = "127.0.0.1"

    def listen(self, port, address=None, **kwargs):  # type: ignore[no-untyped-def, override]
        return super().listen(port, address=address or self.bind_address, **kwargs)


class _BoundBridge(zmqserver.ZMQWebSocketBridge):
    def make_app(self):  # type: ignore[no-untyped-def]
        app = super().make_app()
        bound = _BoundApplication(app.wildcard_router.rules)
        bound.bind_address = self.host
        return bound


def _exit_when_stdin_closes() -> None:
    sys.stdin.buffer.read()  # returns at EOF: the parent closed the pipe or died
    os._exit(0)


def main() -> None:
    """Start the bridge on ``--host`` and print its ZeroMQ and web URLs."""
    parser = argparse.ArgumentParser(description="MeshCat server bound to one address")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--zmq-port", type=int, default=None)
    parser.add_argument("--web-port", type=int, default=None)
    args = parser.parse_args()
    zmq_url = None if args.zmq_port is None else f"tcp://{args.host}:{args.zmq_port}"
    bridge = _BoundBridge(zmq_url=zmq_url, host=args.host, port=args.web_port)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    threading.Thread(target=_exit_when_stdin_closes, daemon=True).start()
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
