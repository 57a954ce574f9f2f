"""Which bodies move fast enough to force neighbour rebuilds, in the last state of a loading run
(docs/performance.md, "Where the defaults' time goes").

    python bench/fast_bodies.py RESULTS.h5 [RESULTS.h5 ...] [--top 10]

The solver rebuilds its neighbour list at a block boundary once some particle has moved a quarter of
the Verlet skin since the last rebuild (NeighbourList.flag_boundary_rebuild). A body at speed v
therefore forces a rebuild about every skin / (4 v dt) steps, whatever the others do. For the run's
final state (the checkpoint in results.h5) this prints one JSON line per file:

* the skin (the run's own, else the default 0.2 x the smallest radius) and the *trigger speed*, the
  speed that moves a quarter of the skin in one block of 100 steps;
* how many free bodies move faster than 1/10, 1/3 and 1 x the trigger speed, and of those above 1/10:
  how many have no intact bond left ("loose"), touch nothing ("free flight") and lie outside the
  specimen's starting envelope (its radius, top and bottom, plus the largest particle diameter);
* the fastest bodies, each with its speed, pebbles, outward distance from the envelope [mm], intact
  bonds and contacts;
* the run's escape radius and how many particles have escaped (in no pair, ignored by the skin checks).

A rebuild interval set by a few loose bodies in free flight outside the specimen is time spent on
particles that no longer touch the test.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import h5py
import numpy as np

from warpdem.loading.protocol import count_escaped

#: Steps per block of the loading runs (SolverOptions.steps_per_block's default).
BLOCK_STEPS = 100
#: BodyFlag.KINEMATIC (warpdem.kernels.enums): the platens.
KINEMATIC = 1
#: Bond status of an intact bond (BondStatus.INTACT).
INTACT = 0


def touching_counts(x: np.ndarray, radius: np.ndarray, body: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Contacts of the particles ``which``: particles of other bodies they overlap (numpy only, by brute
    force, so that it runs where scipy is not installed; meant for the few fast particles)."""
    out = np.zeros(len(x), dtype=int)
    for p in which:
        gap = np.linalg.norm(x - x[p], axis=1) - radius - radius[p]
        out[p] = int(np.count_nonzero((gap < 0.0) & (body != body[p])))
    return out


def analyse(path: Path, top: int) -> dict:
    """The numbers of one results.h5 (see the module docstring)."""
    with h5py.File(path, "r") as f:
        m, s = f["checkpoint/model"], f["checkpoint/state"]
        flags = m["body_flags"][...]
        mass = m["body_mass"][...]
        radius = m["particle_radius"][...]
        body = m["particle_body"][...]
        x0 = m["initial/particle_x"][...]
        x = s["particle_x"][...]
        v = s["body_v"][...]
        dt = float(s["dt"][0])
        step = int(s["clock_step"][0])
        status = s["bond_status"][...]
        bi, bj = m["bonds/i"][...], m["bonds/j"][...]
        options = f["checkpoint"].get("solver_options")
        saved_skin = None if options is None else options.attrs.get("skin")
        escape = None if options is None else options.attrs.get("escape_radius")
    if isinstance(saved_skin, (bytes, str)):  # None is stored as "none"
        saved_skin = None
    if isinstance(escape, (bytes, str)):
        escape = None
    skin = float(saved_skin) if saved_skin is not None else 0.2 * float(radius.min())
    trigger = 0.25 * skin / (BLOCK_STEPS * dt)
    free = (flags & KINEMATIC) == 0
    speed = np.linalg.norm(v, axis=1)

    # the specimen's starting envelope: its particles' extent, widened by one largest diameter
    specimen = free[body]
    axis = np.hypot(x0[specimen, 0], x0[specimen, 1]).max() + 2.0 * radius.max()
    z_low = x0[specimen, 2].min() - 2.0 * radius.max()
    z_high = x0[specimen, 2].max() + 2.0 * radius.max()
    outward = np.maximum.reduce([np.hypot(x[:, 0], x[:, 1]) - axis, z_low - x[:, 2], x[:, 2] - z_high])

    intact = np.bincount(np.r_[bi[status == INTACT], bj[status == INTACT]], minlength=len(x))
    bodies = len(mass)
    fastest = [b for b in np.argsort(-speed) if free[b]][:top]
    watched = (free & (speed > trigger / 10.0)) | np.isin(np.arange(bodies), fastest)
    contacts = touching_counts(x, radius, body, np.nonzero(watched[body])[0])

    def per_body(values, reduce=np.add):
        out = np.full(bodies, -np.inf) if reduce is np.maximum else np.zeros(bodies)
        reduce.at(out, body, values)
        return out

    body_intact = per_body(intact)
    body_contacts = per_body(contacts)
    body_outward = per_body(outward, np.maximum)
    pebbles = np.bincount(body, minlength=bodies)

    def census(threshold: float) -> dict:
        fast = free & (speed > threshold)
        return {
            "bodies": int(fast.sum()),
            "loose": int((fast & (body_intact == 0)).sum()),
            "free_flight": int((fast & (body_intact == 0) & (body_contacts == 0)).sum()),
            "outside_envelope": int((fast & (body_outward > 0.0)).sum()),
        }

    kinetic = 0.5 * mass * speed**2
    return {
        "bench": "fast-bodies",
        "file": str(path),
        "step": step,
        "dt": dt,
        "skin_m": skin,
        "skin_from": "run" if saved_skin is not None else "default 0.2 x smallest radius",
        "trigger_speed_m_per_s": trigger,
        "free_bodies": int(free.sum()),
        # particles that escaped (SolverOptions.escape_radius: in no pair, ignored by the skin checks)
        "escape_radius_m": None if escape is None else float(escape),
        "escaped_particles": count_escaped(x, v[body], radius, escape),
        "kinetic_energy_j": float(kinetic[free].sum()),
        "above_trigger": census(trigger),
        "above_third": census(trigger / 3.0),
        "above_tenth": census(trigger / 10.0),
        "kinetic_share_above_tenth": float(
            kinetic[free & (speed > trigger / 10.0)].sum() / max(kinetic[free].sum(), 1e-300)
        ),
        "fastest": [
            {
                "body": int(b),
                "speed_m_per_s": float(speed[b]),
                "steps_per_forced_rebuild": float(0.25 * skin / (speed[b] * dt)) if speed[b] > 0 else None,
                "pebbles": int(pebbles[b]),
                "outward_mm": float(1e3 * body_outward[b]),
                "intact_bonds": int(body_intact[b]),
                "contacts": int(body_contacts[b]),
            }
            for b in fastest
        ],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", nargs="+", type=Path, help="results.h5 files of warpdem run")
    parser.add_argument("--top", type=int, default=10, help="fastest bodies listed (default 10)")
    args = parser.parse_args(argv)
    for path in args.results:
        if not path.is_file():
            print(f"error: {path} does not exist", file=sys.stderr)
            return 2
        print(json.dumps(analyse(path, args.top)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
