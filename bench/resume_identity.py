"""Does a resumed loading run continue exactly where it stopped? (the CUDA resume defect of
docs/accuracy-vs-cost.md, "The default step": one of eight resumed H100 runs broke 8,617 bonds in the
500 steps after its resume, in the one block that process ran twice.)

In deterministic mode (fixed-order sums) a run is bit-reproducible on CUDA as on the CPU, so a run
stopped at ``--stop`` steps and resumed **in a new process** to ``--steps`` must end bit-identical to
one that ran straight through. A small Verlet skin (``--skin``) makes particles leave it inside blocks,
so that blocks are replayed from their snapshots (on devices that refuse the rebuild inside a graph);
both the replays and the first blocks of the resumed process are then exercised (``--host-rebuilds``
takes that path on a device that would rebuild inside the graph, the CPU). One JSON line:
whether the series and the final state are identical, the first differing row, and the block counts.

    python bench/resume_identity.py --specimen small.h5 --device cuda --out /tmp/ri
    python bench/resume_identity.py --specimen small.h5 --device cuda --out /tmp/ri --nondeterministic

``--nondeterministic`` (atomic sums, the default solver) cannot be bit-identical on CUDA; it reports the
largest jump in bonds broken per measurement after the resume against the straight run's largest.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path


def _phase(args) -> None:
    """One process: a run from the specimen to ``max_steps`` or, with ``--resume-from``, a resume."""
    from warpdem.loading import LoadingOptions, LoadingRun
    from warpdem.record import load_checkpoint
    from warpdem.solver import SolverOptions
    from warpdem.solver.blocks import DEFAULT_GRAPH_SUPPORT

    if args.host_rebuilds:  # as a device that refuses the rebuild inside a graph (the H100) does
        DEFAULT_GRAPH_SUPPORT.refuse_conditional_rebuild(args.device)
    if args.resume_from:
        run = LoadingRun.resume(args.resume_from, max_steps=args.steps)
    else:
        model, state, _ = load_checkpoint(args.specimen, args.device)
        options = LoadingOptions(test=args.test, rate_factor=args.rate_factor, max_steps=args.phase_steps)
        solver = SolverOptions(timestep="conservative", deterministic=not args.nondeterministic,
                               skin=args.skin)  # fmt: skip
        run = LoadingRun(model, state, options, args.phase_out, solver)
    run.run(progress=False)
    run.write()
    print(json.dumps({"stats": {k: int(v) for k, v in run.solver.stats.items()}}))


def _compare(whole: Path, resumed: Path, stop: int) -> dict:
    import h5py
    import numpy as np

    with h5py.File(whole / "results.h5") as a, h5py.File(resumed / "results.h5") as b:
        sa = {k: a["series"][k][...] for k in a["series"]}
        sb = {k: b["series"][k][...] for k in b["series"]}
        state_a = {k: a["checkpoint/state"][k][...] for k in a["checkpoint/state"]}
        state_b = {k: b["checkpoint/state"][k][...] for k in b["checkpoint/state"]}
    n = min(len(sa["step"]), len(sb["step"]))
    differ = [k for k in sa if not np.array_equal(sa[k][:n], sb[k][:n], equal_nan=True)]
    first = None
    if differ:
        same = [(sa[k][:n] == sb[k][:n]) | (np.isnan(sa[k][:n]) & np.isnan(sb[k][:n])) for k in differ]
        rows = np.flatnonzero(~np.all(same, axis=0))
        first = int(sb["step"][rows[0]]) if rows.size else None
    after = sb["step"][1:] > stop
    jumps_b = np.diff(sb["bonds_broken"])[after]
    jumps_a = np.diff(sa["bonds_broken"])
    return {
        "series_identical": not differ and len(sa["step"]) == len(sb["step"]),
        "series_differ": differ,
        "first_differing_step": first,
        "state_differ": [k for k in state_a if k in state_b and not np.array_equal(state_a[k], state_b[k])],
        "max_bonds_broken_per_row_after_resume": int(jumps_b.max()) if jumps_b.size else 0,
        "max_bonds_broken_per_row_straight": int(jumps_a.max()) if jumps_a.size else 0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--specimen", required=True)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", required=True)
    parser.add_argument("--test", default="compression", choices=("compression", "tension"))
    parser.add_argument("--rate-factor", type=float, default=60.0)
    parser.add_argument("--stop", type=int, default=12_600, help="steps before the stop")
    parser.add_argument("--steps", type=int, default=14_000, help="steps of the whole run")
    parser.add_argument("--skin", type=float, default=3e-6, help="Verlet skin [m] (small: replayed blocks)")
    parser.add_argument("--nondeterministic", action="store_true")
    parser.add_argument(
        "--host-rebuilds", action="store_true",
        help="decide rebuilds on the host, as a device that refuses them in graphs does",
    )  # fmt: skip
    parser.add_argument("--resume-from", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--phase-out", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--phase-steps", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.phase_out or args.resume_from:
        _phase(args)
        return
    out = Path(args.out)
    base = [sys.executable, __file__, "--specimen", args.specimen, "--device", args.device, "--out", args.out,
            "--test", args.test, "--rate-factor", str(args.rate_factor), "--steps", str(args.steps),
            "--skin", str(args.skin)]  # fmt: skip
    base += ["--nondeterministic"] if args.nondeterministic else []
    base += ["--host-rebuilds"] if args.host_rebuilds else []

    def phase(*extra) -> dict:
        done = subprocess.run([*base, *extra], capture_output=True, text=True, check=True)
        return json.loads(done.stdout.strip().splitlines()[-1])

    whole = phase("--phase-out", str(out / "whole"), "--phase-steps", str(args.steps))
    phase("--phase-out", str(out / "resumed"), "--phase-steps", str(args.stop))
    resumed = phase("--resume-from", str(out / "resumed"))  # a new process, as after a stopped call
    import warp as wp

    line = {"bench": "resume-identity", "device": wp.get_device(args.device).name, "test": args.test,
            "deterministic": not args.nondeterministic, "rate_factor": args.rate_factor, "skin": args.skin,
            "stop": args.stop, "steps": args.steps, "whole_stats": whole["stats"],
            "resumed_stats": resumed["stats"]}  # fmt: skip
    line.update(_compare(out / "whole", out / "resumed", args.stop))
    print(json.dumps(line))


if __name__ == "__main__":
    main()
