"""omega_max of a specimen in its loading set-up, against the automatic timestep; which bodies set it.

For each test (tension: glued platens; compression: frictional platens) the specimen is set up by
warpdem.loading as a run would be, stepped ``--steps`` steps, and then warpdem.frequency estimates
omega_max of the linearised system. One JSON line per test: device, sizes, the automatic dt, the
critical dt 2 / (sqrt(1 + gamma) omega_max), their ratio (how far the automatic step sits below the
limit), the share of the mode in rotations, the top bodies (phase, clump, mass, share) and the cost of
the host estimate [s]. Each top body says whether it is bonded to or touches a platen. Beside it, the
device estimate that ``--timestep frequency`` uses (warpdem/solver/spectrum.py): its omega_max relative to
the host's, its stiffness products, reads and cost [s] (the first line starts it cold, later ones warm
from the previous line's mode).

    python bench/omega_max.py --scale 0.3 --test tension --test compression      # builds a CA specimen
    python bench/omega_max.py --specimen ca.h5 --test tension
    python bench/omega_max.py --scale 0.4 --rate-factor 20 --track 20000    # along a whole reduced test

With ``--track N`` the run goes on to its stop rule and the estimate is repeated every N steps (one line
each, with the strain, stress and intact bonds at that moment): how omega_max moves as bonds break and
contacts form, so how often a step set from it must be re-estimated.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time

import numpy as np
import warp as wp
from benchlib import specimen_for


def _line(run, test: str, spectrum) -> dict:
    from warpdem.frequency import describe_mode, estimate_frequency

    damping = run.solver_options.damping
    dt_auto = float(run.state.dt.numpy()[0])
    start = time.perf_counter()
    estimate = estimate_frequency(run.model, run.state, damping=damping)
    seconds = time.perf_counter() - start
    wp.synchronize_device(run.model.device)
    start = time.perf_counter()
    device_estimate = spectrum.estimate(run.state, run.solver.bindings(run.state), damping)
    device_seconds = time.perf_counter() - start
    flags = run.model.body_flags.numpy()
    status = run.state.bond_status.numpy()
    return {
        "bench": f"omega-max-{test}",
        "device": run.model.device.name if run.model.device.is_cuda else "cpu",
        "particles": int(run.model.particle_count),
        "bodies": int(run.model.body_count),
        "free_bodies": int(np.count_nonzero((flags & 1) == 0)),
        "bonds": int(estimate.stiffness.bonds),
        "intact_bonds": int(np.count_nonzero(status == 0)),
        "contacts": int(estimate.stiffness.contacts),
        "wall_contacts": int(estimate.stiffness.wall_contacts),
        "step": int(run.state.step),
        "strain": float(run.series["strain"][-1]),
        "stress_mpa": float(run.series["stress"][-1]) / 1e6,
        "damping": damping,
        "omega_max": estimate.omega_max,
        "critical_dt_s": estimate.critical_dt,
        "auto_dt_s": dt_auto,
        "critical_over_auto": estimate.critical_dt / dt_auto,
        "rotation_share": estimate.rotation_share,
        "top_bodies": describe_mode(run.model, run.state, estimate, count=5),
        "estimate_s": seconds,
        "device_omega_over_host": device_estimate.omega_max / estimate.omega_max,
        "device_products": device_estimate.products,
        "device_reads": device_estimate.reads,
        "device_warm": device_estimate.warm,
        "device_estimate_s": device_seconds,
    }


def estimate_case(model, state, test: str, steps: int, rate_factor: float, track: int = 0,
                  platen_glue: str = "spring"):
    """Yield one line after ``steps`` loading steps, then (``track`` > 0) every ``track`` steps to the
    run's stop rule."""
    from warpdem.loading import LoadingOptions, LoadingRun
    from warpdem.solver.spectrum import DeviceSpectrum

    glue = {"platen_glue": platen_glue} if test == "tension" else {}
    options = LoadingOptions(test=test, rate_factor=rate_factor, max_steps=steps, **glue)
    run = LoadingRun(model, state, options, tempfile.mkdtemp(prefix="omega_max_"), checkpoint_seconds=1e9)
    run.run(progress=False)
    spectrum = DeviceSpectrum(model)
    yield _line(run, test, spectrum)
    while track > 0 and run.progress["stop_reason"].startswith("max_steps"):
        run.options = dataclasses.replace(options, max_steps=run.options.max_steps + track)
        run.run(progress=False)
        yield _line(run, test, spectrum)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default=None)
    parser.add_argument("--specimen", default=None, help="specimen .h5 (default: build the CA preset)")
    parser.add_argument("--preset", default="CA")
    parser.add_argument("--scale", type=float, default=0.3, help="preset scale when building (default 0.3)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--test", choices=("tension", "compression"), action="append", default=None)
    parser.add_argument("--steps", type=int, default=200, help="loading steps before the estimate")
    parser.add_argument("--rate-factor", type=float, default=1.0)
    parser.add_argument("--track", type=int, default=0, help="estimate every N steps to the stop rule")
    parser.add_argument("--platen-glue", choices=("spring", "rigid"), default="spring", help="tension's glue")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    device = args.device or ("cuda" if wp.is_cuda_available() else "cpu")
    for test in args.test or ["compression"]:
        model, state, label = specimen_for(args.specimen, device, args.preset, args.scale, args.seed)
        cases = estimate_case(model, state, test, args.steps, args.rate_factor, args.track, args.platen_glue)
        for line in cases:
            line["specimen"] = label
            line["platen_glue"] = args.platen_glue if test == "tension" else None
            line["rate_factor"] = args.rate_factor
            print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
