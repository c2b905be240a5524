"""The import probe for Robot Raconteur and the standard service definitions.

Robot Raconteur is an optional dependency (the ``rr`` extra). :func:`require_robotraconteur`
imports it and the companion package, or raises :class:`~hrica.rr.MissingDependencyError`
with the exact ``pip install`` that fixes it.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

from .errors import PIP_INSTALL, MissingDependencyError

__all__ = [
    "ROBOT_SERVICE",
    "ROBOT_TYPE",
    "new_node",
    "register_standard_types",
    "require_robotraconteur",
]

ROBOT_SERVICE = "com.robotraconteur.robotics.robot"
"""The standard robot service definition of the companion package."""

ROBOT_TYPE = f"{ROBOT_SERVICE}.Robot"
"""The standard robot object type every Robot Raconteur robot driver implements."""


def require_robotraconteur() -> ModuleType:
    """Return the ``RobotRaconteur`` module, checking the companion definitions are present too.

    Raises:
        MissingDependencyError: ``robotraconteur`` or ``robotraconteurcompanion`` is missing.
    """
    try:
        import RobotRaconteur as RR
    except ImportError as exc:
        raise MissingDependencyError(
            f"hrica.rr needs Robot Raconteur, which is not installed: {PIP_INSTALL}"
        ) from exc
    try:
        import RobotRaconteurCompanion.StdRobDef  # noqa: F401
    except ImportError as exc:
        raise MissingDependencyError(
            "hrica.rr needs the standard Robot Raconteur service definitions "
            f"(robotraconteurcompanion), which are not installed: {PIP_INSTALL}"
        ) from exc
    return RR


def register_standard_types(node: Any) -> None:
    """Register the companion's standard service types (``com.robotraconteur.*``) on ``node``."""
    from RobotRaconteurCompanion.StdRobDef import RegisterStdRobDefServiceTypes

    RegisterStdRobDefServiceTypes(node)


def new_node(name: str | None = None) -> Any:
    """A fresh, private ``RobotRaconteurNode`` (not the process-wide ``RRN`` singleton).

    A private node has no local (Unix-socket) transport, no discovery announcements and writes
    nothing to the filesystem; callers add the TCP transport they need and ``Shutdown()`` it.
    """
    RR = require_robotraconteur()
    node = RR.RobotRaconteurNode()
    if name is not None:
        node.SetNodeName(name)
    node.Init()
    return node
