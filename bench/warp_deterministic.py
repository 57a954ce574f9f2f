"""Warp's own deterministic mode against warpdem's hand-written fixed-order gathers, on a loading test.

Three ways to sum the forces of a step, each in its own process (Warp reads ``wp.config.deterministic``
when it builds a module, so the mode is fixed per process):

* ``atomic``: the default: float64 atomic adds (with spread sums on crowded bodies); on CUDA the last
  bits depend on the order of the additions;
* ``gathers``: ``SolverOptions(deterministic=True)``: per-pair and per-bond results stored, then summed per
  particle, pebble chunk and body in a fixed order (kernels/gathers.py);
* ``warp``: the atomic kernels compiled with ``wp.config.deterministic = wp.DeterministicMode.RUN_TO_RUN``
  (Warp >= 1.15 rewrites the atomic accumulations into a record-sort-reduce that is bit-exact from run to
  run on one GPU architecture).

Each mode runs the same specimen twice from the file for ``--steps`` steps after ``--warmup`` and reports
whether the two runs ended bit-identical (body positions, velocities, bond states, the stress series) and
the cost per step. One JSON line per mode. On the CPU every mode is deterministic (kernels run in order), so
only the cost is informative there.

    python bench/warp_deterministic.py --device cuda --specimen CA.h5 --test compression
    python bench/warp_deterministic.py --device cpu --scale 0.25 --steps 200 --warmup 100   # smoke size
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

MODES = ("atomic", "gathers", "warp")


def _one_mode(args) -> dict:
    import numpy as np
    import warp as wp

    wp.config.quiet = True
    if args.mode == "warp":
        wp.config.deterministic = wp.DeterministicMode.RUN_TO_RUN
    wp.init()
    from benchlib import common_fields, specimen_for

    from warpdem.loading import LoadingOptions, LoadingRun
    from warpdem.solver import SolverOptions

    device = args.device
    finals, seconds = [], []
    for _ in range(2):
        model, state, label = specimen_for(args.specimen, device, scale=args.scale)
        options = LoadingOptions(test=args.test, max_steps=args.warmup, measure_every=args.measure_every)
        solver_options = SolverOptions(deterministic=args.mode == "gathers")
        folder = tempfile.mkdtemp(prefix="warp_det_")
        run = LoadingRun(model, state, options, folder, solver_options, checkpoint_seconds=1e9)
        run.run(progress=False)
        run.options = LoadingOptions(test=args.test, max_steps=args.warmup + args.steps,
                                     measure_every=args.measure_every)  # fmt: skip
        wp.synchronize_device(device)
        first = int(state.step)
        start = time.perf_counter()
        run.run(progress=False)
        wp.synchronize_device(device)
        seconds.append((time.perf_counter() - start, int(state.step) - first))
        finals.append({
            "body_q": state.body_q.numpy(), "body_v": state.body_v.numpy(),
            "bond_status": state.bond_status.numpy(), "stress": np.asarray(run.series["stress"]),
        })  # fmt: skip
    identical = {k: bool(np.array_equal(finals[0][k], finals[1][k])) for k in finals[0]}
    differing = int(np.count_nonzero(np.any(finals[0]["body_q"] != finals[1]["body_q"], axis=1)))
    elapsed, steps = seconds[1]  # the second run: modules compiled, graphs captured once already
    line = {"bench": f"deterministic-{args.mode}-{args.test}"}
    line.update(common_fields(model, run.solver, state, device, steps, elapsed))
    line.update(mode=args.mode, run_to_run_identical=all(identical.values()), identical=identical,
                bodies_differing=differing, specimen=label)  # fmt: skip
    return line


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--specimen", default=None, help="specimen .h5 (default: build the CA preset)")
    parser.add_argument("--scale", type=float, default=1.0, help="preset scale when building (default 1)")
    parser.add_argument("--test", choices=("tension", "compression"), default="compression")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--measure-every", type=int, default=1000)
    parser.add_argument("--mode", choices=MODES, action="append", default=None,
                        help="only these modes (default all, each in its own process)")  # fmt: skip
    parser.add_argument("--in-process", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.in_process:
        (args.mode,) = args.mode
        try:
            line = _one_mode(args)
        except Exception as exc:  # a mode Warp cannot compile or run is a finding, not a crash
            line = {"bench": f"deterministic-{args.mode}-{args.test}", "mode": args.mode,
                    "error": f"{type(exc).__name__}: {exc}"[:600]}  # fmt: skip
        print(json.dumps(line), flush=True)
        return
    for mode in args.mode or MODES:
        command = [sys.executable, __file__, "--in-process", "--mode", mode, "--device", args.device,
                   "--test", args.test, "--steps", str(args.steps), "--warmup", str(args.warmup),
                   "--measure-every", str(args.measure_every), "--scale", str(args.scale)]  # fmt: skip
        if args.specimen:
            command += ["--specimen", args.specimen]
        done = subprocess.run(command, capture_output=True, text=True)
        lines = [x for x in done.stdout.splitlines() if x.startswith("{")]
        if lines:
            print(lines[-1], flush=True)
        else:
            error = (done.stderr or "no output")[-600:]
            line = {"bench": f"deterministic-{mode}-{args.test}", "mode": mode, "error": error}
            print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
