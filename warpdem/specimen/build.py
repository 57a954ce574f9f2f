"""Specimen assembly: aggregates from locators, engine-packed mortar, bonds, platens (docs/spec.md §1, §7).

:func:`build_specimen` runs these stages (see docs/specimen.md, "Specimen assembly"):

1. **templates**: the clump templates of the mix (:func:`~warpdem.specimen.templates.load_or_make_template`)
   and their volume ratio (pebble-union volume / volume of the sphere of diameter W);
2. **locators**: :func:`~warpdem.specimen.gradation.place_locators` with those ratios;
3. **aggregates**: each clump locator becomes its template scaled so that W equals the locator diameter,
   turned by the locator's quaternion (``Phase.AGGREGATE``); each fine locator a sphere
   (``Phase.FINE_AGGREGATE``), both of aggregate material; clumps poking out of the container are
   shifted back inside;
4. **mortar**: 2.66 mm spheres on a jittered cubic lattice (spacing ``lattice_spacing`` x d) over a
   column taller than the specimen, skipping sites that overlap an aggregate, as many as the target
   packing (``mortar_packing`` of the space the aggregates leave) times ``mortar_surplus``;
5. **compaction**: gravity (``compaction_gravity``, in g) on all free bodies in a cylinder wall (or four
   side planes for a prism) and a floor, frictionless materials whose Young's modulus is scaled by
   ``compaction_stiffness`` (the packing is quasi-static: a softer contact allows a longer step and the
   overlaps stay far below the limits), local damping ``compaction_damping``, until the kinetic energy is
   small (:func:`_settle`);
6. **trim / top up, press, relax**: spheres whose top lies above ``(1 + press_margin)`` x the target height
   are removed (if the packed mortar does not reach the target height, one more lattice of mortar is added
   above and step 5 repeats); a lid (plane wall) then descends from the top of the packing (clumps
   included) to the target height at ``press_speed`` x sqrt(g H), stops there (its velocity set to zero)
   and the packing settles again under gravity against it;
7. **final model**: the packed positions with the group's real materials, no gravity, the platens
   (:func:`~warpdem.specimen.platens.add_platens`), and bonds (:func:`~warpdem.bonds.install_bonds` with
   the group's BondModel, its gap tolerance raised to ``bond_gap_tolerance``, default 0.05 x the mortar
   radius: PFC-style bonding of the pairs that touch after compaction) between all such specimen pairs
   (platen pairs only with ``platen_bonds=True``).

Only numpy and Warp (no scipy).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..bond_params import CALIBRATED_RADIUS_MULTIPLIER, GROUP_PRESETS
from ..bonds import find_bond_pairs, install_bonds
from ..builder import ModelBuilder
from ..materials import Material
from ..model import Model, Phase, State
from ..rotations import matrix_to_quat, quat_multiply, quat_rotate
from ..solver import Solver
from ..validation import ValidationError, require_range
from .gradation import PRESET_CONTAINERS, PRESET_MIXES, Cylinder, Mix, PlacementError, Prism, place_locators
from .platens import add_platens
from .profile import axial_profile
from .templates import load_or_make_template

__all__ = ["MORTAR_DIAMETER", "SpecimenResult", "build_specimen", "SUMMARY_KEYS"]

_DEBUG = bool(__import__("os").environ.get("WARPDEM_SPECIMEN_DEBUG"))

#: Mortar sphere diameter [m] (docs/spec.md §1).
MORTAR_DIAMETER = 2.66e-3

#: Keys of the summary dict (the issue's CLI JSON).
SUMMARY_KEYS = (
    "particles",
    "clumps",
    "pebbles",
    "fine_aggregates",
    "mortar",
    "platen_pebbles",
    "bonds",
    "contacts_per_particle",
    "height_mm",
    "diameter_mm",
    "volume_fraction_percent",
    "max_overlap_mm",
    "generation_seconds",
    "device",
    "seed",
)


@dataclass
class SpecimenResult:
    """What :func:`build_specimen` returns.

    Attributes:
        model: the final :class:`~warpdem.model.Model` (real materials, platens, bonds attached).
        state: its :class:`~warpdem.model.State` at the packed configuration (velocities zero).
        summary: dict with :data:`SUMMARY_KEYS` plus diagnostics (``stage_seconds``, ``locators``,
            ``compaction_steps``, ``bond_classes``, ``target_height_mm``, ``top_mm``...).
        platens: builder indices (bottom, top) of the platens, or None; ``platen_bodies``: their stored
            body indices in ``model``.
        container: the (scaled) container.
        extra: ``"axial_profile"``: the :class:`~warpdem.specimen.profile.AxialProfile` of a bonded specimen.
    """

    model: Model
    state: State
    summary: dict
    container: Cylinder | Prism
    platens: tuple[int, int] | None = None
    platen_bodies: tuple[int, int] | None = None
    extra: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------------- bodies


@dataclass
class _Bodies:
    """The specimen's bodies as host arrays (independent of any builder / model order)."""

    # clumps
    clump_template: list = field(default_factory=list)  # template key per clump
    clump_component: list = field(default_factory=list)
    clump_scale: list = field(default_factory=list)
    clump_pos: list = field(default_factory=list)  # COM [m]
    clump_quat: list = field(default_factory=list)  # template frame -> world (x, y, z, w)
    # spheres
    sphere_pos: list = field(default_factory=list)
    sphere_radius: list = field(default_factory=list)
    sphere_phase: list = field(default_factory=list)


class _Templates:
    """Clump templates by key, with union mass properties cached across builders."""

    def __init__(self, keys, seed, cache_dir):
        self.tpl = {k: load_or_make_template(k, seed, cache_dir) for k in keys}
        self.W = {k: float(t.size[1]) for k, t in self.tpl.items()}
        self.ratio = {}
        for k, t in self.tpl.items():
            self.ratio[k] = t.union_volume() / (math.pi / 6.0 * self.W[k] ** 3)

    def register(self, builder: ModelBuilder) -> dict:
        ids = {}
        for k, t in self.tpl.items():
            ids[k] = t.to_builder(builder)  # mass properties are cached process-wide by the builder
        return ids

    @staticmethod
    def axes_quat(builder: ModelBuilder, tid: int, scale: float, density: float):
        props = builder.templates[tid].mass_properties(scale, density)
        return matrix_to_quat(props.principal_axes), props.center_of_mass


def _rigid_material(builder: ModelBuilder, like: Material) -> int:
    """A wall material 1000x stiffer than ``like``: a wall is an entity in series with the particle, so a
    wall of the particle's own modulus halves the contact stiffness and doubles how far the soft packing
    sinks into floor, lid and mantle (measured at full scale: 0.3 mm, which put the height 0.5 mm and the
    diameter 0.7 mm over the container's)."""
    return builder.add_material(
        dataclasses.replace(like, name=f"rigid wall ({like.name})", youngs_modulus=1e3 * like.youngs_modulus)
    )


def _container_walls(builder: ModelBuilder, container, material: int) -> None:
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material)
    if isinstance(container, Cylinder):
        builder.add_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), container.radius, material)
    else:
        h = container.half_extents
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                inward = np.zeros(3)
                inward[axis] = sign
                builder.add_plane(-h[axis] * inward, inward, material)


def _make_builder(bodies: _Bodies, templates: _Templates, mortar: Material, aggregate: Material, gravity):
    """A builder with all specimen bodies; returns (builder, mortar id, aggregate id, clump ids, sphere ids,
    template ids)."""
    b = ModelBuilder(gravity=gravity)
    m_id = b.add_material(mortar)
    a_id = b.add_material(aggregate)
    tids = templates.register(b)
    clump_ids = []
    for key, s, p, q in zip(
        bodies.clump_template, bodies.clump_scale, bodies.clump_pos, bodies.clump_quat, strict=True
    ):
        clump_ids.append(b.add_clump(tids[key], p, a_id, orientation=q, scale=s, phase=Phase.AGGREGATE))
    sphere_ids = np.zeros(0, dtype=np.int64)
    if bodies.sphere_pos:
        pos = np.asarray(bodies.sphere_pos)
        rad = np.asarray(bodies.sphere_radius)
        ph = np.asarray(bodies.sphere_phase)
        sphere_ids = np.empty(len(pos), dtype=np.int64)
        for phase, mat in ((Phase.FINE_AGGREGATE, a_id), (Phase.MORTAR, m_id)):
            sel = np.flatnonzero(ph == phase)
            if len(sel):
                sphere_ids[sel] = b.add_spheres(pos[sel], rad[sel], mat, phase=int(phase))
    return b, m_id, a_id, np.asarray(clump_ids, dtype=np.int64), sphere_ids, tids


def _clumps_by_template(bodies: _Bodies) -> dict:
    """Indices (into the clump lists of ``bodies``) of the clumps of each template key, ascending."""
    keys = np.asarray(bodies.clump_template)
    return {key: np.flatnonzero(keys == key) for key in dict.fromkeys(bodies.clump_template)}


def _read_back(bodies: _Bodies, model: Model, state: State, builder, clump_ids, sphere_ids, tids, density):
    """Copy positions (and clump orientations) of the simulated state into ``bodies``."""
    q = state.body_q.numpy()
    rot = state.body_rot.numpy()
    stored = model.body_of_input[clump_ids]
    scale = np.asarray(bodies.clump_scale)
    for key, sel in _clumps_by_template(bodies).items():
        # Template frame -> world is body frame -> world times template frame -> body frame (the
        # principal axes are the same at every scale: one conjugate per template).
        q_axes, _ = _Templates.axes_quat(builder, tids[key], float(scale[sel[0]]), density)
        conj = q_axes * np.array([-1.0, -1.0, -1.0, 1.0])
        qu = quat_multiply(rot[stored[sel]], conj)
        for k, quat in zip(sel, qu, strict=True):
            bodies.clump_pos[k] = q[stored[k]].copy()
            bodies.clump_quat[k] = quat / np.linalg.norm(quat)  # per row: the 1-D norm's own rounding
    if len(sphere_ids):
        stored = model.body_of_input[sphere_ids]
        bodies.sphere_pos = list(q[stored].copy())


def _clump_pebbles(template, scale, pos, quat, com):
    """World pebble centres (..., n, 3) [m] and radii (..., n) [m] of clumps of one template placed with
    their COM at ``pos`` (..., 3) [m]: ``scale`` (...), ``quat`` (..., 4), ``com`` (..., 3) [m] (the
    template-frame COM at that scale); ``...`` is () for one clump or (m,) for m clumps at once."""
    s = np.asarray(scale, dtype=np.float64)[..., None]
    local = template.centers * s[..., None] - np.asarray(com)[..., None, :]
    centres = np.asarray(pos)[..., None, :] + quat_rotate(np.asarray(quat)[..., None, :], local)
    return centres, template.radii * s


# --------------------------------------------------------------------------------------------- mortar sites


def _mortar_sites(container, z0, z1, spacing, radius, obstacles, obstacle_radii, rng, jitter):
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
    _block_obstacles(blocked, (xs, ys, zs), spacing, radius, 0.5 * jitter, obstacles, obstacle_radii)
    ii, jj, kk = np.nonzero(~blocked)
    order = np.lexsort((jj, ii, kk))
    pts = np.column_stack([xs[ii], ys[jj], zs[kk]])[order]
    if jitter > 0:
        pts = pts + rng.uniform(-0.5, 0.5, pts.shape) * jitter
    return pts


def _block_obstacles(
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


# --------------------------------------------------------------------------------------------- compaction


def _settle(
    model, state, gravity, height, max_steps, damping, ke_tol, bar=None, block=500, deterministic=False
):
    """Run until the mean speed sqrt(2 KE / M) is below ``ke_tol`` x sqrt(g H); returns steps taken."""
    solver = Solver(model, damping=damping, deterministic=deterministic)
    total_mass = solver.total_mass
    v_ref = math.sqrt(gravity * height)
    steps = 0
    calm = 0
    while steps < max_steps:
        n = min(block, max_steps - steps)
        solver.advance(state, n)
        steps += n
        if bar is not None:
            bar.update(n)
        v = math.sqrt(2.0 * solver.kinetic_energy(state) / max(total_mass, 1e-300))
        if _DEBUG:
            print(f"settle: step {steps} dt {float(state.dt.numpy()[0]):.3g} v/v_ref {v / v_ref:.3g}")
        if v < ke_tol * v_ref:
            calm += 1
            if calm >= 2:
                break
        else:
            calm = 0
    return steps, solver


class _Press:
    """Press the packing with a rigid lid to a height, and unload it (compaction stage 6)."""

    def __init__(self, bodies, templates, soft, container, g, H, density, dev, damping, tol, max_steps,
                 press_speed, bar, deterministic=False):  # fmt: skip
        self.bodies, self.templates, self.soft, self.container = bodies, templates, soft, container
        self.g, self.H, self.density, self.dev = g, H, density, dev
        self.damping, self.tol, self.max_steps, self.press_speed, self.bar = (
            damping,
            tol,
            max_steps,
            press_speed,
            bar,
        )
        self.deterministic = deterministic
        self.steps = 0

    def _model(self, gravity: float, lid_z=None, lid_speed=0.0):
        b, m_id, a_id, cids, sids, tids = _make_builder(
            self.bodies, self.templates, self.soft["mortar"], self.soft["aggregate"], (0, 0, -gravity)
        )
        wall_id = _rigid_material(b, self.soft["mortar"])
        _container_walls(b, self.container, wall_id)
        lid = None
        if lid_z is not None:
            lid = b.add_plane((0.0, 0.0, lid_z), (0.0, 0.0, -1.0), wall_id, velocity=(0.0, 0.0, -lid_speed))
        model = b.finalize(self.dev)
        return model, model.state(), lid, (b, cids, sids, tids)

    def _top(self) -> float:
        b = _make_builder(self.bodies, self.templates, self.soft["mortar"], self.soft["aggregate"], (0, 0, 0))
        sphere_top, clump_top = _tops(self.bodies, self.templates, b[0], b[5], self.density)
        return float(max(sphere_top.max(initial=0.0), clump_top.max(initial=0.0)))

    def press(self, target: float) -> int:
        """Lower a lid from the top of the packing to ``target`` at press_speed x sqrt(g H), hold it there
        and settle under gravity; returns (lid steps, lid height [m], packing height [m]: top of the highest
        particle minus bottom of the lowest)."""
        top = self._top()
        speed = self.press_speed * math.sqrt(self.g * self.H)
        model, state, lid, (b, cids, sids, tids) = self._model(self.g, max(top, target), speed)
        solver = Solver(model, damping=self.damping, deterministic=self.deterministic)
        lid_steps = 0
        while lid_steps < self.max_steps and float(state.wall_point.numpy()[lid][2]) > target:
            solver.advance(state, 100)
            lid_steps += 100
            self.bar.update(100)
        vel = model.wall_velocity.numpy().copy()
        vel[lid] = 0.0
        model.assign("wall_velocity", vel)
        steps, _ = _settle(model, state, self.g, self.H, self.max_steps, self.damping, self.tol, self.bar,
                           deterministic=self.deterministic)  # fmt: skip
        self.steps += lid_steps + steps
        _read_back(self.bodies, model, state, b, cids, sids, tids, self.density)
        x, r = state.particle_x.numpy(), model.particle_radius.numpy()
        height = float(np.max(x[:, 2] + r) - np.min(x[:, 2] - r))
        return lid_steps, float(state.wall_point.numpy()[lid][2]), height


def _tops(bodies: _Bodies, templates: _Templates, builder, tids, density):
    """Top z (centre z + radius) of every sphere, and of every clump."""
    sp = np.asarray(bodies.sphere_pos).reshape(-1, 3)
    sr = np.asarray(bodies.sphere_radius)
    sphere_top = sp[:, 2] + sr if len(sr) else np.zeros(0)
    clump_top = np.zeros(len(bodies.clump_template))
    scale = np.asarray(bodies.clump_scale)
    pos = np.asarray(bodies.clump_pos).reshape(-1, 3)
    quat = np.asarray(bodies.clump_quat).reshape(-1, 4)
    for key, sel in _clumps_by_template(bodies).items():
        com = np.array([templates.axes_quat(builder, tids[key], s, density)[1] for s in scale[sel]])
        c, r = _clump_pebbles(templates.tpl[key], scale[sel], pos[sel], quat[sel], com)
        clump_top[sel] = np.max(c[..., 2] + r, axis=-1)
    return sphere_top, clump_top


# --------------------------------------------------------------------------------------------- main


def _scaled(container, scale):
    if isinstance(container, Cylinder):
        return Cylinder(container.diameter * scale, container.height * scale)
    return Prism(container.length * scale, container.width * scale, container.height * scale)


def build_specimen(
    preset="CA",
    scale: float = 1.0,
    seed: int = 0,
    device="cpu",
    template_cache=None,
    progress: bool = True,
    *,
    group: str | None = None,
    template_seed: int = 0,
    install: bool = True,
    platens: bool = True,
    platen_bonds: bool = False,
    mortar_packing: float = 0.50,
    mortar_surplus: float = 1.08,
    lattice_spacing: float = 1.1,
    compaction_gravity: float = 100.0,
    compaction_stiffness: float = 0.001,
    compaction_damping: float = 0.5,
    settle_tolerance: float = 5e-3,
    max_compaction_steps: int = 60_000,
    max_rounds: int = 3,
    locator_attempts: int = 20_000,
    max_expansion: float = 4.0,
    press_speed: float = 0.1,
    press_margin: float = 0.03,
    bond_gap_tolerance: float | None = None,
    bond_radius_multiplier: float | None = None,
    calibration=None,
    height_tolerance: float = 0.15e-3,
    max_press_rounds: int = 3,
    deterministic: bool = False,
) -> SpecimenResult:
    """Build a bonded concrete specimen with platens.

    Args:
        preset: ``"CA"``/``"CB"`` (Table 2 mix in its Φ72 mm cylinder, docs/spec.md §7), or a
            ``(container, mix)`` pair (:class:`Cylinder` or :class:`Prism`, :class:`Mix`).
        scale: factor on the container's dimensions only (particle sizes unchanged), in (0, 1] typically.
        seed: seed of locators, lattice jitter and bond variation (same seed, same specimen: on a GPU only
            with ``deterministic``).
        device: Warp device of the packing and of the returned model.
        template_cache: directory of the HDF5 template cache (default: ``load_or_make_template``'s).
        progress: show tqdm bars per stage.
        group: material group (``"CA"``/``"CB"``: mortar, aggregate and bond model of
            :data:`~warpdem.bond_params.GROUP_PRESETS`); default the preset's, else ``"CA"``.
        template_seed: seed of the clump templates.
        install: install bonds; platens: add the two platens (True: :func:`add_platens`; or a function with
            its signature, e.g. :func:`warpdem.specimen.mortar.shear_plates`); platen_bonds: bond platen
            contacts too.
        mortar_packing, mortar_surplus, lattice_spacing, compaction_*, settle_tolerance,
        max_compaction_steps, max_rounds, press_speed (lid speed / sqrt(g H); 0: no lid), press_margin:
        packing controls (module docstring).
        height_tolerance: [m] the pressed packing may stand this far above the target height; otherwise
            the lid presses again lower by the excess (``max_press_rounds`` presses at most).
        bond_gap_tolerance: gap [m] within which pairs are bonded (and counted in ``contacts_per_particle``);
            default 0.05 x mortar radius; never below the BondModel's own tolerance.
        bond_radius_multiplier: λ̄ of the installed bonds (R̄ = λ̄ sqrt(R_A R_B)), > 0; default the group's
            calibrated value :data:`~warpdem.bond_params.CALIBRATED_RADIUS_MULTIPLIER` (a deviation
            from Eq. 1, see docs/validation.md); 1 gives the paper's bond radius.
        calibration: a :class:`~warpdem.calibration.Calibration`, a preset name or a calibration file
            (docs/calibration.md): its λ̄ and bond strength factors replace the defaults; its group is the
            default ``group``. Not together with ``bond_radius_multiplier``.
        deterministic: pack with the solver's fixed-order sums (:class:`~warpdem.solver.SolverOptions`),
            so that a GPU build is the same from run to run for one seed. Without it a GPU build's
            contact sums (atomics) add in a varying order and two builds of one seed differ. CPU builds
            are reproducible either way (one thread adds in one order); on the CPU the flag only costs time.

    Returns:
        :class:`SpecimenResult`.
    """
    from tqdm.auto import tqdm

    t_start = time.perf_counter()
    stage_seconds: dict[str, float] = {}
    if isinstance(preset, str):
        if preset not in PRESET_CONTAINERS:
            raise ValidationError(
                f"preset = {preset!r}; allowed: {sorted(PRESET_CONTAINERS)} or (container, mix)"
            )
        container0, mix = PRESET_CONTAINERS[preset], PRESET_MIXES[preset]
        group = group or preset
    else:
        try:
            container0, mix = preset
        except (TypeError, ValueError):
            raise ValidationError(
                f"preset = {preset!r}; allowed: 'CA', 'CB' or a (container, mix) pair"
            ) from None
        if not isinstance(container0, (Cylinder, Prism)) or not isinstance(mix, Mix):
            raise ValidationError(f"preset = {preset!r}; allowed: (Cylinder | Prism, Mix)")
        if calibration is None:
            group = group or "CA"
    if calibration is not None:
        from ..calibration import load_calibration

        calibration = load_calibration(calibration)
        if bond_radius_multiplier is not None:
            raise ValidationError(
                f"bond_radius_multiplier = {bond_radius_multiplier!r} with calibration {calibration.name!r}; "
                "allowed: one of the two (the calibration sets λ̄)"
            )
        bond_radius_multiplier = calibration.bond_radius_multiplier
        group = group or calibration.group
    if group not in GROUP_PRESETS:
        raise ValidationError(f"group = {group!r}; allowed: {sorted(GROUP_PRESETS)}")
    require_range("scale", scale, 0.0, low_inclusive=False)
    require_range("mortar_surplus", mortar_surplus, 1.0)
    require_range("press_margin", press_margin, 0.0, 0.5)
    require_range("lattice_spacing", lattice_spacing, 1.0, low_inclusive=False)
    container = _scaled(container0, float(scale))
    H = float(container.height)
    mortar_mat, agg_mat, bond_model = GROUP_PRESETS[group]
    if bond_radius_multiplier is None:
        bond_radius_multiplier = CALIBRATED_RADIUS_MULTIPLIER[group]
    require_range("bond_radius_multiplier", bond_radius_multiplier, 0.0, low_inclusive=False)
    bond_model = dataclasses.replace(bond_model, radius_multiplier=float(bond_radius_multiplier))
    if calibration is not None:
        bond_model = calibration.apply(bond_model)
    rng = np.random.default_rng([int(seed), 7])
    wp.init()
    dev = wp.get_device(device)

    stages = ["templates", "locators", "aggregates", "mortar", "compaction", "trim + relax", "final model"]
    if install:
        stages.append("bonds")
    outer = tqdm(total=len(stages), desc="specimen", disable=not progress, leave=False)

    def stage(name, t0):
        stage_seconds[name] = time.perf_counter() - t0
        outer.update(1)
        return time.perf_counter()

    t0 = time.perf_counter()
    outer.set_postfix_str("templates")
    keys = sorted({c.template for c in mix.components if c.kind == "clump"})
    templates = _Templates(keys, template_seed, template_cache)
    t0 = stage("templates", t0)

    outer.set_postfix_str("locators")
    # The locators need (aggregate % / ratio) of the volume, beyond what random sequential addition reaches
    # when the ratio is ~0.5: if placement fails, they go into a column `expansion` times taller (same
    # counts), and the compaction brings aggregates and mortar down together.
    expansion = 1.0
    while True:
        tall = _taller(container, expansion)
        tall_mix = _diluted(mix, expansion)
        try:
            loc = place_locators(
                tall, tall_mix, templates.ratio, rng=int(seed), max_attempts=locator_attempts
            )
            break
        except PlacementError:
            if expansion >= max_expansion:
                raise
            expansion = min(max_expansion, expansion * 1.25)
    column = tall
    t0 = stage("locators", t0)

    outer.set_postfix_str("aggregates")
    r_m = 0.5 * MORTAR_DIAMETER
    v_m = math.pi / 6.0 * MORTAR_DIAMETER**3
    spacing = lattice_spacing * MORTAR_DIAMETER
    jitter = spacing - MORTAR_DIAMETER
    area = container.volume / H
    # The mortar lattice must fit in the same column as the aggregates: stacking the mortar that needs
    # more room above them would leave the top 20 mm of the full-scale CA cylinder without any
    # aggregate. Instead the aggregate centres are stretched along z (which keeps
    # them apart) until the lattice fits among them.
    stretch = 1.0
    for _ in range(12):
        bodies = _Bodies()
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
            pc, pr = _clump_pebbles(templates.tpl[key], s, pos, quat, com)
            pos = pos + _inside_shift(column, pc, pr)
            pc, pr = _clump_pebbles(templates.tpl[key], s, pos, quat, com)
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
        n_target = int(
            math.ceil(mortar_packing * max(container.volume - agg_volume, 0.0) / v_m * mortar_surplus)
        )
        sites = _mortar_sites(
            column, r_m + 0.5 * jitter, float(column.height), spacing, r_m, obstacles, obstacle_r, rng, jitter
        )
        if len(sites) >= n_target:
            break
        grow = max(1.05, 1.0 + 1.2 * (n_target - len(sites)) * spacing**3 / column.volume)
        stretch *= grow
        column = _taller(column, grow)
    t0 = stage("aggregates", t0)

    outer.set_postfix_str("mortar")
    # spread the mortar over the whole column, among the aggregates
    sites = sites[np.sort(rng.choice(len(sites), min(n_target, len(sites)), replace=False))]
    bodies.sphere_pos.extend(sites)
    bodies.sphere_radius.extend([r_m] * len(sites))
    bodies.sphere_phase.extend([int(Phase.MORTAR)] * len(sites))
    t0 = stage("mortar", t0)

    # ---- compaction (soft, frictionless, strong gravity)
    g = 9.81 * float(compaction_gravity)
    soft = dict(
        mortar=dataclasses.replace(
            mortar_mat.with_friction(0.0), youngs_modulus=mortar_mat.youngs_modulus * compaction_stiffness
        ),
        aggregate=dataclasses.replace(
            agg_mat.with_friction(0.0), youngs_modulus=agg_mat.youngs_modulus * compaction_stiffness
        ),
    )
    outer.set_postfix_str("compaction")
    steps_total = 0
    rounds = 0
    bar = tqdm(
        total=max_compaction_steps * max_rounds, desc="compaction steps", disable=not progress, leave=False
    )
    top_mortar = 0.0
    while True:
        rounds += 1
        b, m_id, a_id, cids, sids, tids = _make_builder(
            bodies, templates, soft["mortar"], soft["aggregate"], (0, 0, -g)
        )
        _container_walls(b, container, _rigid_material(b, soft["mortar"]))
        model = b.finalize(dev)
        state = model.state()
        steps, _ = _settle(
            model, state, g, H, max_compaction_steps, compaction_damping, settle_tolerance, bar,
            deterministic=deterministic,
        )  # fmt: skip
        steps_total += steps
        _read_back(bodies, model, state, b, cids, sids, tids, agg_mat.density)
        sphere_top, clump_top = _tops(bodies, templates, b, tids, agg_mat.density)
        is_mortar = np.asarray(bodies.sphere_phase) == Phase.MORTAR
        top_mortar = float(sphere_top[is_mortar].max()) if np.any(is_mortar) else 0.0
        if top_mortar >= H or rounds >= max_rounds:
            break
        # top up: another lattice above the current surface
        missing = (H - top_mortar) * area * mortar_packing / v_m * mortar_surplus + 1
        zt = top_mortar + spacing
        extra = _mortar_sites(
            container,
            zt,
            zt + missing * spacing**3 / area * 1.3 + 2 * spacing,
            spacing,
            r_m,
            [],
            [],
            rng,
            jitter,
        )[: int(math.ceil(missing))]
        bodies.sphere_pos.extend(extra)
        bodies.sphere_radius.extend([r_m] * len(extra))
        bodies.sphere_phase.extend([int(Phase.MORTAR)] * len(extra))
    t0 = stage("compaction", t0)

    # ---- trim the mortar spheres whose top is above the press height, then press and relax
    outer.set_postfix_str("trim + relax")
    # Only mortar is trimmed: fine aggregates are part of the gradation (the lid presses them down).
    keep = (sphere_top <= H * (1.0 + press_margin)) | (np.asarray(bodies.sphere_phase) != Phase.MORTAR)
    removed = int(np.count_nonzero(~keep))
    bodies.sphere_pos = [p for p, k in zip(bodies.sphere_pos, keep, strict=True) if k]
    bodies.sphere_radius = [r for r, k in zip(bodies.sphere_radius, keep, strict=True) if k]
    bodies.sphere_phase = [p for p, k in zip(bodies.sphere_phase, keep, strict=True) if k]
    press = _Press(bodies, templates, soft, container, g, H, agg_mat.density, dev, compaction_damping,
                   settle_tolerance, max_compaction_steps, press_speed, bar, deterministic)  # fmt: skip
    press_steps = 0
    target = H
    press_rounds = 0
    lid_z = None
    if press_speed > 0.0:
        # The particles sink into floor and lid by their (soft) contact overlaps: press again lower by what
        # the loaded packing stands above H (at most ``max_press_rounds`` presses in all).
        while press_rounds < max_press_rounds:
            press_rounds += 1
            lid_steps, lid_z, height = press.press(target)
            press_steps += lid_steps
            excess = height - H
            if excess <= height_tolerance:
                break
            target -= excess
    steps_total += press.steps
    bar.close()
    t0 = stage("trim + relax", t0)

    # ---- final model: real materials, no gravity, platens, bonds
    outer.set_postfix_str("final model")
    b, m_id, a_id, cids, sids, tids = _make_builder(bodies, templates, mortar_mat, agg_mat, (0.0, 0.0, 0.0))
    sphere_top, clump_top = _tops(bodies, templates, b, tids, agg_mat.density)
    top = float(max(sphere_top.max(initial=0.0), clump_top.max(initial=0.0)))
    platen_ids = None
    n_platen = 0
    if platens:
        # The platens take the places of floor and lid: the end particles lie on them with the overlaps
        # of the packing (the loading tests make those contacts stress-free, see docs/loading.md).
        make_platens = platens if callable(platens) else add_platens
        platen_ids = make_platens(b, container, 0.0, top if lid_z is None else lid_z, m_id)
    model = b.finalize(dev)
    n_platen = int(np.count_nonzero(model.particle_phase.numpy() == Phase.PLATEN))
    state = model.state()
    t0 = stage("final model", t0)

    phase = model.particle_phase.numpy()
    body = model.particle_body.numpy()
    gap_tol = 0.05 * r_m if bond_gap_tolerance is None else float(bond_gap_tolerance)
    gap_tol = max(gap_tol, bond_model.bond_gap_tolerance)
    touching = find_bond_pairs(model, state, bond_model.bond_gap_tolerance)
    pairs = find_bond_pairs(model, state, gap_tol)
    bond_model = dataclasses.replace(bond_model, bond_gap_tolerance=gap_tol)
    x = state.particle_x.numpy()
    rad = model.particle_radius.numpy()
    plat_pair = (phase[pairs[:, 0]] == Phase.PLATEN) | (phase[pairs[:, 1]] == Phase.PLATEN)
    overlap = rad[pairs[:, 0]] + rad[pairs[:, 1]] - np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    bond_classes = {}
    n_bonds = 0
    if install:
        outer.set_postfix_str("bonds")
        bond_pairs = pairs if platen_bonds else pairs[~plat_pair]
        bonds = install_bonds(model, state, bond_model, seed=int(seed), pairs=bond_pairs)
        bond_classes = bonds.class_counts()
        n_bonds = int(bonds.count)
        t0 = stage("bonds", t0)
    outer.close()

    # ---- summary
    V = container.volume
    vf = {}
    for i, c in enumerate(mix.components):
        if c.kind != "clump":
            continue
        vol = sum(
            templates.tpl[k].union_volume() * s**3
            for k, s, comp in zip(
                bodies.clump_template, bodies.clump_scale, bodies.clump_component, strict=True
            )
            if comp == i
        )
        vf[f"aggregate_{len(vf) + 1}"] = 100.0 * vol / V
    ph = np.asarray(bodies.sphere_phase)
    rr = np.asarray(bodies.sphere_radius)
    vf["fine_aggregate"] = (
        100.0 * float(np.sum(4.0 / 3.0 * math.pi * rr[ph == Phase.FINE_AGGREGATE] ** 3)) / V
    )
    vf["mortar_solid"] = 100.0 * float(np.sum(4.0 / 3.0 * math.pi * rr[ph == Phase.MORTAR] ** 3)) / V
    n_mortar = int(np.count_nonzero(ph == Phase.MORTAR))
    n_fine = int(np.count_nonzero(ph == Phase.FINE_AGGREGATE))
    n_pebbles = int(sum(templates.tpl[k].count for k in bodies.clump_template))
    particles = int(model.particle_count)
    spec = phase != Phase.PLATEN
    # Overlapping pebble pairs inside clumps (rigid: none of them is a contact the engine computes). An
    # overlap's sign does not change with the clump's scale, so it is counted once per template.
    internal_per_template = {
        key: _overlapping_pairs(tpl.centers, tpl.radii) for key, tpl in templates.tpl.items()
    }
    clump_internal = int(sum(internal_per_template[k] for k in bodies.clump_template))
    n_specimen = int(np.count_nonzero(spec))
    n_specimen_contacts = int(np.count_nonzero(~plat_pair))
    xs = x[spec]
    if isinstance(container, Cylinder):
        diameter = 2.0 * float(np.max(np.hypot(xs[:, 0], xs[:, 1]) + rad[spec]))
    else:
        diameter = float(np.max(xs[:, 1] + rad[spec]) - np.min(xs[:, 1] - rad[spec]))
    summary = dict(
        particles=particles,
        clumps=len(bodies.clump_template),
        pebbles=n_pebbles,
        fine_aggregates=n_fine,
        mortar=n_mortar,
        platen_pebbles=n_platen,
        bonds=n_bonds,
        contacts_per_particle=float(len(pairs)) / particles,
        height_mm=1e3 * (float(np.max(xs[:, 2] + rad[spec])) - float(np.min(xs[:, 2] - rad[spec]))),
        diameter_mm=1e3 * diameter,
        volume_fraction_percent=vf,
        max_overlap_mm=1e3 * float(overlap.max(initial=0.0)),
        generation_seconds=time.perf_counter() - t_start,
        device=str(dev),
        seed=int(seed),
        # diagnostics
        deterministic=bool(deterministic),
        target_height_mm=1e3 * H,
        target_diameter_mm=1e3 * (container.diameter if isinstance(container, Cylinder) else container.width),
        contacts=int(len(pairs)),
        bond_gap_tolerance_mm=1e3 * bond_model.bond_gap_tolerance,
        bond_radius_multiplier=bond_model.radius_multiplier,
        touching_contacts_per_particle=float(len(touching)) / particles,
        bonds_per_particle=float(n_bonds) / particles,
        specimen_contacts_per_particle=n_specimen_contacts / max(n_specimen, 1),
        press_steps=press_steps,
        press_rounds=press_rounds,
        platen_distance_mm=1e3 * (top if lid_z is None else lid_z),
        # The paper's 39,208 particles / 150,659 contacts (docs/spec.md §7) match these counts: specimen
        # particles without the platen pebbles, and contacts with the clump-internal pebble pairs (see
        # docs/specimen.md, "How the paper counts").
        specimen_particles=n_specimen,
        clump_internal_contacts=clump_internal,
        contacts_per_particle_with_clump_internal=(n_specimen_contacts + clump_internal) / max(n_specimen, 1),
        specimen_contacts=n_specimen_contacts,
        bond_classes=bond_classes,
        max_overlap_specimen_mm=1e3 * float(overlap[~plat_pair].max(initial=0.0)),
        target_volume_fraction_percent={
            **{
                f"aggregate_{j + 1}": c.volume_percent
                for j, c in enumerate([c for c in mix.components if c.kind == "clump"])
            },
            "fine_aggregate": float(sum(c.volume_percent for c in mix.components if c.kind == "sphere")),
        },
        mortar_removed=removed,
        locator_column_expansion=expansion,
        compaction_steps=steps_total,
        compaction_rounds=rounds,
        stage_seconds=stage_seconds,
        group=group,
        scale=float(scale),
        calibration=None if calibration is None else calibration.name,
    )
    # Bond capacity of cross-sections and solid fraction of slabs along z, the ends (10 % of the height
    # each) against the interior (docs/specimen.md, "Axial profile"); after generation_seconds, which
    # it is not part of.
    profile = None if model.bonds is None else axial_profile(model, state)
    summary["axial_profile"] = None if profile is None else profile.summary(end_depth=0.1 * H)
    del body
    platen_bodies = None
    if platen_ids is not None:
        platen_bodies = (model.body_index(platen_ids[0]), model.body_index(platen_ids[1]))
    extra = {} if profile is None else {"axial_profile": profile}  # the pictures draw it without redoing it
    return SpecimenResult(model, state, summary, container, platen_ids, platen_bodies, extra)


def _overlapping_pairs(centers: np.ndarray, radii: np.ndarray) -> int:
    """Number of pebble pairs of one clump that overlap or touch (gap <= 1e-8 of the pebble size)."""
    d = np.linalg.norm(centers[:, None, :] - centers[None, :, :], axis=2)
    gap = d - (radii[:, None] + radii[None, :])
    return int(np.count_nonzero(np.triu(gap <= 1e-8 * float(radii.max()), 1)))


def _taller(container, factor):
    if isinstance(container, Cylinder):
        return Cylinder(container.diameter, container.height * factor)
    return Prism(container.length, container.width, container.height * factor)


def _diluted(mix: Mix, factor: float) -> Mix:
    return Mix(
        tuple(dataclasses.replace(c, volume_percent=c.volume_percent / factor) for c in mix.components),
        mortar_percent=mix.mortar_percent / factor,
    )


def _inside_shift(container, centres, radii) -> np.ndarray:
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
