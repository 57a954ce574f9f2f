"""End ratios of specimens against the scatter of their own interior (docs/specimen.md, "Axial profile").

    python bench/end_ratios.py CA_s0.h5 CA_s1.h5 ... [--json out.jsonl]

For each specimen file written by `warpdem specimen` (and its summary JSON beside it, for the end depth:
the build's 10 % of the container height), the axial profile's bottom and top end ratios and weakest
plane (warpdem.specimen.profile), and the same ratio for every window of the interior that is as deep as
an end: the interior planes cut into consecutive windows of as many planes as the bottom end has, each
window's mean capacity over the interior's. Their spread (sd, min, max) is what an end ratio is compared
with: an end whose ratio lies outside it is weaker or stronger than any equal stretch of the interior.
Then mean ± sample sd over the files of each preset.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from warpdem.record import load_checkpoint
from warpdem.specimen.profile import axial_profile


def interior_planes(plane_z: np.ndarray, capacity: np.ndarray, depth: float) -> np.ndarray:
    """Capacity of each interior plane (between the two end zones of AxialProfile.end_ratios) over the
    interior mean."""
    interior = capacity[(plane_z > plane_z[0] + depth) & (plane_z < plane_z[-1] - depth)]
    return interior / interior.mean()


def interior_windows(plane_z: np.ndarray, capacity: np.ndarray, depth: float) -> np.ndarray:
    """Mean of :func:`interior_planes` over each consecutive window of as many planes as the bottom end
    zone has; a last partial window is dropped."""
    interior = interior_planes(plane_z, capacity, depth)
    width = int(np.count_nonzero(plane_z <= plane_z[0] + depth))
    count = len(interior) // width
    if count < 2:
        raise ValueError(f"end depth {depth} m leaves fewer than two interior windows of {width} planes")
    return interior[: count * width].reshape(count, width).mean(axis=1)


def measure(path: Path) -> dict:
    """The profile numbers of one specimen file (lengths in mm)."""
    meta = json.loads(path.with_suffix(".json").read_text())
    depth = 1e-3 * meta["axial_profile"]["end_depth_mm"]
    model, state, _ = load_checkpoint(path, device="cpu")
    profile = axial_profile(model, state)
    summary = profile.summary(end_depth=depth)
    windows = interior_windows(profile.plane_z, profile.capacity, depth)
    return {
        "file": path.name,
        "preset": meta.get("group"),
        "seed": meta.get("seed"),
        "scale": meta.get("scale"),
        "particles": meta.get("particles"),
        "specimen_bonds": meta.get("specimen_contacts"),
        "end_depth_mm": 1e3 * depth,
        "bottom": summary["bottom_end_capacity_ratio"],
        "top": summary["top_end_capacity_ratio"],
        "weakest_plane_mm": summary["weakest_plane_mm"],
        "weakest_plane_from_top_mm": 1e3 * profile.z_high - summary["weakest_plane_mm"],
        "weakest_ratio": summary["weakest_plane_capacity_ratio"],
        "height_mm": 1e3 * (profile.z_high - profile.z_low),
        "interior_windows": len(windows),
        "interior_window_sd": float(np.std(windows, ddof=1)),
        "interior_window_min": float(windows.min()),
        "interior_window_max": float(windows.max()),
        # single planes of the interior, over the interior mean: the scatter before any averaging
        "interior_plane_sd": float(np.std(interior_planes(profile.plane_z, profile.capacity, depth), ddof=1)),
        # the build's own summary, to check that this file is the one it describes
        "summary_bottom": meta["axial_profile"]["bottom_end_capacity_ratio"],
        "summary_top": meta["axial_profile"]["top_end_capacity_ratio"],
    }


def _ms(values) -> str:
    x = np.asarray(values, dtype=float)
    return f"{x.mean():.2f} ± {x.std(ddof=1):.2f}" if len(x) > 1 else f"{x.mean():.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("specimens", nargs="+", type=Path)
    parser.add_argument("--json", type=Path, help="also write one JSON line per specimen here")
    args = parser.parse_args()
    rows = [measure(p) for p in args.specimens]
    print("| preset | seed | bottom / top end ratio | weakest plane: z mm (below the top mm), ratio "
          "| interior windows: sd (min–max) | interior planes: sd |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for r in rows:
        below_top = r["weakest_plane_from_top_mm"]
        weakest = f"{r['weakest_plane_mm']:.1f} ({below_top:.1f}), {r['weakest_ratio']:.2f}"
        lo, hi = r["interior_window_min"], r["interior_window_max"]
        spread = f"{r['interior_window_sd']:.3f} ({lo:.2f}–{hi:.2f})"
        ends = f"{r['bottom']:.2f} / {r['top']:.2f}"
        plane = f"{r['interior_plane_sd']:.3f}"
        print(f"| {r['preset']} | {r['seed']} | {ends} | {weakest} | {spread} | {plane} |")
    for preset in dict.fromkeys(r["preset"] for r in rows):
        g = [r for r in rows if r["preset"] == preset]
        ends = f"{_ms([r['bottom'] for r in g])} / {_ms([r['top'] for r in g])}"
        weakest = _ms([r["weakest_ratio"] for r in g])
        spread = _ms([r["interior_window_sd"] for r in g])
        planes = _ms([r["interior_plane_sd"] for r in g])
        print(f"| {preset} | mean ± sd ({len(g)}) | {ends} | ratio {weakest} | {spread} | {planes} |")
    for r in rows:
        if abs(r["bottom"] - r["summary_bottom"]) > 1e-9 or abs(r["top"] - r["summary_top"]) > 1e-9:
            print(f"note: {r['file']}: end ratios differ from its summary JSON "
                  f"({r['summary_bottom']:.4f} / {r['summary_top']:.4f})")  # fmt: skip
    if args.json:
        args.json.write_text("".join(json.dumps(r) + "\n" for r in rows))


if __name__ == "__main__":
    main()
