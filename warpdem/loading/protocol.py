"""Uniaxial tension and compression protocols (docs/spec.md §7): what is done to a specimen before loading,
and how it is measured while loading.

* Tension: the platens are glued on. With ``platen_glue="spring"`` every platen–specimen pair within
  ``platen_bond_gap`` is bonded with a WALL-class bond ``platen_strength_factor`` times stronger and
  ``platen_stiffness_factor`` times stiffer than a mortar bond (defaults 100 and 10, so it never breaks).
  With ``platen_glue="rigid"`` (its limit) the specimen bodies of those pairs move with their platen as
  kinematic bodies instead, and each platen's reaction is the sum of the forces on it and on the bodies
  glued to it. The platens move apart, 0.25 mm/s each.
* Compression: no platen bonds; the platen pebbles get friction μ_w = 0.15 (pair friction is the
  smaller of the two, docs/spec.md §4.1); the platens move together, 2.5 mm/s each.
* Shear (the mortar short-beam test, :mod:`warpdem.specimen.mortar`): as compression, with the supports
  (one rigid body) as the bottom platen and the loading plate as the top one; the "stress" is the
  mean plate reaction over the two sheared sections, P / (2 b h) (b, h: the beam's width and height), so
  its peak is the cohesion c, and the "strain" is the plates' relative displacement over the height.

Measurement (every ``measure_every`` steps; :class:`PlatenGauge`):

* strain ε = (H − H₀)/H₀ (elongation positive in tension, shortening positive in compression) with H
  the distance between the platen–specimen contact points at the two ends, followed contact by contact
  (:class:`PlatenGauge`); also ``strain_platen`` from the platen displacements alone (it includes the
  platen–specimen contact compliance);
* stress σ = mean of the two platens' axial reactions / A, positive in the sense of the test, with A
  the specimen's cross-section (π · 0.036² m² for the paper's cylinder; a scaled specimen uses its own);
* kinetic energy, the unbalanced-force ratio (mean |net force| on free bodies over the mean force per
  platen contact) and the platen imbalance |F_top + F_bottom| / mean |F| (both → 0 when quasi-static).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import warp as wp

from warpdem.kernels.bonds import BOND_BROKEN
from warpdem.kernels.laws import BODY_KINEMATIC
from warpdem.kernels.measure import (
    fill_measurement_record,
    free_body_force_magnitude,
    platen_bond_contacts,
    platen_pair_contacts,
)

from ..bond_params import ContactClass
from ..bonds import add_bonds, find_bond_pairs
from ..model import Model, Phase, State
from ..validation import ValidationError, require_range
from .measurement import MeasurementRecord, Reading

TESTS = ("tension", "compression", "shear")
#: How the tension test's platens hold the specimen (LoadingOptions.platen_glue).
PLATEN_GLUES = ("spring", "rigid")
#: Platen speeds of the paper [m/s], each platen (docs/spec.md §7). The short-beam shear test (mortar, see
#: warpdem.specimen.mortar) has no speed in the paper: **[choice]** the compression test's.
DEFAULT_PLATEN_SPEED = {"tension": 2.5e-4, "compression": 2.5e-3, "shear": 2.5e-3}
#: Strain caps that stop a run whose peak never shows (well beyond the paper's 3 x peak strain).
DEFAULT_MAX_STRAIN = {"tension": 5.0e-3, "compression": 2.0e-2, "shear": 2.0e-2}
#: Strain between measurements when LoadingOptions.measure_every is automatic (see there).
DEFAULT_MEASURE_STRAIN = {"tension": 5.0e-8, "compression": 5.0e-7, "shear": 5.0e-7}
#: The automatic interval never measures more often than this (steps); the interval of docs/results' runs.
MIN_MEASURE_EVERY = 200

#: The automatic timestep rule of a loading test (SolverOptions.timestep; :func:`loading_solver_options`):
#: the frequency rule at safety 0.5. Measured against the conservative per-body bound on four full-scale
#: CA specimens at the paper's rate, each specimen run with both (H100, 2026-12-22; docs/accuracy-vs-
#: cost.md): compression peak -0.94 +- 0.31 %, peak strain +0.3 +- 3.6 %, crack propagation ratio +1.4
#: +- 2.1 % in 2.5x fewer steps; tension (with rigid glue) peak -0.7 +- 0.7 % in 6.4x fewer steps. The
#: generic Solver keeps the conservative bound as its default: it is safe for any scene, and the
#: frequency rule was measured on bonded specimens.
LOADING_TIMESTEP = "frequency"
#: The glue of the tension test when none is given (:func:`default_platen_glue`; measured with the
#: frequency step above: the crack in the same tenth of the height on every seed).
DEFAULT_PLATEN_GLUE = "rigid"
#: Mass factor of the spring glue's platen-bonded bodies in the mortar tension test (their 10x stiffer
#: bonds set Δt; with the factor it is 2.6-2.7x larger; on the concrete cylinder the peak moved -0.7 % at
#: x 40, at scale 0.4 -0.8 % at x 40 and +1.0 % at x 10): the basis of the mortar calibrations.
SPRING_GLUE_LAYER_MASS_SCALE = 10.0

#: The fast settings (``warpdem run --fast``; ``LoadingOptions(test=t, **FAST_SETTING[t])``), one per test,
#: each chosen to keep the peak stress within the speed issue's 2 % (docs/accuracy-vs-cost.md):
#:
#: * compression: platen speed x 2. From the full CA test with the calibrated bonds: 24.29 MPa at x 1
#:   (H100), 25.78 at x 10 and 26.66 at x 40 (CPU). The error fits 6.1 % per decade of rate: +1.8 % at
#:   x 2 (+0.7 % if it grows linearly between x 1 and x 10 instead).
#: * tension: nothing beyond the defaults. Rigid glue with the frequency step takes about 0.68 million
#:   steps at the paper's rate, fewer than the spring glue's fast setting (platen-bonded bodies 10x
#:   heavier) took at the conservative step (1.69 million, H100, 2026-12-14).
#:
#: Density scaling by M costs like a rate factor sqrt(M) and is not used on top.
FAST_SETTING = {
    "compression": {"rate_factor": 2.0},
    "tension": {},
}


def default_platen_glue(test: str, platen_layer_mass_scale: float = 1.0) -> str:
    """The glue of a test when none is given: :data:`DEFAULT_PLATEN_GLUE` in tension, unless a
    ``platen_layer_mass_scale`` other than 1 asks for the spring glue's layer; ``"spring"`` (unused)
    for the other tests."""
    if test != "tension" or platen_layer_mass_scale != 1.0:
        return "spring"
    return DEFAULT_PLATEN_GLUE


def loading_solver_options(**fields):
    """The :class:`~warpdem.solver.SolverOptions` of a loading test: ``fields`` over the loading tests'
    timestep rule :data:`LOADING_TIMESTEP` (a ``timestep`` in ``fields`` wins)."""
    from ..solver.options import SolverOptions

    fields.setdefault("timestep", LOADING_TIMESTEP)
    return SolverOptions(**fields)


@dataclasses.dataclass(frozen=True)
class LoadingOptions:
    """Options of a uniaxial test (SI units).

    Attributes:
        test: ``"tension"``, ``"compression"`` or ``"shear"`` (the mortar short-beam test).
        platen_speed: speed of each platen [m/s]; ``None``: the paper's (0.25 mm/s tension, 2.5 mm/s
            compression).
        rate_factor: multiplies the platen speed (quick runs), > 0.
        platen_friction: friction coefficient of the platen pebbles (compression), >= 0.
        platen_strength_factor, platen_stiffness_factor: platen bonds (tension, spring glue) against mortar
            bonds.
        platen_glue: tension only: ``"spring"``, the glue as platen bonds (above), or ``"rigid"``, its limit:
            the specimen bodies within ``platen_bond_gap`` of a platen move with it (kinematic), so no
            stiff glue bond sets the timestep (issue 19 §3: with the frequency timestep a mortar sphere
            glued to a platen sets omega_max, 2.7x the compression test's; docs/accuracy-vs-cost.md
            compares the two). ``None``: :func:`default_platen_glue` (rigid, or spring when
            ``platen_layer_mass_scale`` is given, since only spring glue has a layer to make heavier).
        platen_bond_gap: platen–specimen pairs within this gap [m] are bonded (tension). Default 0.665 mm,
            a quarter of a mortar diameter: the rough end face of a packed specimen touches a flat platen
            at few points (Φ30 mm test specimen: 7 particles within 0.0665 mm of the top platen, 74
            within 0.665 mm), and a real tension test glues the platens on, the glue filling that
            roughness. ``None``: the specimen's own bond gap tolerance.
        stop_strain_factor: stop at this multiple of the peak strain (peak recognised once the stress has
            fallen below ``peak_drop`` x its maximum, and only a maximum above ``peak_floor_fraction`` x
            the mortar bond tensile strength counts: seating noise at the start is not a peak).
        max_strain: stop at this strain whatever happens; ``None``: 5e-3 tension, 2e-2 compression.
        max_steps: stop after this many loading steps; ``None``: no limit.
        measure_every: steps between measurements, a multiple of the solver's ``steps_per_block``;
            ``None``: from ``measure_strain`` (below) at the first timestep, rounded up to whole blocks
            and at least ``MIN_MEASURE_EVERY`` steps, then kept for the whole run (resumes included).
        measure_strain: strain between measurements when ``measure_every`` is ``None``; ``None``: 5e-8
            tension, 5e-7 compression, about 1/1250 and 1/2000 of the CA peak strains. A measurement
            costs 1.4-2 ms on an H100 (platen contacts, crack drain, sums): at the paper's rate every 200
            steps made it 12 % of a tension run, and sampling 9,000 points before the peak adds nothing to
            it. Measuring never changes the trajectory (blocks end at the same steps), only the sampling.
        max_measure_strain: the most strain between two measurements (the quasi-static guard's bound,
            warpdem.loading.run.MAX_MEASURE_STRAIN); ``None``: the bound of the test, 1/20 of the CA
            concrete's peak strain. A specimen with another peak strain (the mortar tests) sets its own.
        initial_velocity_field: start every free body with the axial velocity of uniform straining
            between the platens, v_z = v (2 (z - z_bottom) / (z_top - z_bottom) - 1) in the sense of the
            test, instead of at rest **[choice]**. Platens that jump from rest to their speed send a
            stress wave of about ρ c v through the specimen: at 40 x the paper's tension rate that wave
            (0.3 MPa) passed the peak floor and a Φ43 mm specimen stopped at a "peak" strain of 1e-6.
            Local damping does not remove the ringing (it acts on sign changes of velocity).
        mass_scale: uniform density scaling of every body (mass and inertia x this), >= 1. The usual
            quasi-static DEM device: the automatic Δt grows with sqrt(mass_scale), so a test takes
            1/sqrt(mass_scale) of the steps, while inertia effects grow; the unbalanced-force ratio of the
            series tells whether the run stayed quasi-static (docs/accuracy-vs-cost.md).
        platen_layer_mass_scale: tension only: mass and inertia x this (>= 1) for the free bodies bonded
            to a platen, on top of ``mass_scale`` **[choice, off by default]**. Their bonds are
            ``platen_stiffness_factor`` times stiffer than the specimen's, so these few thousand bodies
            set the automatic Δt: measured 2.96x below the rest of the specimen (CA, scale 0.4). A scale
            equal to the stiffness factor (10) restores their frequency; they move with the platen
            anyway, so their inertia hardly matters at quasi-static rates (docs/accuracy-vs-cost.md
            gives the measured effect).
        ignore_escaped: particles thrown off the specimen stop interacting once they are wholly more than
            :data:`ESCAPE_MARGIN_RADII` largest particle radii outside its starting envelope and move
            away from its axis (:func:`escape_radius`, SolverOptions.escape_radius) **[choice]**. Out
            there they can meet only other thrown-off particles, so the test does not see them. A loose
            mortar sphere flying off at a few m/s otherwise forces a neighbour rebuild every ~150 steps,
            to the end of a compression test (docs/performance.md).
    """

    test: str = "compression"
    platen_speed: float | None = None
    rate_factor: float = 1.0
    platen_friction: float = 0.15
    platen_strength_factor: float = 100.0
    platen_stiffness_factor: float = 10.0
    platen_bond_gap: float | None = 0.665e-3
    platen_glue: str | None = None
    stop_strain_factor: float = 3.0
    peak_drop: float = 0.9
    peak_floor_fraction: float = 0.1
    max_strain: float | None = None
    max_steps: int | None = None
    measure_every: int | None = None
    measure_strain: float | None = None
    max_measure_strain: float | None = None
    initial_velocity_field: bool = True
    mass_scale: float = 1.0
    platen_layer_mass_scale: float = 1.0
    ignore_escaped: bool = True

    def __post_init__(self):
        if self.test not in TESTS:
            raise ValidationError(f"test = {self.test!r}; allowed: {', '.join(TESTS)}")
        if self.platen_speed is not None:
            require_range("platen_speed [m/s]", self.platen_speed, 0.0, low_inclusive=False)
        require_range("rate_factor", self.rate_factor, 0.0, low_inclusive=False)
        require_range("platen_friction", self.platen_friction, 0.0)
        require_range("platen_strength_factor", self.platen_strength_factor, 0.0, low_inclusive=False)
        require_range("platen_stiffness_factor", self.platen_stiffness_factor, 0.0, low_inclusive=False)
        if self.platen_bond_gap is not None:
            require_range("platen_bond_gap [m]", self.platen_bond_gap, 0.0)
        if self.platen_glue is None:  # resolved here, so that a run's saved options name the glue
            glue = default_platen_glue(self.test, self.platen_layer_mass_scale)
            object.__setattr__(self, "platen_glue", glue)
        if self.platen_glue not in PLATEN_GLUES:
            raise ValidationError(f"platen_glue = {self.platen_glue!r}; allowed: {', '.join(PLATEN_GLUES)}")
        if self.platen_glue != "spring" and self.test != "tension":
            raise ValidationError(
                f"platen_glue = {self.platen_glue!r} applies to tension (glued platens) only; allowed for "
                f"{self.test}: 'spring' (unused)"
            )
        require_range("stop_strain_factor", self.stop_strain_factor, 1.0, low_inclusive=False)
        require_range("peak_drop", self.peak_drop, 0.0, 1.0, low_inclusive=False, high_inclusive=False)
        require_range("peak_floor_fraction", self.peak_floor_fraction, 0.0)
        if self.max_strain is not None:
            require_range("max_strain", self.max_strain, 0.0, low_inclusive=False)
        if self.max_steps is not None:
            require_range("max_steps", self.max_steps, 1)
        if self.measure_every is not None:
            require_range("measure_every", self.measure_every, 1)
        if self.measure_strain is not None:
            require_range("measure_strain", self.measure_strain, 0.0, low_inclusive=False)
        if self.max_measure_strain is not None:
            require_range("max_measure_strain", self.max_measure_strain, 0.0, low_inclusive=False)
        require_range("mass_scale", self.mass_scale, 1.0)
        require_range("platen_layer_mass_scale", self.platen_layer_mass_scale, 1.0)
        if self.test != "tension" and self.platen_layer_mass_scale != 1.0:
            raise ValidationError(
                f"platen_layer_mass_scale = {self.platen_layer_mass_scale:g} applies to tension (bonded "
                "platens) only; allowed for compression: 1"
            )
        if self.platen_glue == "rigid" and self.platen_layer_mass_scale != 1.0:
            raise ValidationError(
                f"platen_layer_mass_scale = {self.platen_layer_mass_scale:g} needs platen_glue = 'spring' "
                "(with rigid glue the layer moves with the platens); allowed with 'rigid': 1"
            )

    @property
    def speed(self) -> float:
        """Speed of each platen [m/s], rate factor included."""
        base = DEFAULT_PLATEN_SPEED[self.test] if self.platen_speed is None else self.platen_speed
        return base * self.rate_factor

    @property
    def strain_per_measurement(self) -> float:
        """Strain between measurements when ``measure_every`` is automatic."""
        return DEFAULT_MEASURE_STRAIN[self.test] if self.measure_strain is None else self.measure_strain

    @property
    def strain_cap(self) -> float:
        return DEFAULT_MAX_STRAIN[self.test] if self.max_strain is None else self.max_strain


def platen_bodies(model: Model, state: State) -> tuple[int, int]:
    """(bottom, top) stored body indices of the two platens: the kinematic bodies of PLATEN particles."""
    phase = model.particle_phase.numpy()
    bodies = np.unique(model.particle_body.numpy()[phase == Phase.PLATEN])
    if len(bodies) != 2:
        raise ValidationError(
            f"specimen: {len(bodies)} platen bodies found; allowed: exactly 2 (a specimen from "
            "warpdem specimen / build_specimen has them)"
        )
    flags = model.body_flags.numpy()[bodies]
    if np.any((flags & int(BODY_KINEMATIC)) == 0):
        raise ValidationError("specimen: the platens must be kinematic bodies")
    z = state.body_q.numpy()[bodies][:, 2]
    order = np.argsort(z)
    return int(bodies[order[0]]), int(bodies[order[1]])


def cross_section(model: Model, state: State) -> float:
    """Cross-section [m^2] of the specimen (non-platen particles) about its vertical axis: the smaller of
    π r_max² (r_max: outermost particle surface from the centre line) and the bounding rectangle, which
    picks the disc for a cylinder and the rectangle for a prism."""
    phase = model.particle_phase.numpy()
    x = state.particle_x.numpy()[phase != Phase.PLATEN]
    r = model.particle_radius.numpy()[phase != Phase.PLATEN]
    lo = (x[:, :2] - r[:, None]).min(axis=0)
    hi = (x[:, :2] + r[:, None]).max(axis=0)
    centre = 0.5 * (lo + hi)
    r_max = float(np.max(np.hypot(x[:, 0] - centre[0], x[:, 1] - centre[1]) + r))
    return float(min(math.pi * r_max**2, np.prod(hi - lo)))


def sheared_sections(model: Model, state: State) -> float:
    """Area [m^2] of the two sheared sections of the short-beam shear test: 2 x width (y extent) x height
    (z extent) of the specimen (non-platen particles)."""
    phase = model.particle_phase.numpy()
    x = state.particle_x.numpy()[phase != Phase.PLATEN]
    r = model.particle_radius.numpy()[phase != Phase.PLATEN]
    extent = (x[:, 1:] + r[:, None]).max(axis=0) - (x[:, 1:] - r[:, None]).min(axis=0)
    return float(2.0 * extent[0] * extent[1])


def _platen_pairs(model: Model, state: State, gap: float) -> np.ndarray:
    """(k, 2) platen–specimen particle pairs whose gap is <= ``gap`` [m]."""
    phase = model.particle_phase.numpy()
    pairs = find_bond_pairs(model, state, gap)
    return pairs[(phase[pairs[:, 0]] == Phase.PLATEN) != (phase[pairs[:, 1]] == Phase.PLATEN)]


def _glue_pairs(model: Model, state: State, gap: float | None) -> np.ndarray:
    """The platen–specimen pairs that tension glues (LoadingOptions.platen_bond_gap ``gap`` [m]; None:
    the bond model's own tolerance), refused if there are none."""
    gap = model.bonds.bond_model.bond_gap_tolerance if gap is None else gap
    pairs = _platen_pairs(model, state, max(gap, 1e-12))
    if len(pairs) == 0:
        raise ValidationError(
            f"tension: no platen-specimen pair within platen_bond_gap = {gap:g} m; allowed: a gap that "
            "reaches the specimen's end particles"
        )
    return pairs


def prepare_specimen(model: Model, state: State, options: LoadingOptions) -> dict:
    """Make a built specimen ready for ``options.test``: platen bonds (tension) or platen friction
    (compression), platen velocities. Returns facts for the record: platen bodies, cross-section [m^2],
    platen bonds added.

    Call once, before loading starts (a Solver made earlier follows the changes, see
    warpdem/solver/lifecycle.py, but LoadingRun makes its own).
    """
    bottom, top = platen_bodies(model, state)
    if model.bonds is None:
        raise ValidationError("specimen: it has no bonds (build it with install=True)")
    classes = model.bonds.contact_class.numpy()
    wall_bonds = int(np.count_nonzero(classes == int(ContactClass.WALL)))
    added = 0
    platen_contacts = 0
    glued = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    phase = model.particle_phase.numpy()
    if options.test == "tension" and options.platen_glue == "rigid":
        glued = glue_rigidly(model, state, _glue_pairs(model, state, options.platen_bond_gap), bottom, top)
    elif options.test == "tension":
        bm = dataclasses.replace(
            model.bonds.bond_model,
            wall_strength_factor=options.platen_strength_factor,
            wall_stiffness_factor=options.platen_stiffness_factor,
        )
        model.set_bonds(dataclasses.replace(model.bonds, bond_model=bm))
        pairs = _glue_pairs(model, state, options.platen_bond_gap)
        before = model.bonds.count
        add_bonds(model, state, pairs, seed=model.bonds.seed + 1)
        added = model.bonds.count - before
        wall_bonds += added
    else:
        if wall_bonds:
            raise ValidationError(
                f"compression: the specimen has {wall_bonds} platen bonds; allowed: none (build it with "
                "platen_bonds=False)"
            )
        friction = model.particle_friction.numpy().copy()  # a live view on the CPU: change via assign
        friction[phase == Phase.PLATEN] = options.platen_friction
        model.assign("particle_friction", friction)
        # The end particles lie on the platens with the overlaps the soft compaction left against floor
        # and lid (up to a few tenths of a millimetre): with the real moduli that is a kilonewton push per
        # contact. Each touching platen pair becomes a bond that is failed from the start: a frictional
        # linear contact (no tension, no crack event) that pushes only beyond its installed overlap
        # (BondModel.broken_contact_reference), like every failed bond.
        pairs = _platen_pairs(model, state, model.bonds.bond_model.bond_gap_tolerance)
        if len(pairs):
            before = model.bonds.count
            add_bonds(model, state, pairs, seed=model.bonds.seed + 1)
            classes = model.bonds.contact_class.numpy()
            status = state.bond_status.numpy()
            status[classes == int(ContactClass.WALL)] = int(BOND_BROKEN)
            state.bond_status.assign(status)
            platen_contacts = model.bonds.count - before
    area = cross_section(model, state)
    if options.test == "shear":
        area = sheared_sections(model, state)
    if options.mass_scale != 1.0:
        scale_masses(model, state, options.mass_scale)
    layer = np.zeros(0, dtype=np.int64)
    if options.test == "tension" and options.platen_layer_mass_scale != 1.0:
        layer = platen_layer(model, bottom, top)
        scale_masses(model, state, options.platen_layer_mass_scale, bodies=layer)
    sign = 1.0 if options.test == "tension" else -1.0
    v = state.body_v.numpy()
    v[bottom] = (0.0, 0.0, -sign * options.speed)
    v[top] = (0.0, 0.0, sign * options.speed)
    v[glued[0]] = v[bottom]
    v[glued[1]] = v[top]
    # Shear: uniform straining between the plates is not the beam's deformation (its mid-span moves
    # against its ends), so the bodies start at rest.
    if options.initial_velocity_field and options.test != "shear":
        z = state.body_q.numpy()[:, 2]
        z_bottom, z_top = z[bottom], z[top]
        free = (model.body_flags.numpy() & int(BODY_KINEMATIC)) == 0
        v[free, 2] = sign * options.speed * (2.0 * (z[free] - z_bottom) / (z_top - z_bottom) - 1.0)
    state.body_v.assign(v)
    return {
        "platen_bottom": bottom,
        "platen_top": top,
        "area_m2": area,
        "platen_bonds": wall_bonds,
        "platen_bonds_added": added,
        "platen_contacts_preset": platen_contacts,
        "mass_scale": options.mass_scale,
        "platen_layer_mass_scale": options.platen_layer_mass_scale,
        "platen_layer_bodies": int(len(layer)),
        "platen_glue": options.platen_glue if options.test == "tension" else "none",
        "glued_bodies": int(len(glued[0]) + len(glued[1])),
        "escape_radius_m": escape_radius(model, state) if options.ignore_escaped else None,
    }


#: How far outside the specimen's starting envelope a particle must be, wholly, to have escaped, in largest
#: particle radii: one (4 mm in the CA presets), room for the specimen's lateral bulge with the escaped
#: particle still clear of it. Measured: still-bonded particles moved outwards by at most 0.98 mm by 3 x
#: the peak strain (CA seed 0, full scale, compression at x 20, CPU).
ESCAPE_MARGIN_RADII = 1.0


def escape_radius(model: Model, state: State) -> float:
    """The escape radius of a loading test [m] (LoadingOptions.ignore_escaped): the specimen particles'
    largest reach from the z axis now (centre distance plus radius; platens excluded) plus
    :data:`ESCAPE_MARGIN_RADII` largest particle radii. A particle escapes once its centre is farther than
    this plus its own radius (kernels/geometry.py has_escaped)."""
    specimen = model.particle_phase.numpy() != int(Phase.PLATEN)
    x = state.particle_x.numpy()[specimen]
    radius = model.particle_radius.numpy()[specimen]
    reach = float(np.max(np.hypot(x[:, 0], x[:, 1]) + radius))
    return reach + ESCAPE_MARGIN_RADII * float(radius.max())


def count_escaped(x: np.ndarray, v: np.ndarray, particle_radius: np.ndarray, radius: float | None) -> int:
    """How many particles (centres ``x`` [m], their bodies' velocities ``v`` [m/s], radii [m]) have escaped
    ``radius`` [m] by the rule of kernels/geometry.py has_escaped, on the host; 0 for ``None``."""
    if radius is None:
        return 0
    reach = float(radius) + particle_radius
    away = x[:, 0] * v[:, 0] + x[:, 1] * v[:, 1] > 0.0
    return int(np.count_nonzero((x[:, 0] ** 2 + x[:, 1] ** 2 > reach**2) & away))


def escaped_particles(model: Model, state: State, radius: float | None) -> int:
    """How many particles of ``state`` have escaped ``radius`` [m] (:func:`count_escaped`)."""
    if radius is None:
        return 0
    v = state.body_v.numpy()[model.particle_body.numpy()]
    return count_escaped(state.particle_x.numpy(), v, model.particle_radius.numpy(), radius)


def glue_rigidly(model: Model, state: State, pairs: np.ndarray, bottom: int, top: int) -> tuple:
    """The rigid limit of glued platens: the free bodies of the specimen particles in ``pairs``
    (platen–specimen particle pairs) become kinematic, at rest and without rotation (the caller gives
    them their platen's velocity). Returns the sorted body indices glued to the bottom and to the top
    platen. A body within reach of both platens is refused (the specimen would be one rigid piece)."""
    body = model.particle_body.numpy()
    phase = model.particle_phase.numpy()
    a, b = body[pairs[:, 0]], body[pairs[:, 1]]
    on_platen_a = phase[pairs[:, 0]] == Phase.PLATEN
    specimen = np.where(on_platen_a, b, a)
    platen = np.where(on_platen_a, a, b)
    groups = (np.unique(specimen[platen == bottom]), np.unique(specimen[platen == top]))
    both = np.intersect1d(*groups)
    if len(both):
        raise ValidationError(f"tension: bodies {both[:5].tolist()} reach both platens (platen_bond_gap)")
    bodies = np.concatenate(groups)
    flags = model.body_flags.numpy().copy()
    flags[bodies] |= int(BODY_KINEMATIC)
    model.assign("body_flags", flags)
    for name in ("body_inv_mass", "body_inv_inertia"):
        values = getattr(model, name).numpy().copy()
        values[bodies] = 0.0
        model.assign(name, values)
    for name in ("body_v", "body_w", "body_momentum"):
        values = getattr(state, name).numpy().copy()
        values[bodies] = 0.0
        getattr(state, name).assign(values)
    return groups


def platen_layer(model: Model, bottom: int, top: int) -> np.ndarray:
    """The free bodies joined to either platen by a bond (sorted body indices)."""
    body = model.particle_body.numpy()
    bi, bj = body[model.bonds.i.numpy()], body[model.bonds.j.numpy()]
    platen = np.isin(bi, (bottom, top)) | np.isin(bj, (bottom, top))
    layer = np.union1d(bi[platen], bj[platen])
    return layer[~np.isin(layer, (bottom, top))]


def scale_masses(model: Model, state: State, factor: float, bodies: np.ndarray | None = None) -> None:
    """Multiply the mass and inertia of ``bodies`` (default: every body) by ``factor`` (density scaling;
    kinematic bodies keep an inverse mass of 0). Clump angular momenta scale with the inertia so that the
    angular velocities stay."""
    require_range("mass scale factor", factor, 0.0, low_inclusive=False)
    rows = slice(None) if bodies is None else np.asarray(bodies, dtype=np.int64)
    powers = {"body_mass": 1, "body_inertia": 1, "body_inv_mass": -1, "body_inv_inertia": -1}
    for name, power in powers.items():
        values = getattr(model, name).numpy().copy()
        values[rows] *= factor**power
        model.assign(name, values)
    momentum = state.body_momentum.numpy().copy()
    momentum[rows] *= factor
    state.body_momentum.assign(momentum)


class PlatenGauge:
    """Device-side measurement of strain, stress and equilibrium at the platens (module docstring).

    Strain follows the platen–specimen contact points: between two measurements, each end moves by the
    mean z displacement of the contact points present at both (matched by particle pair), and
    H = H₀ + Σ(Δz̄_top − Δz̄_bottom), with H₀ the distance between the seated platen faces. Contacts that
    appear or vanish therefore never make H jump (a flat platen on a packed end touches particles at
    heights that differ by a few tenths of a millimetre, so the plain mean over the current contacts jumps
    whenever one comes or goes: measured 2.7e-4 strain on the first step of a compression test). An end
    with no persisting contact does not move.

    With rigid glue (LoadingOptions.platen_glue) every kinematic body besides the two platens is glued to
    the nearer one: each end's reaction is the sum of the forces on its platen and its glued bodies, and
    the strain is the platens' (a rigid glue has no compliance to exclude).
    """

    def __init__(self, model: Model, test: str, bottom: int, top: int, area: float):
        self.model = model
        self.test = test
        self.bottom, self.top = bottom, top
        self.area = float(area)
        slot = np.full(model.body_count, -1, dtype=np.int32)
        slot[bottom], slot[top] = 0, 1
        dev = model.device
        self.platen_slot = wp.array(slot, dtype=wp.int32, device=dev)
        self._force_magnitude = wp.zeros(model.body_count, dtype=wp.float64, device=dev)
        self._force_magnitude_sum = wp.zeros(1, dtype=wp.float64, device=dev)
        self._free_bodies = int(np.count_nonzero((model.body_flags.numpy() & int(BODY_KINEMATIC)) == 0))
        # The platens, then the bodies glued rigidly to them (the other kinematic bodies), nearer end first.
        kinematic = np.flatnonzero(model.body_flags.numpy() & int(BODY_KINEMATIC))
        self._glued_bodies = kinematic[~np.isin(kinematic, (bottom, top))]
        self.glued = len(self._glued_bodies) > 0
        self._group_end = None  # per row: 0 bottom, 1 top (from the positions at the first measurement)
        rows = np.concatenate([[bottom, top], self._glued_bodies]).astype(np.int32)
        self._platen_index = wp.array(rows, dtype=wp.int32, device=dev)
        #: Everything a measurement reads, filled on the device and read in one copy (kernels/measure.py).
        self.record = MeasurementRecord(dev, len(rows), model.particle_count)
        #: The last measurement's record values (step, time, dt, bond counts, ...); None before the first.
        self.reading: Reading | None = None
        offsets = model.particle_offset.numpy()
        radius = model.particle_radius.numpy()
        body = model.particle_body.numpy()
        # Platen faces relative to the platen body centres (the pebble surfaces facing the specimen).
        self.face_offset = (
            float(np.max(offsets[body == bottom][:, 2] + radius[body == bottom])),
            float(np.min(offsets[body == top][:, 2] - radius[body == top])),
        )
        self.h0 = None
        self.h0_platen = None
        self.end_shift = [0.0, 0.0]
        self.previous = [(np.zeros(0, np.int64), np.zeros(0)), (np.zeros(0, np.int64), np.zeros(0))]

    def state_dict(self) -> dict:
        """What a resumed gauge needs (numpy arrays and floats)."""
        out = {"h0": self.h0, "h0_platen": self.h0_platen, "end_shift": np.asarray(self.end_shift)}
        for k, (keys, z) in enumerate(self.previous):
            out[f"keys_{k}"], out[f"z_{k}"] = keys, z
        return out

    def load_state_dict(self, values: dict) -> None:
        h0, h0_platen = float(values["h0"]), float(values["h0_platen"])
        # Saved before the first measurement: NaN stands for "not yet measured".
        self.h0 = None if math.isnan(h0) else h0
        self.h0_platen = None if math.isnan(h0_platen) else h0_platen
        self.end_shift = [float(v) for v in values["end_shift"]]
        self.previous = [(np.asarray(values[f"keys_{k}"]), np.asarray(values[f"z_{k}"])) for k in (0, 1)]

    def _launch(self, solver, state: State) -> None:
        """Fill the measurement record on the device (no read): the platen–specimen contact rows, the
        gauge bodies' rows, the force-magnitude, kinetic-energy and bond-count sums, the clock."""
        capacity = state.pair_capacity
        bonds = self.model.bonds.count if self.model.bonds is not None else 0
        record, dev = self.record, self.model.device
        record.fit(capacity + bonds)
        record.row_count.zero_()
        bound = solver.bindings(state)
        contact_args = [bound.particles, self.platen_slot, record.row_count, record.rows_start, record.array]
        wp.launch(platen_pair_contacts, capacity, [bound.pairs, *contact_args], device=dev)
        if bonds:
            wp.launch(platen_bond_contacts, bonds, [bound.bonds, *contact_args], device=dev)
        wp.launch(
            free_body_force_magnitude,
            self.model.body_count,
            [state.body_force, self.model.body_flags, int(BODY_KINEMATIC), self._force_magnitude],
            device=dev,
        )
        with wp.ScopedDevice(dev):  # the reduction runs on the current device
            wp.utils.array_sum(self._force_magnitude, out=self._force_magnitude_sum)
        kinetic, bond_counts = solver.device_sums(state)
        wp.launch(
            fill_measurement_record,
            self._platen_index.shape[0],
            [
                self._platen_index, state.body_q, state.body_force, state.clock_step, state.clock_time,
                state.dt, kinetic, bond_counts, self._force_magnitude_sum, record.row_count, record.array,
            ],
            device=dev,
        )  # fmt: skip

    @staticmethod
    def _contacts(reading: Reading) -> list:
        """[(keys sorted, z)] of the platen–specimen contacts at each end now."""
        out = []
        for k in (0, 1):
            sel = reading.contact_end == k
            # A pair is reported once (bonded pairs by the bond kernel); unique keys guard the matching.
            keys, first = np.unique(reading.contact_key[sel], return_index=True)
            out.append((keys, reading.contact_z[sel][first]))
        return out

    def measure(self, solver, state: State) -> dict:
        """One row of the measurement series (floats; see the module docstring), from one device read (the
        measurement record, kept in ``self.reading``)."""
        self._launch(solver, state)
        reading = self.reading = self.record.read()
        contacts = self._contacts(reading)
        # The platens' rows (and their glued bodies') only, positions and force sums, not every body's.
        body_z, force_z = reading.body_z, reading.body_force_z
        if self._group_end is None:
            nearer_top = np.abs(body_z[2:] - body_z[1]) < np.abs(body_z[2:] - body_z[0])
            self._group_end = np.concatenate([[0, 1], nearer_top]).astype(int)
        faces = (body_z[0] + self.face_offset[0], body_z[1] + self.face_offset[1])
        height_platen = float(faces[1] - faces[0])
        if self.h0 is None:
            self.h0, self.h0_platen = height_platen, height_platen
        for k in (0, 1):
            keys, z = contacts[k]
            old_keys, old_z = self.previous[k]
            _, now_idx, old_idx = np.intersect1d(keys, old_keys, return_indices=True)
            if len(now_idx):
                self.end_shift[k] += float(np.mean(z[now_idx] - old_z[old_idx]))
            self.previous[k] = contacts[k]
        height = self.h0 + self.end_shift[1] - self.end_shift[0]
        if self.glued:
            height = height_platen
        sign = 1.0 if self.test == "tension" else -1.0
        # in a fixed order (the host's), so that the sums do not depend on the device
        f_bottom = float(np.sum(force_z[self._group_end == 0]))
        f_top = float(np.sum(force_z[self._group_end == 1]))
        # Tension: the specimen pulls the top platen down (F_top < 0) and the bottom one up.
        stress_top, stress_bottom = -sign * f_top / self.area, sign * f_bottom / self.area
        mean_unbalanced = reading.force_magnitude / max(self._free_bodies, 1)
        mean_reaction = 0.5 * (abs(f_top) + abs(f_bottom))
        n_contacts = len(contacts[0][0]) + len(contacts[1][0])
        per_contact = mean_reaction / max(0.5 * n_contacts, 1.0)
        return {
            "step": float(reading.step),
            "time": reading.time,
            "strain": sign * (height - self.h0) / self.h0,
            "strain_platen": sign * (height_platen - self.h0_platen) / self.h0_platen,
            "stress": 0.5 * (stress_top + stress_bottom),
            "stress_top": stress_top,
            "stress_bottom": stress_bottom,
            "kinetic_energy": reading.kinetic,
            "unbalanced_force_ratio": mean_unbalanced / per_contact if per_contact > 0 else math.nan,
            "platen_imbalance": abs(f_top + f_bottom) / mean_reaction if mean_reaction > 0 else math.nan,
            "contacts_bottom": float(len(contacts[0][0])),
            "contacts_top": float(len(contacts[1][0])),
        }
