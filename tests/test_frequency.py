"""omega_max of the linearised system (warpdem.frequency) against closed forms and the measured limit.

* A bonded chain along a tilted axis: its axial and twisting subsystems decouple from the rest, and
  their highest frequencies are the closed form 2 sqrt(k/m) sin(n pi / (2 (n + 1))) of a fixed-fixed
  chain of n masses.
* A dimer clump bonded end-on to a fixed sphere, in a random orientation: axial, twisting and the
  coupled transverse-rocking pair are closed forms of one or two degrees of freedom.
* The 3x3x3 bonded lattice of docs/stability.md: omega_max = 4.1783e6 rad/s there (from an
  independent dense assembly, bench/stability.py), and the leap-frog with local damping is bounded
  just below 2 / (sqrt(1 + gamma) omega_max) and not just above it.
"""

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from warpdem import MORTAR_CA, ModelBuilder, Phase
from warpdem.bonds import install_bonds
from warpdem.frequency import assemble_stiffness, describe_mode, estimate_frequency
from warpdem.rotations import quat_to_matrix

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
import stability as bench_stability  # noqa: E402  (bench/stability.py: the lattice scene and run_bounded)

R = 1.33e-3  # m
GAMMA = 0.08
#: bonds that never fail, without random variation (bench/stability.py's, shared with its lattice)
ELASTIC_BOND = bench_stability.ELASTIC_BOND


def _random_rotation(seed):
    q = np.random.default_rng(seed).normal(size=4)
    q /= np.linalg.norm(q)
    return q, quat_to_matrix(q)


def _chain(device, free, axis):
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    for k in range(free + 2):
        fixed = k in (0, free + 1)
        # fixed ends of mortar phase: every bond is then a MORTAR bond of one stiffness (a platen phase
        # would make the end bonds WALL bonds, 10x stiffer)
        builder.add_sphere(2 * R * k * axis, R, mortar, phase=Phase.MORTAR, kinematic=fixed)
    model = builder.finalize(device)
    state = model.state()
    install_bonds(model, state, ELASTIC_BOND)
    return model, state


def _fixed_fixed_chain_omega(k, m, n):
    return 2.0 * math.sqrt(k / m) * math.sin(n * math.pi / (2 * (n + 1)))


def test_chain_axial_and_twist_subsystems_match_the_closed_form(device):
    n = 6
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    model, state = _chain(device, n, axis)
    stiff = assemble_stiffness(model, state)
    assert stiff.bonds == n + 1 and stiff.wall_contacts == 0
    area, inertia, polar = model.bonds.section()
    k_axial = float(model.bonds.kn.numpy()[0] * area[0])
    k_twist = float(model.bonds.ks.numpy()[0] * polar[0])
    mass = float(model.body_mass.numpy()[1])
    moment = float(model.body_inertia.numpy()[1, 0])
    k = stiff.dense()
    # project every body's translation and rotation onto the chain axis
    t_axis = np.zeros((6 * n, n))
    r_axis = np.zeros((6 * n, n))
    for b in range(n):
        t_axis[6 * b : 6 * b + 3, b] = axis
        r_axis[6 * b + 3 : 6 * b + 6, b] = axis
    # the axial (and twisting) subspace is invariant: K maps it into itself
    for basis in (t_axis, r_axis):
        image = k @ basis
        residual = image - basis @ np.linalg.lstsq(basis, image, rcond=None)[0]
        assert np.abs(residual).max() <= 1e-9 * np.abs(image).max()
    axial = np.linalg.eigvalsh(t_axis.T @ k @ t_axis / mass).max() ** 0.5
    twist = np.linalg.eigvalsh(r_axis.T @ k @ r_axis / moment).max() ** 0.5
    assert axial == pytest.approx(_fixed_fixed_chain_omega(k_axial, mass, n), rel=1e-9)
    assert twist == pytest.approx(_fixed_fixed_chain_omega(k_twist, moment, n), rel=1e-9)
    estimate = estimate_frequency(model, state, damping=GAMMA)
    assert estimate.omega_max >= max(axial, twist) * (1 - 1e-12)
    assert estimate.critical_dt == pytest.approx(2 / (math.sqrt(1 + GAMMA) * estimate.omega_max), rel=1e-15)
    assert estimate.body_share.sum() == pytest.approx(1.0, rel=1e-12)


def _dimer_on_fixed_sphere(device, orientation_seed):
    """A fixed sphere at the origin and a dimer clump (two touching pebbles of radius R) on a random
    axis e, its near pebble touching the sphere and bonded to it. Returns model, state, axis e."""
    q, rot = _random_rotation(orientation_seed)
    e = rot[:, 0]
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    template = builder.add_clump_template([(-R, 0, 0), (R, 0, 0)], [R, R], name="dimer")
    builder.add_sphere((0, 0, 0), R, mortar, phase=Phase.MORTAR, kinematic=True)
    builder.add_clump(template, 3 * R * e, mortar, orientation=q, phase=Phase.AGGREGATE)
    model = builder.finalize(device)
    state = model.state()
    install_bonds(model, state, ELASTIC_BOND)
    assert model.bonds.count == 1
    return model, state, e


@pytest.mark.parametrize("orientation_seed", [0, 1])
def test_clump_modes_match_the_closed_forms_in_any_orientation(device, orientation_seed):
    model, state, e = _dimer_on_fixed_sphere(device, orientation_seed)
    area, inertia, polar = model.bonds.section()
    kn, ks = float(model.bonds.kn.numpy()[0]), float(model.bonds.ks.numpy()[0])
    m_pebble = MORTAR_CA.density * 4 / 3 * math.pi * R**3
    mass = 2 * m_pebble
    i_axial = 2 * 0.4 * m_pebble * R**2  # two spheres on the axis (they touch: no overlap)
    i_transverse = i_axial + 2 * m_pebble * R**2  # + parallel axis, offsets +-R
    lever = 2 * R  # from the clump's centre (3R along e) to the contact point (R along e)
    # axial: one spring on the mass; twist: one torsion spring on the axial moment
    omega_axial = math.sqrt(kn * area[0] / mass)
    omega_twist = math.sqrt(ks * polar[0] / i_axial)
    # transverse translation u and rocking theta: d = u - lever theta, K = [[ks A, -l ks A],
    # [-l ks A, l^2 ks A + kn I]], M = diag(m, I_t): the larger root of det(K - w^2 M) = 0
    ka, kb = ks * area[0], kn * inertia[0]
    k_matrix = np.array([[ka, -lever * ka], [-lever * ka, lever**2 * ka + kb]])
    m_matrix = np.diag([mass, i_transverse])
    omega_rock = math.sqrt(np.linalg.eigvals(np.linalg.solve(m_matrix, k_matrix)).real.max())
    expected = max(omega_axial, omega_twist, omega_rock)
    estimate = estimate_frequency(model, state, damping=GAMMA)
    # the union inertia is integrated in slabs (docs/engine.md): 1e-3 covers its error
    assert estimate.omega_max == pytest.approx(expected, rel=1e-3)
    # every free frequency: the six of the clump, in any orientation
    k = assemble_stiffness(model, state)
    frequencies = np.sort(np.sqrt(np.clip(np.linalg.eigvalsh(k.dense(scaled=True)), 0, None)))
    rock_pair = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(m_matrix, k_matrix)).real))
    expected_all = np.sort([omega_axial, omega_twist, *rock_pair, *rock_pair])
    np.testing.assert_allclose(frequencies, expected_all, rtol=1e-3)
    (row,) = describe_mode(model, state, estimate, count=1)
    assert row["clump"] and row["pebbles"] == 2 and row["phase"] == "AGGREGATE" and row["platen"]


def test_lattice_omega_max_and_the_measured_stability_limit(device):
    def make():
        return bench_stability.bonded_lattice(device, 3, seed=2, bond=ELASTIC_BOND)

    model, state = make()
    estimate = estimate_frequency(model, state, damping=GAMMA)
    # docs/stability.md: 4.1783e6 rad/s from the dense assembly of bench/stability.py
    assert estimate.omega_max == pytest.approx(bench_stability.lattice_omega_max(model, state), rel=1e-9)
    assert estimate.omega_max == pytest.approx(4.1783e6, rel=1e-4)
    # Stepped at a fixed dt, the damped leap-frog stays bounded at 0.97 of the critical step and grows
    # at 1.03 (measured limit: omega dt = 1.92444 against 2 / sqrt(1.08) = 1.92450, docs/stability.md).
    assert bench_stability.run_bounded(make, 0.97 * estimate.critical_dt, GAMMA, 4000)
    assert not bench_stability.run_bounded(make, 1.03 * estimate.critical_dt, GAMMA, 4000)


def test_lanczos_matches_the_dense_eigenvalue_on_a_larger_lattice(device):
    """6x6x6 lattice (180 free bodies, 1080 DOF: the Lanczos path) against bench/stability.py's dense
    eigenvalues; the iteration stops at a relative residual of 1e-8, so 1e-7 is its tolerance."""
    model, state = bench_stability.bonded_lattice(device, 6, seed=3, bond=ELASTIC_BOND)
    estimate = estimate_frequency(model, state)
    assert estimate.stiffness.size == 6 * 180
    assert estimate.omega_max == pytest.approx(bench_stability.lattice_omega_max(model, state), rel=1e-7)


def test_no_free_connection_is_refused(device):
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    builder.add_sphere((0, 0, 0), R, mortar)
    builder.add_sphere((1.0, 0, 0), R, mortar)
    model = builder.finalize(device)
    with pytest.raises(ValueError, match="no free body is connected"):
        estimate_frequency(model, model.state())
    with pytest.raises(ValueError, match="damping"):
        estimate_frequency(model, model.state(), damping=1.5)


def test_solver_frequency_timestep_sets_the_step_from_omega_max_and_resumes_identically(device):
    """SolverOptions(timestep="frequency"): dt = safety x the critical step (rounded to DT_ROUND_BITS),
    re-estimated on the host at fixed steps, so a run continued by a fresh Solver from the state at an
    intermediate step ends bit-identical to one run straight through; the lattice stays bounded at
    safety 0.9 (0.9 x the limit)."""
    from warpdem import Solver
    from warpdem.solver import SolverOptions

    options = SolverOptions(timestep="frequency", safety=0.9, frequency_every=200, steps_per_block=100)

    def make():
        return bench_stability.bonded_lattice(device, 3, seed=2, bond=ELASTIC_BOND)

    model, state = make()
    solver = Solver(model, options)
    solver.prepare(state)
    critical = estimate_frequency(model, state, damping=options.damping).critical_dt
    assert float(state.dt.numpy()[0]) == pytest.approx(0.9 * critical, rel=2.0**-19)
    calls = []
    original = solver.timestep.estimate_frequency
    solver.timestep.estimate_frequency = lambda s: (calls.append(s.step), original(s))
    energies = bench_stability.kinetic_series(solver, state, 4000)
    assert calls == list(range(200, 4001, 200))[:-1]  # every 200 steps, not at the start (prepare did it)
    assert np.all(np.isfinite(energies)) and energies[-400:].max() <= 10 * energies[0]
    # straight through against stopped at step 300 and continued by a fresh Solver
    model_a, state_a = make()
    Solver(model_a, options).advance(state_a, 700)
    model_b, state_b = make()
    Solver(model_b, options).advance(state_b, 300)
    Solver(model_b, options).advance(state_b, 400)
    for name in ("body_q", "body_v", "body_w", "dt"):
        assert np.array_equal(getattr(state_a, name).numpy(), getattr(state_b, name).numpy()), name


def test_solver_timestep_options_are_checked():
    from warpdem.solver import SolverOptions
    from warpdem.validation import ValidationError

    with pytest.raises(ValidationError, match="timestep = 'sharp' is not one of conservative, frequency"):
        SolverOptions(timestep="sharp")
    with pytest.raises(ValidationError, match="frequency_every = 150 is not a multiple of steps_per_block"):
        SolverOptions(timestep="frequency", frequency_every=150)


def _lattice_run(device, options, safety_override=None, steps=1000):
    from warpdem import Solver

    model, state = bench_stability.bonded_lattice(device, 3, seed=2, bond=ELASTIC_BOND)
    solver = Solver(model, options)
    if safety_override is not None:
        solver.timestep.safety = safety_override  # past the option's range on purpose: an overestimate
    solver.advance(state, steps)
    return solver, state


@pytest.mark.parametrize(
    "timestep, overestimate, recovered",
    [
        # frequency rule at 1.6x the critical step: one halving gives 0.8 of it, which is stable
        ("frequency", 1.6, 0.8),
        # conservative rule at f = 5 (the lattice's limit is f = 2.34, stability.md): 5 -> 2.5 -> 1.25
        ("conservative", 5.0, 1.25),
    ],
)
def test_an_unstable_block_is_redone_at_half_the_step(device, timestep, overestimate, recovered):
    """A deliberately overestimated automatic step: the block that blows up is redone from its snapshot at
    half the step (as often as needed, up to SolverOptions.recover), and the run then ends bit-identical to
    one stepped at the recovered safety factor from the start (the halving is exact in binary, and the
    redo starts from the block's first state)."""
    from warpdem.solver import SimulationError, SolverOptions

    options = SolverOptions(timestep=timestep, frequency_every=200)
    with pytest.warns(UserWarning, match="redone at half the step"):
        solver, state = _lattice_run(device, options, overestimate)
    assert len(solver.recovery.records) == round(math.log2(overestimate / recovered))
    assert solver.recovery.records[0]["step"] == 0 and "unstable" in solver.recovery.records[0]["reason"]
    reference, state_ref = _lattice_run(device, options, recovered)
    assert not reference.recovery.records
    for name in ("body_q", "body_v", "body_w", "dt"):
        assert np.array_equal(getattr(state, name).numpy(), getattr(state_ref, name).numpy()), name
    # without recoveries the same overestimate stops the run
    with pytest.raises(SimulationError, match="unstable"):
        _lattice_run(device, dataclasses.replace(options, recover=0), overestimate)


def _mixed_scene(device):
    """Every term of the stiffness at once: two clumps in random orientations and loose spheres packed
    with overlaps on a plane inside a cylinder, a kinematic sphere, bonds on some touching pairs and
    linear contacts on the others."""
    from warpdem import Solver
    from warpdem.solver import SolverOptions

    rng = np.random.default_rng(7)
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    template = builder.add_clump_template([(-R, 0, 0), (R, 0, 0), (0, R, 0)], [R, R, 0.8 * R], name="tri")
    builder.add_clump(template, (0, 0, 0.9 * R), mortar, orientation=_random_rotation(3)[0])
    builder.add_clump(template, (3.4 * R, 0.5 * R, 1.2 * R), mortar, orientation=_random_rotation(4)[0])
    for k in range(8):
        position = (rng.uniform(-3, 5) * R, rng.uniform(-3, 3) * R, rng.uniform(0.9, 3) * R)
        builder.add_sphere(position, R * rng.uniform(0.8, 1.2), mortar, phase=Phase.MORTAR, kinematic=k == 0)
    builder.add_plane((0, 0, 0), (0, 0, 1), mortar)
    builder.add_cylinder((R, 0, 0), (0, 0, 1), 4.2 * R, mortar)
    model = builder.finalize(device)
    state = model.state()
    x, radius, body = state.particle_x.numpy(), model.particle_radius.numpy(), model.particle_body.numpy()
    i, j = np.triu_indices(len(x), 1)
    touching = (np.linalg.norm(x[j] - x[i], axis=1) < 1.05 * (radius[i] + radius[j])) & (body[i] != body[j])
    pairs = np.stack([i[touching], j[touching]], 1)[::2]  # every other touching pair is bonded
    install_bonds(model, state, ELASTIC_BOND, pairs=pairs)
    solver = Solver(model, SolverOptions(dt=1e-9))
    solver.prepare(state)  # the neighbour list both estimates read
    return model, state, solver


def test_device_stiffness_product_matches_the_host_assembly(device):
    """The matrix-free product of solver/spectrum.py against the host's assembled COO matrix on random
    vectors: the same operator term by term (bonds, contacts, walls, clumps, a kinematic body), so they
    agree to rounding (measured: 3e-16 of the largest entry)."""
    import warp as wp

    from warpdem.solver.spectrum import DeviceSpectrum

    model, state, solver = _mixed_scene(device)
    host = assemble_stiffness(model, state)
    assert host.bonds and host.contacts and host.wall_contacts  # every term is present
    spectrum = DeviceSpectrum(model)
    rng = np.random.default_rng(0)
    for _ in range(3):
        v = rng.standard_normal((model.body_count, 6))
        v[model.body_flags.numpy() & 1 == 1] = 0.0
        out = wp.zeros(2 * model.body_count, dtype=wp.vec3d, device=device)
        vector = wp.array(v.reshape(-1, 3), dtype=wp.vec3d, device=device)
        spectrum.apply(state, solver.bindings(state), vector, out)
        expected = host.scaled_matvec(v[host.free_bodies].ravel()).reshape(-1, 6)
        got = out.numpy().reshape(-1, 6)
        scale = np.abs(expected).max()
        np.testing.assert_allclose(got[host.free_bodies], expected, rtol=0, atol=1e-12 * scale)
        assert not got[model.body_flags.numpy() & 1 == 1].any()


def test_device_lanczos_matches_the_host_estimate_and_warm_starts(device):
    """The 6x6x6 lattice (1080 DOF: the 40-vector basis restarts) against the host's dense eigenvalue
    (measured: 8e-13 relative; the iteration stops at a Ritz residual of 1e-6, whose eigenvalue error is
    its square over the gap); a second estimate warm-started from the first mode takes one check."""
    from warpdem import Solver
    from warpdem.solver import SolverOptions
    from warpdem.solver.spectrum import DeviceSpectrum

    model, state = bench_stability.bonded_lattice(device, 6, seed=3, bond=ELASTIC_BOND)
    solver = Solver(model, SolverOptions(dt=1e-9))
    solver.prepare(state)
    spectrum = DeviceSpectrum(model)
    cold = spectrum.estimate(state, solver.bindings(state), GAMMA)
    assert cold.products > spectrum.basis_size and not cold.warm  # it restarted at least once
    assert cold.omega_max == pytest.approx(bench_stability.lattice_omega_max(model, state), rel=1e-9)
    assert cold.critical_dt == pytest.approx(2.0 / (math.sqrt(1 + GAMMA) * cold.omega_max), rel=1e-15)
    warm = spectrum.estimate(state, solver.bindings(state), GAMMA)
    assert warm.warm and warm.reads == 1 and warm.products == spectrum.check_every
    assert warm.omega_max == pytest.approx(cold.omega_max, rel=1e-12)
    host = estimate_frequency(model, state)
    share = np.zeros(model.body_count)
    share[host.free_bodies] = host.body_share
    np.testing.assert_allclose(spectrum.body_share(), share, atol=1e-5)  # the same mode


def test_device_lanczos_keeps_an_estimate_within_accept_tol_and_raises_beyond_it(device):
    """An estimate that cannot reach ``tol`` (here 1e-15) within ``max_products`` is kept when its
    residual r is within ``accept_tol``, as theta (1 + r): at or above the dense eigenvalue of the 6x6x6
    lattice and within r of it; with too few products for ``accept_tol`` it raises, naming both."""
    from warpdem import Solver
    from warpdem.solver import SolverOptions
    from warpdem.solver.spectrum import DeviceSpectrum

    model, state = bench_stability.bonded_lattice(device, 6, seed=3, bond=ELASTIC_BOND)
    solver = Solver(model, SolverOptions(dt=1e-9))
    solver.prepare(state)
    exact = bench_stability.lattice_omega_max(model, state) ** 2
    kept = DeviceSpectrum(model, tol=1e-15, max_products=120).estimate(state, solver.bindings(state), GAMMA)
    assert not kept.converged and 0.0 < kept.residual <= 1e-3
    lam = kept.omega_max**2
    assert exact * (1 - 1e-12) <= lam <= exact * (1 + kept.residual) * (1 + 1e-12)
    strict = DeviceSpectrum(model, tol=1e-15, max_products=8, accept_tol=1e-12)
    with pytest.raises(RuntimeError, match="did not converge in 8 products.*accept_tol = 1e-12"):
        strict.estimate(state, solver.bindings(state), GAMMA)
