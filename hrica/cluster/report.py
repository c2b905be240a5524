r"""The sweep report: contact rates with exact bounds, per settings row and scenario class.

``write_report(table, out)`` reads a results table of :func:`~hrica.cluster.run_sweep` and
writes ``out/report.html`` — one standalone page (figures embedded, also saved as PNG beside
it) for a risk assessment:

* per settings row: scenarios n, scenarios with contact k, the contact rate k/n with its
  **95 % Clopper–Pearson upper bound** (:func:`~hrica.cluster.clopper_pearson`, the upper end
  of the two-sided exact interval), the must-be-zero counts, min distance (minimum, 5 %,
  median), contact time, time closer than 10 cm, and the task error (max ‖e_p‖ per
  scenario: its median and maximum over the row — the price of the avoidance);
* per scenario class within each row — human-speed bin (0.25 m/s wide), fault kind, sensing
  (ground-truth capsules or the synthetic Kinect) — the same rate and bound;
* the **human-speed envelope** of each safety profile: the highest walking speed v such that
  no scenario at a speed ≤ v had a contact, with the number of scenarios behind it and the
  rate bound they give;
* figures: the envelope plot (contact rate and its bound against human speed, one curve per
  profile) and the min-distance distributions.

A class with few scenarios has a wide bound: the page prints n beside every rate, so a
reader sees what the number rests on.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..exceptions import ConfigurationError
from ..safety.soak import MUST_BE_ZERO as SOAK_MUST_BE_ZERO
from .stats import RateBound, clopper_pearson
from .sweep import RESULT_COLUMNS, read_table

__all__ = ["Envelope", "class_rates", "speed_envelope", "write_report"]

SPEED_BIN_M_S = 0.25
#: The soak's must-be-zero counts that are columns of the table (contacts are rated apart).
MUST_BE_ZERO = tuple(k for k in SOAK_MUST_BE_ZERO if k != "collisions")


class Envelope(NamedTuple):
    """The human-speed envelope of one profile.

    Attributes:
        profile: The safety profile. max_safe_speed: Highest speed [m/s] with no contact at or
            below it (None if the slowest scenario already had one). n: Scenarios at or below
            it. bound: Their contact-rate bound (k = 0). first_contact_speed: Slowest speed
            [m/s] with a contact (None without contacts).
    """

    profile: str
    max_safe_speed: float | None
    n: int
    bound: RateBound | None
    first_contact_speed: float | None


def _rate(rows: Sequence[Mapping[str, Any]]) -> RateBound:
    return clopper_pearson(sum(bool(r["contact"]) for r in rows), len(rows))


def class_rates(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, RateBound]]:
    """Contact rates of ``rows`` per scenario class.

    Returns ``{"speed": {bin: bound}, "fault": {kind: bound}, "sensing": {kind: bound}}``.
    """
    out: dict[str, dict[str, list[Mapping[str, Any]]]] = {"speed": {}, "fault": {}, "sensing": {}}
    for r in rows:
        lo = math.floor(float(r["human_speed_m_s"]) / SPEED_BIN_M_S) * SPEED_BIN_M_S
        out["speed"].setdefault(f"{lo:.2f}–{lo + SPEED_BIN_M_S:.2f} m/s", []).append(r)
        for f in str(r["faults"]).split(";"):
            out["fault"].setdefault(f, []).append(r)
        out["sensing"].setdefault("kinect" if r["kinect"] else "capsules", []).append(r)
    return {c: {k: _rate(v) for k, v in sorted(g.items())} for c, g in out.items()}


def speed_envelope(rows: Sequence[Mapping[str, Any]], profile: str) -> Envelope:
    """The highest human speed below which no scenario of ``rows`` had a contact."""
    speeds = np.array([float(r["human_speed_m_s"]) for r in rows])
    contact = np.array([bool(r["contact"]) for r in rows])
    if not contact.any():
        return Envelope(
            profile, float(speeds.max()), len(rows), clopper_pearson(0, len(rows)), None
        )
    first = float(speeds[contact].min())
    below = speeds < first
    if not below.any():
        return Envelope(profile, None, 0, None, first)
    n = int(below.sum())
    return Envelope(profile, float(speeds[below].max()), n, clopper_pearson(0, n), first)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def _figures(groups: dict[str, list[Mapping[str, Any]]], by_profile: dict[str, list]) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: dict[str, bytes] = {}
    fig, ax = plt.subplots(figsize=(7, 4))
    for profile, rows in sorted(by_profile.items()):
        rates = class_rates(rows)["speed"]
        centres = [float(k.split("–")[0]) + SPEED_BIN_M_S / 2 for k in rates]
        rate = [b.rate for b in rates.values()]
        upper = [b.upper for b in rates.values()]
        line = ax.plot(centres, rate, "o-", label=f"{profile}: contact rate")[0]
        ax.plot(centres, upper, "--", color=line.get_color(), label=f"{profile}: 95 % upper bound")
    ax.set_xlabel("human walking speed [m/s]")
    ax.set_ylabel("scenarios with contact")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Envelope: contact rate against human speed")
    figs["envelope.png"] = _png(fig)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    data = [[float(r["min_distance_m"]) for r in rows] for rows in groups.values()]
    ax.boxplot(data, orientation="horizontal")
    ax.set_yticks(range(1, len(groups) + 1), list(groups), fontsize=7)
    ax.axvline(0.0, color="red", lw=1)
    ax.axvline(0.10, color="orange", lw=1, ls="--")
    ax.set_xlabel("min ground-truth distance per scenario [m] (red: contact, orange: 10 cm)")
    ax.set_title("Min-distance distributions per settings row")
    figs["min_distance.png"] = _png(fig)
    plt.close(fig)
    return figs


def _fmt_bound(b: RateBound) -> str:
    return f"{b.k}/{b.n} = {100 * b.rate:.1f} % (≤ {100 * b.upper:.1f} %)"


def write_report(table: str | Path, out: str | Path) -> Path:
    """Write ``out/report.html`` (and its PNG figures) for the results ``table``; return it.

    Raises:
        ConfigurationError: The table is missing, empty or lacks the result columns.
    """
    table, out = Path(table), Path(out)
    rows = read_table(table)
    if not rows:
        raise ConfigurationError(f"no results in {table} (run `hrica sweep` first)")
    missing = {"settings_id", "contact", "human_speed_m_s", "min_distance_m"} - set(rows[0])
    if missing:
        raise ConfigurationError(f"{table} is not a sweep results table: no {sorted(missing)}")
    out.mkdir(parents=True, exist_ok=True)
    settings = [k for k in rows[0] if k not in {"settings_id", "seed", "index", *RESULT_COLUMNS}]
    firsts: dict[str, Mapping[str, Any]] = {}
    groups_by_id: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        firsts.setdefault(r["settings_id"], r)
        groups_by_id.setdefault(r["settings_id"], []).append(r)
    varying = [k for k in settings if len({json.dumps(f[k]) for f in firsts.values()}) > 1]
    groups = {", ".join(f"{k}={firsts[s][k]}" for k in varying) or "all": g
              for s, g in groups_by_id.items()}  # fmt: skip
    by_profile: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_profile.setdefault(str(r.get("safety", "ssm")), []).append(r)
    figs = _figures(groups, by_profile)
    for name, data in figs.items():
        (out / name).write_bytes(data)

    e = html.escape
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>hrica sweep report</title>",
        "<style>body{font-family:sans-serif;margin:2em;max-width:70em}table{border-collapse:"
        "collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}"
        "th{background:#eee}td.l{text-align:left}.bad{color:#b00;font-weight:bold}</style>",
        "</head><body><h1>hrica sweep report</h1>",
        f"<p>Results table <code>{e(str(table))}</code>: {len(rows)} scenarios in "
        f"{len(groups)} settings rows. Rates are <i>k/n = rate (≤ upper bound)</i>, the "
        "upper bound being that of the two-sided 95 % Clopper–Pearson interval. A contact is "
        "a scenario in which the ground-truth distance between the robot's and the person's "
        "capsules reached 0.</p>",
        "<h2>Human-speed envelope per safety profile</h2><table><tr><th>profile</th>"
        "<th>no contact at speeds ≤ [m/s]</th><th>scenarios there</th><th>their rate bound</th>"
        "<th>slowest contact [m/s]</th><th>all scenarios</th></tr>",
    ]
    for profile, prow in sorted(by_profile.items()):
        env = speed_envelope(prow, profile)
        safe = "none" if env.max_safe_speed is None else f"{env.max_safe_speed:.2f}"
        bound = "–" if env.bound is None else f"≤ {100 * env.bound.upper:.1f} %"
        first = "–" if env.first_contact_speed is None else f"{env.first_contact_speed:.2f}"
        parts.append(
            f"<tr><td class='l'>{e(profile)}</td><td>{safe}</td><td>{env.n}</td><td>{bound}</td>"
            f"<td>{first}</td><td>{_fmt_bound(_rate(prow))}</td></tr>"
        )
    parts.append("</table>")
    parts.append(
        "<h2>Per settings row</h2><table><tr><th>settings</th><th>contact rate</th>"
        "<th>min distance: min / 5 % / median [m]</th><th>contact time [s]</th>"
        "<th>time below 10 cm: mean / max [s]</th><th>task error max: median / max [mm]</th>"
        + "".join(f"<th>{e(k)}</th>" for k in MUST_BE_ZERO)
        + "</tr>"
    )
    for label, g in groups.items():
        d = np.array([float(r["min_distance_m"]) for r in g])
        below = np.array([float(r["time_below_10cm_s"]) for r in g])
        err = np.array([float(r["position_error_max_m"]) for r in g])
        # a column an older table lacks is shown as "–", never as a zero
        zero = [sum(int(r[k]) for r in g) if k in g[0] else "–" for k in MUST_BE_ZERO]
        parts.append(
            f"<tr><td class='l'>{e(label)}</td><td>{_fmt_bound(_rate(g))}</td>"
            f"<td>{d.min():.3f} / {np.percentile(d, 5):.3f} / {np.median(d):.3f}</td>"
            f"<td>{sum(float(r['contact_time_s']) for r in g):.3f}</td>"
            f"<td>{below.mean():.3f} / {below.max():.3f}</td>"
            f"<td>{1e3 * np.median(err):.1f} / {1e3 * err.max():.1f}</td>"
            + "".join(f"<td class='{'bad' if z not in (0, '–') else ''}'>{z}</td>" for z in zero)
            + "</tr>"
        )
    parts.append("</table><h2>Per scenario class</h2>")
    for label, g in groups.items():
        parts.append(f"<h3>{e(label)}</h3><table><tr><th>class</th><th>value</th>"
                     "<th>contact rate</th></tr>")  # fmt: skip
        for cls, rates in class_rates(g).items():
            for value, b in rates.items():
                parts.append(
                    f"<tr><td class='l'>{cls}</td><td class='l'>{e(value)}</td>"
                    f"<td>{_fmt_bound(b)}</td></tr>"
                )
        parts.append("</table>")
    parts.append("<h2>Figures</h2>")
    for name, data in figs.items():
        b64 = base64.b64encode(data).decode()
        parts.append(f"<p><img alt='{name}' src='data:image/png;base64,{b64}'></p>")
    parts.append("</body></html>")
    page = out / "report.html"
    page.write_text("\n".join(parts))
    return page
