"""The first stages of a specimen build (docs/specimen.md, "Specimen assembly", stages 1-4): the set-up
every stage reads, the clump templates, the locators, the aggregates and the mortar lattice.

Each stage is a function from small typed objects to one; its retry loop (a taller locator column, a
stretched aggregate column) stays inside it. Only numpy and Warp (no scipy).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..bond_params import GROUP_PRESETS, BondModel
from ..builder import ModelBuilder
from ..materials import Material
from ..model import Phase
from ..rotations import quat_rotate
from .bodies import Bodies, Templates, clump_pebbles
from .gradation import Cylinder, LocatorSet, Mix, PlacementError, Prism, place_locators
from .options import MORTAR_DIAMETER, SpecimenOptions

__all__ = [
    "Aggregates",
    "LocatorColumn",
    "Setup",
    "add_mortar",
    "load_templates",
    "place_aggregates",
    "place_column_locators",
    "prepare",
]


@dataclass(frozen=True)
class Setup:
    """What every stage of one build reads: the options, the scaled container, the group's materials and
    bond model (λ̄ and calibration applied), the device and the build's random generator.

    ``rng`` is the one generator of lattice jitter and mortar choice; the stages draw from it in their
    fixed order (aggregates, mortar, compaction top-ups), so a seed gives one specimen.
    """

    options: SpecimenOptions
    container: Cylinder | Prism
    mortar: Material
    aggregate: Material
    bond_model: BondModel
    device: object
    rng: np.random.Generator

    @property
    def height(self) -> float:
        """Target height H [m] (the scaled container's)."""
        return float(self.container.height)

    @property
    def mortar_radius(self) -> float:
        return 0.5 * MORTAR_DIAMETER

    @property
    def mortar_volume(self) -> float:
        """Volume of one mortar sphere [m³]."""
        return math.pi / 6.0 * MORTAR_DIAMETER**3

    @property
    def spacing(self) -> float:
        """Mortar lattice spacing [m]."""
        return self.options.packing.lattice_spacing * MORTAR_DIAMETER

    @property
    def jitter(self) -> float:
        """Full width [m] of the uniform jitter of a lattice site: the spacing's room beyond a diameter."""
        return self.spacing - MORTAR_DIAMETER

    @property
    def area(self) -> float:
        """Cross-section of the container [m²]."""
        return self.container.volume / self.height


def prepare(options: SpecimenOptions, device) -> Setup:
    """The :class:`Setup` of a build of ``options`` on ``device`` (initialises Warp)."""
    mortar, aggregate, bond_model = GROUP_PRESETS[options.group]
    bonding = options.bonding
    bond_model = dataclasses.replace(bond_model, radius_multiplier=bonding.multiplier(options.group))
    if bonding.calibration is not None:
        bond_model = bonding.calibration.apply(bond_model)
    rng = np.random.default_rng([int(options.seed), 7])
    wp.init()
    return Setup(options, options.scaled_container, mortar, aggregate, bond_model, wp.get_device(device), rng)


def load_templates(setup: Setup, cache_dir=None) -> Templates:
    """Stage 1: the clump templates of the mix (``cache_dir``: the HDF5 template cache)."""
    keys = sorted({c.template for c in setup.options.mix.components if c.kind == "clump"})
    return Templates(keys, setup.options.packing.template_seed, cache_dir)


@dataclass(frozen=True)
class LocatorColumn:
    """Stage 2's result: the locators and the column they were placed in, ``expansion`` x the container's
    height."""

    locators: LocatorSet
    column: Cylinder | Prism
    expansion: float


def place_column_locators(setup: Setup, templates: Templates) -> LocatorColumn:
    """Stage 2: the locators, with the templates' volume ratios.

    The locators need (aggregate % / ratio) of the volume, beyond what random sequential addition
    reaches when the ratio is ~0.5: if placement fails, they go into a column 1.25 x taller (same
    counts), up to ``packing.max_expansion``, and the compaction brings aggregates and mortar down
    together."""
    packing, mix = setup.options.packing, setup.options.mix
    expansion = 1.0
    while True:
        tall = taller(setup.container, expansion)
        try:
            loc = place_locators(tall, diluted(mix, expansion), templates.ratio, rng=int(setup.options.seed),
                                 max_attempts=packing.locator_attempts)  # fmt: skip
            return LocatorColumn(loc, tall, expansion)
        except PlacementError:
            if expansion >= packing.max_expansion:
                raise
            expansion = min(packing.max_expansion, expansion * 1.25)


@dataclass(frozen=True)
class Aggregates:
    """Stage 3's result: the aggregates (``bodies``, no mortar yet), the mortar lattice ``sites`` [m] among
    them and ``n_target``, how many mortar spheres the build wants."""

    bodies: Bodies
    sites: np.ndarray
    n_target: int


def place_aggregates(setup: Setup, templates: Templates, located: LocatorColumn) -> Aggregates:
    """Stage 3: each clump locator becomes its template scaled so that W equals the locator diameter,
    turned by the locator's quaternion (``Phase.AGGREGATE``); each fine locator a sphere
    (``Phase.FINE_AGGREGATE``); clumps poking out of the column are shifted back inside.

    The mortar lattice must fit in the same column as the aggregates: stacking the mortar that needs
    more room above them would leave the top 20 mm of the full-scale CA cylinder without any
    aggregate. Instead the aggregate centres are stretched along z (which keeps them apart) and the
    column grows until the lattice fits among them (12 tries at most)."""
    mix, agg_mat, packing = setup.options.mix, setup.aggregate, setup.options.packing
    loc, column = located.locators, located.column
    r_m, v_m, spacing, jitter = setup.mortar_radius, setup.mortar_volume, setup.spacing, setup.jitter
    container = setup.container
    stretch = 1.0
    for _ in range(12):
        bodies = Bodies()
        scratch = ModelBuilder()
        scratch.add_material(agg_mat)
        stids = templates.register(scratch)
        obstacles, obstacle_r = [], []
        for k in range(len(loc)):
            comp = mix.components[int(loc.component[k])]
            c = loc.centres[k] * np.array([1.0, 1.0, stretch])
            if comp.kind == "sphere":
                bodies.sphere_pos.append(c.copy())
                bodies.sphere_radius.append(0.5 * float(loc.diameters[k]))
                bodies.sphere_phase.append(int(Phase.FINE_AGGREGATE))
                obstacles.append(c)
                obstacle_r.append(0.5 * float(loc.diameters[k]))
                continue
            key = comp.template
            s = float(loc.diameters[k]) / templates.W[key]
            quat = loc.quaternions[k]
            # The locator centre is the template origin (for generated templates, the union centroid).
            _, com = templates.axes_quat(scratch, stids[key], s, agg_mat.density)
            pos = c + quat_rotate(quat, com)
            pc, pr = clump_pebbles(templates.tpl[key], s, pos, quat, com)
            pos = pos + inside_shift(column, pc, pr)
            pc, pr = clump_pebbles(templates.tpl[key], s, pos, quat, com)
            bodies.clump_template.append(key)
            bodies.clump_component.append(int(loc.component[k]))
            bodies.clump_scale.append(s)
            bodies.clump_pos.append(pos)
            bodies.clump_quat.append(np.asarray(quat, dtype=np.float64))
            obstacles.extend(pc)
            obstacle_r.extend(pr)

        agg_volume = sum(
            templates.tpl[k].union_volume() * s**3
            for k, s in zip(bodies.clump_template, bodies.clump_scale, strict=True)
        ) + sum(4.0 / 3.0 * math.pi * r**3 for r in bodies.sphere_radius)
        free = max(container.volume - agg_volume, 0.0)
        n_target = int(math.ceil(packing.mortar_packing * free / v_m * packing.mortar_surplus))
        sites = mortar_sites(
            column, r_m + 0.5 * jitter, float(column.height), spacing, r_m, obstacles, obstacle_r, setup.rng,
            jitter,
        )  # fmt: skip
        if len(sites) >= n_target:
            break
        grow = max(1.05, 1.0 + 1.2 * (n_target - len(sites)) * spacing**3 / column.volume)
        stretch *= grow
        column = taller(column, grow)
    return Aggregates(bodies, sites, n_target)


def add_mortar(setup: Setup, aggregates: Aggregates) -> Bodies:
    """Stage 4: ``n_target`` of the lattice sites, drawn at random so that the mortar spreads over the
    whole column among the aggregates, become mortar spheres (2.66 mm); returns the aggregates' bodies
    with them (the same object, extended)."""
    sites, bodies = aggregates.sites, aggregates.bodies
    sites = sites[np.sort(setup.rng.choice(len(sites), min(aggregates.n_target, len(sites)), replace=False))]
    bodies.sphere_pos.extend(sites)
    bodies.sphere_radius.extend([setup.mortar_radius] * len(sites))
    bodies.sphere_phase.extend([int(Phase.MORTAR)] * len(sites))
    return bodies


# --------------------------------------------------------------------------------------------- mortar sites


def mortar_sites(container, z0, z1, spacing, radius, obstacles, obstacle_radii, rng, jitter):
    """Cubic-lattice sites (z ascending) inside ``container`` (sphere of ``radius`` fully inside laterally),
    z in [z0, z1), that overlap no obstacle sphere."""
    lo, hi = container.bounds()
    xs = np.arange(lo[0] + radius + 0.5 * (spacing - 2 * radius), hi[0] - radius + 1e-12, spacing)
    ys = np.arange(lo[1] + radius + 0.5 * (spacing - 2 * radius), hi[1] - radius + 1e-12, spacing)
    zs = np.arange(z0, z1, spacing)
    if len(xs) == 0 or len(ys) == 0 or len(zs) == 0:
        return np.zeros((0, 3))
    # centre the lateral lattice
    xs = xs - 0.5 * (xs[0] + xs[-1])
    ys = ys - 0.5 * (ys[0] + ys[-1])
    if isinstance(container, Cylinder):
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        inside2 = np.hypot(X, Y) <= container.radius - radius - 0.5 * jitter
    else:
        inside2 = np.ones((len(xs), len(ys)), dtype=bool)
    blocked = np.zeros((len(xs), len(ys), len(zs)), dtype=bool)
    blocked |= ~inside2[:, :, None]
    block_obstacles(blocked, (xs, ys, zs), spacing, radius, 0.5 * jitter, obstacles, obstacle_radii)
    ii, jj, kk = np.nonzero(~blocked)
    order = np.lexsort((jj, ii, kk))
    pts = np.column_stack([xs[ii], ys[jj], zs[kk]])[order]
    if jitter > 0:
        pts = pts + rng.uniform(-0.5, 0.5, pts.shape) * jitter
    return pts


def block_obstacles(
    blocked, axes, spacing, radius, half_jitter, obstacles, obstacle_radii, chunk_cells=1 << 22
):
    """Mark in ``blocked`` (len(xs), len(ys), len(zs)) the lattice sites (axes = (xs, ys, zs) [m], step
    ``spacing`` [m]) closer than ``r + radius + half_jitter`` [m] to an obstacle sphere (centres (n, 3),
    radii r (n,) [m]).

    Each obstacle tests the sites of its bounding box. The boxes are expanded into (obstacle, site) entries
    in chunks of about ``chunk_cells`` (bounded memory), instead of one numpy call per obstacle: the
    ~10^5-10^6 clump pebbles of a large specimen made that loop most of the "aggregates" stage. The box
    bounds and the distance test are the per-obstacle loop's expressions, so the same sites are blocked.
    """
    centres = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
    if len(centres) == 0:
        return
    reach = np.asarray(obstacle_radii, dtype=np.float64) + radius + half_jitter
    starts = np.array([a[0] for a in axes])
    sizes = np.array([len(a) for a in axes])
    first = np.maximum(0, np.floor((centres - reach[:, None] - starts) / spacing)).astype(np.int64)
    stop = np.minimum(sizes, np.ceil((centres + reach[:, None] - starts) / spacing) + 1).astype(np.int64)
    extent = np.maximum(stop - first, 0)  # sites per axis of each obstacle's box (0: box off the lattice)
    cells = np.prod(extent, axis=1)
    hit_any = np.flatnonzero(cells > 0)
    if len(hit_any) == 0:
        return
    ends = np.cumsum(cells[hit_any])
    edges = np.r_[
        0, np.searchsorted(ends, np.arange(chunk_cells, ends[-1], chunk_cells), "right"), len(hit_any)
    ]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b <= a:
            continue
        k = hit_any[a:b]
        n = cells[k]
        which = np.repeat(np.arange(len(k)), n)
        local = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)  # site rank in its box, C order
        ny, nz = extent[k, 1][which], extent[k, 2][which]
        ix = first[k, 0][which] + local // (ny * nz)
        iy = first[k, 1][which] + (local // nz) % ny
        iz = first[k, 2][which] + local % nz
        c = centres[k][which]
        d2 = (axes[0][ix] - c[:, 0]) ** 2 + (axes[1][iy] - c[:, 1]) ** 2 + (axes[2][iz] - c[:, 2]) ** 2
        r = reach[k][which]
        inside = d2 < r * r
        blocked[ix[inside], iy[inside], iz[inside]] = True


def taller(container, factor):
    if isinstance(container, Cylinder):
        return Cylinder(container.diameter, container.height * factor)
    return Prism(container.length, container.width, container.height * factor)


def diluted(mix: Mix, factor: float) -> Mix:
    return Mix(
        tuple(dataclasses.replace(c, volume_percent=c.volume_percent / factor) for c in mix.components),
        mortar_percent=mix.mortar_percent / factor,
    )


def inside_shift(container, centres, radii) -> np.ndarray:
    """Smallest simple translation that brings the pebbles (centres, radii) inside ``container``."""
    shift = np.zeros(3)
    lo, hi = container.bounds()
    zmin = float(np.min(centres[:, 2] - radii))
    zmax = float(np.max(centres[:, 2] + radii))
    if zmin < 0.0:
        shift[2] = -zmin
    elif zmax > hi[2]:
        shift[2] = hi[2] - zmax
    if isinstance(container, Cylinder):
        rho = np.hypot(centres[:, 0], centres[:, 1])
        k = int(np.argmax(rho + radii))
        excess = float(rho[k] + radii[k] - container.radius)
        if excess > 0.0:
            centre = centres.mean(axis=0)
            d = np.hypot(centre[0], centre[1])
            direction = -centre[:2] / d if d > 1e-12 else -centres[k, :2] / max(rho[k], 1e-12)
            shift[:2] = direction * excess * 1.05
    else:
        for a in range(2):
            lo_a = float(np.min(centres[:, a] - radii))
            hi_a = float(np.max(centres[:, a] + radii))
            if lo_a < lo[a]:
                shift[a] = lo[a] - lo_a
            elif hi_a > hi[a]:
                shift[a] = hi[a] - hi_a
    return shift
