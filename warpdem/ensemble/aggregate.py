"""Ensemble statistics from the members' summary.json files: mean ± sample standard deviation per grid
point, the per-member table (text and CSV), ensemble.json, and the figure of all stress–strain curves
with their mean."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .member import MemberResult

#: The summary.json keys (written by ``warpdem run``, :mod:`warpdem.loading.report`) that are aggregated,
#: with their units/labels for the table.
METRICS = {
    "peak_stress_mpa": "peak MPa",
    "peak_strain": "peak strain",
    # the largest stress a run reached, also when it stopped before its peak (reached_peak false)
    "max_stress_mpa": "max MPa",
    "crack_propagation_stress_mpa": "CP MPa",
    "crack_propagation_ratio": "CP ratio",
    "residual_stress_2x_peak_mpa": "res. 2x MPa",
    "cracks_total": "cracks",
    "cracks_tensile": "tensile",
    "cracks_shear": "shear",
    "cracks_compressive": "compr.",
}
#: Points of the mean curve (a common strain grid from 0 to the largest strain every member reached).
CURVE_POINTS = 200


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def metric_stats(values) -> dict:
    """mean, sample standard deviation (n − 1), its ratio to |mean|, and n over the finite values
    (``None``: a quantity a run did not reach, e.g. the residual of a run stopped before 2 x peak)."""
    x = np.array([float(v) for v in values if _finite(v)], dtype=float)
    n = len(x)
    mean = float(x.mean()) if n else None
    sd = float(x.std(ddof=1)) if n >= 2 else None
    rel = sd / abs(mean) if sd is not None and mean else None
    return {"mean": mean, "sd": sd, "rel_sd": rel, "n": n}


def summarise(summaries: list[dict]) -> dict:
    """{metric: metric_stats} over member summaries (dicts with the keys of :data:`METRICS`)."""
    return {name: metric_stats([s.get(name) for s in summaries]) for name in METRICS}


@dataclass
class PointStats:
    """The statistics of one grid point: the seeds that finished, the metrics' mean ± sd, and the mean
    curve (strain, stress mean and sd [MPa]) over those seeds."""

    params: dict
    seeds: list
    metrics: dict
    curve: dict | None = None
    left_out: dict = field(default_factory=dict)  # {seed: status} of members that did not finish

    def as_dict(self) -> dict:
        return {
            "params": self.params,
            "seeds": self.seeds,
            "metrics": self.metrics,
            "left_out": self.left_out,
            "mean_curve": self.curve,
        }


def read_curve(folder: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(strain, stress [MPa]) of a member's results.h5, or None without one."""
    import h5py

    path = Path(folder) / "results.h5"
    if not path.exists():
        return None
    with h5py.File(path, "r") as f:
        return f["series/strain"][...], f["series/stress"][...] / 1e6


def mean_curve(curves: list[tuple[np.ndarray, np.ndarray]]) -> dict | None:
    """Mean and sd of the stress at common strains, from 0 to the smallest of the members' last strains
    (beyond it some members have no value). Each curve is interpolated at its running-maximum strain:
    the gauge strain can step back by a hair after a fracture, and interpolation needs it ordered."""
    curves = [(s, t) for s, t in curves if len(s) >= 2]
    if not curves:
        return None
    top = min(float(np.max(s)) for s, _ in curves)
    if not top > 0.0:
        return None
    grid = np.linspace(0.0, top, CURVE_POINTS)
    stacked = np.array([np.interp(grid, np.maximum.accumulate(s), t) for s, t in curves])
    sd = stacked.std(axis=0, ddof=1) if len(curves) >= 2 else np.full_like(grid, np.nan)
    return {
        "strain": grid.tolist(),
        "stress_mpa_mean": stacked.mean(axis=0).tolist(),
        "stress_mpa_sd": [None if not math.isfinite(v) else float(v) for v in sd],
    }


def aggregate(members: list[MemberResult], curves: bool = True) -> list[PointStats]:
    """Group the members by grid point (in order of appearance) and compute each point's statistics over
    its finished members (status ``finished``; an unstable or failed member is listed in ``left_out``)."""
    groups: dict[tuple, list[MemberResult]] = {}
    for m in members:
        groups.setdefault(tuple(m.params.items()), []).append(m)
    points = []
    for key, group in groups.items():
        done = [m for m in group if m.status == "finished" and m.summary is not None]
        stats = PointStats(
            params=dict(key),
            seeds=[m.seed for m in done],
            metrics=summarise([m.summary for m in done]),
            left_out={m.seed: m.status for m in group if m not in done},
        )
        if curves:
            stats.curve = mean_curve([c for c in (read_curve(m.folder) for m in done) if c is not None])
        points.append(stats)
    return points


# -- text, files and figure -----------------------------------------------------------------------------
def _fmt(name: str, value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if name == "peak_strain":
        return f"{value:.3e}"
    if name.startswith("cracks"):
        return f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"
    return f"{value:.3f}" if "mpa" in name else f"{value:.2f}"


def table(members: list[MemberResult], points: list[PointStats]) -> str:
    """The per-member table with each grid point's mean ± sd (and sd in % of the mean) below its members."""
    names = list(METRICS)
    head = f"{'member':<28} {'status':<11}" + "".join(f" {METRICS[n]:>12}" for n in names) + f" {'wall s':>8}"
    lines = [head, "-" * len(head)]
    for point in points:
        for m in members:
            if m.params != point.params:
                continue
            s = m.summary or {}
            row = f"{m.name:<28} {m.status:<11}" + "".join(f" {_fmt(n, s.get(n)):>12}" for n in names)
            wall = s.get("wall_seconds")
            lines.append(row + f" {'n/a' if wall is None else f'{wall:.1f}':>8}")
        label = ", ".join(f"{k}={v}" for k, v in point.params.items())
        n = len(point.seeds)
        lines.append(
            f"{'mean (' + str(n) + ' seeds' + (', ' + label if label else '') + ')':<40}"
            + "".join(f" {_fmt(k, point.metrics[k]['mean']):>12}" for k in names)
        )
        lines.append(f"{'sd':<40}" + "".join(f" {_fmt(k, point.metrics[k]['sd']):>12}" for k in names))
        rel = [point.metrics[k]["rel_sd"] for k in names]
        lines.append(
            f"{'sd / mean':<40}" + "".join(f" {'n/a' if r is None else f'{100 * r:.1f} %':>12}" for r in rel)
        )
        lines.append("")
    return "\n".join(lines).rstrip()


def write_csv(path: Path, members: list[MemberResult]) -> None:
    """One row per member: grid coordinates, seed, status, the metrics, wall seconds, folder."""
    grid = list(dict.fromkeys(k for m in members for k in m.params))
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["member", *grid, "seed", "status", "stop_reason", *METRICS, "wall_seconds", "steps"])
        for m in members:
            s = m.summary or {}
            values = ["" if s.get(k) is None else s.get(k) for k in (*METRICS, "wall_seconds", "steps")]
            w.writerow(
                [m.name, *(m.params.get(k, "") for k in grid), m.seed, m.status, m.stop_reason, *values]
            )


def write_json(path: Path, spec_dict: dict, members: list[MemberResult], points: list[PointStats]) -> None:
    data = {
        "spec": spec_dict,
        "metrics": list(METRICS),
        "points": [p.as_dict() for p in points],
        "members": [
            {
                "member": m.name,
                "seed": m.seed,
                "params": m.params,
                "status": m.status,
                "stop_reason": m.stop_reason,
                "attempts": len(m.attempts),
                "folder": m.folder.name if not m.params else f"{m.folder.parent.name}/{m.folder.name}",
                **{k: (m.summary or {}).get(k) for k in (*METRICS, "wall_seconds", "steps", "device")},
            }
            for m in members
        ],
    }
    path.write_text(json.dumps(data, indent=2, allow_nan=False, default=str))


def plot_curves(path: Path, members: list[MemberResult], points: list[PointStats], title: str) -> None:
    """All members' stress–strain curves (thin) with each grid point's mean (thick) and ± sd band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, point in enumerate(points):
        color = "k" if len(points) == 1 else colors[i % len(colors)]
        label = ", ".join(f"{k}={v}" for k, v in point.params.items())
        first = True
        for m in members:
            if m.params != point.params or m.seed not in point.seeds:
                continue
            curve = read_curve(m.folder)
            if curve is not None:
                ax.plot(1e3 * curve[0], curve[1], color=color, lw=0.7, alpha=0.35,
                        label="each seed" if first and len(points) == 1 else None)  # fmt: skip
                first = False
        c = point.curve
        if c is not None:
            eps = 1e3 * np.asarray(c["strain"])
            mean = np.asarray(c["stress_mpa_mean"])
            peak = point.metrics["peak_stress_mpa"]
            text = f"mean of {len(point.seeds)} seeds" + (f" ({label})" if label else "")
            if peak["mean"] is not None:
                sd = f" ± {peak['sd']:.2f}" if peak["sd"] is not None else ""
                text += f": peak {peak['mean']:.2f}{sd} MPa"
            ax.plot(eps, mean, color=color, lw=2.0, label=text)
            sd = np.array([np.nan if v is None else v for v in c["stress_mpa_sd"]], dtype=float)
            if np.isfinite(sd).any():
                ax.fill_between(eps, mean - sd, mean + sd, color=color, alpha=0.15, lw=0)
    ax.set_xlabel("axial strain (‰)")
    ax.set_ylabel("axial stress (MPa)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
