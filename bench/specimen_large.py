"""Time a large specimen build (issue 4: a ~1M-particle specimen on one GPU in <= 5 min).

Builds a cube (or any prism) of the CA mix with the default packing and prints one JSON line:
device, side, particles, bonds, contacts per particle, stage seconds, generation seconds.

    python bench/specimen_large.py --side-mm 250 --device cuda
    python bench/specimen_large.py --side-mm 40 --device cpu      # smoke size

The particle count grows as side³: about 0.063 specimen particles per mm³ for the CA mix
(39.7k in the Φ72 x 155.6 mm cylinder), so a 150 mm cube has ~0.21M and a 252 mm cube ~1M.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--side-mm", type=float, default=250.0, help="cube side [mm] (default 250: ~1M particles)")
    p.add_argument("--height-mm", type=float, default=None, help="prism height [mm] (default: the side)")
    p.add_argument("--device", default="cuda")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--warm-up-mm", type=float, default=0.0,
        help="first build a cube of this side [mm] on the same device (kernel compilation, template cache) "
        "and report its time apart; 0: none (a cold process then times compilation too)",
    )  # fmt: skip
    args = p.parse_args(argv)

    import warp as wp

    from warpdem.specimen.build import build_specimen
    from warpdem.specimen.gradation import PRESET_MIXES, Prism

    wp.config.quiet = True
    side = args.side_mm * 1e-3
    height = (args.height_mm or args.side_mm) * 1e-3
    warm_up_seconds = None
    if args.warm_up_mm > 0:
        t0 = time.perf_counter()
        small = args.warm_up_mm * 1e-3
        build_specimen((Prism(small, small, small), PRESET_MIXES["CA"]), seed=args.seed, device=args.device,
                       progress=False)  # fmt: skip
        warm_up_seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = build_specimen(
        (Prism(side, side, height), PRESET_MIXES["CA"]),
        seed=args.seed,
        device=args.device,
        progress=not args.no_progress,
    )
    wall = time.perf_counter() - t0
    s = result.summary
    line = {
        "case": "specimen_prism_CA",
        "device": wp.get_device(args.device).name,
        "side_mm": args.side_mm,
        "height_mm": args.height_mm or args.side_mm,
        "particles": s["particles"],
        "specimen_particles": s.get("specimen_particles"),
        "bonds": s["bonds"],
        "contacts_per_particle_with_clump_internal": s.get("contacts_per_particle_with_clump_internal"),
        "volume_fraction_percent": s["volume_fraction_percent"],
        "height_measured_mm": s["height_mm"],
        "max_overlap_mm": s["max_overlap_mm"],
        "compaction_steps": s.get("compaction_steps"),
        "stage_seconds": s.get("stage_seconds"),
        "generation_seconds": s["generation_seconds"],
        "wall_seconds": wall,
        "warm_up": {"side_mm": args.warm_up_mm, "seconds": warm_up_seconds} if warm_up_seconds else None,
    }
    print(json.dumps(line, default=float), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
