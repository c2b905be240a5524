"""The safety log: one record per control cycle, written to ``.npz`` without dropping any.

Records go into preallocated chunks of :data:`CHUNK` cycles (no per-record allocation, no
growing arrays: a 500 Hz loop appends in a few microseconds), and :meth:`SafetyLog.save`
concatenates them once at the end. :func:`load_safety_log` reads the file back.

Fields per cycle (shape of one record):

=================== ======== =========================================================
field               shape    meaning
=================== ======== =========================================================
t                   ()       time [s]
q                   (n,)     joint angles θ [rad]
u                   (n,)     command sent [rad/s]
link_distance       (L,)     distance of each measured link to the closest obstacle [m]
                             (inf: nothing within η_lim)
weight_max          ()       max_i W_ii of the joint-limit weighting (eq 8; inf: a joint
                             at/over its limit)
clipped             ()       joints whose outward motion was cut at a position bound
repulsion           ()       ‖f_r‖ of the end-effector repulsion [m/s] (0: inactive)
ssm_scale           ()       SSM scale s (1: not limiting, 0: stopped)
separation          ()       smallest separation S [m] (inf: no obstacle)
protective          ()       S_p of the critical pair [m]
watchdog            ()       :class:`~hrica.safety.WatchdogState` (0: OK)
mode                ()       :class:`~hrica.safety.CycleMode` (0 nominal, 1 sphere fallback,
                             2 stop)
obstacles           ()       number of obstacles
cycle_time          ()       controller wall time [s]
overrun             ()       the cycle took longer than its period
=================== ======== =========================================================
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..exceptions import InvalidParameterError
from .layer import Incident, SafeStep

__all__ = ["CHUNK", "SafetyLog", "SafetyLogData", "load_safety_log"]

#: Records per preallocated chunk.
CHUNK = 4096

_SCALARS = {
    "t": np.float64,
    "weight_max": np.float64,
    "clipped": np.int16,
    "repulsion": np.float64,
    "ssm_scale": np.float64,
    "separation": np.float64,
    "protective": np.float64,
    "watchdog": np.int8,
    "mode": np.int8,
    "obstacles": np.int32,
    "cycle_time": np.float64,
    "overrun": np.bool_,
}


class SafetyLogData(NamedTuple):
    """A loaded safety log (K records, n joints, L links); fields as in the module docstring.

    Attributes:
        t, weight_max, clipped, repulsion, ssm_scale, separation, protective, watchdog, mode,
            obstacles, cycle_time, overrun: shape (K,).
        q, u: shape (K, n). link_distance: shape (K, L).
        link_names: The L link names. incidents: (t, kind, message) of every incident.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    u: NDArray[np.float64]
    link_distance: NDArray[np.float64]
    weight_max: NDArray[np.float64]
    clipped: NDArray[np.int16]
    repulsion: NDArray[np.float64]
    ssm_scale: NDArray[np.float64]
    separation: NDArray[np.float64]
    protective: NDArray[np.float64]
    watchdog: NDArray[np.int8]
    mode: NDArray[np.int8]
    obstacles: NDArray[np.int32]
    cycle_time: NDArray[np.float64]
    overrun: NDArray[np.bool_]
    link_names: tuple[str, ...]
    incidents: tuple[Incident, ...]

    def __len__(self) -> int:  # type: ignore[override]
        return len(self.t)


class SafetyLog:
    """Append-only per-cycle safety records (see the module docstring).

    Args:
        n: Number of joints.
        link_names: Names of the measured links (L of them).
        chunk: Records per preallocated chunk.
    """

    def __init__(self, n: int, link_names: list[str] | tuple[str, ...], chunk: int = CHUNK):
        if int(n) <= 0 or int(chunk) <= 0:
            raise InvalidParameterError(f"n and chunk must be > 0, got {n!r}, {chunk!r}")
        self.n, self.link_names, self.chunk = int(n), tuple(link_names), int(chunk)
        self._chunks: list[dict[str, np.ndarray]] = []
        self._i = self.chunk  # index in the current chunk (full: allocate on next record)
        self.count = 0
        self.incidents: list[Incident] = []

    def _new_chunk(self) -> None:
        c, n, n_l = self.chunk, self.n, len(self.link_names)
        d = {k: np.zeros(c, dtype=v) for k, v in _SCALARS.items()}
        d["q"] = np.zeros((c, n))
        d["u"] = np.zeros((c, n))
        d["link_distance"] = np.full((c, n_l), np.inf)
        self._chunks.append(d)
        self._i = 0

    def record(
        self,
        t: float,
        q: NDArray[np.float64],
        safe: SafeStep,
        *,
        obstacles: int = 0,
        cycle_time: float = 0.0,
        overrun: bool = False,
        u: NDArray[np.float64] | None = None,
    ) -> None:
        """Append one cycle (``u`` defaults to ``safe.u``: pass what was actually sent)."""
        if self._i >= self.chunk:
            self._new_chunk()
        c, i = self._chunks[-1], self._i
        c["t"][i] = t
        c["q"][i] = q
        c["u"][i] = safe.u if u is None else u
        step = safe.step
        if step is not None:
            c["weight_max"][i] = float(np.max(step.control.weights))
            c["clipped"][i] = int(np.count_nonzero(step.control.clipped))
            if step.field is not None:
                d = step.field.distances
                if d.distances.shape[1]:
                    c["link_distance"][i] = d.nearest_in_range()
            if step.repulsion is not None:
                f = step.repulsion.f_r
                c["repulsion"][i] = float(np.sqrt(f @ f))
        else:
            c["weight_max"][i] = np.nan
        c["ssm_scale"][i] = safe.scale
        if safe.ssm is not None:
            c["separation"][i] = safe.ssm.separation
            c["protective"][i] = safe.ssm.protective_distance
        else:
            c["separation"][i] = np.inf
            c["protective"][i] = 0.0
        c["watchdog"][i] = 0 if safe.watchdog is None else int(safe.watchdog.state)
        c["mode"][i] = int(safe.mode)
        c["obstacles"][i] = obstacles
        c["cycle_time"][i] = cycle_time
        c["overrun"][i] = overrun
        self._i += 1
        self.count += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """All records so far, concatenated: field → array of K records."""
        keys = [*_SCALARS, "q", "u", "link_distance"]
        if not self._chunks:
            n, n_l = self.n, len(self.link_names)
            out = {k: np.zeros(0, dtype=v) for k, v in _SCALARS.items()}
            out.update(q=np.zeros((0, n)), u=np.zeros((0, n)), link_distance=np.zeros((0, n_l)))
            return out
        parts = [*self._chunks[:-1], {k: v[: self._i] for k, v in self._chunks[-1].items()}]
        return {k: np.concatenate([p[k] for p in parts]) for k in keys}

    def save(self, path: str | Path) -> Path:
        """Write every record, the link names and the incidents to ``path`` (``.npz``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        inc = self.incidents
        np.savez_compressed(
            path,
            **self.arrays(),
            link_names=np.array(self.link_names, dtype=str),
            incident_t=np.array([x.t for x in inc], dtype=float),
            incident_kind=np.array([x.kind for x in inc], dtype=str),
            incident_message=np.array([x.message for x in inc], dtype=str),
        )
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


def load_safety_log(path: str | Path) -> SafetyLogData:
    """Read a file written by :meth:`SafetyLog.save`.

    Raises:
        InvalidParameterError: the file is missing or not a safety log.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InvalidParameterError(f"cannot read safety log {path}: {exc}") from exc
    need = [*_SCALARS, "q", "u", "link_distance", "link_names"]
    missing = [k for k in need if k not in data]
    if missing:
        raise InvalidParameterError(f"{path} is not a safety log: missing fields {missing}")
    incidents = tuple(
        Incident(float(t), str(k), str(m))
        for t, k, m in zip(
            data["incident_t"], data["incident_kind"], data["incident_message"], strict=True
        )
    )
    fields = {k: data[k] for k in [*_SCALARS, "q", "u", "link_distance"]}
    return SafetyLogData(
        **fields, link_names=tuple(str(x) for x in data["link_names"]), incidents=incidents
    )
