r"""Parameter sweeps: soak scenarios over a grid of settings, one table row per scenario.

A sweep file (TOML)::

    [sweep]
    scenarios = 100          # per settings row
    seed = 0                 # scenario i of every row is seeded by (seed, i)

    [base]                   # SoakConfig fields shared by every row
    duration_s = 2.5
    kinect_every = 0

    [grid]                   # the Cartesian product of these lists
    safety = ["ssm", "off"]
    human_speed = [[0.5, 1.0], [1.0, 1.6]]

    [base.ssm]               # the SSM's terms (SSMParameters)
    human_speed = 1.6

    # or explicit rows, instead of or beside [grid]:
    # [[rows]]
    # safety = "ssm"
    # fault_probability = 0.0

Every key is a field of :class:`~hrica.safety.soak.SoakConfig` (an unknown key is refused with
the list of valid ones). The results table has one row per scenario: the settings (one column
per swept key, plus ``settings_id``), ``seed``, ``index`` and the scenario's outcome
(:data:`RESULT_COLUMNS`); ``occlusion`` is the setting the Kinect scenarios used (unset: the
safety profile's default, :func:`~hrica.runner.resolve_occlusion`). It is written as Parquet
(``.parquet``, with pyarrow) or CSV (``.csv``) after every finished scenario, so a rerun of
the same sweep skips the rows that are already there (resumable after a crash or Ctrl-C).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ConfigurationError, InvalidParameterError
from ..safety.soak import ScenarioResult, SoakConfig
from ..safety.ssm import SSMParameters
from .engine import Batch, run_tasks
from .soak import soak_scenario

__all__ = ["RESULT_COLUMNS", "Sweep", "SweepSummary", "read_table", "run_sweep"]

#: Outcome columns of a results row (besides the settings, ``seed`` and ``index``).
RESULT_COLUMNS = (
    "kinect",
    "faults",
    "human_speed_m_s",
    "cycles",
    "collisions",
    "contact",
    "contact_time_s",
    "robot_approach_contacts",
    "contacts_robot_still_or_retreating",
    "time_below_10cm_s",
    "min_distance_m",
    "position_error_rms_m",
    "position_error_max_m",
    "nonfinite_commands",
    "velocity_limit_violations",
    "joint_limit_violations",
    "watchdog_stops",
    "overruns",
    "incidents",
    "min_ssm_scale",
    "compute_time_ms_median",
)
#: Settings written in every row, swept or not (the report groups by them).
_ALWAYS = ("safety", "human_speed", "fault_probability", "kinect_every", "duration_s", "occlusion")
_SWEEPABLE = tuple(f.name for f in dataclasses.fields(SoakConfig) if f.name not in ("scenarios",))


@dataclass(frozen=True)
class Sweep:
    """A sweep: settings rows × ``scenarios`` scenarios each.

    Attributes:
        rows: The settings of each row (SoakConfig keyword arguments, ``base`` merged in).
        scenarios: Scenarios per row. seed: Base seed of every row.
    """

    rows: tuple[dict[str, Any], ...]
    scenarios: int
    seed: int = 0

    @classmethod
    def from_toml(cls, path: str | Path) -> Sweep:
        """Read a sweep file (see the module docstring)."""
        from ..scenarios.toml import read_toml

        return cls.from_dict(read_toml(path, "sweep", ConfigurationError), source=str(path))

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], source: str = "sweep") -> Sweep:
        """Build from the parsed TOML document."""
        unknown = set(doc) - {"sweep", "base", "grid", "rows"}
        if unknown:
            raise ConfigurationError(
                f"{source}: unknown tables {sorted(unknown)}; valid: sweep, base, grid, rows"
            )
        head = dict(doc.get("sweep", {}))
        scenarios = head.pop("scenarios", None)
        seed = head.pop("seed", 0)
        if head:
            raise ConfigurationError(
                f"{source}: unknown keys {sorted(head)} in [sweep]; valid: scenarios, seed"
            )
        if not isinstance(scenarios, int) or scenarios < 1:
            raise ConfigurationError(f"{source}: [sweep] scenarios must be an integer ≥ 1")
        base = dict(doc.get("base", {}))
        grid = dict(doc.get("grid", {}))
        explicit = list(doc.get("rows", []))
        for name, table in (("base", base), ("grid", grid), *(("rows", r) for r in explicit)):
            bad = set(table) - set(_SWEEPABLE)
            if bad:
                raise ConfigurationError(
                    f"{source}: [{name}] has unknown settings {sorted(bad)}; "
                    f"valid: {', '.join(_SWEEPABLE)}"
                )
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise ConfigurationError(f"{source}: [grid] {key} must be a non-empty list")
        rows: list[dict[str, Any]] = []
        if grid:
            names = list(grid)
            for combo in itertools.product(*(grid[k] for k in names)):
                rows.append({**base, **dict(zip(names, combo, strict=True))})
        rows.extend({**base, **r} for r in explicit)
        if not rows:
            rows = [dict(base)]
        sweep = cls(tuple(_normalise(r) for r in rows), int(scenarios), int(seed))
        for r in sweep.rows:  # every row must be a valid SoakConfig
            sweep.config(r)
        return sweep

    def config(self, row: Mapping[str, Any]) -> SoakConfig:
        """The SoakConfig of a settings row."""
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in row.items()}
        if isinstance(kw.get("ssm"), Mapping):  # [base.ssm] / ssm = {human_speed = 2.0}
            try:
                kw["ssm"] = SSMParameters(**kw["ssm"])
            except TypeError as exc:
                valid = ", ".join(f.name for f in dataclasses.fields(SSMParameters))
                raise ConfigurationError(
                    f"invalid ssm settings {kw['ssm']}; valid: {valid}"
                ) from exc
        try:
            return SoakConfig(scenarios=self.scenarios, seed=self.seed, **kw)
        except TypeError as exc:
            raise InvalidParameterError(f"invalid settings {dict(row)}: {exc}") from exc


def _normalise(row: Mapping[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in sorted(row.items())}


def settings_id(row: Mapping[str, Any]) -> str:
    """A stable 12-hex id of a settings row (same settings → same id on any machine)."""
    text = json.dumps(_normalise(row), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _result_row(r: ScenarioResult) -> dict[str, Any]:
    d = r._asdict()  # compute_time_ms_median: measured, machine-dependent
    d.update(faults=";".join(r.faults) or "none", human_speed_m_s=r.human_speed,
             contact=r.collisions > 0)  # fmt: skip
    return {k: d[k].item() if isinstance(d[k], np.generic) else d[k] for k in RESULT_COLUMNS}


# --------------------------------------------------------------------------- the table
def read_table(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results table (``.parquet`` or ``.csv``); [] if it does not exist."""
    path = Path(path)
    if not path.exists():
        return []
    if path.suffix == ".parquet":
        pq = _parquet()
        return pq.read_table(path).to_pylist()
    if path.suffix == ".csv":
        with path.open(newline="") as f:
            return [_parse_csv_row(r) for r in csv.DictReader(f)]
    raise ConfigurationError(f"results table {path}: use a .parquet or .csv file name")


def _parse_csv_row(row: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in row.items():
        if v in ("True", "False"):
            out[k] = v == "True"
            continue
        try:
            out[k] = int(v)
            continue
        except ValueError:
            pass
        try:
            out[k] = float(v)
        except ValueError:
            out[k] = v
    return out


def write_table(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write ``rows`` (atomically: a temporary file renamed over ``path``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix == ".parquet":
        pq = _parquet()
        import pyarrow as pa

        pq.write_table(pa.Table.from_pylist([dict(r) for r in rows]), tmp)
    elif path.suffix == ".csv":
        columns = list(dict.fromkeys(k for r in rows for k in r))
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns)
            w.writeheader()
            w.writerows(rows)
    else:
        raise ConfigurationError(f"results table {path}: use a .parquet or .csv file name")
    tmp.replace(path)


def _parquet():
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ConfigurationError(
            "Parquet tables need pyarrow: pip install 'hrica[cluster]', or use a .csv name"
        ) from exc
    return pq


# --------------------------------------------------------------------------- running
@dataclass(frozen=True)
class SweepSummary:
    """What :func:`run_sweep` did.

    Attributes:
        table: The results table. rows: Rows in it now. skipped: Rows already there (resumed).
        ran: Scenarios run now. batch: The engine's batch (retries, failures, wall time).
    """

    table: Path
    rows: int
    skipped: int
    ran: int
    batch: Batch


def run_sweep(
    sweep: Sweep,
    table: str | Path,
    *,
    ray: bool | str = False,
    workers: int | None = None,
    progress: bool | None = None,
) -> SweepSummary:
    """Run every (settings row, scenario) of ``sweep`` not yet in ``table``; append them.

    Args:
        sweep: The sweep.
        table: Results table path (``.parquet`` or ``.csv``); created if missing.
        ray: False: serially; True / ``"local"``: a local Ray; an address: that cluster.
        workers: Workers of a local Ray.
        progress: Progress bar.
    """
    table = Path(table)
    if table.suffix not in (".parquet", ".csv"):
        raise ConfigurationError(f"results table {table}: use a .parquet or .csv file name")
    table.parent.mkdir(parents=True, exist_ok=True)
    existing = read_table(table)
    done = {(r["settings_id"], int(r["index"])) for r in existing}
    keys = sorted({*_ALWAYS, *(k for r in sweep.rows for k in r)})
    calls = []
    meta: dict[tuple[str, int], dict[str, Any]] = {}
    for row in sweep.rows:
        cfg = sweep.config(row)
        # the id names the occlusion actually used: a row that leaves it to the profile's
        # default must not resume rows an older default ran
        used = {"occlusion": cfg.resolved_occlusion()}
        if cfg.resolved_background():  # rows without it keep their ids
            used["background"] = True
        sid = settings_id({**row, **used})
        for i in range(sweep.scenarios):
            if (sid, i) in done:
                continue
            full = {**dataclasses.asdict(cfg), "occlusion": cfg.resolved_occlusion()}  # used
            # a cell per setting (ranges and tables as JSON text)
            settings = {k: json.dumps(v) if isinstance(v := full[k], list | tuple | dict) else v
                        for k in keys}  # fmt: skip
            meta[(sid, i)] = {"settings_id": sid, **settings, "seed": sweep.seed, "index": i}
            calls.append(((sid, i), (cfg, i)))
    rows = list(existing)

    def keep(key: tuple[str, int], result: ScenarioResult) -> None:
        rows.append({**meta[key], **_result_row(result)})
        write_table(table, rows)

    batch = run_tasks(
        soak_scenario, calls, ray=ray, workers=workers, progress=progress, label="sweep",
        on_result=keep,
    )  # fmt: skip
    return SweepSummary(table, len(rows), len(existing), len(batch.results), batch)
