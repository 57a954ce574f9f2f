"""The paired step comparison of docs/accuracy-vs-cost.md: stress-strain curves of four full-scale CA
specimens (seeds 0-3), each run with today's default step and the old one, compression and tension.

Input: the ``pairs_<test>_s<seed>_<default|proposed>_series.npz`` files that ``bench/gpu_queue.sh``
(steps ``pairs_compression``, ``pairs_tension``) returns; they are not kept in git (170 kB each).

    python docs/figures/paired_step_curves.py DIR docs/figures/paired_step_h100.png
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LABELS = {
    "default": "conservative step (spring glue in tension)",
    "proposed": "frequency step 0.5 (rigid glue in tension)",
}


def main(folder: str, out: str) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, test in zip(axes, ("compression", "tension"), strict=True):
        for seed, colour in zip(range(4), ("C0", "C1", "C2", "C3"), strict=True):
            for rule, style in (("default", "-"), ("proposed", "--")):
                path = Path(folder) / f"pairs_{test}_s{seed}_{rule}_series.npz"
                if not path.exists():
                    continue
                s = np.load(path)
                label = f"seed {seed}, {LABELS[rule]}" if test == "compression" else None
                ax.plot(s["strain"] * 1e3, s["stress"] / 1e6, style, color=colour, lw=1.2, label=label)
        ax.set_xlabel("strain [1e-3]")
        ax.set_ylabel("stress [MPa]")
        ax.set_title(f"CA {test}, full scale, paper's rate, to 1.5 x peak strain")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Same specimen, two timestep rules (NVIDIA H100, 2026-12-22)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
