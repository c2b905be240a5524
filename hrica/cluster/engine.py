"""Run independent tasks serially or as Ray tasks, with the same results either way.

The unit of work is a plain function of picklable arguments (one soak scenario: ``cfg`` and
its index). Serially it runs in this process; with Ray each call is a task on a local Ray
started for the run (``address=None``) or on an existing cluster (``address="ray://…"``,
``"auto"``, or the ``RAY_ADDRESS`` environment variable). A scenario's result depends only on
its seed and index (the soak's deterministic clock), so the backend changes the wall time,
never a number.

Failures:

* a task whose **worker process died** (killed, out of memory, a crashed native library) is
  submitted once more and reported in :attr:`Batch.retried`; a second death is reported in
  :attr:`Batch.failed` and the run goes on;
* an **exception raised by the task itself** is a bug or bad input, the same in any backend:
  it propagates, as it does serially;
* **Ctrl-C** cancels what is still running and returns what finished, with
  :attr:`Batch.interrupted` set.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .._progress import Progress
from ..exceptions import ConfigurationError, InvalidParameterError

__all__ = ["Batch", "run_tasks"]


@dataclass
class Batch:
    """What :func:`run_tasks` returns.

    Attributes:
        results: ``{key: result}`` of every finished task.
        retried: Keys whose worker died once and that were run again.
        failed: ``{key: message}`` of tasks whose worker died twice.
        interrupted: The run was stopped by Ctrl-C before every task finished.
        backend: ``"serial"`` or ``"ray"``; workers: parallel workers used.
        wall_time_s: Measured wall time of the whole batch [s] (reported, never used).
    """

    results: dict[Any, Any] = field(default_factory=dict)
    retried: list[Any] = field(default_factory=list)
    failed: dict[Any, str] = field(default_factory=dict)
    interrupted: bool = False
    backend: str = "serial"
    workers: int = 1
    wall_time_s: float = 0.0


def run_tasks(
    fn: Callable[..., Any],
    calls: Sequence[tuple[Any, tuple[Any, ...]]],
    *,
    ray: bool | str = False,
    workers: int | None = None,
    progress: bool | None = None,
    label: str = "tasks",
    on_result: Callable[[Any, Any], None] | None = None,
) -> Batch:
    """Run ``fn(*args)`` for every ``(key, args)`` of ``calls``.

    Args:
        fn: A module-level function (Ray pickles it by reference).
        calls: ``(key, args)`` pairs; keys are unique and name the results.
        ray: False: serially in this process. True or ``"local"``: a local Ray started for
            this run. Any other string: the address of an existing Ray cluster. The
            ``RAY_ADDRESS`` environment variable is used when ``ray`` is True and it is set.
        workers: Parallel workers of a local Ray (default: the machine's cores).
        progress: Progress bar on stderr (default: on a terminal).
        label: Progress bar label.
        on_result: Called as ``on_result(key, result)`` in this process, in completion order,
            as each task finishes (to write a resumable table).

    Raises:
        InvalidParameterError: Duplicate keys or ``workers`` < 1.
        ConfigurationError: Ray requested but not installed.
    """
    keys = [k for k, _ in calls]
    if len(set(keys)) != len(keys):
        raise InvalidParameterError("run_tasks: the keys of calls must be unique")
    if workers is not None and int(workers) < 1:
        raise InvalidParameterError(f"workers must be ≥ 1, got {workers!r}")
    t0 = time.perf_counter()
    if ray is False or ray is None:
        batch = _serial(fn, calls, progress, label, on_result)
    else:
        address = None if ray in (True, "local") else str(ray)
        if ray is True and os.environ.get("RAY_ADDRESS"):
            address = os.environ["RAY_ADDRESS"]
        batch = _on_ray(fn, calls, address, workers, progress, label, on_result)
    batch.wall_time_s = time.perf_counter() - t0
    return batch


def _serial(fn, calls, progress, label, on_result) -> Batch:
    batch = Batch()
    with Progress(len(calls), label, enabled=progress) as bar:
        try:
            for i, (key, args) in enumerate(calls):
                batch.results[key] = result = fn(*args)
                if on_result is not None:
                    on_result(key, result)
                bar.update(i + 1)
        except KeyboardInterrupt:
            batch.interrupted = True
    return batch


def _on_ray(fn, calls, address, workers, progress, label, on_result) -> Batch:
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ConfigurationError(
            "running on Ray needs the `ray` package: pip install 'hrica[cluster]'"
        ) from exc
    from ray.exceptions import RayError, RayTaskError

    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = dict(
            include_dashboard=False, log_to_driver=False, configure_logging=False
        )
        if address is None:
            kwargs["num_cpus"] = int(workers or os.cpu_count() or 1)
        else:
            kwargs["address"] = address
        ray.init(**kwargs)
    batch = Batch(backend="ray", workers=int(ray.cluster_resources().get("CPU", 1)))
    # one attempt per submission: a death is retried here, once, so that it can be reported
    remote = ray.remote(max_retries=0, num_cpus=1)(fn)
    pending: dict[Any, tuple[Any, tuple[Any, ...], int]] = {}
    for key, args in calls:
        pending[remote.remote(*args)] = (key, args, 0)
    done = 0
    try:
        with Progress(len(calls), label, enabled=progress) as bar:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                ref = ready[0]
                key, args, attempt = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayTaskError as exc:  # raised by fn itself: as serially
                    cause = exc.as_instanceof_cause()
                    raise cause from None
                except RayError as exc:  # the worker died (WorkerCrashedError, …)
                    if attempt == 0:
                        batch.retried.append(key)
                        pending[remote.remote(*args)] = (key, args, 1)
                        continue
                    batch.failed[key] = f"{type(exc).__name__}: {exc}".splitlines()[0]
                    done += 1
                    bar.update(done)
                    continue
                batch.results[key] = result
                if on_result is not None:
                    on_result(key, result)
                done += 1
                bar.update(done)
    except KeyboardInterrupt:
        batch.interrupted = True
        for ref in pending:
            ray.cancel(ref, force=True)
    finally:
        if started_here:
            ray.shutdown()
    return batch
