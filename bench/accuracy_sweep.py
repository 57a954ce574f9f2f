"""Error against run time (issue 6 §2): loading tests with cheaper settings against a reference run.

For one specimen and each test (tension, compression), runs the reference (platen speed x
``--reference-rate``, mass scale 1, the loading tests' timestep rule at safety 0.5, default skin,
float64) and then one change at a time:

* loading-rate factor: x 4, 16, 64 (relative to the reference rate);
* uniform density (mass) scaling: 10, 100 (Δt grows with its square root);
* timestep safety factor: 0.3, 0.7, 0.9;
* neighbour skin: 0.1 and 0.4 x the smallest radius (default 0.2);
* the fast setting of ``warpdem run --fast`` (``FAST_SETTING[test]``: compression x 2 the rate, tension
  10x heavier platen-bonded bodies), and rate x 2 alone (tension only: in compression it is the fast
  setting).

The runs go in two tiers (:func:`run_order`): every test's reference, fast setting, rates and mass
scales first, then the safety factors and skins, so that a sweep cut short by the device budget still
has what chooses the fast setting.

One JSON line per run: the setting, steps, wall seconds, peak stress / strain, crack propagation ratio
and their relative errors against the reference. ``--plot FILE.png`` draws the Pareto view (peak-stress
error against wall time) from the lines of ``--jsonl``; a recommended fast setting is the cheapest run
whose peak-stress error is within ``--tolerance`` (default 2 %).

    python bench/accuracy_sweep.py --specimen ca.h5 --device cuda --jsonl out/sweep.jsonl
    python bench/accuracy_sweep.py --specimen ca04.h5 --device cpu --reference-rate 40 --quick   # smoke
    python bench/accuracy_sweep.py --plot docs/figures/accuracy_vs_cost.png --jsonl out/sweep.jsonl

Precision (float32 forces / float32 throughout) and specimen resolution (other mortar diameters) are
not swept: warpdem has no float32 force path yet, and a resolution sweep needs specimens built at each
diameter (docs/accuracy-vs-cost.md).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import numpy as np


def variants(quick: bool) -> list[list[dict]]:
    """The changes run after the reference, in two tiers; ``quick`` keeps one per kind.

    Tier 1 (the fast setting, loading rate, mass scaling) answers what ``--fast`` should be and costs
    1.2-1.6 references per test (in steps, :func:`step_ratio`); tier 2 (safety factor, skin) about 4.9.
    The sweep runs tier 1 of every test before tier 2 of any, so a device budget that runs out part-way
    still has the runs that choose the fast setting.
    """
    tier1 = [{"fast": True}] + [{"rate": r} for r in (2.0, 4.0, 16.0, 64.0)]
    tier1 += [{"mass_scale": m} for m in (10.0, 100.0)]
    tier2 = [{"safety": f} for f in (0.7, 0.9, 0.3)] + [{"skin_factor": s} for s in (0.4, 0.1)]
    if quick:
        tier1 = [{"fast": True}, {"rate": 4.0}, {"mass_scale": 10.0}]
        tier2 = [{"safety": 0.7}, {"skin_factor": 0.4}]
    return [tier1, tier2]


def _same_as_fast(test: str, change: dict) -> bool:
    """A run already made: a rate change equal to the test's fast setting (compression's is rate x 2),
    or the fast setting of a test whose fast setting is its defaults (tension's), the reference."""
    from warpdem.loading import FAST_SETTING

    if change == {"fast": True}:
        return not FAST_SETTING[test]
    return set(change) == {"rate"} and FAST_SETTING[test] == {"rate_factor": change["rate"]}


def run_order(tests: list[str], quick: bool) -> list[tuple[str, dict]]:
    """(test, change) in the order they run: each test's reference and tier 1, then each test's tier 2."""
    tier1, tier2 = variants(quick)
    order = [(t, c) for t in tests for c in [{}, *tier1]] + [(t, c) for t in tests for c in tier2]
    return [(t, c) for t, c in order if not _same_as_fast(t, c)]


def step_ratio(test: str, change: dict) -> float:
    """Steps of a run with ``change`` over the reference's (Δt ∝ safety × sqrt(mass), steps ∝ 1/rate):
    what a run costs before it is made, for ``--time-left``."""
    from warpdem.loading import FAST_SETTING

    ratio = 1.0 / change.get("rate", 1.0) / np.sqrt(change.get("mass_scale", 1.0))
    ratio *= 0.5 / change.get("safety", 0.5)
    if change.get("fast"):
        fast = FAST_SETTING[test]
        # The tension setting's Δt gain was measured (2.6-2.7x, accuracy-vs-cost.md).
        ratio /= fast.get("rate_factor", 1.0) * (2.6 if "platen_layer_mass_scale" in fast else 1.0)
    return float(ratio)


def run_one(
    path: str, device: str, test: str, reference_rate: float, change: dict, stop_strain_factor: float = 3.0
) -> dict:
    import warp as wp

    from warpdem.analysis import analyse
    from warpdem.loading import FAST_SETTING, LoadingOptions, LoadingRun, loading_solver_options
    from warpdem.record import load_checkpoint

    model, state, _ = load_checkpoint(path, device)
    r_min = float(model.particle_radius.numpy().min())
    fast = FAST_SETTING[test] if change.get("fast") else {}
    options = LoadingOptions(
        test=test,
        rate_factor=reference_rate * change.get("rate", 1.0) * fast.get("rate_factor", 1.0),
        mass_scale=change.get("mass_scale", 1.0),
        platen_layer_mass_scale=fast.get("platen_layer_mass_scale", 1.0),
        stop_strain_factor=stop_strain_factor,
    )
    solver_options = loading_solver_options(  # the loading tests' timestep rule at this safety factor
        safety=change.get("safety", 0.5), skin=change.get("skin_factor", 0.2) * r_min
    )
    run = LoadingRun(model, state, options, tempfile.mkdtemp(prefix="sweep_"), solver_options,
                     checkpoint_seconds=1e9)  # fmt: skip
    start = time.perf_counter()
    progress = run.run(progress=False)
    wall = time.perf_counter() - start
    series, _ = run.arrays()
    result = analyse(series, test)
    return {
        "bench": "accuracy-sweep",
        "device": wp.get_device(device).name,
        "test": test,
        "change": change,
        "rate_factor": options.rate_factor,
        "stop_strain_factor": stop_strain_factor,
        "particles": model.particle_count,
        "steps": int(state.step),
        "dt": float(state.dt.numpy()[0]),
        "wall_seconds": wall,
        "status": progress["status"],
        "peak_stress_mpa": result["peak_stress_mpa"],
        "peak_strain": result["peak_strain"],
        "crack_propagation_ratio": result["crack_propagation_ratio"],
        "max_unbalanced_ratio_to_peak": _max_before_peak(series, "unbalanced_force_ratio"),
    }


def _max_before_peak(series: dict, column: str):
    if column not in series or len(series[column]) == 0:
        return None
    k = int(np.argmax(np.abs(series["stress"])))
    return float(np.nanmax(series[column][: k + 1]))


def with_errors(line: dict, reference: dict) -> dict:
    for key in ("peak_stress_mpa", "peak_strain", "crack_propagation_ratio"):
        ref, val = reference.get(key), line.get(key)
        ok = ref not in (None, 0) and val is not None
        line[f"{key}_rel_error"] = (val - ref) / ref if ok else None
    line["speedup"] = reference["wall_seconds"] / line["wall_seconds"]
    return line


def recommend(lines: list[dict], tolerance: float) -> dict | None:
    """The cheapest run whose peak-stress error is within ``tolerance`` in every test it was run for."""
    by_change: dict[str, list[dict]] = {}
    for line in lines:
        by_change.setdefault(json.dumps(line["change"], sort_keys=True), []).append(line)
    best = None
    for key, runs in by_change.items():
        if not json.loads(key):
            continue
        errors = [
            abs(r["peak_stress_mpa_rel_error"]) if r["peak_stress_mpa_rel_error"] is not None else np.inf
            for r in runs
        ]
        if max(errors) <= tolerance:
            cost = sum(r["wall_seconds"] for r in runs)
            if best is None or cost < best[0]:
                best = (cost, json.loads(key), max(errors))
    return None if best is None else {"change": best[1], "wall_seconds": best[0], "max_peak_error": best[2]}


def plot(lines: list[dict], path: str, tolerance: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for test, marker in (("tension", "o"), ("compression", "s")):
        rows = [r for r in lines if r["test"] == test]
        for r in rows:
            err = 100 * abs(r.get("peak_stress_mpa_rel_error") or 0.0)
            label = ", ".join(f"{k} {v:g}" for k, v in r["change"].items()) or "reference"
            ax.scatter(
                r["wall_seconds"], max(err, 1e-2), marker=marker, color="C0" if test == "tension" else "C3"
            )
            ax.annotate(label, (r["wall_seconds"], max(err, 1e-2)), fontsize=6, xytext=(3, 2),
                        textcoords="offset points")  # fmt: skip
    ax.axhline(100 * tolerance, color="grey", lw=0.8, ls="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s]" + (f" ({lines[0]['device']})" if lines else ""))
    ax.set_ylabel("|peak stress error| vs reference [%]")
    ax.set_title("Error against run time (o tension, s compression; reference at 0.01 %)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def _percent(value) -> str:
    return "—" if value is None else f"{100 * value:+.1f} %"


def table(lines: list[dict]) -> str:
    """The finished runs of ``lines`` as the markdown table of docs/accuracy-vs-cost.md."""
    rows = [
        "| test | change | Δt s | steps | wall s | peak MPa | peak error | peak-strain error | crack prop. "
        "ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in lines:
        if r.get("bench") != "accuracy-sweep":
            continue
        change = ", ".join(f"{k} {v:g}" for k, v in r["change"].items()) or "reference"
        ratio = r.get("crack_propagation_ratio")
        errors = (
            (None, None)
            if not r["change"]
            else (r.get("peak_stress_mpa_rel_error"), r.get("peak_strain_rel_error"))
        )
        rows.append(
            f"| {r['test']} | {change} | {r['dt']:.3g} | {r['steps']:,} | {r['wall_seconds']:.1f} | "
            f"{r['peak_stress_mpa']:.3f} | {_percent(errors[0])} | {_percent(errors[1])} | "
            f"{'—' if ratio is None else f'{ratio:.2f}'} |"
        )
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--specimen", help="specimen .h5 (warpdem specimen)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--test", action="append", choices=("tension", "compression"), default=None)
    parser.add_argument("--reference-rate", type=float, default=1.0, help="rate factor of the reference")
    parser.add_argument("--quick", action="store_true", help="one variant per kind")
    parser.add_argument("--jsonl", default=None, help="append lines here (and read them for --plot)")
    parser.add_argument("--plot", default=None, help="write the Pareto PNG from --jsonl and stop")
    parser.add_argument(
        "--table", action="store_true", help="print the runs of --jsonl as a markdown table and stop"
    )
    parser.add_argument("--tolerance", type=float, default=0.02)
    parser.add_argument(
        "--stop-strain-factor", type=float, default=3.0,
        help="stop each run at this multiple of its peak strain (default 3, the test's; the sweep's "
        "measures are all at or before the peak, so 1.3 gives the same errors for less than half the steps)",
    )  # fmt: skip
    parser.add_argument(
        "--time-left", type=float, default=None,
        help="seconds this call may take: runs whose predicted wall time (reference wall x step ratio x 1.2) "
        "no longer fits are left for the next call; runs already in --jsonl are skipped (resumable sweep)",
    )  # fmt: skip
    parser.add_argument("--reference-estimate", type=float, default=None,
                        help="predicted wall seconds of a reference run, for --time-left")  # fmt: skip
    args = parser.parse_args()
    if args.table:
        print(table([json.loads(x) for x in open(args.jsonl) if x.strip()]))
        return
    if args.plot:
        lines = [json.loads(x) for x in open(args.jsonl) if x.strip()]
        plot(lines, args.plot, args.tolerance)
        print(json.dumps({"recommended": recommend(lines, args.tolerance)}))
        return
    if not args.specimen:
        parser.error("--specimen is required (or --plot)")
    import warp as wp

    wp.config.quiet = True
    start = time.perf_counter()
    done = []
    if args.jsonl and args.time_left is not None:
        try:
            done = [json.loads(x) for x in open(args.jsonl) if x.strip().startswith("{")]
        except FileNotFoundError:
            pass
    # Lines of this sweep only: same specimen, device, reference rate and stop rule (a jsonl may hold others).
    device_name = wp.get_device(args.device).name
    sweep = {"specimen": args.specimen, "device": device_name, "reference_rate": args.reference_rate,
             "stop_strain_factor": args.stop_strain_factor}  # fmt: skip
    done = [d for d in done if all(d.get(k) == v for k, v in sweep.items())]
    finished = [d for d in done if d.get("bench") == "accuracy-sweep"]
    # A run that started in an earlier call and left no result was killed (time, memory): not retried.
    started = [d for d in done if d.get("bench") == "accuracy-sweep-started"]
    lines = []
    references = {d["test"]: d for d in finished if not d["change"]}
    for test, change in run_order(args.test or ["tension", "compression"], args.quick):
        reference = references.get(test)
        key = json.dumps(change, sort_keys=True)
        earlier = [
            d for d in finished if d["test"] == test and json.dumps(d["change"], sort_keys=True) == key
        ]
        if earlier:
            lines.append(earlier[0])
            continue
        if any(d["test"] == test and json.dumps(d["change"], sort_keys=True) == key for d in started):
            print(json.dumps({"killed_earlier": {"test": test, "change": change}}), flush=True)
            continue
        if args.time_left is not None:
            ref_wall = reference["wall_seconds"] if reference else args.reference_estimate
            predicted = 1.2 * ref_wall * step_ratio(test, change) if ref_wall else 0.0
            if predicted > args.time_left - (time.perf_counter() - start):
                print(
                    json.dumps(
                        {
                            "left_for_next_call": {
                                "test": test,
                                "change": change,
                                "predicted_seconds": predicted,
                            }
                        }
                    ),
                    flush=True,
                )
                continue
        if change and reference is None:
            continue  # its errors need the reference, which has not run yet
        if args.jsonl and args.time_left is not None:
            with open(args.jsonl, "a") as f:
                f.write(json.dumps({"bench": "accuracy-sweep-started", "test": test, "change": change,
                                    **sweep}) + "\n")  # fmt: skip
        line = run_one(args.specimen, args.device, test, args.reference_rate, change, args.stop_strain_factor)
        line.update(sweep)
        if not change:
            reference = references[test] = line
        line = with_errors(line, reference)
        lines.append(line)
        print(json.dumps(line), flush=True)
        if args.jsonl:
            with open(args.jsonl, "a") as f:
                f.write(json.dumps(line) + "\n")
    print(json.dumps({"recommended": recommend(lines, args.tolerance)}), flush=True)


if __name__ == "__main__":
    main()
