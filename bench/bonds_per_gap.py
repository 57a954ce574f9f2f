"""Bonds per particle against the bond gap (issue 18 §1): how many specimen pairs a bond network with a
contact-detection gap g would hold, on built specimens.

The paper's ~3.8 contacts per particle exclude clump-internal contacts, so its count most likely holds
near-neighbour pairs within a detection gap (as PFC's contacts do). For each specimen file and each gap,
the pairs of particles of different bodies, both outside the platens, whose surfaces are at most g apart
(``find_bond_pairs``) are counted; one JSON line per file and gap: pairs, pairs per specimen particle
(2 pairs / particles, a clump's pebbles counted one by one) and per body (a clump once), and by kind
(mortar-mortar, with an aggregate pebble, with a fine aggregate).

    python bench/bonds_per_gap.py CA_s0.h5 CA_s1.h5 --gap-mm 0 0.0665 0.2 0.4 0.665
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import warp as wp


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("specimens", nargs="+", help="specimen .h5 files (warpdem specimen)")
    parser.add_argument("--gap-mm", type=float, nargs="+", default=[0.0, 0.0665, 0.2, 0.4, 0.665])
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    from warpdem.bonds import find_bond_pairs
    from warpdem.model import Phase
    from warpdem.record import load_checkpoint

    for path in args.specimens:
        model, state, _ = load_checkpoint(path, args.device)
        phase = model.particle_phase.numpy()
        specimen = phase != Phase.PLATEN
        n = int(np.count_nonzero(specimen))
        bodies = len(np.unique(model.particle_body.numpy()[specimen]))  # a clump counts once
        installed = int(model.bonds.count) if model.bonds is not None else 0
        for gap_mm in args.gap_mm:
            pairs = find_bond_pairs(model, state, gap_mm * 1e-3)
            pairs = pairs[specimen[pairs[:, 0]] & specimen[pairs[:, 1]]]
            kinds = np.sort(phase[pairs], axis=1)
            line = {
                "bench": "bonds-per-gap", "specimen": str(path), "particles": n, "gap_mm": gap_mm,
                "bodies": bodies, "pairs": int(len(pairs)),
                "pairs_per_particle": 2.0 * len(pairs) / n, "pairs_per_body": 2.0 * len(pairs) / bodies,
                "installed_bonds": installed,
                "mortar_mortar": int(np.count_nonzero((kinds == Phase.MORTAR).all(axis=1))),
                "with_aggregate": int(np.count_nonzero((kinds == Phase.AGGREGATE).any(axis=1))),
                "with_fine": int(np.count_nonzero((kinds == Phase.FINE_AGGREGATE).any(axis=1))),
            }  # fmt: skip
            print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
