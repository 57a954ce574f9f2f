"""Benchmark the full model in a loading test: a CA specimen under tension (or compression) loading.

Everything a real run does per step is timed: bonds, contacts, clumps, kinematic platens, the automatic
timestep and a platen-gauge measurement every ``measure_every`` steps (crack events drained). The
one-off writes of results.h5 are timed separately and left out of µs/step. The measurements' own wall
time is reported as ``measure_seconds`` and ``measure_us_per_measurement`` (part of µs/step). One JSON
line per case.

    python bench/bench_loading.py --device cuda                       # full CA specimen, built first
    python bench/bench_loading.py --device cuda --specimen ca.h5      # a specimen file
    python bench/bench_loading.py --device cpu --scale 0.25 --steps 400   # smoke size
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time

import warp as wp
from benchlib import common_fields, kernel_profile, specimen_for


def run_case(model, state, device: str, test: str, steps: int, warmup: int, rate_factor: float,
             profile: bool = False, deterministic: bool = False,
             steps_per_block: int = 100, measure_every: int | None = None) -> dict:  # fmt: skip
    from warpdem.loading import LoadingOptions, LoadingRun, loading_solver_options

    options = LoadingOptions(
        test=test, rate_factor=rate_factor, max_steps=warmup, measure_every=measure_every
    )
    # the loading tests' own defaults (the frequency step; rigid glue in tension), as `warpdem run` steps
    solver_options = loading_solver_options(deterministic=deterministic, steps_per_block=steps_per_block)
    run = LoadingRun(model, state, options, tempfile.mkdtemp(prefix="bench_loading_"), solver_options,
                     checkpoint_seconds=1e9)  # fmt: skip
    run.run(progress=False)  # warm-up: kernel compilation, graph capture, first rebuilds
    run.options = dataclasses.replace(options, max_steps=warmup + steps)
    wp.synchronize_device(device)
    first_step = int(state.step)
    measured_before = len(run.series["step"])
    measure_before = run.progress["timing"].get("measure_seconds", 0.0)
    start = time.perf_counter()
    run.run(progress=False)
    wp.synchronize_device(device)
    total = time.perf_counter() - start
    # The measurements of the timed part and their wall time (gauge, its device read, crack-event
    # bookkeeping, frames, the interval check: LoadingRun's "measure" phase).
    measurements = len(run.series["step"]) - measured_before
    measure_seconds = run.progress["timing"].get("measure_seconds", 0.0) - measure_before
    # A run stops at the first measurement at or past max_steps: count the steps it took.
    steps = int(state.step) - first_step
    t_write = time.perf_counter()
    run.write()
    write_seconds = time.perf_counter() - t_write
    seconds = max(total - write_seconds, 1e-9)
    line = {"bench": f"loading-{test}", **common_fields(model, run.solver, state, device, steps, seconds)}
    line.update(
        bonds=int(model.bonds.count),
        bodies=model.body_count,
        measure_every=run.measure_every(),
        steps_per_block=steps_per_block,
        timestep_rule=run.solver_options.timestep,
        platen_glue=options.platen_glue if test == "tension" else "none",
        results_write_seconds=write_seconds,
        rate_factor=rate_factor,
        measurements=measurements,
        measure_seconds=measure_seconds,
        measure_us_per_measurement=1e6 * measure_seconds / max(measurements, 1),
    )
    if profile:
        line["kernel_us_per_step"] = kernel_profile(
            run.solver, state, 1000 if wp.get_device(device).is_cuda else 100
        )
    return line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None)
    parser.add_argument("--specimen", default=None, help="specimen .h5 (default: build the CA preset)")
    parser.add_argument("--scale", type=float, default=1.0, help="preset scale when building (default 1)")
    parser.add_argument("--test", choices=("tension", "compression"), action="append", default=None)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--warmup", type=int, default=2_000)
    parser.add_argument("--rate-factor", type=float, default=1.0)
    parser.add_argument(
        "--profile", action="store_true", help="time per kernel over 1000 more steps (CPU: 100)"
    )
    parser.add_argument("--deterministic", action="store_true", help="fixed-order sums (its cost)")
    parser.add_argument("--measure-every", type=int, default=None,
                        help="steps between measurements (default: the automatic interval)")  # fmt: skip
    parser.add_argument("--steps-per-block", type=int, default=100,
                        help="steps per graph launch / host check (the solver's default 100)")  # fmt: skip
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    device = args.device or ("cuda" if wp.is_cuda_available() else "cpu")
    for test in args.test or ["tension"]:
        model, state, _ = specimen_for(args.specimen, device, scale=args.scale)
        line = run_case(model, state, device, test, args.steps, args.warmup, args.rate_factor, args.profile,
                        args.deterministic, args.steps_per_block, args.measure_every)  # fmt: skip
        line["specimen"] = args.specimen or f"CA scale {args.scale}"
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
