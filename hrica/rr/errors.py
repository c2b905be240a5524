"""Errors of the Robot Raconteur seam, all subclasses of :class:`hrica.HricaError`.

This module never imports Robot Raconteur, so it can be imported (and its errors caught)
on a machine without the ``rr`` extra.
"""

from __future__ import annotations

from ..exceptions import HricaError

__all__ = [
    "MissingDependencyError",
    "RemoteRobotError",
    "RobotAuthenticationError",
    "RobotConnectionError",
    "RobotFaultError",
    "RobotMismatchError",
    "ServiceLostError",
]

PIP_INSTALL = "pip install 'robotraconteur>=1.2' 'robotraconteurcompanion>=0.4'"


class MissingDependencyError(HricaError, ImportError):
    """An optional package that this part of hrica needs is not installed."""


class RemoteRobotError(HricaError, RuntimeError):
    """Root of the errors raised while talking to a robot over Robot Raconteur."""


class RobotConnectionError(RemoteRobotError, ConnectionError):
    """The robot service could not be reached (wrong URL, no service listening, ...)."""


class RobotAuthenticationError(RobotConnectionError):
    """The robot service refused the credentials (or their absence)."""


class ServiceLostError(RobotConnectionError):
    """A connected robot service stopped answering: killed, network cut, or its clock stalled.

    The client does not reconnect by itself; call :meth:`hrica.rr.RemoteRobot.reconnect`.

    Attributes:
        longest_gap_s: The longest time without a new robot state before the loss [s]
            (NaN when raised without one).
    """

    longest_gap_s: float = float("nan")


class RobotMismatchError(RemoteRobotError, ValueError):
    """The remote robot's ``robot_info`` does not match the loaded model (names or limits)."""


class RobotFaultError(RemoteRobotError):
    """The remote robot left velocity-command mode or reports an error (e.g. a refused command)."""
