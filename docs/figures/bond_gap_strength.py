"""CA compression strength against the bond gap (docs/figures/bond_gap_strength.png, docs/specimen.md).

    python docs/figures/bond_gap_strength.py

Reads docs/results/seeds_cpu_scale05/CA_specimen_gapTAG_sN.json (the specimen summaries: bonds and
specimen particles) and the loading summaries CA_compression_gapTAG_sN.json (at the default gap the seed
set's CA_compression_sN.json), TAG 000 (touching), default (0.0665 mm), 200 or 400 (0.2, 0.4 mm).
Prints one markdown table row per gap: bond ends per specimen particle (2 x bonds / specimen particles,
platens left out), peak stress, peak strain and crack propagation ratio as mean ± sample sd over the
seeds, and the peak stress's change from the default gap on the same seeds (mean ± sd of the per-seed
changes).
"""

import json
import math
import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results" / "seeds_cpu_scale05"
FIGURE = ROOT / "docs" / "figures" / "bond_gap_strength.png"
GAPS = {"000": 0.0, "default": 0.0665, "200": 0.2, "400": 0.4}  # tag -> bond gap [mm]


def load(tag: str) -> dict[int, dict]:
    """Seed -> {ends, peak, strain, ratio} of the runs at one gap that have both summaries."""
    runs = {}
    pattern = "CA_compression_s[0-9]*.json" if tag == "default" else f"CA_compression_gap{tag}_s*.json"
    for path in sorted(RESULTS.glob(pattern)):
        seed = int(path.stem.rsplit("_s", 1)[1])
        spec_path = RESULTS / f"CA_specimen_gap{tag}_s{seed}.json"
        if not spec_path.exists():
            continue
        run = json.loads(path.read_text())
        spec = json.loads(spec_path.read_text())
        runs[seed] = {
            "ends": 2.0 * spec["bonds"] / spec["specimen_particles"],
            "peak": run["peak_stress_mpa"],
            "strain": run["peak_strain"],
            "ratio": run["crack_propagation_ratio"],
        }
    return runs


def mean_sd(values: list[float], fmt: str) -> str:
    sd = statistics.stdev(values) if len(values) > 1 else float("nan")
    return f"{statistics.mean(values):{fmt}} ± {sd:{fmt.lstrip('+')}}"


def main() -> None:
    sets = {tag: load(tag) for tag in GAPS}
    ref = sets["default"]
    print("| gap [mm] | bond ends per particle | peak stress [MPa] | vs default gap | peak strain [1e-3] "
          "| crack propagation ratio | seeds |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for tag, runs in sets.items():
        if not runs:
            continue
        col = {k: [r[k] for r in runs.values()] for k in ("ends", "peak", "strain", "ratio")}
        paired = [100 * (runs[s]["peak"] / ref[s]["peak"] - 1) for s in runs if s in ref]
        change = "—" if tag == "default" or not paired else mean_sd(paired, "+.1f") + " %"
        print(f"| {GAPS[tag]:g} | {mean_sd(col['ends'], '.2f')} | {mean_sd(col['peak'], '.2f')} | {change} "
              f"| {mean_sd([1e3 * x for x in col['strain']], '.2f')} | {mean_sd(col['ratio'], '.2f')} "
              f"| {len(runs)} ({', '.join(map(str, sorted(runs)))}) |")  # fmt: skip
    # Per seed, the log-log slope of peak stress against bond ends per particle: the exponent n of
    # f_p ∝ (bond ends)^n, over the three gaps every seed has, then over all four where 0.4 mm was run.
    for tags in (("000", "default", "200"), tuple(GAPS)):
        slopes = []
        for seed in sorted(ref):
            if all(seed in sets[t] for t in tags):
                x = [math.log(sets[t][seed]["ends"]) for t in tags]
                y = [math.log(sets[t][seed]["peak"]) for t in tags]
                slopes.append(statistics.linear_regression(x, y).slope)
        if len(slopes) > 1:
            gaps = ", ".join(f"{GAPS[t]:g}" for t in tags)
            print(f"f_p ∝ (bond ends)^n over gaps {gaps} mm: n = {mean_sd(slopes, '.2f')} "
                  f"({len(slopes)} seeds)")  # fmt: skip
    fig, ax = plt.subplots(figsize=(5.2, 3.6), dpi=110)
    for seed in sorted(ref):  # one seed's specimens share their packing: a line joins its gaps
        pts = [(r[seed]["ends"], r[seed]["peak"]) for r in sets.values() if seed in r]
        ax.plot(*zip(*pts, strict=True), "-", color="0.7", lw=0.8, zorder=0)
    for tag, runs in sets.items():
        ends = [r["ends"] for r in runs.values()]
        peaks = [r["peak"] for r in runs.values()]
        ax.plot(ends, peaks, "o", ms=4, alpha=0.5, color="C0")
        if len(runs) > 1:
            ax.errorbar(statistics.mean(ends), statistics.mean(peaks), yerr=statistics.stdev(peaks), fmt="s",
                        color="C3", capsize=4)  # fmt: skip
            ax.annotate(f"{GAPS[tag]:g} mm", (statistics.mean(ends), statistics.mean(peaks)),
                        textcoords="offset points", xytext=(8, -12), fontsize=8)  # fmt: skip
    ax.axhline(24.54, color="k", ls="--", lw=0.8, label="experiment CA, 24.54 MPa")
    ax.set_xlabel("bond ends per specimen particle")
    ax.set_ylabel("compressive peak stress [MPa]")
    ax.set_title("CA compression against the bond gap (scale 0.5, ×20, CPU)", fontsize=9)
    ax.plot([], [], "o-", color="C0", mfc="C0", alpha=0.5, label="one seed (line: its gaps)")
    ax.errorbar([], [], yerr=[], fmt="s", color="C3", capsize=4, label="mean ± sd")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(FIGURE)
    print(f"figure: {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
