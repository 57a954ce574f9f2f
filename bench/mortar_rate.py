"""Rate-factor error of the mortar tests (docs/calibration.md, "Rate factor").

Runs each mortar test on the same specimens (seeds) at several platen speed factors and writes one JSON
line per run: test, seed, rate factor, peak [MPa], peak strain, steps, wall seconds. Each run stops at
``--stop-strain-factor`` x its peak strain (the peak is what the calibration uses).

    python bench/mortar_rate.py --scale 0.4 --seeds 0 1 --rates 10 20 40 --jsonl out/mortar_rate.jsonl
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

from warpdem.loading.mortar import run_mortar_test


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mortar", default="MA")
    p.add_argument("--tests", nargs="+", default=["compression", "shear", "tension"])
    p.add_argument("--scale", type=float, default=0.4)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--rates", type=float, nargs="+", default=[10.0, 20.0, 40.0])
    p.add_argument("--tension-rate-multiple", type=float, default=2.0,
                   help="tension: this multiple of each rate (its paper speed is 10x lower)")  # fmt: skip
    p.add_argument("--stop-strain-factor", type=float, default=1.25)
    p.add_argument("--calibration", default=None)
    p.add_argument("--device", default="cpu")
    p.add_argument("--jsonl", required=True)
    args = p.parse_args(argv)
    for test in args.tests:
        for seed in args.seeds:
            for rate in args.rates:
                rf = rate * (args.tension_rate_multiple if test == "tension" else 1.0)
                t0 = time.perf_counter()
                with tempfile.TemporaryDirectory() as tmp:
                    s = run_mortar_test(test, args.mortar, tmp, scale=args.scale, seed=seed, rate_factor=rf,
                                        calibration=args.calibration, device=args.device, report=False,
                                        stop_strain_factor=args.stop_strain_factor)  # fmt: skip
                row = {"test": test, "seed": seed, "rate_factor": rf, "scale": args.scale,
                       "mortar": args.mortar, "calibration": args.calibration,
                       "peak_mpa": s["peak_stress_mpa"], "peak_strain": s["peak_strain"], "steps": s["steps"],
                       "particles": s["particles"], "wall_seconds": time.perf_counter() - t0,
                       "device": args.device, "date": time.strftime("%Y-%m-%d", time.gmtime())}  # fmt: skip
                print(json.dumps(row), flush=True)
                with open(args.jsonl, "a") as f:
                    f.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
