"""The validation table at full scale: CA and CB, compression and tension, four or five seeds each, at the
loading defaults (frequency step, safety 0.5; rigid platen glue in tension), the paper's platen speed.
Draws docs/figures/full_scale_peaks.png from the default specimens (`--trim random`) and prints the two
tables of docs/validation.md ("Full scale, the four tests"): the default specimens and `--trim top` ones.

    python docs/figures/full_scale_vs_experiment.py

Reads warpdem run summaries (copies of summary.json) from docs/results:
* the default specimens (`--trim random`): h100_2026-12-22_eve/PRESET_TEST_trimrandom_sN.json
  (`warpdem ensemble TEST --preset CA|CB --seeds 0-4 --trim random`; CB seeds 0-3);
* `--trim top`: CA compression h200_2026-12-21/CA_compression_freq05_s0.json and
  h200_2026-12-22/CA_compression_freq05_s1-4; CA tension h200_2026-12-21/CA_tension_rigid_freq05_s0-4;
  CB compression and tension h100_2026-12-22_pm/CB_TEST_s0-4 (`warpdem ensemble TEST --preset CB
  --seeds 0-4`).
"""

from pathlib import Path

from warpdem.ensemble.aggregate import metric_stats
from warpdem.ensemble.experiment import peak_sets, plot_peaks, read_summaries

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results"
FIGURE = ROOT / "docs" / "figures" / "full_scale_peaks.png"

#: The default specimens (`--trim random`), H100, 2026-12-22.
SETS = {
    (preset, test): [f"h100_2026-12-22_eve/{preset}_{test}_trimrandom_s{s}.json" for s in seeds]
    for preset, seeds in (("CA", range(5)), ("CB", range(4)))
    for test in ("compression", "tension")
}
#: `--trim top` specimens (H200 and H100, 2026-12-21/22).
TOP_TRIM_SETS = {
    ("CA", "compression"): ["h200_2026-12-21/CA_compression_freq05_s0.json"]
    + [f"h200_2026-12-22/CA_compression_freq05_s{s}.json" for s in range(1, 5)],
    ("CA", "tension"): [f"h200_2026-12-21/CA_tension_rigid_freq05_s{s}.json" for s in range(5)],
    ("CB", "compression"): [f"h100_2026-12-22_pm/CB_compression_s{s}.json" for s in range(5)],
    ("CB", "tension"): [f"h100_2026-12-22_pm/CB_tension_s{s}.json" for s in range(5)],
}

#: (summary key, column heading, format of mean and sd)
COLUMNS = [
    ("peak_stress_mpa", "peak stress [MPa]", "{:.2f}"),
    ("peak_strain", "peak strain [1e-3]", "{:.3f}", 1e3),
    ("crack_propagation_ratio", "crack propagation ratio", "{:.2f}"),
    ("residual_stress_2x_peak_mpa", "residual at 2 ε_p [MPa]", "{:.2f}"),
    ("cracks_tensile", "tensile cracks", "{:,.0f}"),
    ("cracks_shear", "shear cracks", "{:,.0f}"),
    ("cracks_compressive", "compressive cracks", "{:,.0f}"),
]


def _cell(values, fmt: str, scale: float = 1.0) -> str:
    st = metric_stats([v * scale for v in values])
    return f"{fmt.format(st['mean'])} ± {fmt.format(st['sd'])}"


def print_table(title: str, sets: dict) -> dict:
    """Print one markdown table of ``sets`` ({(preset, test): [summary paths]}); return the summaries."""
    summaries = {key: read_summaries([RESULTS / p for p in paths]) for key, paths in sets.items()}
    print(f"\n{title}\n")
    print("| preset, test | seeds | device | " + " | ".join(c[1] for c in COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 3) + "|")
    for (preset, test), runs in summaries.items():
        devices = sorted({s["device"] for _, s in runs})
        for name, s in runs:  # the set is what its name says: one preset, one test, the defaults
            assert (s["preset"], s["test"], s["status"]) == (preset, test, "finished"), name
            assert s["platen_glue"] == ("rigid" if test == "tension" else "none"), name
        cells = [_cell([s[c[0]] for _, s in runs], c[2], *c[3:]) for c in COLUMNS]
        seeds = ", ".join(str(s["seed"]) for _, s in runs)
        print(f"| {preset} {test} | {seeds} | {', '.join(devices)} | " + " | ".join(cells) + " |")
    return summaries


def main() -> None:
    summaries = print_table("default specimens (--trim random)", SETS)
    print_table("--trim top specimens", TOP_TRIM_SETS)
    sets = peak_sets([run for runs in summaries.values() for run in runs])
    plot_peaks(FIGURE, sets, "full scale, the paper's platen speed, defaults; CA 5 seeds, CB 4; "
                             "H100; docs/validation.md")  # fmt: skip
    print(f"figure: {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
