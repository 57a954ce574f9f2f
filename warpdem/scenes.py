"""Ready-made scenes for the demo, the benchmarks and the stability cases."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .builder import ModelBuilder
from .materials import AGGREGATE_BASALT, MORTAR_CA
from .model import Phase
from .rotations import random_quaternions

MORTAR_RADIUS = 1.33e-3  # m, the paper's 2.66 mm mortar spheres


def tetrad_template(reach: float) -> tuple[np.ndarray, np.ndarray]:
    """A small irregular four-pebble aggregate shape that fits in a sphere of radius ``reach`` [m]."""
    centers = np.array([[0.0, 0.0, 0.0], [1.3, 0.0, 0.0], [0.5, 1.1, 0.0], [0.5, 0.4, 1.0]])
    radii = np.array([1.0, 0.9, 0.85, 0.8])
    centers = centers - centers.mean(axis=0)
    extent = np.max(np.linalg.norm(centers, axis=1) + radii)
    return centers * (reach / extent), radii * (reach / extent)


def granular_column(
    bodies: int,
    clump_fraction: float = 0.1,
    seed: int = 0,
    container: str = "cylinder",
    gravity: float = 9.81,
    spacing_factor: float = 1.02,
    youngs_modulus: float | None = None,
) -> ModelBuilder:
    """Spheres (mortar) and four-pebble clumps (basalt) on a jittered lattice inside a container.

    The lattice fills a square column (box) or the cylinder inscribed in it, with aspect ratio about 2,
    so the bodies settle under gravity into a dense packing with many contacts.

    Args:
        bodies: number of bodies (spheres + clumps), >= 1.
        clump_fraction: fraction of the bodies that are clumps, in [0, 1].
        seed: random seed (positions jitter, clump orientations, initial velocities).
        container: ``"cylinder"`` (a cylinder wall and a floor) or ``"box"`` (five planes).
        gravity: [m/s^2] along -z.
        spacing_factor: lattice spacing / sphere diameter, >= 1. Exactly 1 (no jitter) gives a lattice
            of touching bodies that gravity loads within a few hundred steps (benchmarks); above 1 the
            sites are jittered within the gap and the bodies pour (demo). A clump fits in a sphere
            site (its pebbles are smaller than the spheres).
        youngs_modulus: [Pa] overrides both materials' modulus (a softer scene takes longer steps).
    Returns:
        A ModelBuilder ready for ``finalize(device)``.
    """
    if bodies < 1:
        raise ValueError(f"bodies = {bodies}; allowed: >= 1")
    if not 0.0 <= clump_fraction <= 1.0:
        raise ValueError(f"clump_fraction = {clump_fraction}; allowed: [0, 1]")
    if container not in ("cylinder", "box"):
        raise ValueError(f"container = {container!r}; allowed: 'cylinder', 'box'")
    if spacing_factor < 1.0:
        raise ValueError(f"spacing_factor = {spacing_factor}; allowed: >= 1 (no initial overlaps)")
    rng = np.random.default_rng(seed)
    r = MORTAR_RADIUS
    spacing = 2.0 * r * spacing_factor
    cylinder_share = math.pi / 4 if container == "cylinder" else 1.0
    # A cylinder keeps the sites inside its wall: a 2 x 2 grid would keep none, so it needs at least 3 x 3.
    side_min = 3 if container == "cylinder" else 2
    side = max(side_min, int(math.ceil((bodies / (2.0 * cylinder_share)) ** (1.0 / 3.0))))
    width = side * spacing
    ii, jj = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    xy = np.stack([ii.ravel(), jj.ravel()], 1) * spacing - 0.5 * width + 0.5 * spacing
    if container == "cylinder":
        xy = xy[np.linalg.norm(xy, axis=1) < 0.5 * width - 0.5 * spacing]
    layers = int(math.ceil(bodies / len(xy)))
    z = (np.arange(layers) + 0.5) * spacing
    sites = np.concatenate([np.column_stack([xy, np.full(len(xy), zk)]) for zk in z])[:bodies]
    sites = sites + rng.uniform(-0.5, 0.5, sites.shape) * (spacing - 2.0 * r)

    builder = ModelBuilder(gravity=(0.0, 0.0, -gravity))
    materials = [MORTAR_CA, AGGREGATE_BASALT]
    if youngs_modulus is not None:
        materials = [dataclasses.replace(m, youngs_modulus=youngs_modulus) for m in materials]
    mortar = builder.add_material(materials[0])
    aggregate = builder.add_material(materials[1])
    is_clump = rng.random(len(sites)) < clump_fraction
    velocities = np.zeros_like(sites) if spacing_factor == 1.0 else rng.normal(0.0, 0.05, sites.shape)
    builder.add_spheres(sites[~is_clump], r, mortar, velocities=velocities[~is_clump], phase=Phase.MORTAR)
    if np.any(is_clump):
        centers, radii = tetrad_template(r)
        template = builder.add_clump_template(centers, radii, "tetrad")
        rotations = random_quaternions(int(is_clump.sum()), rng)
        for p, q, v in zip(sites[is_clump], rotations, velocities[is_clump], strict=True):
            builder.add_clump(template, p, aggregate, orientation=q, velocity=v, phase=Phase.AGGREGATE)
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), mortar)
    if container == "cylinder":
        wall_radius = np.linalg.norm(xy, axis=1).max() + 0.5 * spacing
        builder.add_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), wall_radius, mortar)
    else:
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                inward = np.zeros(3)
                inward[axis] = sign
                builder.add_plane(-0.5 * width * inward, inward, mortar)
    return builder


def basalt_dimer_lattice(
    device, shape, bond_model, anchor: str = "bottom", radius: float = 0.45e-3, seed: int = 3
):
    """Two-pebble basalt clumps (pebble radius ``radius`` [m], the paper's smallest) on a touching
    lattice of ``shape`` = (nx, ny, nz) clumps, every touching pebble pair bonded with ``bond_model``,
    random velocities (s.d. 0.02 m/s) and spins (s.d. 20 rad/s) from ``seed``; a stiff-bond stability
    scene (docs/stability.md). ``anchor``: ``"bottom"`` makes the k = 0 layer kinematic, ``"corner"``
    only the clump at (0, 0, 0). Returns (model, state) with the bonds installed."""
    from .bonds import install_bonds

    if anchor not in ("bottom", "corner"):
        raise ValueError(f"anchor = {anchor!r}; allowed: 'bottom', 'corner'")
    r = radius
    rng = np.random.default_rng(seed)
    builder = ModelBuilder()
    basalt = builder.add_material(AGGREGATE_BASALT)
    dimer = builder.add_clump_template([[-r, 0, 0], [r, 0, 0]], [r, r], "dimer")
    nx, ny, nz = shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                fixed = k == 0 if anchor == "bottom" else (i, j, k) == (0, 0, 0)
                builder.add_clump(
                    dimer,
                    (4 * r * i, 2 * r * j, 2 * r * k),
                    basalt,
                    velocity=(0, 0, 0) if fixed else rng.normal(0, 0.02, 3),
                    angular_velocity=(0, 0, 0) if fixed else rng.normal(0, 20.0, 3),
                    kinematic=fixed,
                )
    model = builder.finalize(device)
    state = model.state()
    install_bonds(model, state, bond_model)
    return model, state


def landing_needle(device, pebbles: int, radius: float = 0.5e-3, gravity: float = 1.0e4, tilt: float = 1e-5,
                   spin: float = 200.0):  # fmt: skip
    """A straight basalt needle of ``pebbles`` pebbles (radius [m], spacing 1.9 r) touching a basalt
    plane at one end, tilted ``tilt`` [rad] about y and spinning about its axis at ``spin`` [rad/s],
    under ``gravity`` [m/s²] (a large-inertia-ratio stability scene, docs/stability.md).
    Returns (model, builder index of the needle)."""
    r = radius
    centers = np.zeros((pebbles, 3))
    centers[:, 0] = (np.arange(pebbles) - (pebbles - 1) / 2) * 1.9 * r
    builder = ModelBuilder(gravity=(0, 0, -gravity))
    basalt = builder.add_material(AGGREGATE_BASALT)
    needle = builder.add_clump_template(centers, np.full(pebbles, r), "needle")
    half_length = 0.5 * (pebbles - 1) * 1.9 * r
    q = (0.0, math.sin(tilt / 2), 0.0, math.cos(tilt / 2))
    body = builder.add_clump(
        needle, (0, 0, r + half_length * math.sin(tilt)), basalt, orientation=q, angular_velocity=(spin, 0, 0)
    )
    builder.add_plane((0, 0, 0), (0, 0, 1), basalt)
    return builder.finalize(device), body


def bonded_lattice_block(device, side: int = 5, speed: float = 0.05, seed: int = 0, radius: float = 1.33e-3):
    """A touching cubic lattice of ``side``^3 CA mortar spheres of ``radius`` [m], two of them fine
    aggregate (so that ITZ bonds exist), every touching pair bonded (BOND_CA, seeded variation), with
    random velocities of sd ``speed`` [m/s] large enough to break bonds within a few hundred steps
    (tests of the bond law and its bookkeeping, and the bit-identity script). Returns (model, state)."""
    from .bond_params import BOND_CA
    from .bonds import install_bonds

    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    positions = (grid + 0.5) * 2.0 * radius
    rng = np.random.default_rng(seed)
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    phases = np.full(len(positions), Phase.MORTAR)
    phases[[0, len(positions) // 2]] = Phase.FINE_AGGREGATE
    for p, v, phase in zip(positions, rng.normal(0, speed, positions.shape), phases, strict=True):
        builder.add_sphere(p, radius, mortar, velocity=v, phase=int(phase))
    model = builder.finalize(device)
    state = model.state()
    install_bonds(model, state, BOND_CA, seed=seed)
    return model, state
