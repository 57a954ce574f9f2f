"""Re-bond a specimen with a changed bond model and run loading tests: one JSON line per run.

    python bench/bond_sensitivity.py --specimen out/ca04.h5 --rate-factor 40 \
        --test compression --test tension --override '{}' --override '{"radius_multiplier": 1.5}' \
        --override '{"bond_gap_tolerance": 4e-4}' [--loading '{"platen_layer_mass_scale": 10}']

Used for the sensitivity table of docs/validation.md. The packing stays as built; only the bonds change
(the specimen's own pairs within the new gap tolerance; platen pairs are left to the protocol).
"""

import argparse
import dataclasses
import json
import tempfile
import time

import numpy as np
import warp as wp

from warpdem.analysis import analyse
from warpdem.bonds import find_bond_pairs, install_bonds
from warpdem.loading import LoadingOptions, LoadingRun
from warpdem.model import Phase
from warpdem.record import load_checkpoint


def run_case(path: str, device: str, rate_factor: float, override: dict, test: str = "compression",
             loading: dict | None = None) -> dict:  # fmt: skip
    model, state, _ = load_checkpoint(path, device)
    bond_model = dataclasses.replace(model.bonds.bond_model, **override)
    seed = model.bonds.seed
    model.set_bonds(None)
    phase = model.particle_phase.numpy()
    pairs = find_bond_pairs(model, state, bond_model.bond_gap_tolerance)
    specimen = (phase[pairs[:, 0]] != Phase.PLATEN) & (phase[pairs[:, 1]] != Phase.PLATEN)
    install_bonds(model, state, bond_model, seed=seed, pairs=pairs[specimen])
    n_specimen = int(np.count_nonzero(phase != Phase.PLATEN))
    start = time.perf_counter()
    options = LoadingOptions(test=test, rate_factor=rate_factor, **(loading or {}))
    run = LoadingRun(model, state, options, tempfile.mkdtemp())
    run.run(progress=False)
    series, _ = run.arrays()
    result = analyse(series, test)
    early = np.abs(series["strain"]) < (3e-4 if test == "compression" else 3e-5)
    return {
        "bench": "bond-sensitivity",
        "device": wp.get_device(device).name,
        "test": test,
        "override": override,
        "loading": loading or {},
        "steps": int(state.step),
        "dt": float(state.dt.numpy()[0]),
        "bonds_per_specimen_particle": model.bonds.count / n_specimen,
        "peak_stress_mpa": result["peak_stress_mpa"],
        "peak_strain": result["peak_strain"],
        "slope_gpa": float(np.polyfit(series["strain"][early], series["stress"][early], 1)[0] / 1e9),
        "crack_propagation_ratio": result["crack_propagation_ratio"],
        "wall_seconds": time.perf_counter() - start,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--specimen", required=True)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--rate-factor", type=float, default=40.0)
    parser.add_argument("--test", action="append", choices=("compression", "tension"), default=None)
    parser.add_argument("--override", action="append", default=None, help="BondModel fields as JSON")
    parser.add_argument("--loading", default="{}", help="LoadingOptions fields as JSON (e.g. mass scales)")
    args = parser.parse_args()
    wp.config.quiet = True
    for text in args.override or ["{}"]:
        for test in args.test or ["compression"]:
            line = run_case(args.specimen, args.device, args.rate_factor, json.loads(text), test,
                            json.loads(args.loading))  # fmt: skip
            print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
