"""Serve a :class:`~hrica.rr.SimulatedRobotService` over Robot Raconteur's TCP transport."""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Any

from numpy.typing import ArrayLike

from .._closing import ClosesOnExit
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from .auth import read_password_file
from .backend import ROBOT_TYPE, new_node, register_standard_types, require_robotraconteur
from .errors import RobotConnectionError
from .sim_service import SimulatedRobotService

__all__ = ["DEFAULT_PORT", "SERVICE_NAME", "SimRobotServer"]

DEFAULT_PORT = 58660
"""Default TCP port of ``hrica serve-sim``."""

SERVICE_NAME = "robot"
"""Service name of the simulated robot (the ``?service=robot`` of the URL)."""

_ALL_INTERFACES = ("0.0.0.0", "::", "*")


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class SimRobotServer(ClosesOnExit):
    """A Robot Raconteur node serving the simulated robot; a context manager.

    Security: by default the node listens on loopback only. ``host="0.0.0.0"`` (all
    interfaces; Robot Raconteur's TCP transport cannot bind one specific address) is refused
    unless a ``password_file`` is given, and with a password file every connection must
    authenticate (``requirevaliduser``), also on loopback. See :mod:`hrica.rr` for the set-up.

    Args:
        robot: The robot to simulate.
        port: TCP port (0: any free port; read :attr:`port`).
        host: ``127.0.0.1``/``::1``/``localhost`` (loopback) or ``0.0.0.0`` (all interfaces).
        password_file: Robot Raconteur password file; makes authentication mandatory.
        q0: Initial configuration, shape (n,) [rad] (default ``robot.q_home``).
        dt: Tick period [s].
        command_timeout: Velocity-command timeout [s].
        start: Start the robot's clock now (False: call ``service.start()`` later, e.g. after
            freezing the garbage collector and raising the priority, as ``serve-sim`` does).

    Raises:
        InvalidParameterError: a non-loopback host without a password file, a host that is
            neither loopback nor all-interfaces, a bad port or a malformed password file.
        RobotConnectionError: the port is taken.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        password_file: str | Path | None = None,
        q0: ArrayLike | None = None,
        dt: float = 1.0 / 500.0,
        command_timeout: float = 0.020,
        start: bool = True,
    ) -> None:
        RR = require_robotraconteur()
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise InvalidParameterError(f"port must be an integer in [0, 65535], got {port!r}")
        loopback = _is_loopback(host)
        if not loopback and host not in _ALL_INTERFACES:
            raise InvalidParameterError(
                f"host {host!r}: Robot Raconteur listens on loopback (127.0.0.1, ::1, localhost) "
                "or on all interfaces (0.0.0.0); pick one of these"
            )
        if not loopback and password_file is None:
            raise InvalidParameterError(
                f"listening on {host!r} (all interfaces) requires authentication: give a "
                "password file (see hrica.rr's documentation for how to create one)"
            )
        users = None if password_file is None else read_password_file(password_file)
        self.robot = robot
        self.host = host
        self.loopback = loopback
        self.authenticated = users is not None
        self._node = new_node(f"hrica_sim_{robot.name}")
        try:
            register_standard_types(self._node)
            self._tcp = RR.TcpTransport(self._node)
            try:
                self._tcp.StartServer(port, loopback)
            except Exception as exc:  # Robot Raconteur raises a bare Exception here
                raise RobotConnectionError(
                    f"cannot listen on TCP port {port}: {exc} (another service on it, or a "
                    "killed one whose connections linger in TIME_WAIT for about a minute: "
                    "use another --port, or 0 for any free port)"
                ) from exc
            self._node.RegisterTransport(self._tcp)
            self.service = SimulatedRobotService(
                robot, self._node, q0=q0, dt=dt, command_timeout=command_timeout
            )
            if users is None:
                self._node.RegisterService(SERVICE_NAME, ROBOT_TYPE, self.service)
            else:
                auth = RR.PasswordFileUserAuthenticator(users)
                policy = RR.ServiceSecurityPolicy(auth, {"requirevaliduser": "true"})
                self._node.RegisterService(SERVICE_NAME, ROBOT_TYPE, self.service, policy)
        except Exception:
            self._node.Shutdown()
            raise
        self.port = int(self._tcp.GetListenPort())
        if start:
            self.service.start()

    @property
    def url(self) -> str:
        """The loopback connection URL, ``rr+tcp://127.0.0.1:PORT/?service=robot``."""
        return f"rr+tcp://127.0.0.1:{self.port}/?service={SERVICE_NAME}"

    @property
    def node(self) -> Any:
        """The serving ``RobotRaconteurNode``."""
        return self._node

    def close(self) -> None:
        """Stop the clock and shut the node down (clients see the connection close)."""
        self.service.close()
        self._node.Shutdown()
