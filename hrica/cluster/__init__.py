"""Safety evidence at scale: soak scenarios and parameter sweeps on Ray, and their report.

* :func:`run_tasks` — one engine, serial or Ray (local or a cluster), same results;
* :func:`run_soak_parallel` — ``hrica soak --ray``: the soak's scenarios as Ray tasks;
* :class:`Sweep`, :func:`run_sweep` — ``hrica sweep CONFIG.toml``: settings × scenarios into
  one resumable results table (Parquet or CSV);
* :func:`write_report` — ``hrica report RESULTS``: a standalone HTML page with contact rates,
  95 % Clopper–Pearson bounds (:func:`clopper_pearson`), the human-speed envelope and figures.

Ray and pyarrow are the optional extra ``cluster`` (``pip install 'hrica[cluster]'``).
"""

from .engine import Batch, run_tasks
from .report import Envelope, class_rates, speed_envelope, write_report
from .soak import run_soak_parallel, soak_scenario
from .stats import RateBound, clopper_pearson
from .sweep import RESULT_COLUMNS, Sweep, SweepSummary, read_table, run_sweep

__all__ = [
    "RESULT_COLUMNS",
    "Batch",
    "Envelope",
    "RateBound",
    "Sweep",
    "SweepSummary",
    "class_rates",
    "clopper_pearson",
    "read_table",
    "run_soak_parallel",
    "run_sweep",
    "run_tasks",
    "soak_scenario",
    "speed_envelope",
    "write_report",
]
