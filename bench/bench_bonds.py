"""Bonded-block benchmark: mortar spheres on a touching FCC lattice with ~3.8 bonds per particle (the
concrete specimen's density of bonds; 12 neighbours per site, a seeded random 63 % of the touching
pairs bonded), modified parallel bonds of Group CA, under slow tension: the bottom layer is fixed and
the top layer moves up at 0.25 mm/s (the paper's platen speed). One JSON line per case.

    python bench/bench_bonds.py [--device cuda] [--particles 40000 1000000] [--steps 1000]

Each line: device, particles, bonds, contacts, steps, us_per_step, particle_steps_per_s, bonds broken.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import warp as wp
from benchlib import common_fields, time_steps


def bonded_block(particles: int, device: str, seed: int = 0, bonds_per_particle: float = 3.8):
    """The FCC block (z up), its bottom layer fixed and top layer pulled; returns (model, state)."""
    from warpdem import MORTAR_CA, ModelBuilder, Phase
    from warpdem.bond_params import BOND_CA
    from warpdem.bonds import find_bond_pairs, install_bonds

    r = 1.33e-3
    a = 2.0 * np.sqrt(2.0) * r  # FCC cube edge for touching spheres
    cells = max(2, round((particles / 4.0) ** (1.0 / 3.0)))
    corner = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    positions = ((corner[:, None, :] + basis[None]) * a).reshape(-1, 3)
    z = positions[:, 2]
    bottom = z < z.min() + 0.25 * a
    top = z > z.max() - 0.25 * a
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    speed = 2.5e-4  # m/s
    for group, velocity in ((~(bottom | top), 0.0), (bottom, 0.0), (top, speed)):
        v = np.zeros((int(group.sum()), 3))
        v[:, 2] = velocity
        builder.add_spheres(
            positions[group],
            r,
            mortar,
            velocities=v,
            phase=Phase.MORTAR,
            kinematic=not np.array_equal(group, ~(bottom | top)),
        )
    model = builder.finalize(device)
    state = model.state()
    pairs = find_bond_pairs(model, state, BOND_CA.bond_gap_tolerance)
    rng = np.random.default_rng(seed)
    keep = rng.random(len(pairs)) < bonds_per_particle * model.particle_count / len(pairs)
    install_bonds(model, state, BOND_CA, seed=seed, pairs=pairs[keep])
    return model, state


def run_case(device: str, particles: int, steps: int, warmup: int, deterministic: bool) -> dict:
    from warpdem.solver import Solver

    t0 = time.perf_counter()
    model, state = bonded_block(particles, device)
    solver = Solver(model, deterministic=deterministic)
    build_seconds = time.perf_counter() - t0
    seconds = time_steps(solver, state, device, warmup, steps)
    return {
        "bench": "bonds-block-tension",
        **common_fields(model, solver, state, device, steps, seconds),
        "bonds": model.bonds.count,
        "bonds_per_particle": model.bonds.count / model.particle_count,
        "bonds_broken": solver.bond_counts(state)["broken"],
        "build_seconds": build_seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default=None)
    parser.add_argument("--particles", type=int, nargs="+", default=[40_000, 1_000_000])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--deterministic", action="store_true")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    device = args.device or ("cuda" if wp.is_cuda_available() else "cpu")
    for n in args.particles:
        print(json.dumps(run_case(device, n, args.steps, args.warmup, args.deterministic)), flush=True)


if __name__ == "__main__":
    main()
