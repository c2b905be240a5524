"""The exception hierarchy of hrica: one root, :class:`HricaError`.

Every error raised on bad user input, or wrapped around a failure of Pinocchio or Coal,
derives from :class:`HricaError`, so ``except hrica.HricaError`` catches all of them.
Subclasses also derive from the closest built-in (``ValueError``, ``KeyError``, ...),
so code written against the standard library keeps working.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "ArgumentTypeError",
    "ConfigurationError",
    "DepthFrameError",
    "HricaError",
    "HricaWarning",
    "InvalidFrameError",
    "InvalidObstacleError",
    "InvalidParameterError",
    "InvalidReferenceError",
    "ModelLoadError",
    "UnknownRobotError",
]


class HricaError(Exception):
    """Root of every error raised by hrica."""


class HricaWarning(UserWarning):
    """Root of every warning hrica gives: worth knowing, the run goes on. The ``hrica``
    command prints them as one line, ``hrica: warning: …``."""


class UnknownRobotError(HricaError, KeyError):
    """A robot name that :func:`hrica.load_robot` does not know.

    Attributes:
        name: The name asked for.
        available: The valid names.
    """

    def __init__(self, name: str, available: Iterable[str]) -> None:
        self.name = name
        self.available = sorted(available)
        super().__init__(f"unknown robot {name!r}; available robots: {', '.join(self.available)}")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class InvalidFrameError(HricaError, KeyError):
    """A frame name that the robot model does not have.

    Attributes:
        frame: The name asked for.
        available: The frame names of the model.
    """

    def __init__(self, frame: str, available: Iterable[str], robot: str = "") -> None:
        self.frame = frame
        self.available = list(available)
        where = f" of robot {robot!r}" if robot else ""
        super().__init__(
            f"frame {frame!r} is not a frame{where}; valid frames: {', '.join(self.available)}"
        )

    def __str__(self) -> str:
        return str(self.args[0])


class ModelLoadError(HricaError, RuntimeError):
    """A URDF/SRDF that fails to parse, misses meshes, or cannot be located."""


class ConfigurationError(HricaError, ValueError):
    """A joint configuration or velocity of the wrong size, or with non-finite values."""


class InvalidParameterError(HricaError, ValueError):
    """A gain, limit, range or other parameter outside its valid domain."""


class InvalidReferenceError(HricaError, ValueError):
    """A reference pose or velocity with non-finite values or an invalid quaternion."""


class DepthFrameError(HricaError, ValueError):
    """A depth frame of the wrong shape, dtype or depth scale."""


class InvalidObstacleError(InvalidParameterError):
    """An obstacle that cannot be measured: a non-finite placement, a size that is not finite
    and > 0, an unknown geometry kind, or an octree without occupied cells.

    Raised at construction and again where obstacles enter the controller (a shape mutated
    after construction cannot vanish from the distance computation silently).
    """


class ArgumentTypeError(HricaError, TypeError):
    """An argument of the wrong kind (a ``Robot`` where a ``RobotState`` belongs, a reference
    object where its sample at time t belongs, ...); the message says what to pass."""
