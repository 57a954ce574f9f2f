"""Stability on stiff and extreme cases (issue 6, part 3): the fast cases; bench/stability.py runs the rest.

Each case either steps stably with the automatic timestep (checked against a closed form or an energy
bound) or stops with an error that names the parameter, its value and the allowed range. The scenes are
tiny and reuse a few kernel variants that the rest of the suite compiles as well (bonded spheres or clumps
with kinematic bodies, with and without damping; clumps on a plane), so the file runs in seconds once
Warp's kernel cache is warm.
docs/stability.md lists the cases, what happens and the messages.
"""

import dataclasses
import math

import numpy as np
import pytest

from warpdem import MORTAR_CA, ModelBuilder, Phase, Solver
from warpdem.bond_params import BOND_CA, BondModel
from warpdem.bonds import install_bonds
from warpdem.builder import MIN_CRITICAL_TIMESTEP
from warpdem.materials import AGGREGATE_BASALT, Material
from warpdem.scenes import basalt_dimer_lattice, landing_needle
from warpdem.solver import MOTION_ROUNDING_TOLERANCE, SimulationError
from warpdem.validation import ValidationError

R = 1.33e-3  # m, the paper's mortar sphere radius
GAMMA = 0.08  # the paper's local damping
#: 2 / sqrt(1 + gamma): the leap-frog limit of omega dt with local damping (docs/stability.md derives it).
DAMPED_LIMIT = 2.0 / math.sqrt(1.0 + GAMMA)
#: The paper's platen speed in tension [m/s] (docs/spec.md §7), per platen.
PAPER_TENSION_SPEED = 2.5e-4

#: Bonds that never fail (strengths far beyond any load here), without random variation, so that the
#: bond is the linear spring of the closed forms: k_axial = k̄_n Ā = (E / 2R) π R² for equal spheres.
ELASTIC_BOND = dataclasses.replace(
    BOND_CA,
    tensile_strength=1e15,
    compressive_strength=1e15,
    cohesion=1e15,
    strength_cv=0.0,
    modulus_cv=0.0,
    bond_radius="geometric",  # R̄ = R for equal spheres, whatever the preset's calibration
    radius_multiplier=1.0,
)


def _axial_bond_stiffness(bond: BondModel, radius: float, factor: float = 1.0) -> float:
    """k̄_n Ā [N/m] of a bond between two spheres of ``radius`` [m] (Eq. 20, 26), times a class factor."""
    return factor * bond.youngs_modulus / (2.0 * radius) * math.pi * radius**2


def _sphere_mass(material: Material, radius: float) -> float:
    return material.density * 4.0 / 3.0 * math.pi * radius**3


def _bonded_chain(device, free, bond, platen_speed=0.0, origin=(0.0, 0.0, 0.0), free_velocity=0.0):
    """Kinematic platen sphere - ``free`` mortar spheres - kinematic platen sphere, touching along x and
    bonded (platen bonds are WALL class). The platens move apart at ``platen_speed`` [m/s] each; the free
    spheres start at ``free_velocity`` [m/s] along x. Returns model, state, (left, right) stored indices."""
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    x0 = np.asarray(origin, dtype=float)
    left = builder.add_sphere(
        x0, R, mortar, velocity=(-platen_speed, 0, 0), phase=Phase.PLATEN, kinematic=True
    )
    for k in range(free):
        builder.add_sphere(x0 + (2 * R * (k + 1), 0, 0), R, mortar, velocity=(free_velocity, 0, 0))
    right = builder.add_sphere(
        x0 + (2 * R * (free + 1), 0, 0),
        R,
        mortar,
        velocity=(platen_speed, 0, 0),
        phase=Phase.PLATEN,
        kinematic=True,
    )
    model = builder.finalize(device)
    state = model.state()
    install_bonds(model, state, bond)
    assert model.bonds.count == free + 1  # every neighbour pair, nothing else
    return model, state, (model.body_index(left), model.body_index(right))


# ------------------------------------------------------------------------- stiff platens, fast loading
def leapfrog_chain_window(dt, k_mortar, k_wall, mass, speed, start, steps=300, gamma=GAMMA):
    """The platen-bond chain as a numpy leap-frog with local damping (the kernels' scheme, docs/engine.md):
    the platen reaction minus k_tot 2 v t [N] over steps start..start + steps, every step."""
    k_total = 1.0 / (1.0 / k_mortar + 2.0 / k_wall)
    left, right, u, v = 0.0, 0.0, np.zeros(2), np.zeros(2)  # displacements [m], velocities [m/s]
    out = []
    for n in range(start + steps):
        force = np.array([k_wall * (left - u[0]) + k_mortar * (u[1] - u[0]),
                          k_mortar * (u[0] - u[1]) + k_wall * (right - u[1])])  # fmt: skip
        if n >= start:
            out.append(k_wall * (right - u[1]) - k_total * 2.0 * speed * (n + 1) * dt)
        v = v + (force - gamma * np.abs(force) * np.sign(v)) / mass * dt
        u = u + v * dt
        left, right = left - speed * dt, right + speed * dt
    return np.asarray(out)


def test_platen_bonds_1000x_stiffer_at_100x_the_paper_rate_step_stably_about_the_closed_form(
    device, timestep_rule
):
    """Platen bonds 1000x the specimen's stiffness (wall_stiffness_factor = 1000; the default is 10),
    platens pulled apart at 100x the paper's tension speed. The automatic step resolves the stiff bonds
    (omega_max dt < 2 / sqrt(1 + gamma)) and 3000 steps stay bounded. The platen reaction oscillates about
    the series-spring force k_tot 2 v t with the amplitude k_w v / omega of the free spheres' start from
    rest, which local damping does not remove: their velocity never changes sign, so the damping force
    never opposes the oscillation (docs/stability.md). The same chain stepped at the automatic dt it
    would get with the default factor 10 is caught as unstable: the stiff platen bonds set the step."""
    speed = 100 * PAPER_TENSION_SPEED
    stiff = dataclasses.replace(ELASTIC_BOND, wall_stiffness_factor=1000.0)
    model, state, (left, right) = _bonded_chain(device, 2, stiff, platen_speed=speed)
    solver = Solver(model, timestep=timestep_rule)  # automatic step, damping 0.08
    solver.advance(state, 2700)
    reaction, quasi_static = [], []
    k_mortar = _axial_bond_stiffness(stiff, R)
    k_wall = _axial_bond_stiffness(stiff, R, 1000.0)
    k_total = 1.0 / (1.0 / k_mortar + 2.0 / k_wall)
    for _ in range(300):  # ~11 periods of the fast mode at the conservative step, sampled every step
        solver.advance(state, 1)
        reaction.append(-state.body_force.numpy()[right][0])
        quasi_static.append(k_total * 2.0 * speed * state.time)
    dt = float(state.dt.numpy()[0])
    mass = _sphere_mass(MORTAR_CA, R)
    # Two free masses, each on a platen bond, joined by a mortar bond: moving apart is the fast mode.
    omega_max = math.sqrt((k_wall + 2.0 * k_mortar) / mass)
    assert omega_max * dt < DAMPED_LIMIT
    assert np.all(np.isfinite(state.body_q.numpy()))
    deviation = np.asarray(reaction) - np.asarray(quasi_static)
    amplitude = k_wall * speed / omega_max  # 24 N here, against a quasi-static 33 N
    # Measured at the conservative step (omega dt = 0.34): extremes +1.037 and -0.958 of the amplitude (the
    # damping skews the two half-cycles). 3 % was set there, so it includes that step's own leap-frog
    # error. Leap-frog's amplitude of this mode is k_w v / omega x omega dt / sin(omega_d dt), with
    # sin(omega_d dt / 2) = omega dt / 2 (undamped closed form: +1.5 % at omega dt = 0.34, +6.5 % at the
    # frequency rule's 0.69, where the damped run gives 0.954; docs/stability.md): at larger steps that
    # error is the tolerance.
    omega_d_dt = 2.0 * math.asin(0.5 * omega_max * dt)
    leapfrog_error = omega_max * dt / math.sin(omega_d_dt) - 1.0
    tolerance = max(0.03, leapfrog_error)
    assert 0.5 * (deviation.max() - deviation.min()) == pytest.approx(amplitude, rel=tolerance)
    assert abs(0.5 * (deviation.max() + deviation.min())) < 0.06 * amplitude
    # Sharper: the same chain as a numpy leap-frog with the same local damping gives the kernels' half
    # range to 2e-5 at either rule (0.9960 and 0.9543 of the amplitude; tests/stability_steps.py).
    reference = leapfrog_chain_window(dt, k_mortar, k_wall, mass, speed, 2700)
    assert np.ptp(deviation) == pytest.approx(np.ptp(reference), rel=1e-3)

    soft = dataclasses.replace(ELASTIC_BOND, wall_stiffness_factor=10.0)
    soft_model, soft_state, _ = _bonded_chain(device, 2, soft, platen_speed=speed)
    Solver(soft_model, timestep=timestep_rule).prepare(soft_state)
    dt_soft = float(soft_state.dt.numpy()[0])
    # 3.23 (conservative rule) or 6.72 (frequency rule) > 2.12, so the run below must blow up
    assert omega_max * dt_soft > 1.1 * DAMPED_LIMIT
    model, state, _ = _bonded_chain(device, 2, stiff, platen_speed=speed)
    with pytest.raises(SimulationError, match=r"unstable at step \d+: body \d+"):
        Solver(model, dt=dt_soft).advance(state, 3000)


# ------------------------------------------------------------------- the stability limit with damping
def _bonded_oscillator(device, damping, omega_dt):
    """A free mortar sphere bonded to a fixed kinematic sphere on each side, moving along the bonds at
    0.01 m/s from the unstressed position: one oscillator, stepped at dt = omega_dt / omega."""
    model, state, _ = _bonded_chain(device, 1, ELASTIC_BOND, free_velocity=0.01)
    # Two platen (WALL class) bonds of k̄_n Ā x wall_stiffness_factor: omega^2 = 2 k_w / m.
    k_wall = _axial_bond_stiffness(ELASTIC_BOND, R, ELASTIC_BOND.wall_stiffness_factor)
    omega = math.sqrt(2.0 * k_wall / _sphere_mass(MORTAR_CA, R))
    solver = Solver(model, dt=omega_dt / omega, damping=damping, steps_per_block=50)
    return model, state, solver


def _kinetic_history(solver, state, steps):
    energies = []
    solver.advance(state, steps, callback=lambda s, done: energies.append(solver.kinetic_energy(s)))
    return np.asarray(energies)


def test_local_damping_lowers_the_leapfrog_limit_to_2_over_sqrt_1_plus_gamma(device):
    """Leap-frog is stable for omega dt < 2. With local damping the highest mode sees a stiffness
    k (1 + gamma) (its velocity sign follows its displacement), so the limit is 2 / sqrt(1 + gamma) =
    1.9245 for gamma = 0.08. Checked on a bonded oscillator at +-2 % of that limit, and undamped at the
    same dt (1.963 < 2): stable, its kinetic energy within the leap-frog bound 1 / (1 - (omega dt / 2)^2)."""
    kinetic0 = 0.5 * _sphere_mass(MORTAR_CA, R) * 0.01**2

    _, state, solver = _bonded_oscillator(device, GAMMA, 0.98 * DAMPED_LIMIT)
    energies = _kinetic_history(solver, state, 2000)
    window_peaks = energies.reshape(4, -1).max(axis=1)  # 500-step windows
    assert np.all(np.diff(window_peaks) < 0) and energies[-1] < 1e-3 * kinetic0  # damped, never growing

    _, state, solver = _bonded_oscillator(device, GAMMA, 1.02 * DAMPED_LIMIT)
    with pytest.raises(SimulationError, match="unstable"):
        solver.advance(state, 2000)

    omega_dt = 1.02 * DAMPED_LIMIT
    _, state, solver = _bonded_oscillator(device, 0.0, omega_dt)
    energies = _kinetic_history(solver, state, 2000)
    bound = kinetic0 / (1.0 - (omega_dt / 2) ** 2)
    assert energies.max() <= bound * (1 + 1e-9)
    assert energies[1000 // 50 :].max() <= 1.0001 * energies[: 1000 // 50].max()  # no growth


# --------------------------------------------------------------------------- overlaps > 50 % of radius
def test_bond_and_contact_at_overlaps_beyond_half_the_radius_follow_the_linear_law(device):
    """Two pairs of kinematic spheres driven into each other up to an overlap of 1.2 R: one bonded
    (unbreakable), one a plain contact. The forces stay finite and exactly linear, k̄_n Ā U and
    k_n U with k_n = 4 E R / 2, at every overlap: nothing in the numerics breaks down; the model's own
    validity (a bond fails in compression at U ~ 4e-6 m with the paper's strengths) is the limit."""
    speed = 50.0  # m/s: 5e-7 m (4e-4 R) a step at dt = 1e-8 s
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    ids = []
    for y in (0.0, 10 * R):
        ids.append(builder.add_sphere((0.0, y, 0.0), R, mortar, kinematic=True))
        ids.append(builder.add_sphere((2 * R, y, 0.0), R, mortar, velocity=(-speed, 0, 0), kinematic=True))
    model = builder.finalize(device)
    a, b, c, d = (model.body_index(i) for i in ids)
    state = model.state()
    install_bonds(model, state, ELASTIC_BOND, pairs=[(a, b)])
    solver = Solver(model, dt=1e-8, steps_per_block=10)
    k_bond = _axial_bond_stiffness(ELASTIC_BOND, R)
    k_contact = 0.5 * MORTAR_CA.normal_stiffness(R)
    checked = []
    for target in (0.25, 0.5, 0.6, 0.9, 1.2):
        steps = round(target * R / (speed * 1e-8)) - state.step
        solver.advance(state, steps)
        x = state.body_q.numpy().copy()  # a copy: on the CPU numpy() views the state's memory
        assert 2 * R - (x[b, 0] - x[a, 0]) == pytest.approx(target * R, rel=1e-9)
        # The forces of the last step were computed at the positions before it: one step back.
        x[[b, d], 0] += speed * 1e-8
        force = state.body_force.numpy()
        overlap_bond = 2 * R - (x[b, 0] - x[a, 0])
        overlap_contact = 2 * R - (x[d, 0] - x[c, 0])
        # The force on the fixed sphere pushes it away (-x), exactly the linear law.
        assert -force[a, 0] == pytest.approx(k_bond * overlap_bond, rel=1e-9)
        assert -force[c, 0] == pytest.approx(k_contact * overlap_contact, rel=1e-9)
        assert np.all(np.isfinite(force)) and np.abs(force[:, 1:]).max() <= 1e-9 * k_bond * R
        checked.append(target)
    assert solver.bond_counts(state) == {"intact": 1, "residual": 0, "broken": 0}
    assert checked[-1] > 1.0


# ------------------------------------------------------------------- basalt-stiff bonds, small pebbles
def test_basalt_stiff_bonds_on_small_pebble_clumps_stay_bounded(device, timestep_rule):
    """Two-pebble clumps of the paper's smallest pebbles (0.45 mm radius) on a lattice, every touching
    pebble pair bonded with basalt's modulus (73 GPa, 3.6x the mortar's), random velocities and spins.
    With the automatic step the kinetic energy never exceeds its start (nothing feeds energy in; damping
    takes it out) and decays. The estimate is conservative for clumps (measured with the earlier, looser
    estimate: stable up to 8x the automatic dt; the tightened one leaves less margin, f = 3.45 on the
    bench's larger scene); stepped at 12x it the same scene is caught as unstable."""
    r = 0.45e-3
    basalt_bond = dataclasses.replace(
        ELASTIC_BOND, youngs_modulus=AGGREGATE_BASALT.youngs_modulus, poisson_ratio=0.25
    )

    def scene():
        return basalt_dimer_lattice(device, (2, 3, 3), basalt_bond, anchor="corner", radius=r)

    model, state = scene()
    solver = Solver(model, steps_per_block=100, timestep=timestep_rule)
    solver.prepare(state)
    dt_auto = float(state.dt.numpy()[0])
    kinetic0 = solver.kinetic_energy(state)
    energies = _kinetic_history(solver, state, 2000)
    assert model.bonds.count > 30
    # Leap-frog's half-step kinetic energy can exceed the true energy by 1 / (1 - (omega dt / 2)^2); the
    # automatic step keeps omega_max dt at 0.28 (conservative rule) or 0.96 (frequency rule, half of
    # 2 / sqrt(1 + gamma)) here, so 1.34 x the start bounds it (1.30 at 0.96).
    assert energies.max() <= 1.34 * kinetic0
    assert energies[-1] < 0.5 * kinetic0

    model, state = scene()
    with pytest.raises(SimulationError, match="unstable"):
        Solver(model, dt=12 * dt_auto).advance(state, 2000)


# ------------------------------------------------------------------------- clumps of inertia ratio > 100
def test_needle_clump_with_inertia_ratio_above_100_settles_at_the_closed_form_overlap(device, timestep_rule):
    """A straight 16-pebble basalt needle (principal moments 1 : 192 : 192) lands tilted on one end and
    spinning about its axis at 200 rad/s. The automatic step (its sqrt(I_min / K_r) term, with the full
    lever arm) keeps it stable; it comes to rest lying flat with the mean pebble overlap m g / (16 k),
    k = 2 E r (pebble against a wall of its own material). A centrifuge-like g = 1e4 m/s^2 lets it
    settle within 4000 steps (measured: rel. error 2e-8 at 4000 steps)."""
    r = 0.5e-3
    pebbles = 16
    g = 1.0e4
    model, body = landing_needle(device, pebbles, radius=r, gravity=g)
    i = model.body_index(body)
    moments = model.body_inertia.numpy()[i]
    assert moments.max() / moments.min() > 100
    state = model.state()
    # The needle touches the plane at zero overlap, so nothing is connected at the first estimate: the
    # frequency rule then takes the conservative step (docs/stability.md, "The suite at the frequency step").
    solver = Solver(model, damping=0.7, timestep=timestep_rule)
    solver.advance(state, 4000)
    mass = model.body_mass.numpy()[i]
    static_overlap = mass * g / (pebbles * 0.5 * AGGREGATE_BASALT.normal_stiffness(r))
    z = state.particle_x.numpy()[:, 2]
    assert np.all(np.isfinite(z))
    assert np.ptp(z) < 1e-3 * static_overlap  # lying flat
    assert np.mean(r - z) == pytest.approx(static_overlap, rel=1e-5)


def test_the_frequency_rule_takes_the_conservative_step_while_nothing_is_connected(device):
    """With no stiffness on any free body (the needle above at zero overlap) there is no omega_max: the
    frequency rule's estimate falls back to the conservative step, exactly, instead of raising. Once the
    needle lies on the plane its estimates are frequency steps again, larger than the conservative one
    (measured 21x lying flat, docs/stability.md), and it settles at the closed-form overlap."""
    r, pebbles, g = 0.5e-3, 16, 1.0e4
    model, body = landing_needle(device, pebbles, radius=r, gravity=g)
    state = model.state()
    at_start = state.clone()
    Solver(model, damping=0.7).prepare(at_start)
    solver = Solver(model, damping=0.7, timestep="frequency", frequency_every=100)
    solver.prepare(state)
    assert state.dt.numpy()[0] == at_start.dt.numpy()[0] > 0.0
    assert solver.timestep.fallbacks == 1 and solver.timestep.spectrum.last is None
    solver.advance(state, 4000)
    lying = state.clone()
    lying.dt.zero_()  # a state with a step keeps it: make prepare() estimate one
    Solver(model, damping=0.7).prepare(lying)
    assert state.dt.numpy()[0] > 5.0 * lying.dt.numpy()[0]
    i = model.body_index(body)
    static_overlap = model.body_mass.numpy()[i] * g / (pebbles * 0.5 * AGGREGATE_BASALT.normal_stiffness(r))
    assert np.mean(r - state.particle_x.numpy()[:, 2]) == pytest.approx(static_overlap, rel=1e-4)


# --------------------------------------------------------------------------- rejected at build time
@pytest.mark.parametrize(
    "make, words",
    [
        (lambda: Material("m", 2200.0, 0.0, 0.2, 0.5), ["youngs_modulus [Pa] = 0.0", "(0.0, inf)"]),
        (
            lambda: Material("m", 2200.0, -1e9, 0.2, 0.5),
            ["youngs_modulus [Pa] = -1000000000.0", "(0.0, inf)"],
        ),
        (lambda: Material("m", 0.0, 20e9, 0.2, 0.5), ["density [kg/m^3] = 0.0", "(0.0, inf)"]),
        (
            lambda: dataclasses.replace(BOND_CA, youngs_modulus=0.0),
            ["youngs_modulus [Pa] = 0.0", "(0.0, inf)"],
        ),
        (
            lambda: dataclasses.replace(BOND_CA, itz_stiffness_factor=0.0),
            ["itz_stiffness_factor = 0.0", "(0.0, 1.0]"],
        ),
        (
            lambda: dataclasses.replace(BOND_CA, wall_stiffness_factor=-10.0),
            ["wall_stiffness_factor = -10.0", "(0.0, inf)"],
        ),
    ],
)
def test_zero_or_negative_stiffness_and_density_are_rejected_with_the_range(make, words):
    with pytest.raises(ValidationError) as info:
        make()
    for word in words:
        assert word in str(info.value), f"{word!r} not in: {info.value}"


def test_near_zero_mass_is_rejected_at_finalize_with_the_critical_timestep(device):
    """A free body whose critical step sqrt(m / k) is below MIN_CRITICAL_TIMESTEP (1e-12 s) is refused;
    the paper's smallest pebble (0.45 mm basalt, ~1e-7 s) and a kinematic body of any mass are not."""
    feather = Material("feather", 1e-15, 20.4e9, 0.2, 0.5)  # a placeholder density
    builder = ModelBuilder()
    builder.add_sphere((0, 0, 0), 0.45e-3, builder.add_material(AGGREGATE_BASALT))
    builder.add_sphere((0.01, 0, 0), R, builder.add_material(feather))
    with pytest.raises(ValidationError) as info:
        builder.finalize(device)
    message = str(info.value)
    for word in ("body 1", "mass [kg]", "near zero", "critical timestep", f">= {MIN_CRITICAL_TIMESTEP:g} s"):
        assert word in message, f"{word!r} not in: {message}"

    builder = ModelBuilder()
    builder.add_sphere((0, 0, 0), 0.45e-3, builder.add_material(AGGREGATE_BASALT))
    builder.add_sphere((0.01, 0, 0), R, builder.add_material(feather), kinematic=True)
    model = builder.finalize(device)  # accepted: the light body is kinematic, the pebble is heavy enough
    assert model.body_count == 2


# --------------------------------------------------------------------- float32 / motion resolution
def test_float32_cannot_resolve_a_loading_step_that_float64_does():
    """The paper's platen step v dt = 2.5e-4 m/s x 4e-8 s = 1e-11 m, added to a coordinate of 0.08 m:
    float32 (spacing 7.5e-9 m there) never moves the platen; float64 (spacing 1.4e-17 m) moves it with a
    relative error below 1e-6 after 10,000 steps."""
    step = PAPER_TENSION_SPEED * 4e-8
    x32 = np.float32(0.08)
    x64 = np.float64(0.08)
    for _ in range(10_000):
        x32 = np.float32(x32 + np.float32(step))
        x64 = x64 + step
    assert float(np.spacing(np.float32(0.08))) == pytest.approx(7.45e-9, rel=1e-2)
    assert x32 == np.float32(0.08)  # stuck
    assert (x64 - 0.08) == pytest.approx(10_000 * step, rel=1e-6)


def test_prescribed_motion_below_float64_resolution_stops_with_a_named_error(device, timestep_rule):
    """A platen at x = 0.156 m (the specimen top) moving at the paper's speed: fine with the automatic
    step, refused before the first step when dt makes v dt smaller than 500 float64 spacings there."""
    origin = (0.156, 0.0, 0.0)
    model, state, (left, _) = _bonded_chain(device, 2, ELASTIC_BOND, PAPER_TENSION_SPEED, origin)
    Solver(model, timestep=timestep_rule).advance(state, 200)  # automatic dt: v dt ~ 1e-11 m, 4e5 spacings
    assert state.body_q.numpy()[left][0] < origin[0]

    model, state, (left, _) = _bonded_chain(device, 2, ELASTIC_BOND, PAPER_TENSION_SPEED, origin)
    with pytest.raises(SimulationError) as info:
        Solver(model, dt=1e-14).advance(state, 10)
    message = str(info.value)
    for word in (
        "prescribed motion below float64 resolution",
        "kinematic body",
        "along x",
        "2.5e-18 m",
        f"<= {MOTION_ROUNDING_TOLERANCE:g}",
        "at step 0",
    ):
        assert word in message, f"{word!r} not in: {message}"
    assert state.step == 0  # stopped before stepping


def test_float32_positions_into_the_builder_warn_with_the_rounding():
    positions = np.array([[0.0, 0.0, 0.155], [0.0, 0.0, 0.155 - 2 * R]], dtype=np.float32)
    builder = ModelBuilder()
    m = builder.add_material(MORTAR_CA)
    with pytest.warns(
        UserWarning, match=r"float32: each coordinate carries a rounding error of up to 7.45e-09 m"
    ):
        builder.add_spheres(positions, R, m)
