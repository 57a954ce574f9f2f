"""How the cost per step grows with particle count: a log-log plot of µs/step against particles, one
line per scene and device, from the benchmarks' JSON lines (issue 6: docs/performance.md).

    cd docs/results && python ../../bench/plot_scaling.py bench_cpu_scaling.jsonl bench_engine_cuda.jsonl \
        bench_bonds_cuda.jsonl bench_loading_cuda.jsonl --out ../figures/scaling.png

Lines that are not JSON (Warp's start-up banner) are skipped; deterministic-mode cases are left out so
that each line compares like with like. A dotted line of slope 1 (cost proportional to particles)
runs through each GPU series' largest case: where a series bends above it at small sizes, the fixed
cost per step (kernel launches, a nearly idle GPU) dominates.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

SCENE_LABELS = {
    "engine-granular": "granular (spheres + 10 % clumps)",
    "bonds-block-tension": "bonded block (FCC, tension)",
    "loading-tension": "CA specimen, tension test",
    "loading-compression": "CA specimen, compression test",
}


def read_cases(paths: list[str]) -> dict:
    """{(bench, device): [(particles, us_per_step), ...]} sorted by particles."""
    series = defaultdict(list)
    for path in paths:
        with open(path) as f:
            for line in f:
                if not line.startswith("{"):
                    continue
                case = json.loads(line)
                if case.get("deterministic"):
                    continue
                series[(case["bench"], case["device"])].append((case["particles"], case["us_per_step"]))
    return {key: sorted(points) for key, points in series.items()}


def plot(series: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for (bench, device), points in sorted(series.items()):
        particles, cost = zip(*points, strict=True)
        on_gpu = device != "cpu"
        label = f"{SCENE_LABELS.get(bench, bench)}, {'2-core CPU' if not on_gpu else device}"
        style = "-o" if on_gpu else "--s"
        (line,) = ax.loglog(particles, cost, style, label=label, markersize=5)
        if on_gpu and len(points) > 1:
            n_max, c_max = points[-1]
            ax.loglog([n_max / 100, n_max], [c_max / 100, c_max], ":", color=line.get_color(), linewidth=1)
    ax.set_xlabel("particles")
    ax.set_ylabel("µs per step")
    ax.set_title("cost per step against scene size (float64; dotted: slope 1)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("jsonl", nargs="+", help="benchmark JSON-lines files")
    parser.add_argument("--out", default="out/scaling.png")
    args = parser.parse_args()
    plot(read_cases(args.jsonl), args.out)


if __name__ == "__main__":
    main()
