"""Input checks shared by the public functions (internal)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .exceptions import ArgumentTypeError, ConfigurationError, InvalidParameterError


def as_vector(
    x: ArrayLike, size: int | None, name: str, error: type[Exception] = ConfigurationError
) -> NDArray[np.float64]:
    """Return ``x`` as a finite float64 vector of ``size`` entries, or raise ``error``.

    An (size,) float64 array is returned as it is once one dot product shows it finite (the
    hot paths pass such arrays every cycle; an overflow of xᵀx takes the full check)."""
    if type(x) is np.ndarray and x.shape == (size,) and x.dtype == np.float64:
        if math.isfinite(float(x @ x)):
            return x
    try:
        v = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a numeric vector, got {x!r}") from exc
    if v.ndim != 1:
        v = v.reshape(-1) if v.size == (size or v.size) and v.ndim == 2 and 1 in v.shape else v
    if v.ndim != 1:
        raise error(f"{name} must be a vector of shape ({size},), got shape {v.shape}")
    if size is not None and v.shape[0] != size:
        raise error(f"{name} must have {size} entries, got {v.shape[0]}")
    if not np.all(np.isfinite(v)):
        bad = np.flatnonzero(~np.isfinite(v)).tolist()
        raise error(f"{name} has non-finite entries at indices {bad}: {v.tolist()}")
    return v


def as_points(
    x: ArrayLike,
    name: str,
    rows: int | None = None,
    *,
    empty: bool = True,
    error: type[Exception] = InvalidParameterError,
) -> NDArray[np.float64]:
    """``x`` as a finite float64 (N, 3) array of points [m] (one point (3,) as one row when
    ``rows`` is None or 1), with ``rows`` rows if given and at least one unless ``empty``."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be a numeric (N, 3) array, got {x!r}") from exc
    if a.ndim == 1 and a.shape == (3,) and rows in (None, 1):
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3 or (not empty and len(a) == 0):
        kind = "an (N, 3)" if empty else "a non-empty (N, 3)"
        raise error(f"{name} must be {kind} array, got shape {a.shape}")
    if rows is not None and a.shape[0] != rows:
        raise error(f"{name} must have {rows} rows, got {a.shape[0]}")
    if not np.isfinite(a).all():
        raise error(f"{name} has non-finite entries (NaN or inf)")
    return a


def positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float if it is finite and > 0 (>= 0 with ``allow_zero``)."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidParameterError(f"{name} must be finite and {bound}, got {value!r}")
    return v


def positive_int(value: object, name: str) -> int:
    """Return ``value`` as an int if it is a whole number ≥ 1 (not a bool)."""
    try:
        ok = not isinstance(value, bool) and int(value) == value and value >= 1  # type: ignore
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InvalidParameterError(f"{name} must be a positive integer, got {value!r}")
    return int(value)  # type: ignore[call-overload]


_STEP_TYPES: tuple[type, type, type] | None = None


def _step_types() -> tuple[type, type, type]:
    """(RobotState, ReferenceSample, Robot), imported on first use (no import cycle)."""
    global _STEP_TYPES
    if _STEP_TYPES is None:
        from .references.sample import ReferenceSample
        from .robots.robot import Robot
        from .state import RobotState

        _STEP_TYPES = (RobotState, ReferenceSample, Robot)
    return _STEP_TYPES


def check_step_arguments(robot: object, state: object, reference: object) -> None:
    """Refuse a controller step's ``state`` and ``reference`` unless they are a
    :class:`~hrica.RobotState` of the controller's robot and a
    :class:`~hrica.references.ReferenceSample`, saying what to pass instead.

    Costs two type tests when the arguments are right (it runs every control cycle).

    Raises:
        ArgumentTypeError: a ``Robot``, an array or anything else as ``state``; a reference
            object (``ConstantPose``, ``WaypointPath``) or anything else as ``reference``.
        InvalidParameterError: a state of another robot.
    """
    RobotState, ReferenceSample, Robot = _STEP_TYPES or _step_types()
    if type(state) is not RobotState and not isinstance(state, RobotState):
        if isinstance(state, Robot):
            hint = "a Robot; make its state once with hrica.RobotState(robot)"
        elif isinstance(state, np.ndarray | list | tuple):
            hint = "a configuration; keep a hrica.RobotState and call state.update(q) first"
        else:
            hint = f"{type(state).__name__}"
        raise ArgumentTypeError(
            f"state must be a hrica.RobotState (updated with state.update(q) each cycle), "
            f"got {hint}"
        )
    if state.robot is not robot and (
        state.robot.name != robot.name or state.robot.nq != robot.nq  # type: ignore[attr-defined]
    ):
        raise InvalidParameterError(
            f"state is of robot {state.robot.name!r} (n = {state.robot.nq}), the controller "
            f"of robot {robot.name!r} (n = {robot.nq}); make the state with "  # type: ignore[attr-defined]
            f"hrica.RobotState(controller.robot)"
        )
    if type(reference) is not ReferenceSample and not isinstance(reference, ReferenceSample):
        if hasattr(reference, "sample"):
            hint = (
                f"the {type(reference).__name__} itself; pass its value at time t, "
                f"reference.sample(t)"
            )
        else:
            hint = (
                f"{type(reference).__name__}; build one with "
                f"ReferenceSample(p_d, pdot_d, q_d, omega_d) or reference.sample(t)"
            )
        raise ArgumentTypeError(
            f"reference must be a hrica.references.ReferenceSample (the desired pose at one "
            f"instant), got {hint}"
        )


def check_avoidance_step(
    robot: object, state: object, reference: object, obstacles: object
) -> list:
    """:func:`check_step_arguments` plus the per-cycle obstacle re-check
    (:func:`hrica.obstacle_checks.recheck_obstacles`); returns the obstacles as a list.

    Raises:
        ArgumentTypeError, InvalidParameterError: see :func:`check_step_arguments`.
        InvalidObstacleError: an entry that is not an obstacle, or one no longer measurable.
    """
    check_step_arguments(robot, state, reference)
    if isinstance(obstacles, str | bytes) or not hasattr(obstacles, "__iter__"):
        raise ArgumentTypeError(
            f"obstacles must be a sequence of hrica.obstacles.Obstacle (may be empty), "
            f"got {type(obstacles).__name__}"
        )
    from .obstacle_checks import recheck_obstacles

    return recheck_obstacles(obstacles)  # type: ignore[arg-type]


def require_robot(robot: object, where: str) -> None:
    """Refuse anything but a :class:`~hrica.Robot` (a robot *name* gets the call to make).

    Raises:
        ArgumentTypeError: ``robot`` is not a ``Robot``.
    """
    Robot = (_STEP_TYPES or _step_types())[2]
    if not isinstance(robot, Robot):
        name = repr(robot) if isinstance(robot, str) else "name"
        hint = f"hrica.load_robot({name})"
        raise ArgumentTypeError(
            f"{where} takes a hrica.Robot, got {type(robot).__name__} {robot!r}; load it with "
            f"{hint}"
        )


def at_least_one_period(duration: float, rate: float, name: str = "duration") -> int:
    """The number of cycles ``round(duration · rate)`` of a run, if it is finite and ≥ 1.

    Raises:
        InvalidParameterError: a non-finite duration, or one shorter than one period.
    """
    d, r = float(duration), float(rate)
    if not (math.isfinite(d) and math.isfinite(r) and d > 0 and r > 0):
        raise InvalidParameterError(
            f"{name} must be a finite time > 0 [s] at a finite rate > 0 [Hz], got {duration!r} "
            f"at {rate!r} Hz"
        )
    cycles = round(d * r)
    if cycles < 1:
        raise InvalidParameterError(
            f"{name} {duration!r} s is shorter than one control period ({1 / r:g} s at {r:g} Hz)"
            f"; give at least {1 / r:g} s"
        )
    return cycles


def check_perception_arguments(robot: object, camera: object) -> None:
    """A :class:`~hrica.Robot` and a :class:`~hrica.perception.DepthCamera` for
    :class:`~hrica.perception.Perception`, or an error that says how to make them.

    Raises:
        ArgumentTypeError: either is of another kind (a robot name, a camera name).
    """
    require_robot(robot, "Perception")
    from .perception.camera import DepthCamera

    if not isinstance(camera, DepthCamera):
        raise ArgumentTypeError(
            f"Perception takes a hrica.perception.DepthCamera, got {type(camera).__name__} "
            f"{camera!r}; e.g. DepthCamera.kinect_v1('320x240')"
        )
