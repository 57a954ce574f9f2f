"""Several loading runs at once on one device against one after another: does an ensemble gain from
sharing a GPU between its members (issue 18 §2)?

Each run is ``bench_loading.py`` in its own process (as ``warpdem ensemble`` runs its members) on the same
specimen file. The script times ``--runs`` processes started together, then the same number run one
after another, and prints one JSON line per arrangement: device, runs, steps each, wall seconds, and the
throughput in particle-steps/s of all runs together. A speed-up above 1 means several at once is faster.

    python bench/concurrent_runs.py --device cuda --specimen CA.h5 --runs 4 --steps 20000
    python bench/concurrent_runs.py --device cpu --scale 0.25 --runs 2 --steps 1000 --warmup 1000   # smoke
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _command(args) -> list[str]:
    command = [sys.executable, str(HERE / "bench_loading.py"), "--device", args.device, "--test", args.test,
               "--steps", str(args.steps), "--warmup", str(args.warmup)]  # fmt: skip
    if args.specimen:
        command += ["--specimen", args.specimen]
    else:
        command += ["--scale", str(args.scale)]
    return command


def _lines(outputs) -> list[dict]:
    return [json.loads(x) for out in outputs for x in out.splitlines() if x.startswith("{")]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--specimen", default=None, help="specimen .h5 (default: build the CA preset)")
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--test", choices=("tension", "compression"), default="tension")
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--warmup", type=int, default=1_000)
    args = parser.parse_args()
    if args.runs < 1:
        raise SystemExit(f"--runs = {args.runs}; allowed: >= 1")
    results = {}
    for arrangement in ("together", "one_after_another"):
        start = time.perf_counter()
        if arrangement == "together":
            processes = [subprocess.Popen(_command(args), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                          text=True) for _ in range(args.runs)]  # fmt: skip
            outputs = [p.communicate()[0] for p in processes]
        else:
            outputs = [subprocess.run(_command(args), capture_output=True, text=True).stdout
                       for _ in range(args.runs)]  # fmt: skip
        wall = time.perf_counter() - start
        lines = _lines(outputs)
        particle_steps = sum(x["particles"] * x["steps"] for x in lines)
        results[arrangement] = {
            "bench": f"concurrent-{arrangement}",
            "device": lines[0]["device"] if lines else args.device,
            "runs": args.runs,
            "runs_finished": len(lines),
            "steps_each": args.steps,
            "particles": lines[0]["particles"] if lines else None,
            # the whole processes (start-up, compilation, warm-up included), as an ensemble sees them
            "wall_seconds": wall,
            "particle_steps_per_s": particle_steps / wall,
            "us_per_step_each": [x["us_per_step"] for x in lines],
        }
    together, serial = results["together"], results["one_after_another"]
    finished = together["runs_finished"] == serial["runs_finished"] == args.runs
    # only when every run finished in both arrangements: otherwise the times compare failures
    together["speedup_over_one_after_another"] = (
        serial["wall_seconds"] / together["wall_seconds"] if finished else None
    )
    for line in results.values():
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
