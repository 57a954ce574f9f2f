"""One model lifecycle: a model changed after its Solver was made (Model.assign, Model.set_bonds) is
honoured by that Solver, checked against closed forms; direct field changes and unknown arrays are
refused with one-line errors."""

import dataclasses
import math

import numpy as np
import pytest

from warpdem.bond_params import BOND_CA
from warpdem.bonds import add_bonds, install_bonds
from warpdem.builder import ModelBuilder
from warpdem.loading.protocol import scale_masses
from warpdem.materials import Material
from warpdem.solver import Solver
from warpdem.validation import ValidationError

MAT = Material("test", density=2200.0, youngs_modulus=20.4e9, poisson_ratio=0.2, friction=0.5)
R = 1.0e-3  # m
G = 9.81  # m/s^2
#: a bond that never fails, without random variation (stress far below these strengths)
ELASTIC = dataclasses.replace(
    BOND_CA, tensile_strength=1e15, compressive_strength=1e15, cohesion=1e15, strength_cv=0.0, modulus_cv=0.0
)


def _sphere_on_floor(device, overlap_in_weights: float, velocity=(0.0, 0.0, 0.0)):
    """A sphere on a floor plane (z = 0) under gravity, its overlap ``overlap_in_weights`` x m g / k_n.
    Returns model, state, k_n [N/m] of the contact, m [kg]."""
    mass = MAT.density * 4.0 / 3.0 * math.pi * R**3
    k_particle = 4.0 * MAT.youngs_modulus * R
    kn = 0.5 * k_particle  # the floor is of the sphere's material: two like entities in series
    builder = ModelBuilder(gravity=(0.0, 0.0, -G))
    m = builder.add_material(MAT)
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), m)
    builder.add_sphere((0.0, 0.0, R - overlap_in_weights * mass * G / kn), R, m, velocity=velocity)
    model = builder.finalize(device)
    return model, model.state(), kn, mass


def test_direct_field_changes_and_unknown_arrays_are_refused(device):
    model, _, _, _ = _sphere_on_floor(device, 1.0)
    with pytest.raises(AttributeError, match=r"Model.bonds cannot be set .*model.set_bonds"):
        model.bonds = None
    with pytest.raises(ValidationError, match="array 'particle_radius' cannot change.*allowed: body_mass"):
        model.assign("particle_radius", np.ones(1))
    with pytest.raises(ValidationError, match=r"shape \(2,\); allowed: \(1,\)"):
        model.assign("particle_friction", np.ones(2))
    with pytest.raises(ValidationError, match="model part 'mass' is unknown; allowed: bonds, masses"):
        model.changed("mass")
    with pytest.raises(ValidationError, match=r"entry 0 \(flat\) is .*nan.*; allowed: finite numbers"):
        model.assign("particle_friction", [float("nan")])
    revision = model.revision
    model.assign("particle_friction", [0.3])
    assert model.revision == revision + 1 and model.changes_since(revision) == {"friction"}


def test_a_friction_change_sets_the_deceleration_of_a_sliding_sphere(device):
    """A sphere sliding on the floor decelerates at mu g while it slips (Coulomb: the shear force is mu
    m g; the spin it picks up does not slow the centre). Friction changed from 0.5 to 0.2 after the
    Solver was made: the next window decelerates at 0.2 g."""
    model, state, _, _ = _sphere_on_floor(device, 1.0, velocity=(0.1, 0.0, 0.0))
    dt, steps = 1.0e-7, 500
    # slip lasts 2 v0 / (7 mu g) = 58 ms at mu = 0.5, far beyond the 0.1 ms run
    solver = Solver(model, dt=dt, damping=0.0)
    decelerations = []
    for mu in (0.5, 0.2):
        model.assign("particle_friction", [mu])
        v0 = float(state.body_v.numpy()[0, 0])
        solver.advance(state, steps)
        decelerations.append((v0 - float(state.body_v.numpy()[0, 0])) / (steps * dt))
    # Measured within 2e-10 and 1.6e-9 of mu g: the shear force saturates at mu F_n on the first step of
    # each window, and F_n = m g to rounding (the sphere starts in equilibrium). A stale friction is off
    # by 150 %.
    assert decelerations[0] == pytest.approx(0.5 * G, rel=1e-6)
    assert decelerations[1] == pytest.approx(0.2 * G, rel=1e-6)


def test_a_wall_set_moving_after_the_solver_was_made_moves(device):
    """A lid at rest when the Solver was made (no moving-wall code compiled) is given a velocity: the
    feature set changes, the Solver makes its parts again, and the lid travels v t."""
    builder = ModelBuilder(gravity=(0.0, 0.0, -G))
    m = builder.add_material(MAT)
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), m)
    lid = builder.add_plane((0.0, 0.0, 0.01), (0.0, 0.0, -1.0), m)
    builder.add_sphere((0.0, 0.0, R), R, m)
    model = builder.finalize(device)
    state = model.state()
    dt, steps, v = 1.0e-7, 200, 0.1
    solver = Solver(model, dt=dt, damping=0.0)
    solver.advance(state, 10)
    assert not solver.features.moving_walls
    velocity = np.zeros((2, 3))
    velocity[lid, 2] = -v
    model.assign("wall_velocity", velocity)
    solver.advance(state, steps)
    assert solver.features.moving_walls
    # 200 additions of v dt = 1e-8 m to 0.01 m: rounding of 1e-18 m each, 2e-16 m in all.
    assert float(state.wall_point.numpy()[lid, 2]) == pytest.approx(0.01 - v * steps * dt, abs=1e-15)


def _half_periods(series: np.ndarray, dt: float) -> np.ndarray:
    """Times [s] between sign changes of ``series`` (one value per step), linearly interpolated."""
    s = np.sign(series)
    k = np.flatnonzero(s[1:] * s[:-1] < 0)
    t = (k + series[k] / (series[k] - series[k + 1])) * dt
    return np.diff(t)


def test_a_mass_change_sets_the_period_of_a_sphere_bouncing_on_its_contact(device):
    """The sphere pressed into the floor oscillates on its contact spring: T = 2 pi sqrt(m / k_n) (the
    leap-frog's own period: omega_d = (2 / dt) asin(omega dt / 2)). Its mass made 4x larger after the
    Solver was made doubles the period; the solver's free mass follows."""
    model, state, kn, mass = _sphere_on_floor(device, 1.5)  # amplitude 0.5 m g / k: always in contact
    dt = 2.0e-8  # 150 steps per period at the original mass
    solver = Solver(model, dt=dt, damping=0.0, steps_per_block=1)
    periods = []
    for scale in (1.0, 4.0):
        if scale != 1.0:
            scale_masses(model, state, scale)
        vz = []

        def record(s, done, vz=vz):
            vz.append(float(s.body_v.numpy()[0, 2]))

        solver.advance(state, 1200, callback=record)
        half = _half_periods(np.asarray(vz[20:]), dt)  # after the first crossings: the new orbit
        periods.append(2.0 * float(np.mean(half)))
        omega = math.sqrt(kn / (scale * mass))
        expected = 2.0 * math.pi / ((2.0 / dt) * math.asin(0.5 * omega * dt))
        # Measured within 5e-8 and 1.3e-9 of the leap-frog period (the crossings are interpolated).
        assert periods[-1] == pytest.approx(expected, rel=1e-6)
        assert solver.total_mass == pytest.approx(scale * mass, rel=1e-12)
    # sqrt(4) = 2; measured 2.00011: the leap-frog's period error (omega dt)^2 / 24 at the lighter mass.
    assert periods[1] / periods[0] == pytest.approx(2.0, rel=3e-4)


def test_a_mass_change_makes_the_automatic_step_follow_at_once(device):
    """The automatic step is safety x sqrt(m / K) for a lone sphere on the floor (translation and
    rotation both scale with sqrt(m)): 4x the mass, 2x the step, re-estimated before the next block
    instead of at the next multiple of steps_per_block."""
    model, state, _, _ = _sphere_on_floor(device, 1.0)
    solver = Solver(model, damping=0.0)
    solver.advance(state, 1)
    dt0 = float(state.dt.numpy()[0])
    scale_masses(model, state, 4.0)
    solver.advance(state, 1)
    # dt is rounded to 20 significant bits (DT_ROUND_BITS): the ratio is 2 within 2^-19.
    assert float(state.dt.numpy()[0]) == pytest.approx(2.0 * dt0, rel=2.0**-19)


def test_bonds_installed_after_the_solver_was_made_hold_the_pair(device):
    """Two touching spheres separating at v: unbonded they fly apart; bonded after the Solver was made
    (its parts are made again, with bonds), the pair oscillates on the bond's axial spring k = k_n A, and
    the largest opening is v / omega with omega = sqrt(k / mu), mu = m / 2 (energy)."""
    builder = ModelBuilder()
    m = builder.add_material(MAT)
    v = 1.0e-3  # m/s: the bond's stress stays far below any strength
    builder.add_sphere((-R, 0.0, 0.0), R, m, velocity=(-0.5 * v, 0.0, 0.0))
    builder.add_sphere((R, 0.0, 0.0), R, m, velocity=(0.5 * v, 0.0, 0.0))
    model = builder.finalize(device)
    state = model.state()
    dt = 1.0e-8
    solver = Solver(model, dt=dt, damping=0.0, steps_per_block=2)
    solver.advance(state, 1)
    bonds = install_bonds(model, state, ELASTIC, pairs=[(0, 1)])
    gap0 = -float(bonds.overlap0.numpy()[0])  # the pair opened by v dt in the first step
    assert solver.bond_counts(state) == {"intact": 1, "residual": 0, "broken": 0}  # followed at once
    area, _, _ = bonds.section()
    k = float(bonds.kn.numpy()[0] * area[0])
    mass = float(model.body_mass.numpy()[0])
    omega = math.sqrt(k / (0.5 * mass))
    openings = []
    steps = int(1.5 * 2.0 * math.pi / omega / dt)  # one and a half periods

    def record(s, done):
        x = s.body_q.numpy()[:, 0]
        openings.append(abs(x[1] - x[0]) - 2.0 * R - gap0)

    solver.advance(state, steps, callback=record)
    assert solver.features.bonds and solver.bond_counts(state)["intact"] == 1
    # Sampled every 2 steps, 1/119 of the 2.4 us period: the peak is missed by at most
    # 1 - cos(pi / 119) = 3.5e-4. Measured 2.3e-5 below v / omega; a free pair would have opened 9x more.
    assert max(openings) == pytest.approx(v / omega, rel=1e-3)


def test_a_state_bonded_for_another_bond_list_is_refused(device):
    """Bond arrays belong to one bond list: a state that kept those of an earlier list (the bonds were
    extended with another state) cannot be stepped, and the error says why."""
    builder = ModelBuilder()
    m = builder.add_material(MAT)
    for k in range(3):
        builder.add_sphere((2.0 * R * k, 0.0, 0.0), R, m)
    model = builder.finalize(device)
    first, second = model.state(), model.state()
    install_bonds(model, first, ELASTIC, pairs=[(0, 1)])
    solver = Solver(model, dt=1.0e-8, damping=0.0)
    solver.advance(second, 1)  # given the bond arrays of the one-bond list
    add_bonds(model, first, [(1, 2)])
    with pytest.raises(ValueError, match="state: its bond arrays hold 1 bonds, the model has 2"):
        solver.advance(second, 1)
    solver.advance(first, 1)


def test_a_body_made_kinematic_after_the_solver_was_made_keeps_its_velocity(device):
    """A sphere falling freely (no floor contact yet) gains g dt per step; made kinematic mid-run (the
    kinematic bit of body_flags and a zero inverse mass: rigid platen glue does this), it moves on at the
    velocity it had, exactly. Only the kinematic bit may change."""
    model, state, _, _ = _sphere_on_floor(device, -100.0)  # 100 weights of gap: it falls freely
    solver = Solver(model)
    solver.advance(state, 200)
    v0 = state.body_v.numpy()[0].copy()
    model.assign("body_flags", model.body_flags.numpy() | 1)
    model.assign("body_inv_mass", np.zeros(1))
    model.assign("body_inv_inertia", np.zeros((1, 3)))
    solver.advance(state, 200)
    np.testing.assert_array_equal(state.body_v.numpy()[0], v0)
    assert v0[2] < 0.0  # it was falling
    with pytest.raises(ValidationError, match="changes a bit other than KINEMATIC"):
        model.assign("body_flags", model.body_flags.numpy() | 2)
