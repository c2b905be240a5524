r"""The controller's side: any robot implementing ``com.robotraconteur.robotics.robot.Robot``.

The client of the paper's set-up: the controller PC reads the measured θ from the robot's
``robot_state`` wire and writes u of eq 1 to its ``velocity_command`` wire, every cycle.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._closing import ClosesOnExit
from .._validation import as_vector, positive
from ..robots.robot import Robot
from .backend import ROBOT_SERVICE, new_node, require_robotraconteur
from .errors import (
    RemoteRobotError,
    RobotAuthenticationError,
    RobotConnectionError,
    RobotFaultError,
    RobotMismatchError,
    ServiceLostError,
)
from .gaps import GapHistogram
from .wire import LatestValueWire

__all__ = ["RemoteRobot", "RemoteState"]

_STATE_FIELDS = ("ts", "seqno", "command_mode", "robot_state_flags", "joint_position",
                 "joint_velocity", "joint_velocity_command")  # fmt: skip
"""The ``RobotState`` members the client reads (:meth:`LatestValueWire.latest_fields`)."""


def _number(x: Any) -> int:
    return int(np.ravel(x)[0])


class RemoteState(NamedTuple):
    """One ``robot_state`` sample of the remote robot.

    Attributes:
        q: Measured joint positions θ, shape (n,) [rad].
        qdot: Measured joint velocities θ̇, shape (n,) [rad/s].
        seqno: The robot's state sequence number (increases by one per robot tick).
        stamp: The robot's clock at this state [s] (``ts`` of the state).
        age_s: Time since this client first read this ``seqno`` [s]: 0 for a new state, and
            growing while the robot's states are late (see :func:`hrica.rr.run_remote_loop`).
    """

    q: NDArray[np.float64]
    qdot: NDArray[np.float64]
    seqno: int
    stamp: float
    age_s: float = 0.0


class RemoteRobot(ClosesOnExit):
    """A velocity-controlled robot reached through Robot Raconteur; a context manager.

    On construction it connects to ``url``, reads ``robot_info`` and checks it against the
    loaded model (:meth:`check_robot_info`), waits for the first ``robot_state`` and puts the
    robot in ``velocity_command`` mode. Leaving the ``with`` block — normally, on an error or
    on Ctrl-C (``KeyboardInterrupt``) — halts the robot and disconnects.

    A dead service is detected by :meth:`read_state`: the connection closing, or the state
    ``seqno`` not advancing for ``loss_timeout`` [s] (a network cut, a stalled robot clock),
    raise :class:`~hrica.rr.ServiceLostError` naming the longest gap. Shorter gaps are only
    reported (:attr:`RemoteState.age_s`, :attr:`state_gaps`): riding through them is the
    loop's job (:func:`~hrica.rr.run_remote_loop` commands zero velocity while states are
    late). The client never reconnects by itself: call :meth:`reconnect` once the service
    is back.

    Args:
        url: Robot Raconteur URL, e.g. ``rr+tcp://127.0.0.1:58660/?service=robot``.
        robot: The loaded model the controller uses.
        username: User name, for services that require authentication.
        password: Password of ``username``.
        loss_timeout: Longest time [s] without a new state before the service counts as lost.
        connect_timeout: Longest time [s] to connect and receive the first state.
        limit_tolerance: Tolerance of the limit check [rad, rad/s].
        enable: Call the robot's ``enable()`` if it is not enabled (default: refuse instead).

    Raises:
        RobotConnectionError: nothing answers at ``url``.
        RobotAuthenticationError: the service refused the credentials.
        RobotMismatchError: the joint names or limits do not match the model.
        RobotFaultError: the robot cannot enter velocity mode (disabled, active errors).
    """

    def __init__(
        self,
        url: str,
        robot: Robot,
        *,
        username: str | None = None,
        password: str | None = None,
        loss_timeout: float = 0.5,
        connect_timeout: float = 5.0,
        limit_tolerance: float = 1e-6,
        enable: bool = False,
    ) -> None:
        self._RR = require_robotraconteur()
        self.url = url
        self.robot = robot
        self.n = robot.nv
        self._username = username
        self._password = password
        self.loss_timeout = positive(loss_timeout, "loss_timeout")
        self.connect_timeout = positive(connect_timeout, "connect_timeout")
        self.limit_tolerance = positive(limit_tolerance, "limit_tolerance", allow_zero=True)
        self._enable = enable
        self._node = new_node()
        self._node.RequestTimeout = 2  # [s] bounds a call (e.g. halt) to a vanished service
        self._tcp = self._RR.TcpTransport(self._node)
        self._tcp.DefaultConnectTimeout = max(1, math.ceil(self.connect_timeout))  # whole [s]
        self._node.RegisterTransport(self._tcp)
        self._client: Any = None
        self._state_wire: Any = None
        self._command_wire: Any = None
        self._active = False
        self._closed_by_peer = False
        self._lost_reason: str | None = None
        self._state_seqno = 0
        self._state_key: Any = None
        self._last: RemoteState | None = None
        self._last_change = time.perf_counter()
        self._skip_gap = True
        self.applied_command = np.zeros(self.n)
        """The velocity the robot applied in the last state read, shape (n,) [rad/s]."""
        self.state_gaps = GapHistogram()
        """Time between consecutive new states read (replace it to start counting afresh)."""
        self.last_gap_s = 0.0
        """The gap [s] closed by the latest new state read (time since the one before)."""
        try:
            self._connect()
        except BaseException:
            self._node.Shutdown()
            raise

    # ---- connection --------------------------------------------------------------------

    def _connect(self) -> None:
        RR = self._RR
        credentials = None
        if self._password is not None:
            credentials = {"password": RR.RobotRaconteurVarValue(self._password, "string")}
        try:
            self._client = self._node.ConnectService(self.url, self._username, credentials)
        except RR.AuthenticationException as exc:
            raise RobotAuthenticationError(
                f"the robot service at {self.url} refused the connection: {exc} "
                "(give username= and password= of a user in its password file)"
            ) from exc
        except RR.RobotRaconteurException as exc:
            raise RobotConnectionError(f"cannot connect to a robot at {self.url}: {exc}") from exc
        try:
            c = self._node.GetConstants(ROBOT_SERVICE, self._client)
            self._modes = dict(c["RobotCommandMode"])
            self._HALT = c["RobotCommandMode"]["halt"]
            self._VEL = c["RobotCommandMode"]["velocity_command"]
            self._flags = c["RobotStateFlags"]
            self.check_robot_info(self._client.robot_info)
            self._closed_by_peer = False
            self._lost_reason = None
            self._state_wire = LatestValueWire(self._client.robot_state, self._on_closed)
            self._state_key, self._last = None, None
            self._last_seqno = -1
            self._last_change = time.perf_counter()
            self._skip_gap = True
            state = self._wait_state()
            if self._enable and not state.robot_state_flags & self._flags["enabled"]:
                self._client.enable()
            mode = int(self._client.command_mode)
            if mode not in (self._HALT, self._VEL):
                self._client.command_mode = self._HALT
            self._client.command_mode = self._VEL
            self._wait_state(self._VEL)
            self._command_wire = self._client.velocity_command.Connect()
            self._command = self._node.NewStructure(
                f"{ROBOT_SERVICE}.RobotJointCommand", self._client
            )
            self._command_seqno = 0
            self._active = True
        except RR.InvalidOperationException as exc:
            self._disconnect()
            raise RobotFaultError(
                f"the robot at {self.url} refused velocity-command mode: {exc}"
            ) from exc
        except RR.RobotRaconteurException as exc:
            self._disconnect()
            raise RobotConnectionError(f"robot at {self.url}: {exc}") from exc
        except BaseException:
            self._disconnect()
            raise

    def _on_closed(self, wire: Any) -> None:
        self._closed_by_peer = True

    def _wait_state(self, mode: int | None = None) -> Any:
        """Wait for a published state (with ``command_mode == mode`` when given); return it."""
        deadline = time.perf_counter() + self.connect_timeout
        while time.perf_counter() < deadline:
            _, s = self._state_wire.latest()
            if s is not None and (mode is None or int(s.command_mode) == mode):
                self._last_seqno = self._state_seqno = int(s.seqno)
                self._last_change = time.perf_counter()
                return s
            time.sleep(0.001)
        if mode is None:
            raise RobotConnectionError(
                f"the robot at {self.url} sent no robot_state within {self.connect_timeout} s"
            )
        raise RobotFaultError(
            f"the robot at {self.url} did not report command mode {mode} within "
            f"{self.connect_timeout} s"
        )

    def check_robot_info(self, info: Any) -> None:
        """Check the remote ``robot_info`` against the model.

        The joint names must be the model's, in the same order. The limits match when the
        model never allows what the robot forbids: θ_min ≥ θ_min,robot, θ_max ≤ θ_max,robot and
        u_max ≤ u_max,robot, each within ``limit_tolerance``.

        Raises:
            RobotMismatchError: listing every joint that differs.
        """
        joints = list(info.joint_info or [])
        names = [
            (j.joint_identifier.name if j.joint_identifier is not None else "") for j in joints
        ]
        if names != self.robot.joint_names:
            raise RobotMismatchError(
                f"the robot at {self.url} has joints {names}, but the model "
                f"{self.robot.name!r} has {self.robot.joint_names}"
            )
        tol = self.limit_tolerance
        lo, hi, vmax = self.robot.lower, self.robot.upper, self.robot.velocity_limit
        problems = []
        for i, j in enumerate(joints):
            lim = j.joint_limits
            if lim is None:
                problems.append(f"{names[i]}: no joint_limits")
                continue
            if lo[i] < lim.lower - tol or hi[i] > lim.upper + tol:
                problems.append(
                    f"{names[i]}: model range [{lo[i]:.6g}, {hi[i]:.6g}] rad exceeds the "
                    f"robot's [{lim.lower:.6g}, {lim.upper:.6g}]"
                )
            if vmax[i] > lim.velocity + tol:
                problems.append(
                    f"{names[i]}: model velocity limit {vmax[i]:.6g} rad/s exceeds the robot's "
                    f"{lim.velocity:.6g}"
                )
        if problems:
            raise RobotMismatchError(
                f"the limits of the robot at {self.url} do not match the model "
                f"{self.robot.name!r}: " + "; ".join(problems)
            )

    def _disconnect(self) -> None:
        self._active = False
        client, self._client = self._client, None
        self._state_wire = self._command_wire = None
        if client is not None:
            try:
                self._node.DisconnectService(client)
            except Exception:
                pass

    def reconnect(self, url: str | None = None) -> None:
        """Drop the current connection (if any) and connect again, with the same checks.

        Args:
            url: A new URL (default: the same), e.g. for a service restarted on another port.
        """
        self._disconnect()
        if url is not None:
            self.url = url
        self._connect()

    def close(self) -> None:
        """Halt (best effort), disconnect and shut the private node down."""
        try:
            if self._active:
                self.halt()
        except RemoteRobotError as exc:
            warnings.warn(f"could not halt the robot at {self.url}: {exc}", stacklevel=2)
        finally:
            self._disconnect()
            self._node.Shutdown()

    # ---- the cycle ---------------------------------------------------------------------

    def _lost(self, why: str, cause: BaseException | None = None) -> ServiceLostError:
        self._active = False
        if self._lost_reason is None:
            self._lost_reason = why
        err = ServiceLostError(f"lost the robot service at {self.url}: {why}")
        err.__cause__ = cause
        err.longest_gap_s = self.longest_gap_s
        return err

    @property
    def longest_gap_s(self) -> float:
        """The longest time without a new state since :attr:`state_gaps` was reset [s],
        including the gap still open now."""
        return max(self.state_gaps.longest_s, self.state_age_s)

    @property
    def state_age_s(self) -> float:
        """Time since the last new state was read [s]."""
        return time.perf_counter() - self._last_change

    def reset_gaps(self) -> None:
        """Start :attr:`state_gaps` afresh; the gap open now is not counted."""
        self.state_gaps = GapHistogram()
        self._skip_gap = True

    def wait_for_new_state(self, timeout: float | None = None) -> RemoteState:
        """Wait for a state newer than the last one read, and return it (age 0).

        For the start of a loop after a pause in reading (set-up work): the time since the
        last read is not a gap of the robot's, and is not counted as one.

        Raises:
            ServiceLostError: no new state within ``timeout`` [s] (default ``loss_timeout``),
                or the connection is closed.
        """
        timeout = self.loss_timeout if timeout is None else positive(timeout, "timeout")
        seqno = self._last_seqno
        end = time.perf_counter() + timeout
        while True:
            if self._state_wire is None or self._closed_by_peer:
                raise self._lost("the connection was closed")
            try:
                key, s = self._state_wire.latest_fields(self._state_key, _STATE_FIELDS)
            except self._RR.RobotRaconteurException as exc:
                raise self._lost(str(exc), exc) from exc
            if s is not None:
                self._state_key = key
                if _number(s["seqno"]) != seqno:
                    self._last_seqno = _number(s["seqno"])
                    self._last_change = time.perf_counter()
                    self._skip_gap = True
                    self._last = self._parse(s)
                    return self._last
            if time.perf_counter() > end:
                raise self._lost(
                    f"no new robot_state for {1e3 * timeout:.0f} ms at the start of the loop "
                    f"(loss_timeout {1e3 * self.loss_timeout:.0f} ms)"
                )
            time.sleep(0.0005)

    def read_state(self) -> RemoteState:
        """The latest ``robot_state``: ``(q, qdot, seqno, stamp)``.

        The velocity the robot applied in that tick (its ``joint_velocity_command``) is kept
        in :attr:`applied_command`; a state already read comes back with its ``age_s``, and
        the time between new states is counted in :attr:`state_gaps`.

        Raises:
            ServiceLostError: not connected, connection closed, or no new state for
                ``loss_timeout`` (the message names the longest gap).
            RobotFaultError: the robot left velocity mode or reports an error (while this
                client commands it).
        """
        if self._state_wire is None:
            raise self._lost("not connected (call reconnect())")
        if self._lost_reason is not None:
            raise self._lost(f"{self._lost_reason} (call reconnect())")
        if self._closed_by_peer:
            raise self._lost("the connection was closed")
        try:
            key, s = self._state_wire.latest_fields(self._state_key, _STATE_FIELDS)
        except self._RR.RobotRaconteurException as exc:
            raise self._lost(str(exc), exc) from exc
        now = time.perf_counter()
        if s is not None:
            self._state_key = key
            seqno = _number(s["seqno"])
            new = seqno != self._last_seqno
            if new:
                self.last_gap_s = now - self._last_change
                if self._skip_gap:
                    self._skip_gap = False
                else:
                    self.state_gaps.add(self.last_gap_s)
                self._last_seqno = seqno
                self._last_change = now
            if self._last is None or self._last.seqno != seqno:
                self._last = self._parse(s)
            if new:
                return self._last
        age = now - self._last_change
        if age > self.loss_timeout or self._last is None:
            raise self._lost(
                f"no new robot_state for {1e3 * age:.0f} ms "
                f"(loss_timeout {1e3 * self.loss_timeout:.0f} ms; longest gap "
                f"{1e3 * max(age, self.state_gaps.longest_s):.0f} ms)"
            )
        return self._last._replace(age_s=age)

    def _parse(self, s: dict[str, Any]) -> RemoteState:
        """A new ``robot_state`` (its :data:`_STATE_FIELDS`) → :class:`RemoteState` (age 0);
        checks the robot's mode."""
        q = np.asarray(s["joint_position"], dtype=float)
        qdot = np.asarray(s["joint_velocity"], dtype=float)
        if q.shape != (self.n,) or not np.all(np.isfinite(q)):
            raise RemoteRobotError(
                f"the robot at {self.url} sent joint_position {q.tolist()}; "
                f"{self.n} finite values expected"
            )
        if qdot.shape != (self.n,):
            qdot = np.zeros(self.n)
        seqno, mode = _number(s["seqno"]), _number(s["command_mode"])
        if self._active and (
            mode != self._VEL or _number(s["robot_state_flags"]) & self._flags["error"]
        ):
            self._active = False
            raise RobotFaultError(
                f"the robot at {self.url} left velocity-command mode "
                f"(command_mode {mode}): {self._errors_text()}"
            )
        self._state_seqno = seqno
        applied = s["joint_velocity_command"]
        self.applied_command = np.zeros(0) if applied is None else np.asarray(applied, float)
        ts = s["ts"]
        stamp = float("nan")
        if ts is not None and len(ts):
            stamp = float(ts[0]["microseconds"] if ts.dtype.names else ts[0]) * 1e-6
        return RemoteState(q, qdot, seqno, stamp, 0.0)

    def _errors_text(self) -> str:
        try:
            errors = self._client.current_errors or []
            text = "; ".join(str(e.message) for e in errors)
        except Exception:
            text = ""
        return text or "no error reported"

    def send_velocity(self, u: ArrayLike) -> None:
        """Write u [rad/s], shape (n,), to the ``velocity_command`` wire.

        The command carries the ``seqno`` of the last state read (``state_seqno``), so the
        robot can ignore commands computed from old states.

        Raises:
            ConfigurationError: u of the wrong size or non-finite.
            ServiceLostError: the service is gone.
            RobotFaultError: this client is not in velocity mode (after a fault or halt).
        """
        u = as_vector(u, self.n, "u")
        if self._lost_reason is not None:
            raise self._lost(f"{self._lost_reason} (call reconnect())")
        if not self._active or self._command_wire is None:
            raise RobotFaultError(
                f"the robot at {self.url} is not in velocity-command mode "
                "(halted or faulted; call reconnect() or enter_velocity_mode())"
            )
        self._command_seqno += 1
        try:
            cmd = self._command  # reused: the wire packs it at once
            cmd.seqno = self._command_seqno
            cmd.state_seqno = self._state_seqno
            cmd.command = u
            self._command_wire.OutValue = cmd
        except self._RR.RobotRaconteurException as exc:
            raise self._lost(str(exc), exc) from exc

    @property
    def command_mode(self) -> str:
        """The robot's current ``command_mode`` by name (``"halt"``, ``"velocity_command"``, ...).

        Raises:
            ServiceLostError: not connected, or the service did not answer.
        """
        if self._client is None:
            raise self._lost("not connected (call reconnect())")
        try:
            mode = int(self._client.command_mode)
        except self._RR.RobotRaconteurException as exc:
            raise self._lost(str(exc), exc) from exc
        return next((k for k, v in self._modes.items() if v == mode), str(mode))

    def halt(self) -> None:
        """Halt the robot (its ``halt()``); the client leaves velocity mode.

        Raises:
            ServiceLostError: the service did not answer.
        """
        self._active = False
        if self._client is None:
            raise self._lost("not connected")
        try:
            self._client.halt()
        except self._RR.RobotRaconteurException as exc:
            raise self._lost(f"halt() failed: {exc}", exc) from exc

    def enter_velocity_mode(self, reset_errors: bool = False) -> None:
        """Re-enter ``velocity_command`` mode after a halt (optionally ``reset_errors()`` first).

        Raises:
            RobotFaultError: the robot refuses (disabled, active errors).
            ServiceLostError: the service did not answer.
        """
        RR = self._RR
        if self._client is None:
            raise self._lost("not connected (call reconnect())")
        try:
            if reset_errors:
                self._client.reset_errors()
            self._client.command_mode = self._HALT
            self._client.command_mode = self._VEL
        except RR.InvalidOperationException as exc:
            raise RobotFaultError(f"the robot at {self.url} refused velocity mode: {exc}") from exc
        except RR.RobotRaconteurException as exc:
            raise self._lost(str(exc), exc) from exc
        self._wait_state(self._VEL)
        self._active = True
