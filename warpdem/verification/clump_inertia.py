"""Verification case ``clump-inertia``: union mass properties of sphere clumps against independent references.

:func:`warpdem.massprops.union_mass_properties` (slabs in x, exact union-of-discs integrals by Green's
theorem in each slab) is compared with references that share none of its machinery:

* one sphere: the closed forms ``m = 4/3 pi r^3 rho`` and ``I = 2/5 m r^2``;
* two overlapping equal spheres: the union volume in closed form (two spheres minus the lens) and the
  axial and transverse moments as 1-D Gauss-Legendre integrals (exact here) over disc slices along the
  line of centres, which is tilted against the coordinate axes so that no grid aligns with it;
* two random clumps of overlapping pebbles (20 and 60): a brute-force count of the voxels of a fine
  regular grid whose centres lie inside any pebble.

All quantities are SI: lengths in m, density in kg/m^3, mass in kg, inertia in kg m^2.
"""

from __future__ import annotations

import math

import numpy as np

from warpdem.massprops import union_mass_properties
from warpdem.verification.core import Check, check_below, check_close

CASE = "clump-inertia"
TOLERANCE = 5e-3  # 0.5 %: the accuracy the clump mass properties are specified to
DENSITY = 2500.0  # kg/m^3, a glass-like pebble


def _principal_checks(label: str, expected_moments, got_moments) -> list[Check]:
    """One check per principal moment, both sorted ascending so the pairs correspond."""
    exp = np.sort(np.asarray(expected_moments, dtype=float))
    got = np.sort(np.asarray(got_moments, dtype=float))
    return [
        check_close(CASE, f"principal inertia {k + 1} [kg m^2] ({label})", exp[k], got[k], TOLERANCE)
        for k in range(3)
    ]


def _single_sphere() -> list[Check]:
    r = 1.2e-3
    center = np.array([[1.3e-3, -0.7e-3, 2.1e-3]])  # off the origin so nothing is centred on it
    props = union_mass_properties(center, [r], DENSITY)
    mass = 4.0 / 3.0 * math.pi * r**3 * DENSITY
    inertia = 0.4 * mass * r * r
    label = "single sphere"
    return [
        check_close(CASE, f"mass [kg] ({label})", mass, props.mass, TOLERANCE),
        *_principal_checks(label, [inertia] * 3, props.principal_moments),
        check_below(
            CASE,
            f"centre of mass offset / r [-] ({label})",
            1e-3,
            np.linalg.norm(props.center_of_mass - center[0]) / r,
        ),
    ]


def _two_spheres_reference(r: float, d: float, rho: float) -> tuple[float, float, float]:
    """Union volume [m^3], axial and transverse inertia [kg m^2] of two equal spheres of radius r whose
    centres lie at z = -d/2 and z = +d/2.

    Volume in closed form: two spheres minus the lens ``pi (4 r + d) (2 r - d)^2 / 12``. The inertias
    by slicing along z into discs of radius ``R(z)`` (the larger of the two spheres' slice radii): a
    disc of mass ``rho pi R^2 dz`` contributes ``rho pi R^4 / 2 dz`` about the z-axis and
    ``rho (pi R^4 / 4 + pi R^2 z^2) dz`` about a transverse axis through the centre of mass (z = 0,
    by symmetry). The union is symmetric in z, so twice the z >= 0 half is integrated, where the
    nearer sphere is the one at +d/2.
    """
    top = 0.5 * d + r
    # On [0, top] the slice radius^2 is r^2 - (z - d/2)^2, a polynomial (d < 2 r): the integrands are
    # polynomials of degree 4, which 8-point Gauss-Legendre quadrature integrates exactly.
    nodes, weights = np.polynomial.legendre.leggauss(8)
    z = 0.5 * top * (nodes + 1.0)
    w = 0.5 * top * weights
    r2 = r * r - (z - 0.5 * d) ** 2
    axial = 2.0 * rho * float(np.sum(w * 0.5 * math.pi * r2**2))
    trans = 2.0 * rho * float(np.sum(w * math.pi * (0.25 * r2**2 + r2 * z * z)))
    volume = 2.0 * (4.0 / 3.0) * math.pi * r**3 - math.pi * (4.0 * r + d) * (2.0 * r - d) ** 2 / 12.0
    return volume, axial, trans


def _two_spheres() -> list[Check]:
    r, d = 1.0e-3, 1.2e-3  # d < 2 r: a deep overlap, the lens is ~20 % of a sphere
    axis = np.array([1.0, 2.0, 2.0]) / 3.0  # tilted so that the line of centres follows no grid axis
    mid = np.array([0.4e-3, -0.3e-3, 0.25e-3])
    centers = np.stack([mid - 0.5 * d * axis, mid + 0.5 * d * axis])
    props = union_mass_properties(centers, [r, r], DENSITY)
    volume, axial, trans = _two_spheres_reference(r, d, DENSITY)
    label = "two spheres"
    m = props.principal_moments  # ascending: the axial moment is the smallest of an elongated body
    return [
        check_close(CASE, f"volume [m^3] ({label})", volume, props.volume, TOLERANCE),
        check_close(CASE, f"mass [kg] ({label})", volume * DENSITY, props.mass, TOLERANCE),
        check_close(CASE, f"axial inertia [kg m^2] ({label})", axial, m[0], TOLERANCE),
        check_close(CASE, f"transverse inertia a [kg m^2] ({label})", trans, m[1], TOLERANCE),
        check_close(CASE, f"transverse inertia b [kg m^2] ({label})", trans, m[2], TOLERANCE),
        check_below(
            CASE,
            f"centre of mass offset / r [-] ({label})",
            1e-3,
            np.linalg.norm(props.center_of_mass - mid) / r,
        ),
        check_below(
            CASE,
            f"axial principal axis misalignment 1 - |cos| [-] ({label})",
            1e-6,
            1.0 - abs(float(props.principal_axes[:, 0] @ axis)),
        ),
    ]


def random_clump(
    n: int, seed: int, r_min: float = 0.9e-3, r_max: float = 1.5e-3, bound: float = 5.0e-3
) -> tuple[np.ndarray, np.ndarray]:
    """A seeded clump of ``n`` overlapping pebbles [m] grown by aggregation.

    Each new pebble (radius uniform in [r_min, r_max]) is placed in a random direction from a random
    earlier one at 40-90 % of the sum of their radii, so it overlaps that pebble, and is kept only if
    it lies wholly inside the ball of radius ``bound`` about the origin (a clump of ~2 bound across).
    """
    rng = np.random.default_rng(seed)
    centers = [np.zeros(3)]
    radii = [rng.uniform(r_min, r_max)]
    while len(centers) < n:
        k = int(rng.integers(len(centers)))
        rk = rng.uniform(r_min, r_max)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        p = centers[k] + direction * (radii[k] + rk) * rng.uniform(0.4, 0.9)
        if np.linalg.norm(p) + rk <= bound:
            centers.append(p)
            radii.append(rk)
    return np.array(centers), np.array(radii)


def voxel_mass_properties(
    centers, radii, density: float, voxels_per_radius: float = 60.0, chunk_bytes: int = 64 << 20
) -> tuple[float, np.ndarray, np.ndarray]:
    """Brute-force reference: mass [kg], centre of mass [m] and inertia about it [kg m^2] of the union.

    A regular cubic grid of spacing ``min(radii) / voxels_per_radius`` covers the clump; a voxel
    belongs to the body when its centre lies inside any pebble, and counts as a solid cube (its own
    ``h^2/12`` per axis included). Its error is that of counting lattice points in a ball: ~1e-3 for
    a lone sphere at 60 voxels per radius, less for a clump, whose pebbles' errors partly cancel.

    The grid is filled in slabs of x-planes of at most ``chunk_bytes`` so that the memory stays
    bounded (the default keeps it well under 1 GB); in each slab every pebble marks the voxels of its
    own bounding box, and the slab's occupancy is reduced to its three projections, from which all
    moments up to second order follow.
    """
    c = np.asarray(centers, dtype=float)
    r = np.asarray(radii, dtype=float)
    h = float(r.min()) / voxels_per_radius
    lo = (c - r[:, None]).min(axis=0)
    hi = (c + r[:, None]).max(axis=0)
    shape = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[k] + np.arange(shape[k]) * h for k in range(3)]  # voxel centres, spanning the clump
    ref = c.mean(axis=0)
    xs, ys, zs = (axes[k] - ref[k] for k in range(3))
    nx, ny, nz = (int(s) for s in shape)
    planes = max(1, chunk_bytes // (ny * nz))

    p_xy = np.zeros((nx, ny))  # voxel counts projected along z
    p_xz = np.zeros((nx, nz))  # ... along y
    p_yz = np.zeros((ny, nz))  # ... along x
    cl = c - ref
    for i0 in range(0, nx, planes):
        i1 = min(i0 + planes, nx)
        occ = np.zeros((i1 - i0, ny, nz), dtype=bool)
        x = xs[i0:i1]
        for (cx, cy, cz), rk in zip(cl, r, strict=True):
            ia, ib = np.searchsorted(x, [cx - rk, cx + rk])
            if ia >= ib:
                continue
            ja, jb = np.searchsorted(ys, [cy - rk, cy + rk])
            ka, kb = np.searchsorted(zs, [cz - rk, cz + rk])
            inside = (
                (x[ia:ib, None, None] - cx) ** 2
                + (ys[None, ja:jb, None] - cy) ** 2
                + (zs[None, None, ka:kb] - cz) ** 2
            ) <= rk * rk
            occ[ia:ib, ja:jb, ka:kb] |= inside
        p_xy[i0:i1] = np.count_nonzero(occ, axis=2)
        p_xz[i0:i1] = np.count_nonzero(occ, axis=1)
        p_yz += np.count_nonzero(occ, axis=0)

    dv = h**3
    vol = dv * p_xy.sum()
    s1 = dv * np.array([xs @ p_xy.sum(axis=1), ys @ p_xy.sum(axis=0), zs @ p_xz.sum(axis=0)])
    own = h * h / 12.0  # a cube's own second moment per axis, per unit volume
    sxx = dv * (xs**2 @ p_xy.sum(axis=1)) + own * vol
    syy = dv * (ys**2 @ p_xy.sum(axis=0)) + own * vol
    szz = dv * (zs**2 @ p_xz.sum(axis=0)) + own * vol
    sxy = dv * (xs @ p_xy @ ys)
    sxz = dv * (xs @ p_xz @ zs)
    syz = dv * (ys @ p_yz @ zs)
    com = s1 / vol
    S = np.array([[sxx, sxy, sxz], [sxy, syy, syz], [sxz, syz, szz]]) - vol * np.outer(com, com)
    inertia = density * (np.trace(S) * np.eye(3) - S)
    return density * vol, com + ref, inertia


def _random_clumps() -> list[Check]:
    checks: list[Check] = []
    for n, seed in ((20, 20), (60, 60)):
        centers, radii = random_clump(n, seed)
        props = union_mass_properties(centers, radii, DENSITY)
        mass, com, inertia = voxel_mass_properties(centers, radii, DENSITY)
        label = f"{n} pebbles"
        checks.append(check_close(CASE, f"mass [kg] ({label})", mass, props.mass, TOLERANCE))
        checks.extend(_principal_checks(label, np.linalg.eigvalsh(inertia), props.principal_moments))
        checks.append(
            check_below(
                CASE,
                f"centre of mass offset / min radius [-] ({label})",
                1e-3,
                np.linalg.norm(props.center_of_mass - com) / radii.min(),
            )
        )
    return checks


def case_clump_inertia(device: str = "cpu") -> list[Check]:
    """Union mass properties of sphere clumps vs analytic, quadrature and brute-force voxel references.

    ``device`` is unused (the computation is host-side numpy); it keeps the common case signature.
    """
    del device
    return [*_single_sphere(), *_two_spheres(), *_random_clumps()]
