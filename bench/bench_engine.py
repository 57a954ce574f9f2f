"""Engine benchmark: a granular scene of spheres + clumps (no bonds), one JSON line per case.

    python bench/bench_engine.py [--device cpu|cuda] [--bodies 40000 1000000] [--steps 1000]

Each line: device, bodies, particles, contacts (overlapping pairs at the end), pairs (candidates),
steps, us_per_step, particle_steps_per_s, rebuilds, peak_memory_mb (CUDA: Warp's mempool high water).
The scene settles under gravity for ``--warmup`` steps first, so contacts are those of a dense pile.
"""

from __future__ import annotations

import argparse
import json
import time

import warp as wp
from benchlib import common_fields, kernel_profile, time_steps


def run_case(
    device: str,
    bodies: int,
    steps: int,
    warmup: int,
    clump_fraction: float,
    deterministic: bool = False,
    profile: bool = False,
) -> dict:
    from warpdem.scenes import granular_column
    from warpdem.solver import Solver

    t0 = time.perf_counter()
    model = granular_column(bodies, clump_fraction=clump_fraction, seed=0, spacing_factor=1.0).finalize(
        device
    )
    state = model.state()
    solver = Solver(model, deterministic=deterministic)
    build_seconds = time.perf_counter() - t0
    solver.advance(state, warmup)
    rebuilds0 = solver.rebuild_count  # count the rebuilds of the timed steps only
    seconds = time_steps(solver, state, device, 0, steps)
    profile_result = kernel_profile(solver, state, 200) if profile else None
    return {
        "bench": "engine-granular",
        **common_fields(model, solver, state, device, steps, seconds),
        "bodies": model.body_count,
        "clumps": int((model.body_flags.numpy() & 2).astype(bool).sum()),
        "pairs": state.pair_count,
        "rebuilds": solver.rebuild_count - rebuilds0,
        "build_seconds": build_seconds,
        "kernel_us_per_step": profile_result,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default=None, help="cpu or cuda (default: cuda if present)")
    parser.add_argument("--bodies", type=int, nargs="+", default=[40_000, 1_000_000])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--clump-fraction", type=float, default=0.1)
    parser.add_argument("--deterministic", action="store_true", help="fixed-order force sums")
    parser.add_argument("--profile", action="store_true", help="also report GPU time per kernel")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    device = args.device or ("cuda" if wp.is_cuda_available() else "cpu")
    for n in args.bodies:
        result = run_case(
            device, n, args.steps, args.warmup, args.clump_fraction, args.deterministic, args.profile
        )
        print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
