r"""The simulated robot as a Robot Raconteur ``com.robotraconteur.robotics.robot.Robot`` object.

The velocity-controlled robot of eq 1, θ̇ = u, integrated by :class:`hrica.sim.SimulatedRobot`
at a fixed period Δt (default 1/500 s) on the service's own clock thread, exposed through the
standard robot interface of the companion definitions, so a client written for it drives real
Robot Raconteur robot drivers unchanged.

Implemented members of the standard interface:

- ``robot_info`` / ``device_info``: joint names, types, limits θ_min, θ_max, u_max, home θ,
  and the kinematic chain (``chains[0]``: joint axes ``H`` and offsets ``P`` at θ = 0 in the
  base frame, product-of-exponentials form, and the flange pose), so the companion's
  ``RobotUtil.robot_info_to_rox_robot`` turns it into a ``general_robotics_toolbox`` robot whose
  forward kinematics is the model's end-effector frame.
- ``command_mode`` (read/write): ``halt`` (u = 0) or ``velocity_command``. Entering
  ``velocity_command`` requires the robot enabled and no active error.
- ``robot_state`` wire, published once per tick: ``seqno`` (tick count), ``ts`` (simulated
  clock, microseconds since the service started), ``joint_position`` θ [rad],
  ``joint_velocity`` θ̇ [rad/s], ``joint_velocity_command`` (the u applied this tick),
  ``kin_chain_tcp`` (end-effector pose), ``robot_state_flags``.
- ``velocity_command`` wire (a ``RobotJointCommand``, one client at a time).
- ``enable()``, ``disable()``, ``halt()``, ``reset_errors()``; ``current_errors``.

Other members of the interface (jogging, trajectories, signals, ...) are not implemented and
raise on the client side.

**Safety, as a real controller does it.** At each tick the latest velocity command is applied
only if it is *fresh*: received less than ``command_timeout`` (default 20 ms) ago and sent for a
state at most ``command_timeout / Δt`` ticks old (its ``state_seqno``); otherwise the robot
is commanded u = 0 and stops (counted in :attr:`SimulatedRobotService.command_timeouts`).
A fresh command *outside the limits* — wrong length, non-finite, |u_i| > u_max,i, or units other
than implicit/rad·s⁻¹ (m·s⁻¹ for prismatic joints) — is **refused**: it is not applied, the
robot halts (``command_mode`` becomes ``halt``), the ``error`` flag is set and the reason is in
``current_errors`` until ``reset_errors()``; the client then re-enters ``velocity_command``.
Position limits are enforced by the simulated hard stops (:class:`hrica.sim.SimulatedRobot`).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._realtime import sleep_until
from .._validation import positive
from ..robots.robot import Robot
from ..sim.simulated_robot import SimulatedRobot
from .backend import ROBOT_SERVICE, require_robotraconteur
from .gaps import GapHistogram

__all__ = ["SimulatedRobotService"]

_JOINTS = "com.robotraconteur.robotics.joints"
_RAD_S, _M_S = 17, 16  # JointVelocityUnits radian_second, meter_second
_IMPLICIT = 0


class SimulatedRobotService:
    """A :class:`~hrica.sim.SimulatedRobot` served as a standard Robot Raconteur robot.

    Create it, register it on a node (see :class:`~hrica.rr.SimRobotServer`, which does both),
    then :meth:`start` the clock thread; :meth:`close` stops it.

    Args:
        robot: The robot model simulated.
        node: The ``RobotRaconteurNode`` that serves this object (standard types registered).
        q0: Initial configuration θ(0), shape (n,) [rad] (default ``robot.q_home``).
        dt: Tick period Δt [s] (default 1/500 s, the paper's 500 Hz).
        command_timeout: Age [s] after which a velocity command is ignored and the robot stops.
        enabled: Start enabled (motors on), as a simulator conveniently does.
    """

    def __init__(
        self,
        robot: Robot,
        node: Any,
        *,
        q0: ArrayLike | None = None,
        dt: float = 1.0 / 500.0,
        command_timeout: float = 0.020,
        enabled: bool = True,
    ) -> None:
        self._RR = require_robotraconteur()
        self._node = node
        self.robot = robot
        self.dt = positive(dt, "dt")
        self.command_timeout = positive(command_timeout, "command_timeout")
        self._max_state_lag = max(1, int(np.ceil(self.command_timeout / self.dt)))
        self._sim = SimulatedRobot(robot, q0, self.dt)
        self._data = robot.model.createData()
        self._ee = robot.frame_id(robot.ee_frame)
        self._vmax = robot.velocity_limit
        self._prismatic = np.array(
            [j.shortname().startswith("JointModelP") for j in robot.model.joints[1:]]
        )
        c = node.GetConstants(ROBOT_SERVICE)
        self._mode_codes = c["RobotCommandMode"]
        self._flag_codes = c["RobotStateFlags"]
        self._ctrl_codes = c["RobotControllerState"]
        self._op_auto = c["RobotOperationalMode"]["auto"]
        self._ts_dtype = node.GetNamedArrayDType("com.robotraconteur.datetime.TimeSpec3")
        self._pose_dtype = node.GetNamedArrayDType("com.robotraconteur.geometry.Pose")
        self._HALT = self._mode_codes["halt"]
        self._VEL = self._mode_codes["velocity_command"]

        self._lock = threading.Lock()
        self._mode = self._HALT
        self._enabled = bool(enabled)
        self._errors: list[str] = []
        # (RobotJointCommand, arrival time, u as floats, why it is refused or None), checked on
        # arrival by the receiving thread so that a tick only picks it
        self._command: tuple[Any, float, np.ndarray, str | None] | None = None
        self._fresh = False
        self._seqno = 0
        self._zero = np.zeros(robot.nv)
        self._speed_ratio = 1.0
        self.command_timeouts = 0
        """Times the applied command went stale (older than the timeout) and the robot stopped."""
        self.refused_commands = 0
        """Commands refused for being outside the limits."""
        self.late_ticks = 0
        """Ticks that started more than one period late (the clock re-anchors after them)."""
        self.tick_gaps = GapHistogram()
        """Time between the starts of consecutive ticks of the clock thread."""
        self.tick_work_max_s = 0.0
        """Longest time one tick took (integrate, build and publish the state) [s]."""
        self._state = self._new_state()
        self.robot_info = self._make_robot_info()
        self.device_info = self.robot_info.device_info
        self.robot_state: Any = None  # set by Robot Raconteur when the service is registered
        self.velocity_command: Any = None
        self._state_out: Any = None
        self._command_in: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # ---- Robot Raconteur life cycle -------------------------------------------------------

    def RRServiceObjectInit(self, context: Any, service_path: str) -> None:
        """Called by Robot Raconteur once the wires exist: attach broadcaster and receiver."""
        RR = self._RR
        self._state_out = RR.WireBroadcaster(self.robot_state)
        self._command_in = RR.WireUnicastReceiver(self.velocity_command)
        self._command_in.InValueChanged += self._on_command

    def start(self) -> None:
        """Start the clock thread (ticks every Δt)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="hrica-sim-clock", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the clock thread (the robot then stops moving)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None

    # ---- properties of the standard interface -------------------------------------------

    @property
    def command_mode(self) -> int:
        """``RobotCommandMode``: ``halt`` or ``velocity_command``."""
        with self._lock:
            return self._mode

    @command_mode.setter
    def command_mode(self, mode: int) -> None:
        RR = self._RR
        mode = int(mode)
        with self._lock:
            if mode == self._HALT:
                self._mode = self._HALT
                self._command = None
                return
            if mode != self._VEL:
                names = {v: k for k, v in self._mode_codes.items()}
                raise RR.InvalidArgumentException(
                    f"command mode {names.get(mode, mode)!r} is not supported by the simulated "
                    "robot; supported: 'halt', 'velocity_command'"
                )
            if not self._enabled:
                raise RR.InvalidOperationException("robot is disabled; call enable() first")
            if self._errors:
                raise RR.InvalidOperationException(
                    f"robot has active errors ({'; '.join(self._errors)}); call reset_errors()"
                )
            self._command = None
            self._fresh = False
            self._mode = self._VEL

    @property
    def operational_mode(self) -> int:
        """``RobotOperationalMode``: always ``auto``."""
        return self._op_auto

    @property
    def controller_state(self) -> int:
        """``RobotControllerState``: ``motor_on`` when enabled, ``motor_off`` otherwise."""
        return self._ctrl_codes["motor_on" if self._enabled else "motor_off"]

    @property
    def current_errors(self) -> list[Any]:
        """Active errors as ``EventLogMessage`` structures."""
        with self._lock:
            errors = list(self._errors)
        out = []
        for text in errors:
            m = self._node.NewStructure("com.robotraconteur.eventlog.EventLogMessage")
            h = self._node.NewStructure("com.robotraconteur.eventlog.EventLogMessageHeader")
            h.level = self._node.GetConstants("com.robotraconteur.eventlog")["EventLogLevel"][
                "error"
            ]
            h.source_component = "hrica.sim"
            m.header = h
            m.title = "command refused"
            m.message = text
            out.append(m)
        return out

    @property
    def speed_ratio(self) -> float:
        """Not used by velocity commands; kept at 1."""
        return self._speed_ratio

    @speed_ratio.setter
    def speed_ratio(self, value: float) -> None:
        if float(value) != 1.0:
            raise self._RR.InvalidArgumentException("the simulated robot supports speed_ratio 1")

    # ---- functions of the standard interface --------------------------------------------

    def halt(self) -> None:
        """Stop now: command mode ``halt``, u = 0."""
        self.command_mode = self._HALT

    def enable(self) -> None:
        """Motors on (the command mode stays ``halt``)."""
        with self._lock:
            self._enabled = True

    def disable(self) -> None:
        """Motors off and halt."""
        with self._lock:
            self._enabled = False
            self._mode = self._HALT
            self._command = None

    def reset_errors(self) -> None:
        """Clear the active errors (the robot stays halted)."""
        with self._lock:
            self._errors.clear()

    # ---- the clock ------------------------------------------------------------------------

    def _on_command(self, value: Any, ts: Any, ep: Any) -> None:
        arrival = time.perf_counter()
        problem = self._check(value)
        u = None if problem is not None else np.asarray(value.command, dtype=float)
        with self._lock:
            self._command = (value, arrival, u, problem)

    def _run(self) -> None:
        next_tick = time.perf_counter()
        last = None
        while not self._stop.is_set():
            start = time.perf_counter()
            if last is not None:
                self.tick_gaps.add(start - last)
            last = start
            self.tick()
            work = time.perf_counter() - start
            if work > self.tick_work_max_s:
                self.tick_work_max_s = work
            next_tick += self.dt
            delay = next_tick - time.perf_counter()
            if delay > 0:
                sleep_until(next_tick)
            elif delay < -self.dt:  # more than a period behind: do not burst to catch up
                self.late_ticks += 1
                next_tick = time.perf_counter()

    def stats(self) -> dict[str, Any]:
        """The clock's figures so far (JSON-ready): ticks, late ticks, tick gaps, timeouts."""
        return {
            "ticks": int(self._seqno),
            "late_ticks": int(self.late_ticks),
            "command_timeouts": int(self.command_timeouts),
            "refused_commands": int(self.refused_commands),
            "tick_work_max_ms": 1e3 * self.tick_work_max_s,
            "tick_gaps": self.tick_gaps.as_dict(),
        }

    def _check(self, cmd: Any) -> str | None:
        """Why ``cmd`` is outside the limits, or None if it is valid."""
        u = np.asarray(cmd.command if cmd.command is not None else [], dtype=float)
        n = self.robot.nv
        if u.shape != (n,):
            return f"velocity command has {u.size} entries; the robot has {n} joints"
        if not np.all(np.isfinite(u)):
            return f"velocity command has non-finite entries: {u.tolist()}"
        over = np.abs(u) > self._vmax * (1 + 1e-9) + 1e-12
        if np.any(over):
            i = int(np.flatnonzero(over)[0])
            return (
                f"velocity command {u[i]:.6g} for joint {self.robot.joint_names[i]!r} exceeds "
                f"its limit {self._vmax[i]:.6g} rad/s (|u| ≤ u_max is required)"
            )
        units = np.asarray(cmd.units if cmd.units is not None else [], dtype=int)
        if units.size:
            allowed = np.where(self._prismatic, _M_S, _RAD_S)
            if units.shape != (n,) or np.any((units != _IMPLICIT) & (units != allowed)):
                return f"velocity command units {units.tolist()} are not implicit/rad·s⁻¹/m·s⁻¹"
        return None

    def tick(self) -> None:
        """One period: pick the command (fresh, valid, or u = 0), integrate, publish the state."""
        now = time.perf_counter()
        with self._lock:
            u = self._zero
            fresh = False
            if self._mode == self._VEL and self._enabled and not self._errors:
                if self._command is not None:
                    cmd, arrival, u_cmd, problem = self._command
                    lag = self._seqno - int(cmd.state_seqno)
                    if now - arrival <= self.command_timeout and 0 <= lag <= self._max_state_lag:
                        if problem is None:
                            u = u_cmd
                            fresh = True
                        else:
                            self.refused_commands += 1
                            self._errors.append(problem)
                            self._mode = self._HALT
                            self._command = None
            if self._fresh and not fresh:
                self.command_timeouts += int(self._mode == self._VEL)
            self._fresh = fresh
            q = self._sim.step(u)
            self._seqno += 1
            state = self._make_state(q, u, fresh)
        if self._state_out is not None:
            self._state_out.OutValue = state

    # ---- structures -------------------------------------------------------------------------

    def _flags(self, fresh: bool) -> int:
        f = self._flag_codes
        flags = 0
        if self._enabled:
            flags |= f["enabled"]
            if not self._errors:
                flags |= f["ready"]
        if self._errors:
            flags |= f["error"]
        if fresh:
            flags |= f["valid_velocity_command"]
        return flags

    def _new_state(self) -> Any:
        """The one ``RobotState`` structure every tick fills in (the wire packs it at once,
        so reusing it is safe; a new structure per tick cost ≈ 90 µs of the tick)."""
        s = self._node.NewStructure(f"{ROBOT_SERVICE}.RobotState")
        s.ts = np.zeros((1,), self._ts_dtype)
        s.operational_mode = self._op_auto
        s.joint_effort = np.zeros(self.robot.nv)
        s.joint_position_command = np.zeros(0)
        s.kin_chain_tcp = np.zeros((1,), self._pose_dtype)
        s.trajectory_running = False
        return s

    def _make_state(self, q: np.ndarray, u: np.ndarray, fresh: bool) -> Any:
        s = self._state
        s.ts[0]["microseconds"] = round(self._sim.t * 1e6)
        s.seqno = self._seqno
        s.command_mode = self._mode
        s.controller_state = self.controller_state
        s.robot_state_flags = self._flags(fresh)
        s.joint_position = q
        s.joint_velocity = self._sim.qdot
        s.joint_velocity_command = np.array(u, dtype=float)
        pin.framesForwardKinematics(self.robot.model, self._data, q)
        oMf = self._data.oMf[self._ee]
        pose = s.kin_chain_tcp[0]
        x, y, z, w = pin.Quaternion(oMf.rotation).coeffs()
        pose["orientation"] = (w, x, y, z)
        pose["position"] = tuple(oMf.translation)
        return s

    def _identifier(self, name: str) -> Any:
        ident = self._node.NewStructure("com.robotraconteur.identifier.Identifier")
        ident.name = name
        ident.uuid = np.zeros((1,), self._node.GetNamedArrayDType("com.robotraconteur.uuid.UUID"))
        return ident

    def _make_robot_info(self) -> Any:
        node, robot = self._node, self.robot
        jt = node.GetConstants(_JOINTS)["JointType"]
        units = node.GetConstants(_JOINTS)["JointPositionUnits"]
        caps = node.GetConstants(ROBOT_SERVICE)["RobotCapabilities"]
        dev = node.NewStructure("com.robotraconteur.device.DeviceInfo")
        dev.device = self._identifier(f"hrica_sim_{robot.name}")
        dev.manufacturer = self._identifier("hrica")
        dev.model = self._identifier(robot.name)
        dev.user_description = f"hrica simulated {robot.name} (θ̇ = u at {1 / self.dt:g} Hz)"
        dev.serial_number = "0"
        dev.implemented_types = [f"{ROBOT_SERVICE}.Robot"]
        joints = []
        for i, name in enumerate(robot.joint_names):
            ji = node.NewStructure(f"{_JOINTS}.JointInfo")
            ji.joint_identifier = self._identifier(name)
            ji.joint_type = jt["prismatic" if self._prismatic[i] else "revolute"]
            lim = node.NewStructure(f"{_JOINTS}.JointLimits")
            lim.lower = float(robot.lower[i])
            lim.upper = float(robot.upper[i])
            lim.home = float(robot.q_home[i])
            lim.velocity = float(self._vmax[i])
            lim.reduced_velocity = float(self._vmax[i])
            ji.joint_limits = lim
            ji.default_units = units["meter" if self._prismatic[i] else "radian"]
            ji.passive = False
            joints.append(ji)
        info = node.NewStructure(f"{ROBOT_SERVICE}.RobotInfo")
        info.device_info = dev
        info.robot_type = node.GetConstants(ROBOT_SERVICE)["RobotTypeCode"]["serial"]
        info.joint_info = joints
        info.robot_capabilities = (
            caps["velocity_command"] | caps["software_reset_errors"] | caps["software_enable"]
        )
        info.chains = [self._make_chain()]
        info.config_seqno = 1
        return info

    def _make_chain(self) -> Any:
        r"""``RobotKinChainInfo`` of the serial chain, product-of-exponentials form at θ = 0.

        With the joint frames of the model at θ = 0 (``oMi``): ``H[i]`` = the axis of joint i
        in the base frame (the rotation axis, or the direction of a prismatic joint);
        ``P[0]`` = base → joint 1, ``P[i]`` = joint i → joint i+1, ``P[n]`` = joint n → the
        end-effector frame, all in the base frame [m]; ``flange_pose`` = the end-effector
        orientation at θ = 0 (position 0, the offset is ``P[n]``). Then
        T(θ) = (Π_i [exp(ĥ_i θ_i) | p_i]) · flange_pose is the model's ``oMf[ee]``.
        """
        node, robot = self._node, self.robot
        model = robot.model
        data = model.createData()
        q0 = pin.neutral(model)
        pin.forwardKinematics(model, data, q0)
        pin.updateFramePlacements(model, data)
        # the joints from the base to the end effector (all of them for a serial arm)
        path = [int(j) for j in model.supports[model.frames[self._ee].parentJoint]][1:]
        n = len(path)
        vec3 = node.GetNamedArrayDType("com.robotraconteur.geometry.Vector3")
        H = np.zeros((n,), vec3)
        P = np.zeros((n + 1,), vec3)
        origin = np.zeros(3)
        for k, j in enumerate(path):
            oMi = data.oMi[j]
            S = np.asarray(data.joints[j].S).reshape(6)
            axis = S[:3] if self._prismatic[model.joints[j].idx_v] else S[3:]
            H[k] = tuple(oMi.rotation @ axis)
            P[k] = tuple(oMi.translation - origin)
            origin = oMi.translation
        oMf = data.oMf[self._ee]
        P[n] = tuple(oMf.translation - origin)
        flange = np.zeros((1,), self._pose_dtype)
        x, y, z, w = pin.Quaternion(oMf.rotation).coeffs()
        flange[0]["orientation"] = (w, x, y, z)
        flange[0]["position"] = (0.0, 0.0, 0.0)
        chain = node.NewStructure(f"{ROBOT_SERVICE}.RobotKinChainInfo")
        chain.kin_chain_identifier = self._identifier(f"{robot.name}_chain")
        chain.H = H
        chain.P = P
        chain.joint_numbers = np.array([model.joints[j].idx_v for j in path], dtype=np.uint32)
        chain.flange_identifier = self._identifier(robot.ee_frame)
        chain.flange_pose = flange
        chain.description = f"{robot.name}: base → {robot.ee_frame}"
        return chain
