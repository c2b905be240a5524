r"""The safety layer: the paper's controller wrapped in a watchdog, SSM, stop ramp and fallbacks.

One call per control cycle replaces ``controller.step``::

    safe = layer.step(state, reference.sample(t), obstacles, t, q=q_measured)
    ...
    robot.send(layer.finish_cycle(elapsed))   # the held command if the cycle overran

Per cycle:

1. ``state.update(q)`` and the controller step run inside ``try``: if Coal or Pinocchio (or
   the input checks in front of them) raise, the cycle falls back to the paper's sphere
   distances (a second controller, ``distance="spheres"``), and if that fails too, to a
   stop; the incident is recorded in :attr:`SafetyLayer.incidents`. Coal failures that the
   distance calculator absorbs itself (its per-pair sphere fallback warns) are recorded too.
2. A joint found outside its position limits is driven back inward at a bounded speed (the
   controller gives it W⁻¹ = 0 and would leave it there; it never pushes it outward).
3. The watchdog (:class:`~hrica.safety.PerceptionWatchdog`) may demand a stop.
4. Otherwise the SSM (:class:`~hrica.safety.SpeedSeparationMonitor`) scales the command.
4b. With an :class:`~hrica.safety.EvasionLayer` (the ``evade`` profile) the command (after
   the ramp) is projected onto the velocity dampers, with the SSM's approach speed of every
   pair within the cutoff as a cap (evasion never makes a pair approach faster than the
   monitor allowed; retreat is always allowed). The dampers add what the SSM cannot: a link
   is driven away from a person who walks at it, and no pair in contact or inside d_s gets
   closer by the robot's motion. While stopping (a watchdog stop: the obstacle data is not
   trusted), only that last rule is kept, on the last obstacles: the stop ramp may slow a
   link that touches a person, never move it further in.
4c. The evasion command is then verified by the SSM (:meth:`SpeedSeparationMonitor.admits`:
   every pair, free pairs beyond the cutoff with their link speed bound, at the command's own
   stop time T_s): the dampers' retreat may raise a joint speed above the SSM's command, and
   T_s enters S_p of every approaching pair. A command that fails is solved again with the
   SSM's stop-time box |u_i| ≤ a_i T_s(u_ssm) added (then within the cutoff v_r ≤ the SSM's
   v_r and T_s ≤ the SSM's: admissible whenever no free pair binds); if that fails too, the
   SSM's command is sent (an ``"evasion"`` incident). :attr:`EvasionResult.ssm_check` says
   which.
4d. **Contact guard** (``ssm`` and ``evade`` profiles, every cycle the stop ramp shapes: a
   stop, the resume after it, and a cycle whose controller failed): the ramped command is
   projected onto "never closer", ∇ηᵀu ≥ 0 for every pair of the last obstacles below d_s
   (:meth:`EvasionLayer.compute` with ``stopping=True``, exact distances measured here, not the
   controller's). The ramp scales the last command down joint by joint and does not look at
   the geometry: the same joint velocities that moved a link out of a person may, a few
   centimetres later, move it back in (soak sweep 424242, ssm, human speed [1.0, 1.6],
   scenario 51: an intrusion stop ramped a retreat into 14 cycles of approach in contact). The
   guard may cut a joint faster than the ramp's a: giving up deceleration smoothness is the
   price of never pushing into a person. When the distances cannot be measured (an obstacle
   without a valid geometry, a ``coal`` fault) the guard cannot tell which way is in: the
   command is 0 (u = 0 reduces no distance). The same holds during a **watchdog stop** with a
   pair below d_s: the obstacles are then the last accepted frame's (an intrusion, stale or
   frozen data), the person has moved on since, and "never closer" on where they were is not
   "never closer" on where they are (scenario 51 above: the projection on the stale obstacles
   changed nothing, the ground truth still saw the links approach at up to 4 mm/s). Holding
   still (u = 0) is the only command that reduces no distance whatever the person did.
5. While stopping, and resuming after a stop, the command passes the stop ramp
   (:class:`~hrica.safety.CommandRamp`, |Δu| ≤ a Δt); in normal operation it does not (a
   rate limit inside the position loop makes it oscillate). Then,
   last, :func:`~hrica.control.limit_command` (velocity limits, no outward motion at the
   position bounds): the command sent is finite and within the limits whatever happened.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from enum import IntEnum
from typing import NamedTuple

import coal
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import positive
from ..control.avoidance import AvoidanceController, AvoidanceStep
from ..control.velocity_limits import limit_command
from ..obstacles import Obstacle
from ..references.sample import ReferenceSample
from ..state import RobotState
from . import _daqp
from ._kernels import KERNELS as _KERNELS
from .deceleration import CommandRamp, deceleration_limits
from .evasion import EvasionLayer, EvasionResult
from .ssm import SpeedSeparationMonitor, SSMResult
from .watchdog import PerceptionWatchdog, WatchdogStatus

__all__ = ["CycleMode", "Incident", "SafeStep", "SafetyLayer"]


def within_limits(u, q, lower, upper, vmax, dt: float, margin: float) -> bool:
    """:func:`~hrica.control.limit_command` returns ``u`` itself (finite, no joint above its
    speed limit, none leaving its position bounds within Δt): the same tests, in its order."""
    return limit_command(u, q, lower, upper, vmax, dt, margin).u is u


def in_box(q, lower, upper) -> bool:
    """lower ≤ q ≤ upper for every joint (:mod:`hrica.safety._kernels` compiles it)."""
    return not bool(((q < lower) | (q > upper)).any())


class CycleMode(IntEnum):
    """How the command of a cycle was computed."""

    NOMINAL = 0
    FALLBACK_SPHERES = 1
    STOP = 2


class Incident(NamedTuple):
    """A failure the loop survived.

    Attributes:
        t: Time [s]. kind: ``"controller"``, ``"fallback"``, ``"state"``, ``"coal-pair"``,
            ``"overrun"``, ``"obstacle"``, ``"evasion"``, ``"guard"``. message: What was raised
            or warned.
    """

    t: float
    kind: str
    message: str


class SafeStep(NamedTuple):
    """The result of one :meth:`SafetyLayer.step`.

    Attributes:
        u: The command to send, shape (n,) [rad/s] (finite, within the limits).
        nominal: The controller's command before SSM and ramp, shape (n,) [rad/s]
            (zeros when the controller failed).
        step: The controller's output (None when it failed).
        ssm: The SSM result (None when off, stopped or without distances).
        watchdog: The watchdog state (None without a watchdog).
        mode: :class:`CycleMode` of the cycle.
        recovering: Joints outside their limits driven inward, shape (n,) bool.
        evasion: The velocity dampers' result (None without an evasion layer or when
            stopping).
    """

    u: NDArray[np.float64]
    nominal: NDArray[np.float64]
    step: AvoidanceStep | None
    ssm: SSMResult | None
    watchdog: WatchdogStatus | None
    mode: CycleMode
    recovering: NDArray[np.bool_]
    evasion: EvasionResult | None = None

    @property
    def scale(self) -> float:
        """SSM scale of the cycle (1 without SSM, 0 when stopped)."""
        if self.mode == CycleMode.STOP or (self.watchdog is not None and self.watchdog.stop):
            return 0.0
        return 1.0 if self.ssm is None else self.ssm.scale


class SafetyLayer:
    """Wrap an :class:`~hrica.control.AvoidanceController` (see the module docstring).

    Args:
        controller: The paper's controller.
        ssm: The monitor (None: no SSM, only watchdog, ramp and fallbacks).
        watchdog: The perception watchdog (None: obstacle data is always trusted).
        ramp: The stop ramp (default: a = θ̇_max / ``ssm.params.stop_time``, or / 0.25 s).
        fallback: The controller used when the first fails (default: a copy of
            ``controller`` with the paper's sphere distances; None to stop at once).
        recovery_speed: Fraction of θ̇_max at most used to bring a joint back inside its
            limits (0 < · ≤ 1).
        recovery_gain: Gain of that recovery [1/s].
        overrun_budget: A cycle longer than this [s] is an overrun (default: the period).
        evasion: The velocity dampers (None: the ``ssm`` profile, no dampers).
        verify_evasion: Verify the evasion command by the SSM (step 4c; False: the behaviour
            before it, which the soak sweep of 2026-12-17 measured).
    """

    def __init__(
        self,
        controller: AvoidanceController,
        *,
        ssm: SpeedSeparationMonitor | None = None,
        watchdog: PerceptionWatchdog | None = None,
        ramp: CommandRamp | None = None,
        fallback: AvoidanceController | str | None = "spheres",
        recovery_speed: float = 0.2,
        recovery_gain: float = 5.0,
        overrun_budget: float | None = None,
        evasion: EvasionLayer | None = None,
        verify_evasion: bool = True,
    ) -> None:
        self.controller = controller
        self.evasion = evasion
        # the contact guard of step 4d: the evasion layer itself, or for the ssm profile one
        # that only ever builds the "never closer" rows (no fixtures, no self pairs)
        self._guard = evasion
        if evasion is None and ssm is not None:
            kin = controller.kinematic
            self._guard = EvasionLayer(
                controller.robot, dt=kin.dt, limit_margin=kin.limit_margin, self_collision=False
            )
        self.verify_evasion = bool(verify_evasion)
        self.robot = controller.robot
        kin = controller.kinematic
        self.dt = kin.dt
        self.ssm = ssm
        self.watchdog = watchdog
        if ramp is None:
            stop = ssm.params.stop_time if ssm is not None else 0.25
            ramp = CommandRamp(deceleration_limits(self.robot, stop), self.dt)
        self.ramp = ramp
        self._resuming = False
        self.fallback = controller.with_spheres() if fallback == "spheres" else fallback
        self.recovery_speed = positive(recovery_speed, "recovery_speed")
        self.recovery_gain = positive(recovery_gain, "recovery_gain")
        self.overrun_budget = (
            self.dt if overrun_budget is None else positive(overrun_budget, "overrun_budget")
        )
        self._lo, self._hi, self._vmax = (
            self.robot.lower,
            self.robot.upper,
            self.robot.velocity_limit,
        )
        self._margin = kin.limit_margin
        # the evasion QP's box is limit_command's set (same limits, Δt and margin): then its
        # command passes limit_command unchanged (see step)
        self._box_is_limits = evasion is not None and (
            evasion.dt == self.dt
            and evasion.limit_margin == self._margin
            and np.array_equal(evasion._lo, self._lo)
            and np.array_equal(evasion._hi, self._hi)
            and np.array_equal(evasion._vmax, self._vmax)
        )
        self.incidents: list[Incident] = []
        self.overruns = 0
        self.stops = 0  # transitions into a watchdog stop
        self._stopping = False
        self._held = np.zeros(self.robot.nv)
        self._last = np.zeros(self.robot.nv)
        self._t = 0.0

    # ---------------------------------------------------------------- private
    def _run(self, controller, state, reference, obstacles, t):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            step = controller.step(state, reference, obstacles)
        for w in caught:
            self.incidents.append(Incident(t, "coal-pair", str(w.message)))
        return step

    def _recovery(self, q: NDArray[np.float64], u: NDArray[np.float64]):
        if (_KERNELS["in_box"] if fast.enabled() and _KERNELS else in_box)(q, self._lo, self._hi):
            return u, np.zeros(q.size, dtype=bool)  # no joint outside its limits
        lo, hi = self._lo + self._margin, self._hi - self._margin
        below, above = q < self._lo, q > self._hi
        out = below | above
        if not out.any():
            return u, out
        cap = self.recovery_speed * self._vmax
        target = np.clip(q, lo, hi)
        rec = np.clip(self.recovery_gain * (target - q), -cap, cap)
        u = u.copy()
        u[below] = np.maximum(u[below], rec[below])
        u[above] = np.minimum(u[above], rec[above])
        return u, out

    def _check_evasion(
        self, state, u, obstacles, distances, cap, ssm, ev, admitted=None
    ) -> EvasionResult:
        """The evasion command, verified by the SSM on the pairs within the cutoff (step 4c of
        the module docstring; ``admitted``: that check's verdict if known, ``cap`` None: the
        cap made of the SSM's v_r)."""
        if admitted is None:
            admitted = self.ssm.admits(state, ev.u, distances, obstacles, free_pairs=False)
        if admitted:
            return ev._replace(ssm_check="admissible")
        if cap is None:
            cap = _approach_cap(distances, ssm)
        # the dampers' retreat raised a joint speed, so T_s and S_p of an approaching pair:
        # solve again with |u_i| ≤ a_i T1 (T1 = T_s of the first solution: its own speeds stay
        # feasible) and every approach within v_a(T1) (then v_r ≤ v_a(T1) ≤ v_a(T_s))
        t1 = float(np.max(np.abs(ev.u) / self.ssm.deceleration))
        cap2 = np.minimum(cap, self.ssm.approach_caps(state, distances, obstacles, t1))
        again = self.evasion.compute(
            state, u, obstacles, distances, approach_cap=cap2,
            speed_cap=self.ssm.deceleration * t1,
        )  # fmt: skip
        if self.ssm.admits(state, again.u, distances, obstacles, free_pairs=False):
            return again._replace(ssm_check="stop-time capped")
        self.incidents.append(
            Incident(self._t, "evasion", "evasion command not admissible to the SSM: SSM's sent")
        )
        return again._replace(u=np.asarray(u, dtype=np.float64).copy(), ssm_check="ssm command")

    def _touching(self, distances) -> bool:
        """A pair of ``distances`` (LinkDistances) is below d_s of the contact guard."""
        if distances is None or not distances.distances.size:
            return False
        return bool(np.any(distances.distances < self._guard.params.safety))

    def _guarded(self, state, u, obstacles, state_ok, trusted):
        """Step 4d of the module docstring: ``u`` without any approach of a pair below d_s."""
        guard = self._guard
        if not obstacles:
            return u
        if not state_ok or any(
            not isinstance(o.geometry, coal.CollisionGeometry) for o in obstacles
        ):
            return np.zeros_like(u)
        try:
            distances = guard._obstacle_calc.compute(state, obstacles)
        except Exception as exc:  # a geometry Coal cannot query
            self.incidents.append(Incident(self._t, "guard", f"{type(exc).__name__}: {exc}"))
            return np.zeros_like(u)
        if not trusted and self._touching(distances):
            return np.zeros_like(u)
        return guard.compute(state, u, obstacles, distances, stopping=True).u

    # ----------------------------------------------------------------- public
    def step(
        self,
        state: RobotState,
        reference: ReferenceSample,
        obstacles: Sequence[Obstacle] = (),
        t: float = 0.0,
        *,
        q: ArrayLike | None = None,
    ) -> SafeStep:
        """One safe cycle at time ``t`` [s]; ``q`` (measured θ) updates ``state`` first."""
        self._t = float(t)
        mode, step = CycleMode.NOMINAL, None
        state_ok = True
        if q is not None:
            try:
                state.update(q)
            except Exception as exc:  # a bad measurement or a Pinocchio failure
                self.incidents.append(Incident(t, "state", f"{type(exc).__name__}: {exc}"))
                state_ok = False
        if state_ok and any(o.geometry is None for o in obstacles):
            # Coal dereferences a None geometry (a segfault, not an exception): never pass it
            self.incidents.append(Incident(t, "obstacle", "obstacle without a geometry"))
            state_ok, mode = False, CycleMode.STOP
            bad_obstacle = True
        else:
            bad_obstacle = False
        if state_ok:
            try:
                step = self._run(self.controller, state, reference, obstacles, t)
            except Exception as exc:
                self.incidents.append(Incident(t, "controller", f"{type(exc).__name__}: {exc}"))
                mode = CycleMode.FALLBACK_SPHERES
                if self.fallback is not None:
                    try:
                        step = self._run(self.fallback, state, reference, obstacles, t)
                    except Exception as exc2:
                        msg = f"{type(exc2).__name__}: {exc2}"
                        self.incidents.append(Incident(t, "fallback", msg))
                if step is None:
                    mode = CycleMode.STOP
        else:
            mode = CycleMode.STOP
        n = self.robot.nv
        nominal = np.zeros(n) if step is None else np.asarray(step.u, dtype=float)
        if not math.isfinite(float(nominal @ nominal)) and not np.isfinite(nominal).all():
            self.incidents.append(Incident(t, "controller", "non-finite command replaced by 0"))
            nominal, mode = np.zeros(n), CycleMode.STOP
        target, recovering = (
            self._recovery(state.q, nominal)
            if state_ok or bad_obstacle
            else (nominal, np.zeros(n, bool))
        )
        wd = self.watchdog.status(t) if self.watchdog is not None else None
        stop = mode == CycleMode.STOP or (wd is not None and wd.stop)
        if stop and not self._stopping:
            self.stops += 1
        self._stopping = stop
        ssm = None
        if stop:
            target = np.zeros(n)
        elif self.ssm is not None and step is not None and step.field is not None:
            ssm = self.ssm.compute(state, target, step.field.distances, obstacles)
            target = ssm.u
        # The ramp shapes stops and the resume after a stop only: rate-limiting the nominal
        # command all the time puts a lag inside the K_p = 70 s⁻¹ position loop, which then
        # oscillates (a limit cycle of ~1 rad/s, measured in Experiment 1).
        ramped = stop or self._resuming
        if stop:
            u = self.ramp(target)
            self._resuming = True
        elif self._resuming:
            u = self.ramp(target)
            self._resuming = not np.array_equal(u, target)
        else:
            u = target
        trusted = wd is None or not wd.stop  # a watchdog stop: the obstacles are stale
        if self._guard is not None and ramped and (self.evasion is None or step is None):
            u = self._guarded(state, u, obstacles, state_ok, trusted)
        ev = None
        if self.evasion is not None and step is not None:
            distances = step.field.distances if step.field is not None else None
            capped = ssm is not None and distances is not None and distances.distances.size
            if capped and self.verify_evasion and fast.enabled() and _KERNELS and _daqp.available():
                # the rows capped by the SSM's v_r, the QP and the SSM's check in one call
                admit = self.ssm.within_check(state, distances, obstacles)
                ev, ok = self.evasion._tail(
                    state, u, obstacles, distances, ssm.directed_speed, True, None, stop, admit
                )
                if not ok:  # (ok: ev.ssm_check is "admissible")
                    ev = self._check_evasion(state, u, obstacles, distances, None, ssm, ev, ok)
            else:
                cap = _approach_cap(distances, ssm) if capped else None
                ev = self.evasion.compute(
                    state, u, obstacles, distances, approach_cap=cap, stopping=stop
                )
                if self.verify_evasion and ssm is not None and distances is not None:
                    ev = self._check_evasion(state, u, obstacles, distances, cap, ssm, ev)
            u = ev.u
            if not trusted and self._touching(distances):
                u = np.zeros_like(u)  # step 4d: stale obstacles and a person within d_s
        if ev is not None and u is ev.solution.u and self._box_is_limits:
            # u is the QP's point, clipped into ℓ ≤ u ≤ h (a speed cap only shrinks the box):
            # |u_i| ≤ θ̇_max,i, so limit_command's scale is 1 (|u_i|/θ̇_max,i ≤ 1, division is
            # monotone), and h_i ≤ max(0, (θ_max,i − m − θ_i)/Δt), the same expression, likewise
            # ℓ_i: nothing is clipped and limit_command would return u itself
            final = u
        elif (
            fast.enabled()
            and _KERNELS
            and _KERNELS["within_limits"](
                u, state.q, self._lo, self._hi, self._vmax, self.dt, self._margin
            )
        ):
            final = u  # limit_command would return u itself (its tests, compiled)
        else:
            final = limit_command(
                u, state.q, self._lo, self._hi, self._vmax, self.dt, self._margin
            ).u
        self.ramp.u = final  # ramp.reset(final) without its check: final is (n,), finite
        self._held = self._last
        self._last = final
        return SafeStep(final.copy(), nominal, step, ssm, wd, mode, recovering, ev)

    def finish_cycle(self, elapsed: float) -> NDArray[np.float64]:
        """The command to apply after a cycle that took ``elapsed`` [s] of compute.

        On time: the new command. An overrun (``elapsed`` > budget) is counted, and for this
        period the drive still runs the previous cycle's command (the new one arrives late and
        takes effect one period later — the one period of command latency in T_r). Both are
        outputs of this layer, so finite, within the limits and within the ramp.
        """
        if elapsed > self.overrun_budget:
            self.overruns += 1
            self.incidents.append(
                Incident(self._t, "overrun", f"cycle took {elapsed * 1e3:.2f} ms")
            )
            return self._held.copy()
        return self._last.copy()


def _approach_cap(distances, ssm: SSMResult) -> NDArray[np.float64]:
    """The evasion's approach cap from the SSM: max(v_r, 0) of each pair within the cutoff
    (``directed_speed``), inf for a free pair, shape (n_l, n_o) [m/s]."""
    return np.where(distances.within, np.maximum(ssm.directed_speed, 0.0), np.inf)
