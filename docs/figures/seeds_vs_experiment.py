"""Draw the seed sets' peak stresses against the experiment (docs/figures/seeds_cpu_scale05_peaks.png).

    python docs/figures/seeds_vs_experiment.py

Reads the summaries in docs/results/seeds_cpu_scale05/ named PRESET_TEST_sSEED.json (the runs at the
default, conservative timestep; the *_freq05_* files of the timestep comparison are another set) and
prints each set's peaks, mean ± sd and difference from the experiment.
"""

from pathlib import Path

from warpdem.ensemble.experiment import peak_sets, plot_peaks, read_summaries

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results" / "seeds_cpu_scale05"
FIGURE = ROOT / "docs" / "figures" / "seeds_cpu_scale05_peaks.png"


def main() -> None:
    paths = sorted(p for preset in ("CA", "CB") for test in ("compression", "tension")
                   for p in RESULTS.glob(f"{preset}_{test}_s[0-9]*.json"))  # fmt: skip
    sets = peak_sets(read_summaries(paths))
    for s in sets:
        st = s.stats
        sd = "n/a" if st["sd"] is None else f"{st['sd']:.2f}"
        err = "" if s.mean_error is None else f", {100 * s.mean_error:+.1f} % from {s.experiment_mpa} MPa"
        peaks = " / ".join(f"{p:.2f}" for p in s.peaks_mpa)
        print(f"{s.preset} {s.test}: seeds {s.seeds}: {peaks} MPa, mean {st['mean']:.2f} ± {sd}{err}"
              + (f"; left out {s.left_out}" if s.left_out else ""))  # fmt: skip
    plot_peaks(FIGURE, sets, "scale 0.5, platen speed × 20, 2-core CPU (AMD EPYC), conservative step; "
                             "docs/results/seeds_cpu_scale05")  # fmt: skip
    print(f"figure: {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
