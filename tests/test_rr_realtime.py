"""Real-time scheduling helpers: what they change is undone, and they say what they did."""

from __future__ import annotations

import gc
import os
import subprocess
import sys

import pytest

from hrica._realtime import (
    control_cpu,
    freeze_gc,
    limit_blas_threads,
    perception_cpus,
    promote,
    realtime_permitted,
)

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="Linux only")


def test_control_and_perception_cpus_partition_the_allowed_cpus():
    allowed = os.sched_getaffinity(0)
    cpu, others = control_cpu(), perception_cpus()
    if len(allowed) < 2:
        assert cpu is None and others is None
    else:
        assert cpu in allowed and others == allowed - {cpu} and others


def test_promotion_is_undone_by_restore_or_reported_as_not_permitted():
    policy, switch = os.sched_getscheduler(0), sys.getswitchinterval()
    affinity = os.sched_getaffinity(0)
    p = promote(priority=10, cpus=control_cpu())
    try:
        assert p.realtime == realtime_permitted()
        if p.realtime:
            assert p.policy == "SCHED_FIFO 10" and p.threads >= 1
            assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
            assert sys.getswitchinterval() < switch
            if p.cpus is not None:
                assert os.sched_getaffinity(0) == set(p.cpus)
        else:
            assert p.policy.startswith("normal (") and p.threads == 0
    finally:
        p.restore()
    assert os.sched_getscheduler(0) == policy
    assert os.sched_getaffinity(0) == affinity
    assert sys.getswitchinterval() == switch


def test_frozen_objects_are_left_out_of_collections_until_unfrozen():
    try:
        freeze_gc()
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
    assert gc.get_freeze_count() == 0


def test_blas_thread_limit_reports_what_it_did():
    import numpy  # noqa: F401  (loads OpenBLAS)

    assert limit_blas_threads(1) in ("OpenBLAS: 1 thread", "OpenBLAS: not found")


def test_own_cpu_share_starts_a_session_of_its_own_with_the_groups_nice():
    # in a child: setsid and nice cannot be undone in this process (+5 is always permitted)
    import subprocess
    from pathlib import Path

    code = (
        "import os\n"
        "from hrica._realtime import own_cpu_share\n"
        "print(own_cpu_share(5))\n"
        "print(os.getsid(0) == os.getpid(), os.getpriority(os.PRIO_PROCESS, 0))\n"
    )
    root = str(Path(__file__).resolve().parents[1])
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=root), timeout=60, check=True)  # fmt: skip
    said, facts = out.stdout.strip().splitlines()
    assert facts == "True 5"  # a session leader, nice +5
    assert said.startswith("own session") and said.endswith("nice 5")
    if Path("/proc/self/autogroup").exists():
        assert "group nice 5" in said


def test_sleep_until_never_returns_before_the_deadline_and_sleeps_only_until_the_spin(
    monkeypatch,
):
    import time

    from hrica import _realtime

    slept: list[float] = []
    real_sleep = time.sleep

    def record(s: float) -> None:
        slept.append(s)
        real_sleep(s)

    for delay in (0.0002, 0.002, 0.004):
        slept.clear()
        monkeypatch.setattr(_realtime.time, "sleep", record)
        deadline = time.perf_counter() + delay
        _realtime.sleep_until(deadline, spin_s=0.0005)
        monkeypatch.undo()
        assert time.perf_counter() >= deadline
        if delay <= 0.0005:
            assert slept == []  # all of it polled
        else:
            assert len(slept) == 1 and slept[0] <= delay - 0.0005 + 1e-6


def test_sleep_until_lets_the_other_threads_run_while_it_polls():
    """The polling part releases the GIL: a thread that needs it (Robot Raconteur's, taking
    in a command) runs during the poll, not only after the switch interval (here 1 s)."""
    import sys
    import threading
    import time

    from hrica import _realtime

    count, stop = [0], threading.Event()

    def other() -> None:
        while not stop.is_set():
            count[0] += 1
            time.sleep(1e-5)  # gives the GIL up; needs it back to go on

    interval = sys.getswitchinterval()
    thread = threading.Thread(target=other, daemon=True)
    thread.start()
    try:
        time.sleep(0.01)
        sys.setswitchinterval(1.0)
        before = count[0]
        _realtime.sleep_until(time.perf_counter() + 0.03, spin_s=0.03)  # all of it polled
        during = count[0] - before
    finally:
        sys.setswitchinterval(interval)
        stop.set()
        thread.join(5.0)
    assert during >= 5


def test_keep_freed_memory_serves_frame_sized_blocks_from_the_heap_not_fresh_mappings():
    code = (
        "import ctypes, numpy as np\n"
        "class M(ctypes.Structure):\n"
        "    _fields_ = [(n, ctypes.c_size_t) for n in ('arena', 'ordblks', 'smblks', 'hblks',"
        " 'hblkhd', 'usmblks', 'fsmblks', 'uordblks', 'fordblks', 'keepcost')]\n"
        "libc = ctypes.CDLL('libc.so.6'); libc.mallinfo2.restype = M\n"
        "def mapped(): return libc.mallinfo2().hblkhd\n"
        # 8 MB: by default a fresh mapping per array; after keep_freed_memory from the heap
        "m = mapped(); a = np.ones(1 << 20); before = mapped() > m; del a\n"
        "from hrica._realtime import keep_freed_memory\n"
        "print(keep_freed_memory())\n"
        "m = mapped(); a = np.ones(1 << 20); print(before, mapped() == m)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    if "mallinfo2" in run.stderr or "libc.so.6" in run.stderr:
        pytest.skip("not glibc >= 2.33")
    assert run.returncode == 0, run.stderr
    assert run.stdout.split("\n")[:2] == ["heap: kept (mallopt)", "True True"]
