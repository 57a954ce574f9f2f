"""Bonded-block benchmark: mortar spheres on a touching cubic lattice, every touching pair bonded
(modified parallel bonds, Group CA), random small velocities; one JSON line per case.

    python bench/bench_bonded.py [--device cuda] [--particles 40000 1000000] [--steps 1000]

Each line: device, particles, bonds, contacts, steps, us_per_step, particle_steps_per_s, bonds broken.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import warp as wp


def bonded_block(particles: int, device: str, seed: int = 0):
    from warpdem import MORTAR_CA, ModelBuilder, Phase
    from warpdem.bond_params import BOND_CA
    from warpdem.bonds import install_bonds

    r = 1.33e-3
    side = max(2, round(particles ** (1.0 / 3.0)))
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    positions = (grid + 0.5) * 2.0 * r
    rng = np.random.default_rng(seed)
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    builder.add_spheres(
        positions, r, mortar, velocities=rng.normal(0.0, 1e-3, positions.shape), phase=Phase.MORTAR
    )
    model = builder.finalize(device)
    state = model.state()
    install_bonds(model, state, BOND_CA, seed=seed)
    return model, state


def run_case(device: str, particles: int, steps: int, warmup: int, deterministic: bool) -> dict:
    from warpdem.solver import Solver

    t0 = time.perf_counter()
    model, state = bonded_block(particles, device)
    solver = Solver(model, deterministic=deterministic)
    build_seconds = time.perf_counter() - t0
    solver.advance(state, warmup)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    solver.advance(state, steps)
    wp.synchronize_device(device)
    seconds = time.perf_counter() - t0
    dev = wp.get_device(device)
    return {
        "bench": "bonded-block",
        "device": dev.name if dev.is_cuda else "cpu",
        "particles": model.particle_count,
        "bonds": model.bonds.count,
        "contacts": solver.contact_count(state),
        "precision": "float64",
        "deterministic": deterministic,
        "steps": steps,
        "dt": float(state.dt.numpy()[0]),
        "us_per_step": seconds / steps * 1e6,
        "particle_steps_per_s": model.particle_count * steps / seconds,
        "bonds_broken": solver.bond_counts(state)["broken"],
        "build_seconds": build_seconds,
        "peak_memory_mb": wp.get_mempool_used_mem_high(dev) / 2**20 if dev.is_cuda else None,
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
