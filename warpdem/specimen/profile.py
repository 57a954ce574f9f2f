"""How a specimen varies along its axis: the bonds that cross each horizontal plane, and the solid
fraction of each phase per slab (docs/specimen.md, "Axial profile").

A tension specimen fails at its weakest cross-section. :func:`axial_profile` measures each
cross-section's bond capacity before any test is run, so an end that was packed looser than the
rest shows up in the specimen itself, and a crack that forms there in a test can be traced to the
packing rather than to the loading.

Pure numpy on the host (a specimen of 45,000 particles takes well under a second).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bond_params import ContactClass
from ..model import Model, Phase, State

__all__ = ["AxialProfile", "axial_profile", "plot_axial_profile", "PROFILE_PHASES"]

#: Phases whose solid fraction the profile reports, with the names it uses for them.
PROFILE_PHASES = {
    "mortar": Phase.MORTAR,
    "fine_aggregate": Phase.FINE_AGGREGATE,
    "aggregate": Phase.AGGREGATE,
}


@dataclass(frozen=True)
class AxialProfile:
    """Cross-sections and slabs of a specimen along z (SI units; arrays over planes or slabs).

    plane_z [m]: the horizontal planes; bonds_crossing: specimen bonds (not platen bonds) whose two
    particle centres lie on either side of the plane; itz_fraction: the share of those in the ITZ class;
    capacity [N]: sum over them of sigma_t A |n_z| (tensile strength x bond area x the axial component of
    the bond's unit normal), the axial force at which they would all reach their tensile strength if
    each carried the axial load along its own normal: a measure for comparing sections, not a strength
    prediction. slab_edges [m] (slabs + 1); solid_fraction: phase name -> fraction of each slab's
    volume (the cross-section x slab thickness) that the phase fills; cross_section_area [m^2];
    z_low, z_high [m]: the specimen's particle extent (bottom of the lowest, top of the highest).
    """

    plane_z: np.ndarray
    bonds_crossing: np.ndarray
    itz_fraction: np.ndarray
    capacity: np.ndarray
    slab_edges: np.ndarray
    solid_fraction: dict
    cross_section_area: float
    z_low: float
    z_high: float

    def weakest(self) -> tuple[float, float]:
        """(z [m] of the plane of least capacity, that capacity / the mean over all planes)."""
        k = int(np.argmin(self.capacity))
        return float(self.plane_z[k]), float(self.capacity[k] / np.mean(self.capacity))

    def end_ratios(self, depth: float) -> tuple[float, float]:
        """Mean capacity of the planes within ``depth`` [m] of the lowest and of the highest plane, each
        over the mean capacity of the planes between (the interior): (bottom ratio, top ratio)."""
        z = self.plane_z
        low, high = z[0] + depth, z[-1] - depth
        zones = {"bottom": z <= low, "interior": (z > low) & (z < high), "top": z >= high}
        for name, zone in zones.items():
            if not np.any(zone):
                raise ValueError(f"AxialProfile.end_ratios: depth = {depth} m leaves no plane in the {name}")
        interior = np.mean(self.capacity[zones["interior"]])
        return tuple(float(np.mean(self.capacity[zones[k]]) / interior) for k in ("bottom", "top"))

    def summary(self, end_depth: float) -> dict:
        """Plain numbers for a JSON summary (mm where lengths): the weakest plane, the end ratios
        (:meth:`end_ratios`) and the solid fraction of the end slabs against the interior ones."""
        z_min, ratio = self.weakest()
        bottom, top = self.end_ratios(end_depth)
        solid = sum(self.solid_fraction.values())
        return {
            "weakest_plane_mm": 1e3 * z_min,
            "weakest_plane_capacity_ratio": ratio,
            "end_depth_mm": 1e3 * end_depth,
            "bottom_end_capacity_ratio": bottom,
            "top_end_capacity_ratio": top,
            "solid_fraction_bottom_slab": float(solid[0]),
            "solid_fraction_top_slab": float(solid[-1]),
            "solid_fraction_interior": float(np.mean(solid[1:-1])),
        }


def _volume_below(z_centre: np.ndarray, radius: np.ndarray, h: float) -> np.ndarray:
    """Volume [m^3] of each sphere below the plane z = h (spherical cap)."""
    t = np.clip(h - (z_centre - radius), 0.0, 2.0 * radius)
    return np.pi * t * t * (3.0 * radius - t) / 3.0


def axial_profile(
    model: Model, state: State, planes: int = 60, slabs: int = 12, margin: float | None = None
) -> AxialProfile:
    """Axial profile of a bonded specimen (platens and platen bonds left out).

    Args:
        model, state: a specimen with bonds (``model.bonds``), e.g. from ``build_specimen`` or a specimen
            file (``warpdem.record.load_checkpoint``).
        planes: number of horizontal planes (>= 2), evenly spaced over [z_lo + margin, z_hi - margin],
            where [z_lo, z_hi] is the specimen's particle extent: at z_lo + margin + k (z_hi - z_lo -
            2 margin) / (planes + 1), k = 1..planes.
        slabs: number of slabs of equal thickness over the extent (>= 3: two ends and an interior).
        margin: [m] >= 0; default one median particle diameter. Closer to an end than that, a plane
            cuts through the first layer of particles (below their centres, it crosses no bond at all),
            so its capacity is low by geometry and says little about the packing.

    Solid fractions: spheres count exactly (spherical caps); a clump's volume (its mass over its
    material's density, i.e. the pebble union) is shared among the slabs in proportion to its
    pebbles' own volumes in each, which is close but not exact where pebbles overlap across a slab face.
    """
    if model.bonds is None:
        raise ValueError("axial_profile: model has no bonds (install_bonds first)")
    if int(planes) < 2:
        raise ValueError(f"axial_profile: planes = {planes}; allowed: >= 2")
    if int(slabs) < 3:
        raise ValueError(f"axial_profile: slabs = {slabs}; allowed: >= 3")
    x = state.particle_x.numpy()
    r = model.particle_radius.numpy()
    phase = model.particle_phase.numpy()
    body = model.particle_body.numpy()
    specimen = phase != Phase.PLATEN
    if not np.any(specimen):
        raise ValueError("axial_profile: no specimen particles (all are platen)")
    z_lo = float(np.min(x[specimen, 2] - r[specimen]))
    z_hi = float(np.max(x[specimen, 2] + r[specimen]))

    bonds = model.bonds
    i, j = bonds.i.numpy(), bonds.j.numpy()
    cls = bonds.contact_class.numpy()
    keep = cls != int(ContactClass.WALL)
    i, j, cls = i[keep], j[keep], cls[keep]
    area = (np.pi * bonds.radius.numpy() ** 2)[keep]
    tensile = bonds.tensile.numpy()[keep]
    d = x[j] - x[i]
    n_z = np.abs(d[:, 2]) / np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    lo, hi = np.minimum(x[i, 2], x[j, 2]), np.maximum(x[i, 2], x[j, 2])
    if margin is None:
        margin = 2.0 * float(np.median(r[specimen]))
    if not 0.0 <= margin < 0.5 * (z_hi - z_lo):
        raise ValueError(f"axial_profile: margin = {margin} m; allowed: [0, {0.5 * (z_hi - z_lo)}) m")
    plane_z = np.linspace(z_lo + margin, z_hi - margin, int(planes) + 2)[1:-1]
    weight = tensile * area * n_z
    count = _crossing_sum(lo, hi, np.ones_like(weight), plane_z)
    capacity = _crossing_sum(lo, hi, weight, plane_z)
    is_itz = (cls == int(ContactClass.ITZ)).astype(np.float64)
    itz = _crossing_sum(lo, hi, is_itz, plane_z) / np.maximum(count, 1)
    count = np.rint(count).astype(np.int64)

    # Solid fraction per slab: each particle's share of its body's volume, by spherical caps.
    edges = np.linspace(z_lo, z_hi, int(slabs) + 1)
    density = np.array([m.density for m in model.materials])[model.particle_material.numpy()]
    body_volume = model.body_mass.numpy()[body] / density  # per particle: its body's volume
    sphere_volume = 4.0 / 3.0 * np.pi * r**3
    body_sphere_sum = np.bincount(body, weights=sphere_volume, minlength=model.body_count)[body]
    below = np.stack([_volume_below(x[:, 2], r, h) for h in edges])  # (slabs + 1, particles)
    share = np.diff(below, axis=0) * (body_volume / body_sphere_sum)[None, :]
    section = _cross_section_area(x[specimen], r[specimen])
    slab_volume = section * np.diff(edges)
    solid = {name: share[:, phase == int(p)].sum(axis=1) / slab_volume for name, p in PROFILE_PHASES.items()}
    return AxialProfile(plane_z, count, itz, capacity, edges, solid, section, z_lo, z_hi)


def _crossing_sum(lo: np.ndarray, hi: np.ndarray, weight: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Sum of ``weight`` over the segments [lo, hi] that cross each plane z (lo < z < hi), by sorted
    cumulative sums: (sum over lo < z) - (sum over hi <= z), exact for lo < hi (then hi <= z implies
    lo < z). Horizontal segments (lo == hi) cross no plane and are left out, also where z == lo. Memory
    O(bonds), so a specimen of millions of bonds needs no planes x bonds matrix."""
    tilted = lo < hi
    lo, hi, weight = lo[tilted], hi[tilted], weight[tilted]

    def below(ends, side):
        order = np.argsort(ends, kind="stable")
        cumulative = np.concatenate(([0.0], np.cumsum(weight[order])))
        return cumulative[np.searchsorted(ends[order], z, side=side)]

    return below(lo, "left") - below(hi, "right")


def _cross_section_area(x: np.ndarray, r: np.ndarray) -> float:
    """Cross-section [m^2] of the particles' horizontal extent: a circle for a cylinder (which it is
    when the extent's corners hold no particle), else the bounding rectangle."""
    lo, hi = np.min(x[:, :2] - r[:, None], axis=0), np.max(x[:, :2] + r[:, None], axis=0)
    width = hi - lo
    centre = 0.5 * (lo + hi)
    radial = np.linalg.norm(x[:, :2] - centre, axis=1) + r
    if np.max(radial) <= 0.5 * np.max(width) * 1.02:  # nothing in the corners: a cylinder
        return float(np.pi * (0.25 * width[0] * width[1]))
    return float(width[0] * width[1])


def plot_axial_profile(profile: AxialProfile, path, title: str = "") -> Path:
    """PNG: capacity of each plane over the mean (left) and solid fraction by phase per slab (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(8.0, 6.0), sharey=True)
    z = 1e3 * profile.plane_z
    ax0.plot(profile.capacity / np.mean(profile.capacity), z, "-o", ms=3, color="C3")
    ax0.axvline(1.0, color="0.6", lw=0.8)
    ax0.set_xlabel("bond capacity of the plane / mean")
    ax0.set_ylabel("z (mm)")
    mid = 1e3 * 0.5 * (profile.slab_edges[1:] + profile.slab_edges[:-1])
    left = np.zeros_like(mid)
    height = 1e3 * np.diff(profile.slab_edges)
    for k, (name, frac) in enumerate(profile.solid_fraction.items()):
        ax1.barh(mid, frac, height=0.9 * height, left=left, color=f"C{k}", label=name.replace("_", " "))
        left = left + frac
    ax1.set_xlim(0.0, 1.0)
    ax1.set_xlabel("solid fraction of the slab")
    ax1.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, frameon=False)
    fig.suptitle(title or "axial profile", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
