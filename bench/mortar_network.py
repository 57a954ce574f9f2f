"""The mortar's bond network in a specimen: how dense it is, and how much of it lies next to an aggregate.

A calibration on the mortar-only specimens transfers to the concrete only as far as their mortar is the
concrete's. For each specimen file (a ``warpdem specimen`` file, or a run's results.h5: its bonds are the
installed network, broken ones included) one JSON line:

* the interior solid fraction of each phase (warpdem.specimen.profile.axial_profile, end slabs left out)
  and the mortar's share of the space the aggregates leave (``mortar_in_free_space``);
* mortar-mortar bonds per cm^3 of that free space, per mortar sphere (``mm_coordination``), and every
  bond end per mortar sphere (mortar, fine aggregate and ITZ bonds: ``all_bond_ends``);
* the bond classes' shares (mortar-mortar, mortar-fine aggregate, ITZ);
* the interior mortar spheres (more than two mortar diameters inside the specimen's extent) by their gap
  to the nearest aggregate or fine-aggregate surface, in mortar diameters: count and coordination per
  band. In a mortar-only specimen there is no aggregate, and every interior sphere is in the last band.

    python bench/mortar_network.py ca_s0.h5 out/ma_c/results.h5 ...

Pure numpy and scipy on the host; seconds per specimen.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

#: Bands of the gap to the nearest aggregate surface [mortar diameters].
GAP_BANDS = ((-np.inf, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, np.inf))


def network(path) -> dict:
    from scipy.spatial import cKDTree

    from warpdem.kernels.enums import ContactClass
    from warpdem.model import Phase
    from warpdem.record import load_checkpoint
    from warpdem.specimen.profile import axial_profile

    model, state, _ = load_checkpoint(path, "cpu")
    x = state.particle_x.numpy()
    r = model.particle_radius.numpy()
    phase = model.particle_phase.numpy()
    bonds = model.bonds
    cls = bonds.contact_class.numpy()
    keep = cls != int(ContactClass.WALL)
    i, j, cls = bonds.i.numpy()[keep], bonds.j.numpy()[keep], cls[keep]
    mortar = phase == int(Phase.MORTAR)
    fine = phase == int(Phase.FINE_AGGREGATE)
    aggregate = (phase == int(Phase.AGGREGATE)) | fine
    specimen = phase != int(Phase.PLATEN)
    mm = mortar[i] & mortar[j]
    mf = (mortar[i] & fine[j]) | (fine[i] & mortar[j])
    itz = cls == int(ContactClass.ITZ)

    profile = axial_profile(model, state, planes=40, slabs=10)
    solid = {k: float(np.mean(v[1:-1])) for k, v in profile.solid_fraction.items()}
    free = 1.0 - solid["aggregate"] - solid["fine_aggregate"]
    volume = profile.cross_section_area * (profile.z_high - profile.z_low)  # [m^3]
    n_mortar = int(mortar.sum())
    coordination = np.bincount(np.concatenate([i[mm], j[mm]]), minlength=len(r)).astype(float)
    ends = np.bincount(np.concatenate([i, j]), minlength=len(r)).astype(float)

    diameter = 2.0 * float(np.median(r[mortar]))
    lo = (x[specimen] - r[specimen, None]).min(axis=0)
    hi = (x[specimen] + r[specimen, None]).max(axis=0)
    inner = np.all((x - lo > 2 * diameter) & (hi - x > 2 * diameter), axis=1) & mortar
    if np.any(aggregate):
        k = min(8, int(aggregate.sum()))
        dist, near = cKDTree(x[aggregate]).query(x[inner], k=k)
        dist, near = dist.reshape(len(dist), -1), near.reshape(len(near), -1)
        gap = (np.min(dist - r[aggregate][near], axis=1) - r[inner]) / diameter
    else:
        gap = np.full(int(inner.sum()), np.inf)
    bands = []
    for low, high in GAP_BANDS:
        sel = (gap >= low) & (gap < high) | ((high == np.inf) & (gap == np.inf))
        if np.any(sel):
            bands.append({
                "gap_diameters": [low if np.isfinite(low) else None, high if np.isfinite(high) else None],
                "spheres": int(sel.sum()),
                "mm_coordination": round(float(coordination[inner][sel].mean()), 2),
                "all_bond_ends": round(float(ends[inner][sel].mean()), 2),
            })  # fmt: skip
    total = len(i)
    return {
        "file": str(path),
        "mortar_spheres": n_mortar,
        "solid_fraction_interior": {k: round(v, 3) for k, v in solid.items()},
        "mortar_in_free_space": round(solid["mortar"] / free, 3),
        "mm_bonds_per_cm3_free_space": round(int(mm.sum()) / (volume * free) * 1e-6, 1),
        "mm_coordination": round(2 * int(mm.sum()) / n_mortar, 2),
        "all_bond_ends_per_mortar_sphere": round(float(ends[mortar].mean()), 2),
        "bond_shares": {
            "mortar_mortar": round(int(mm.sum()) / total, 3),
            "mortar_fine_aggregate": round(int(mf.sum()) / total, 3),
            "itz": round(int(itz.sum()) / total, 3),
        },  # fmt: skip
        "interior_mortar_by_gap_to_aggregate": bands,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("files", nargs="+", type=Path, help="specimen files or results.h5 of runs")
    args = p.parse_args()
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # Warp 1.x prints its start-up banner at INFO
    for path in args.files:
        print(json.dumps(network(path)), flush=True)


if __name__ == "__main__":
    main()
