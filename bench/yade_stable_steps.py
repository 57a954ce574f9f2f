"""warpdem's stable steps on the YADE side-by-side scene (bench/yade_compare.py), for a comparison per
simulated second: the conservative automatic step (the default), the critical step from the scene's
omega_max, and the frequency rule's step at a safety factor. YADE is not needed: its per-step times
and its own step estimate come from the side-by-side run (docs/yade-compare.md).

    python bench/yade_stable_steps.py                       # the 40k-sphere cylinder of the side-by-side
    python bench/yade_stable_steps.py --particles 3000 --diameter 0.03   # smoke size

One JSON line: particles, bonds, the three steps [s] and their ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from yade_compare import DAMPING, bcc_cylinder, warpdem_scene  # noqa: E402


def stable_steps(particles: int, diameter: float, safety: float) -> dict:
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from warpdem.solver import Solver, SolverOptions

    positions, group, height = bcc_cylinder(particles, diameter)
    model, state = warpdem_scene(positions, group, height)
    steps = {}
    for rule in ("conservative", "frequency"):
        probe = state.clone()
        t0 = time.perf_counter()
        solver = Solver(
            model,
            SolverOptions(damping=DAMPING, timestep=rule, safety=safety if rule == "frequency" else 0.5),
        )
        solver.prepare(probe)
        steps[rule] = (float(probe.dt.numpy()[0]), time.perf_counter() - t0)
    dt_cons, _ = steps["conservative"]
    dt_freq, seconds = steps["frequency"]
    estimate = solver.timestep.spectrum.last  # the frequency rule's omega_max estimate
    critical = estimate.critical_dt
    return {
        "bench": "yade-stable-steps",
        "device": "cpu",
        "particles": model.particle_count,
        "bonds": model.bonds.count,
        "damping": DAMPING,
        "dt_conservative_s": dt_cons,
        "omega_max": estimate.omega_max,
        "dt_critical_s": critical,
        "frequency_safety": safety,
        "dt_frequency_s": dt_freq,
        "critical_over_conservative": critical / dt_cons,
        "frequency_over_conservative": dt_freq / dt_cons,
        "frequency_estimate_seconds": seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=40_000, help="about this many spheres")
    parser.add_argument("--diameter", type=float, default=0.072, help="cylinder diameter [m]")
    parser.add_argument("--safety", type=float, default=0.5, help="the frequency rule's safety factor")
    args = parser.parse_args()
    print(json.dumps(stable_steps(args.particles, args.diameter, args.safety)), flush=True)


if __name__ == "__main__":
    main()
