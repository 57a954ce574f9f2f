"""Where integrate_bodies' time goes: its GPU time per step on a loading specimen, with parts of its work
switched off one at a time (docs/performance.md, "Where the defaults' time goes on the H100").

On the H100 the kernel takes 18.7 us/step for the CA specimen's 20,666 bodies (2026-12-22), a third of
the step, for one thread per body. Two parts of its work are candidates:

* ``rotor``: the clumps' free-rotor step (five float64 axis rotations, each a sin and a cos). The 492
  clumps of the CA specimen lie in about 60 % of the 32-body warps, so most warps run it beside the
  spheres' path.
* ``fold``: a crowded body's 16 partial force sums (bodies of 16 pebbles or more, and the platens),
  folded in and reset each step.

Each case profiles ``--steps`` steps with direct launches (benchlib.kernel_profile), after a warm-up of
the loading test, and prints one JSON line with every kernel's us/step:

* ``as_is``: the run's own arrays;
* ``no_rotor``: the clump flag cleared on every body, so the clumps step as spheres do;
* ``no_fold``: every spread slot set to -1, so every body takes its sums straight (the force kernels then
  add into the crowded bodies' own sums: a different cost there too);
* ``neither``: both.

The changed cases are not the physics of the test (clumps that do not rotate as rigid bodies); they only
time the kernel without those parts. Each case restores the arrays it changed.

    python bench/integrate_variants.py --device cuda --specimen CA.h5 --test compression
    python bench/integrate_variants.py --device cpu --scale 0.25 --steps 50 --warmup 100   # smoke size
"""

from __future__ import annotations

import argparse
import json
import tempfile

import numpy as np
import warp as wp
from benchlib import kernel_profile, specimen_for

#: BodyFlag.CLUMP (warpdem.kernels.enums).
CLUMP = 2
CASES = ("as_is", "no_rotor", "no_fold", "neither")


def loading_run(model, state, test: str, warmup: int):
    """A LoadingRun of ``test`` with the loading defaults, run for ``warmup`` steps (compilation, graph
    capture, the first rebuilds)."""
    from warpdem.loading import LoadingOptions, LoadingRun, loading_solver_options

    options = LoadingOptions(test=test, max_steps=warmup)
    run = LoadingRun(model, state, options, tempfile.mkdtemp(prefix="iv_"), loading_solver_options(),
                     checkpoint_seconds=1e9)  # fmt: skip
    run.run(progress=False)
    return run


def profile_case(run, state, case: str, steps: int) -> dict:
    """Every kernel's us/step over ``steps`` steps with ``case``'s parts switched off."""
    model, solver = run.model, run.solver
    flags = model.body_flags
    slots = solver.integrator.sums.spread_slot
    saved_flags, saved_slots = flags.numpy().copy(), slots.numpy().copy()
    try:
        if case in ("no_rotor", "neither"):
            flags.assign(saved_flags & ~np.int32(CLUMP))
        if case in ("no_fold", "neither"):
            slots.assign(np.full_like(saved_slots, -1))
        wp.synchronize_device(solver.device)
        return kernel_profile(solver, state, steps)
    finally:
        flags.assign(saved_flags)
        slots.assign(saved_slots)
        wp.synchronize_device(solver.device)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None)
    parser.add_argument("--specimen", default=None, help="specimen .h5 (default: build the CA preset)")
    parser.add_argument("--scale", type=float, default=1.0, help="preset scale when building (default 1)")
    parser.add_argument("--test", choices=("tension", "compression"), default="compression")
    parser.add_argument("--steps", type=int, default=1000, help="steps profiled per case (default 1000)")
    parser.add_argument("--warmup", type=int, default=2000, help="loading steps before the cases")
    args = parser.parse_args()
    device = args.device or ("cuda" if wp.is_cuda_available() else "cpu")
    model, state, label = specimen_for(args.specimen, device, scale=args.scale)
    run = loading_run(model, state, args.test, args.warmup)
    model, state = run.model, run.state  # the test's own (prepared) model and state
    flags = model.body_flags.numpy()
    clumps = np.flatnonzero(flags & CLUMP)
    warps = -(-model.body_count // 32)
    slots = run.solver.integrator.sums.spread_slot.numpy()
    for case in CASES:
        kernels = profile_case(run, state, case, args.steps)
        integrate = next((v for k, v in kernels.items() if "integrate_bodies" in k), None)
        print(json.dumps({
            "bench": "integrate-variants", "case": case, "test": args.test, "specimen": label,
            "device": wp.get_device(device).name, "bodies": model.body_count, "clumps": int(clumps.size),
            "warps_with_a_clump": int(np.unique(clumps // 32).size), "warps": warps,
            "crowded_bodies": int(np.count_nonzero(slots >= 0)), "steps": args.steps,
            "integrate_bodies_us_per_step": integrate, "kernel_us_per_step": kernels,
        }), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
