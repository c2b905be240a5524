r"""Real-time scheduling of a control process on a shared PC: priority, CPU affinity, GC, GIL.

Measured on the project's 2-core machine (``hrica bench rr``, issue #16), a Python control
loop and the simulated robot beside it lose 40–150 ms at a time to four causes, worst first:

1. **Full (generation-2) garbage collections**: every few seconds CPython walks every object
   of the process (Pinocchio, Coal, Robot Raconteur and numpy bindings: hundreds of
   thousands), 40–150 ms with the GIL held. :func:`freeze_gc` moves everything allocated
   during set-up out of the collector's reach (``gc.freeze``), so a later full collection
   only walks what the loop allocated since: ≈ 1 ms.
2. **CPU starvation**: CPU-bound processes beside the loop (tests, the perception process, a
   compiler) get the same time slices; a woken loop thread may wait 10–20 ms for a core.
   :func:`promote` puts every thread of the process in ``SCHED_FIFO`` (Linux real-time
   class: it preempts every normal process at once), optionally pinned to one CPU.
3. **The GIL**: a thread waiting for the GIL waits up to ``sys.getswitchinterval()`` (5 ms)
   for a busy Python thread (Robot Raconteur callbacks, the frame receiver) to hand it over;
   :func:`promote` lowers the interval to :data:`SWITCH_INTERVAL_S` while promoted.
4. **BLAS threads**: OpenBLAS starts a helper thread per core when numpy is imported; they
   spin after each call, and pinned to the loop's CPU they cost 3–4 % overruns (perception
   pinned to one CPU with them: 0 frames/s). :func:`limit_blas_threads` sets numpy's OpenBLAS
   to one thread at run time (``OPENBLAS_NUM_THREADS=1`` only works before numpy is imported);
   :func:`promote` calls it.

``SCHED_FIFO`` needs root or an ``rtprio`` limit (Linux: ``ulimit -r``; e.g.
``@realtime - rtprio 50`` in ``/etc/security/limits.conf`` and the user in group
``realtime``). Without it :func:`promote` changes nothing and says so in its
:class:`Promotion` (``policy`` starts with ``"normal"``); the loop then runs as a normal process.
Linux keeps 5 % of every second for normal processes (``sched_rt_runtime_us``), so a
real-time loop that never sleeps cannot lock the machine up. Other systems: no promotion.

CPU convention on a multi-core machine: the control loop is pinned to :func:`control_cpu`
(the last CPU it may use) and a simulated robot on the same machine (``serve-sim``) to
:func:`perception_cpus` (all the others). (Unpinned, the robot's clock thread, at a higher
real-time priority than the loop, preempted it on its own core: 1–4 % overruns under load.)
**The perception process** (the remote experiment's operator, synthetic Kinect and
perception, ≈ 27 ms of CPU per 33 ms frame here) stays a *normal* process, never real-time:
real-time, it would use most of a core beside the loop and trip the kernel's real-time
throttling (``sched_rt_runtime_us``: 95 % per CPU), which would then stall the loop itself.
Being normal, it can never delay the loop or the robot; what it must get is the CPU time they
leave, against the other users of the machine. Linux's autogroups (``sched_autogroup_enabled``,
on here) share CPU time between *sessions* first, so the worker's nice value alone did
nothing against other engineers' shells (3 frames/s at nice 0 and at nice −10, load 5–8).
:func:`own_cpu_share` starts a session of its own for it and sets that group's nice to
:data:`PERCEPTION_NICE` (and the process's nice, for machines without autogroups): measured
in ``hrica bench rr --with-operator`` at load 5–6, 3 → 23 frames/s, render 68 → 35 ms.
Affinity: when the loop can be real-time (:func:`realtime_permitted`) the worker is not
pinned (it uses the idle time of both cores; the loop preempts it at once on its own);
otherwise it is pinned to :func:`perception_cpus`, off the loop's core.

**Robot Raconteur's own threads.** Its Python wire connection converted *every* state the
robot published into Python objects on Robot Raconteur's threads, with the GIL held, to fire
``WireValueChanged`` — 500 conversions a second of 0.1–0.4 ms (354 ms of GIL time in 2 s),
competing with the loop on its pinned CPU. The client's wire (:mod:`hrica.rr.wire`) converts
a state only when the loop reads it and it is new; see :mod:`hrica.bench.rr` for what the
round trip consists of.
"""

from __future__ import annotations

import ctypes
import gc
import os
import sys
import time
from typing import NamedTuple

__all__ = [
    "SWITCH_INTERVAL_S",
    "Promotion",
    "control_cpu",
    "freeze_gc",
    "keep_freed_memory",
    "limit_blas_threads",
    "perception_cpus",
    "promote",
    "realtime_permitted",
    "reset_to_normal",
    "sleep_until",
]

SWITCH_INTERVAL_S = 2e-4
"""GIL switch interval while promoted [s] (CPython's default is 5 ms)."""


def _allowed_cpus() -> set[int]:
    try:
        return set(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return set()


def realtime_permitted() -> bool:
    """This process may enter ``SCHED_FIFO`` (root, or an ``rtprio`` limit above 0; Linux)."""
    if not hasattr(os, "SCHED_FIFO"):
        return False
    try:
        import resource

        if resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0:
            return True
    except (ImportError, AttributeError, OSError, ValueError):
        pass
    return os.geteuid() == 0


def control_cpu() -> int | None:
    """The CPU reserved for the control loop: the last one allowed, None on a 1-CPU machine."""
    cpus = _allowed_cpus()
    return max(cpus) if len(cpus) >= 2 else None


def perception_cpus() -> set[int] | None:
    """The CPUs of the perception process: all allowed but :func:`control_cpu` (None: no pin)."""
    cpu = control_cpu()
    return None if cpu is None else _allowed_cpus() - {cpu}


_BLAS_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)


def limit_blas_threads(n: int = 1) -> str:
    """Set every OpenBLAS loaded in this process to ``n`` threads; say what was done.

    Returns:
        ``"OpenBLAS: 1 thread"`` or ``"OpenBLAS: not found"``.
    """
    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower()}
    except OSError:
        return "OpenBLAS: not found"
    done = 0
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SETTERS:
            setter = getattr(lib, name, None)
            if setter is not None:
                setter(ctypes.c_int(n))
                done += 1
                break
    return f"OpenBLAS: {n} thread{'s' if n != 1 else ''}" if done else "OpenBLAS: not found"


def freeze_gc() -> None:
    """Collect once, then exclude every object alive now from later collections (gc.freeze)."""
    gc.collect()
    gc.freeze()


class Promotion(NamedTuple):
    """What :func:`promote` did; :meth:`restore` undoes it.

    Attributes:
        policy: ``"SCHED_FIFO 40"`` or ``"normal (<why not>)"``.
        threads: Threads promoted.
        cpus: The CPUs the threads were pinned to (None: not pinned).
        saved: ``(tid, policy, priority, affinity)`` of each thread before.
        switch_interval_s: The GIL switch interval before [s].
    """

    policy: str
    threads: int
    cpus: frozenset[int] | None
    saved: tuple[tuple[int, int, int, frozenset[int]], ...]
    switch_interval_s: float

    @property
    def realtime(self) -> bool:
        """The threads run in the real-time class."""
        return self.policy.startswith("SCHED_FIFO")

    def restore(self) -> None:
        """Put every still-running thread back to its policy, priority and affinity."""
        for tid, policy, priority, cpus in self.saved:
            try:
                os.sched_setscheduler(tid, policy, os.sched_param(priority))
                if self.cpus is not None:
                    os.sched_setaffinity(tid, cpus)
            except OSError:  # the thread ended meanwhile
                pass
        sys.setswitchinterval(self.switch_interval_s)


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def promote(
    priority: int = 40, cpus: int | set[int] | None = None, reset_on_fork: bool = True
) -> Promotion:
    """Every thread of this process into ``SCHED_FIFO`` at ``priority``, optionally on ``cpus``.

    Args:
        priority: Real-time priority, 1–99 (the robot's clock should be above the client's).
        cpus: Pin the threads to this CPU or these CPUs (None: leave the affinity alone).
        reset_on_fork: Children forked later (processes *and* threads) start as normal
            processes (``SCHED_RESET_ON_FORK``), so a perception process spawned from a
            promoted thread does not compete at real-time priority.

    Returns:
        The :class:`Promotion` (``policy`` says ``"normal (...)"`` when the OS refused).
    """
    switch = sys.getswitchinterval()
    pin = None if cpus is None else frozenset({cpus} if isinstance(cpus, int) else cpus)
    if not hasattr(os, "SCHED_FIFO"):
        return Promotion("normal (no SCHED_FIFO on this OS)", 0, None, (), switch)
    flags = os.SCHED_FIFO | (os.SCHED_RESET_ON_FORK if reset_on_fork else 0)
    saved = []
    for tid in _threads():
        try:
            before = (
                tid,
                os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK,
                os.sched_getparam(tid).sched_priority,
                frozenset(os.sched_getaffinity(tid)),
            )
            os.sched_setscheduler(tid, flags, os.sched_param(priority))
        except PermissionError as exc:
            Promotion("", 0, pin, tuple(saved), switch).restore()
            return Promotion(
                f"normal (SCHED_FIFO not permitted: {exc.strerror}; needs root or an rtprio "
                "limit, see hrica._realtime)",
                0,
                None,
                (),
                switch,
            )
        except OSError:  # the thread ended meanwhile
            continue
        saved.append(before)
        if pin is not None:
            try:
                os.sched_setaffinity(tid, pin)
            except OSError:
                pass
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    limit_blas_threads(1)
    return Promotion(f"SCHED_FIFO {priority}", len(saved), pin, tuple(saved), switch)


#: glibc's ``mallopt`` parameters: M_TRIM_THRESHOLD, M_MMAP_THRESHOLD [bytes].
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def keep_freed_memory(limit: int = 1 << 25) -> str:
    """Let glibc keep freed memory for reuse (as a real-time process should), say what was done.

    Called by :func:`reset_to_normal` (the perception process) and ``hrica bench perception``.

    A frame's temporary arrays (MBs with shadows and two cameras) are by default mmap-ed
    fresh and returned to the system on every frame, so every page is faulted in and
    zeroed again: measured here, 35.0 → 30.5 ms of CPU per two-camera frame (one camera
    and the paper pipeline: within noise). Blocks up to ``limit`` bytes then come from the
    heap, which is not trimmed below 1 GiB.

    Returns:
        ``"heap: kept (mallopt)"`` or ``"heap: default (no glibc)"``.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        ok = libc.mallopt(_M_TRIM_THRESHOLD, 1 << 30) and libc.mallopt(_M_MMAP_THRESHOLD, limit)
    except (OSError, AttributeError):
        ok = 0
    return "heap: kept (mallopt)" if ok else "heap: default (no glibc)"


def reset_to_normal(cpus: set[int] | None = None, nice: int = 0) -> str:
    """Make this process a normal one (``SCHED_OTHER``), on ``cpus``, ``nice`` steps lower.

    For a helper process (the perception) started from a real-time one; its freed frame
    buffers are kept for reuse (:func:`keep_freed_memory`). Returns what was applied, e.g.
    ``"SCHED_OTHER nice 0 on CPUs [0] heap: kept (mallopt)"``.
    """
    out = []
    if hasattr(os, "SCHED_OTHER"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            out.append("SCHED_OTHER")
        except OSError:
            pass
    if nice:
        try:
            os.nice(nice)
        except OSError:
            pass
    out.append(f"nice {os.getpriority(os.PRIO_PROCESS, 0)}" if hasattr(os, "getpriority") else "")
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            out.append(f"on CPUs {sorted(cpus)}")
        except OSError:
            pass
    out.append(keep_freed_memory())
    return " ".join(x for x in out if x)


PERCEPTION_NICE = -10
"""Nice value of the perception process's own scheduling group (:func:`own_cpu_share`)."""


def own_cpu_share(nice: int = PERCEPTION_NICE) -> str:
    """Give this (normal) process its own CPU share against the other users of the machine.

    Linux with ``sched_autogroup_enabled`` (the default on desktops and on the project's
    machine) shares CPU time between *sessions* (autogroups) first, and a process's nice
    value only counts within its session: a perception process at nice −10 still got 1/N of
    the CPU beside N busy shells (measured: 3 frames/s at nice 0 and at nice −10). So this
    starts a session of its own (``setsid``: a new autogroup), sets that group's nice
    (``/proc/self/autogroup``) and the process's own (for machines without autogroups).
    Negative values need root, ``CAP_SYS_NICE`` or an ``RLIMIT_NICE``; what was refused
    stays at 0. It stays a normal process: it can never delay a real-time one (the loop,
    the robot), and cannot trip the kernel's real-time throttling, which a real-time
    perception using most of a core beside the loop would.

    Returns:
        What was applied, e.g. ``"own session, group nice -10, nice -10"``.
    """
    out = []
    try:
        os.setsid()
        out.append("own session")
    except OSError:  # already a session or group leader
        pass
    try:
        with open("/proc/self/autogroup", "w", encoding="ascii") as f:
            f.write(str(int(nice)))
    except OSError:
        pass
    try:
        with open("/proc/self/autogroup", encoding="ascii") as f:
            out.append(f"group nice {f.read().split()[-1]}")
    except (OSError, IndexError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, int(nice))
    except (OSError, AttributeError):
        pass
    if hasattr(os, "getpriority"):
        out.append(f"nice {os.getpriority(os.PRIO_PROCESS, 0)}")
    return ", ".join(out)


#: The last part of a period spent polling the clock instead of sleeping [s]: on an idle
#: virtual machine a sleeping vCPU wakes up late (measured: the robot's tick gaps reached
#: 7.4 ms with nothing else running), a polling one does not.
SPIN_S = 0.5e-3


def sleep_until(deadline: float, spin_s: float = SPIN_S) -> None:
    """Sleep until ``time.perf_counter()`` reaches ``deadline`` [s]: ``time.sleep`` up to
    ``spin_s`` before it, then poll the clock (the wake-up of a sleeping CPU is not late by
    more than the sleep part).

    Each poll yields (``os.sched_yield``, which releases the GIL): a bare ``pass`` loop held
    the GIL and, in ``SCHED_FIFO`` with every thread of the process pinned to the same CPU,
    the CPU itself, so Robot Raconteur's threads could not take in a command (robot side)
    or a state (client side) during the last 0.5 ms of a period; a command that arrived
    then missed the tick. Measured with ``hrica bench rr``, 3 + 3 alternating runs at load
    10–12: round trip median 2.33–2.35 ms with the bare loop, 1.76–1.99 ms yielding; p99
    3.33–3.41 → 2.78–3.08 ms.
    """
    rest = deadline - time.perf_counter() - spin_s
    if rest > 0:
        time.sleep(rest)
    while time.perf_counter() < deadline:
        _yield()


_yield = getattr(os, "sched_yield", lambda: time.sleep(0))
