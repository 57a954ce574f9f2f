"""Verification cases of the engine core (issue: engine), each against a closed form or an invariant.

Every case is ``case_<name>(device) -> list[Check]``; :data:`warpdem.verification.CASES` lists them by
their fixed names. The scenes are small so that the whole set runs in about a minute on a 2-core CPU.
"""

from __future__ import annotations

import math

import numpy as np

from warpdem.builder import ModelBuilder
from warpdem.materials import Material
from warpdem.model import State
from warpdem.rotations import quat_to_matrix
from warpdem.solver import SimulationError, Solver

from .core import Check, check_below, check_close, check_true

# A soft, light test material keeps the number of steps per oscillation modest on the CPU.
SOFT = Material("soft", density=2000.0, youngs_modulus=1.0e7, poisson_ratio=0.25, friction=0.5)
MORTAR_LIKE = Material("mortar-like", density=2200.0, youngs_modulus=20.4e9, poisson_ratio=0.2, friction=1.02)


def _series(a: float, b: float) -> float:
    return a * b / (a + b)


# ---------------------------------------------------------------------------------------------- grid
def _brute_force_pairs(x: np.ndarray, r: np.ndarray, body: np.ndarray, gap: float) -> set:
    """All pairs i < j of different bodies with centre distance < r_i + r_j + gap (O(n^2), numpy)."""
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    close = d < r[:, None] + r[None, :] + gap
    close &= body[:, None] != body[None, :]
    i, j = np.nonzero(np.triu(close, k=1))
    return set(zip(i.tolist(), j.tolist(), strict=True))


def case_grid_pairs(device: str = "cpu") -> list[Check]:
    """Hash-grid candidate pairs equal brute-force pairs on a random polydisperse packing.

    Checked at the first build, and again after the particles have moved far enough to trigger
    skin rebuilds; in between, every touching pair must be in the list (the Verlet guarantee).
    Two-pebble clumps are mixed in, so the "pebbles of one clump never pair" rule is exercised.
    """
    name = "grid-pairs"
    rng = np.random.default_rng(7)
    builder = ModelBuilder()
    mat = builder.add_material(MORTAR_LIKE.with_friction(0.3))
    box = 0.02
    radii_all = rng.uniform(0.5e-3, 1.5e-3, 420)
    placed: list[tuple[np.ndarray, float]] = []
    for r in radii_all:  # random sequential addition: no initial overlaps, polydisperse
        for _ in range(200):
            p = rng.uniform(r, box - r, 3)
            if all(np.linalg.norm(p - q) > r + s + 2e-4 for q, s in placed):
                placed.append((p, r))
                break
    template = builder.add_clump_template([[-0.6e-3, 0, 0], [0.6e-3, 0, 0]], [0.8e-3, 0.8e-3], "dimer")
    for k, (p, r) in enumerate(placed):
        v = rng.normal(0.0, 3.0, 3)  # fast enough to leave the skin a few times in 600 steps
        if k % 20 == 0 and r > 1.2e-3:
            builder.add_clump(template, p, mat, velocity=v, angular_velocity=rng.normal(0, 50, 3))
        else:
            builder.add_sphere(p, r, mat, velocity=v)
    model = builder.finalize(device)
    state = model.state()
    solver = Solver(model, damping=0.0, skin=0.3e-3)
    solver.prepare(state)
    radius = model.particle_radius.numpy()
    body = model.particle_body.numpy()

    def listed(s: State) -> set:
        return set(map(tuple, solver.candidate_pairs(s).tolist()))

    def compare(label: str) -> list[Check]:
        expected = _brute_force_pairs(state.particle_x_at_build.numpy(), radius, body, solver.skin)
        got = listed(state)
        return [
            check_below(name, f"brute-force pairs missing from the list ({label})", 0, len(expected - got)),
            check_below(name, f"listed pairs not in brute force ({label})", 0, len(got - expected)),
            check_true(name, f"pair count > 0 ({label})", len(expected) > 0, len(expected)),
        ]

    checks = compare("first build")
    missed_touching = 0
    rebuilds_before = solver.rebuild_count
    for _ in range(30):
        solver.advance(state, 20)
        touching = _brute_force_pairs(state.particle_x.numpy(), radius, body, 0.0)
        missed_touching += len(touching - listed(state))
    rebuilds = solver.rebuild_count - rebuilds_before
    checks.append(check_true(name, "skin-triggered rebuilds happened", rebuilds >= 2, rebuilds))
    checks.append(check_below(name, "touching pairs missing between rebuilds", 0, missed_touching))
    checks += compare("after motion and rebuilds")
    return checks


# ------------------------------------------------------------------------------------------- impact
def _head_on_impact(device: str):
    """Two equal spheres approaching head-on; returns (contact time, restitution, closed-form time)."""
    radius = 1.33e-3
    speed = 0.5
    builder = ModelBuilder()
    mat = builder.add_material(MORTAR_LIKE)
    a = builder.add_sphere((0.0, 0.0, 0.0), radius, mat, velocity=(speed, 0.0, 0.0))
    b = builder.add_sphere((2 * radius + 2e-6, 0.0, 0.0), radius, mat, velocity=(-speed, 0.0, 0.0))
    model = builder.finalize(device)
    m = MORTAR_LIKE.density * 4.0 / 3.0 * math.pi * radius**3
    k = _series(MORTAR_LIKE.normal_stiffness(radius), MORTAR_LIKE.normal_stiffness(radius))
    reduced_mass = m / 2.0
    expected = math.pi * math.sqrt(reduced_mass / k)
    dt = expected / 400.0
    state = model.state()
    solver = Solver(model, dt=dt, damping=0.0)
    ia, ib = model.body_index(a), model.body_index(b)
    times, overlaps = [], []
    for _ in range(int(3 * expected / dt) + 40):
        solver.advance(state, 1)
        x = state.body_q.numpy()
        times.append(state.time)
        overlaps.append(2 * radius - (x[ib, 0] - x[ia, 0]))
    overlaps = np.asarray(overlaps)
    times = np.asarray(times)
    inside = np.flatnonzero(overlaps > 0)
    first, last = inside[0], inside[-1]

    def crossing(k0: int) -> float:  # linear interpolation of the zero crossing between k0 and k0 + 1
        t0, t1, o0, o1 = times[k0], times[k0 + 1], overlaps[k0], overlaps[k0 + 1]
        return t0 + (t1 - t0) * (0.0 - o0) / (o1 - o0)

    duration = crossing(last) - crossing(first - 1)
    v = state.body_v.numpy()
    restitution = (v[ib, 0] - v[ia, 0]) / (2.0 * speed)  # separation speed / approach speed
    return duration, restitution, expected


def case_impact_duration(device: str = "cpu") -> list[Check]:
    """Linear contact, no damping: contact time = pi sqrt(m*/k) (half a period of the contact spring)."""
    duration, _, expected = _head_on_impact(device)
    # The method's error: semi-implicit Euler runs a linear spring at (2/dt) asin(w dt / 2) instead of
    # w, a relative period error of (w dt)^2 / 24 = (pi/400)^2 / 24 = 2.57e-6 at dt = T_c/400 (measured
    # 2026-12-17, CPU: 2.5702e-6; 1.028e-5 at T_c/200, x4 as second order). Twice that leading term:
    # a contact one step too long (1/400 = 2.5e-3) or a stiffness off by 1e-4 fails.
    tolerance = 2.0 * (math.pi / 400.0) ** 2 / 24.0
    return [check_close("impact-duration", "contact time [s]", expected, duration, tolerance)]


def case_impact_restitution(device: str = "cpu") -> list[Check]:
    """Linear contact, no damping: the spheres separate as fast as they met (restitution 1)."""
    _, restitution, _ = _head_on_impact(device)
    return [check_close("impact-restitution", "coefficient of restitution", 1.0, restitution, 1e-3)]


# -------------------------------------------------------------------------------------- energy drift
def case_energy_drift(device: str = "cpu", spheres: int = 1000, steps: int = 10_000) -> list[Check]:
    """1000 spheres in a box of six walls, no damping, no friction: total energy drifts < 0.1 %.

    Energy is the leap-frog invariant of linear springs, 1/2 m v(n-1/2).v(n+1/2) + 1/2 k U(n)^2
    (:meth:`Solver.energy_terms`), so what is left is the error of contacts starting and ending
    between steps.
    """
    name = "energy-drift"
    rng = np.random.default_rng(3)
    mat_def = MORTAR_LIKE.with_friction(0.0)
    builder = ModelBuilder()
    mat = builder.add_material(mat_def)
    radius = 1.0e-3
    per_side = int(math.ceil(spheres ** (1.0 / 3.0)))
    spacing = 2.6 * radius
    box = per_side * spacing
    grid = np.stack(np.meshgrid(*[np.arange(per_side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:spheres]
    positions = (grid + 0.5) * spacing + rng.uniform(-0.2, 0.2, (spheres, 3)) * radius
    radii = radius * rng.uniform(0.8, 1.0, spheres)
    builder.add_spheres(positions, radii, mat, velocities=rng.normal(0.0, 0.5, (spheres, 3)))
    for axis in range(3):
        n = np.zeros(3)
        n[axis] = 1.0
        builder.add_plane(np.zeros(3), n, mat)
        builder.add_plane(n * box, -n, mat)
    model = builder.finalize(device)
    state = model.state()
    # Safety 0.3 resolves a collision in ~10 steps; at the default 0.5 (~5 steps) the drift measured
    # 1.05e-3 (docs/verification.md): the error of contacts starting between steps grows with dt.
    solver = Solver(model, damping=0.0, track_energy=True, safety=0.3)
    solver.advance(state, 1)
    initial = solver.energy_terms()["total"]
    solver.advance(state, steps - 1)
    final = solver.energy_terms()["total"]
    pairs_touching = state.pair_count
    return [
        check_below(
            name, f"|E({steps}) - E(1)| / E(1) over {steps} steps", 1e-3, abs(final - initial) / initial
        ),
        check_true(name, "collisions happened (candidate pairs listed)", pairs_touching > 0, pairs_touching),
    ]


# ------------------------------------------------------------------------------------------ incline
def _flat_clump_template(builder: ModelBuilder, radius: float) -> int:
    """Three pebbles in a triangle around a central one, all in one plane: a clump that slides, not rolls."""
    ring = 1.6 * radius
    centers = [[0.0, 0.0, 0.0]] + [
        [ring * math.cos(a), ring * math.sin(a), 0.0] for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)
    ]
    return builder.add_clump_template(centers, [radius] * 4, "flat-tetrad")


def _incline_run(device: str, tan_theta: float, friction: float, duration: float):
    """A flat clump on the plane z = 0 under gravity tilted by theta; returns (v(T/2), v(T), a_expected)."""
    g = 9.81
    theta = math.atan(tan_theta)
    radius = 5.0e-3
    mat_def = SOFT.with_friction(friction)
    builder = ModelBuilder(gravity=(g * math.sin(theta), 0.0, -g * math.cos(theta)))
    mat = builder.add_material(mat_def)
    template = _flat_clump_template(builder, radius)
    props = builder.templates[template].mass_properties(1.0, mat_def.density)
    # Start at the static overlap of the three outer pebbles (the central one carries its share too).
    k_n = _series(mat_def.normal_stiffness(radius), mat_def.normal_stiffness(radius))
    overlap = props.mass * g * math.cos(theta) / (4 * k_n)
    body = builder.add_clump(template, (0.0, 0.0, radius - overlap), mat)
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), mat)
    model = builder.finalize(device)
    state = model.state()
    solver = Solver(model, damping=0.0, safety=0.3)
    solver.prepare(state)
    dt = float(state.dt.numpy()[0])
    half = int(round(0.5 * duration / dt))
    i = model.body_index(body)
    solver.advance(state, half)
    v_half = state.body_v.numpy()[i, 0]
    t_half = state.time
    solver.advance(state, half)
    v_end = state.body_v.numpy()[i, 0]
    t_end = state.time
    acceleration = (v_end - v_half) / (t_end - t_half)
    expected = max(0.0, g * (math.sin(theta) - friction * math.cos(theta)))
    x_end = state.body_q.numpy()[i, 0]
    return acceleration, expected, x_end


def case_incline_slip(device: str = "cpu") -> list[Check]:
    """A clump on a plane slides iff tan(theta) > mu: checked at 0.8 mu (sticks) and 1.2 mu (slides).

    Sliding: the clump's acceleration along the slope is g (sin theta - mu cos theta) (within 2 %).
    Sticking: it creeps less than 1e-3 of the distance it would slide at the 1.2 mu slope.
    """
    name = "incline-slip"
    mu = 0.5
    duration = 0.1
    a_slide, a_expected, _ = _incline_run(device, 1.2 * mu, mu, duration)
    a_stick, _, x_stick = _incline_run(device, 0.8 * mu, mu, duration)
    slide_distance = 0.5 * a_expected * duration**2
    return [
        check_close(name, "sliding acceleration at tan(theta) = 1.2 mu [m/s^2]", a_expected, a_slide, 2e-2),
        check_below(
            name, "creep / sliding distance at tan(theta) = 0.8 mu", 1e-3, abs(x_stick) / slide_distance
        ),
        check_below(name, "|acceleration| at tan(theta) = 0.8 mu [m/s^2] / g", 1e-3, abs(a_stick) / 9.81),
    ]


# ------------------------------------------------------------------------------------ torque-free clump
def _spinning_clump(device: str, spin_axis: int, omega: float, dt: float):
    """An asymmetric clump spinning about principal axis ``spin_axis`` with a 1e-3 perturbation."""
    builder = ModelBuilder()
    mat = builder.add_material(SOFT)
    r = 1.0e-3
    # Three unequal pebbles in an L: distinct principal moments (about 1 : 2.2 : 2.8 here).
    template = builder.add_clump_template(
        [[0, 0, 0], [1.6e-3, 0, 0], [0, 1.0e-3, 0.3e-3]], [r, 0.9 * r, 0.8 * r]
    )
    # With the identity orientation the clump's principal frame is the template's principal axes.
    axes = builder.templates[template].mass_properties(1.0, SOFT.density).principal_axes
    w_body = np.full(3, 1e-3 * omega)
    w_body[spin_axis] = omega
    body = builder.add_clump(template, (0.0, 0.0, 0.0), mat, angular_velocity=axes @ w_body)
    model = builder.finalize(device)
    return model, model.body_index(body), Solver(model, dt=dt, damping=0.0)


def _rotor_invariants(model, state: State, i: int):
    rot = quat_to_matrix(state.body_rot.numpy()[i])
    inertia = model.body_inertia.numpy()[i]
    w = state.body_w.numpy()[i]
    w_body = rot.T @ w
    momentum = rot @ (inertia * w_body)
    energy = 0.5 * np.dot(w_body, inertia * w_body)
    return momentum, energy, w_body


def case_clump_torque_free(device: str = "cpu") -> list[Check]:
    """A free clump keeps angular momentum and kinetic energy (1e-6 over 1e4 steps) near its major axis;
    spun near its intermediate axis it tumbles (the body-frame spin component reverses: Dzhanibekov)."""
    name = "clump-torque-free"
    omega = 100.0
    model, i, solver = _spinning_clump(device, 2, omega, dt=1e-3 / omega)
    state = model.state()
    l0, e0, wb0 = _rotor_invariants(model, state, i)
    solver.advance(state, 10_000)
    l1, e1, wb1 = _rotor_invariants(model, state, i)
    checks = [
        check_below(
            name,
            "|L - L0| / |L0| after 1e4 steps (major axis)",
            1e-6,
            np.linalg.norm(l1 - l0) / np.linalg.norm(l0),
        ),
        check_below(name, "|E - E0| / E0 after 1e4 steps (major axis)", 1e-6, abs(e1 - e0) / e0),
        check_true(
            name,
            "major-axis spin stays (body-frame component > 0.99 of initial)",
            wb1[2] > 0.99 * wb0[2],
            wb1[2] / wb0[2],
        ),
    ]
    model, i, solver = _spinning_clump(device, 1, omega, dt=4e-3 / omega)
    state = model.state()
    _, e0, wb0 = _rotor_invariants(model, state, i)
    lowest = 1.0
    for _ in range(150):  # 60 rad of spin: the 1e-3 perturbation grows at ~0.36 omega
        solver.advance(state, 100)
        _, e, wb = _rotor_invariants(model, state, i)
        lowest = min(lowest, wb[1] / wb0[1])
    checks.append(
        check_true(name, "intermediate-axis spin reverses (min of w2/w2(0) < 0)", lowest < 0.0, lowest)
    )
    checks.append(check_below(name, "|E - E0| / E0 while tumbling (15000 steps)", 1e-4, abs(e - e0) / e0))
    return checks


# ------------------------------------------------------------------------------------- local damping
def case_local_damping(device: str = "cpu") -> list[Check]:
    """A sphere resting on a plane under gravity oscillates on its contact spring; local damping
    (Eq. 34-35) shrinks each full-cycle amplitude by (1 - gamma) / (1 + gamma).

    Derivation: moving towards equilibrium the damping force opposes motion with gamma |F| = gamma k x,
    so the effective stiffness is k (1 - gamma); moving away it is k (1 + gamma). Energy balance over the
    two quarter cycles gives A'/A = sqrt((1 - gamma)/(1 + gamma)) per half cycle.
    """
    name = "local-damping"
    gamma = 0.08
    g = 9.81
    radius = 5.0e-3
    builder = ModelBuilder(gravity=(0.0, 0.0, -g))
    mat = builder.add_material(SOFT)
    m = SOFT.density * 4.0 / 3.0 * math.pi * radius**3
    k = _series(SOFT.normal_stiffness(radius), SOFT.normal_stiffness(radius))  # wall of the same material
    static = m * g / k
    amplitude = 0.5 * static  # the contact never opens: a linear spring about the static overlap
    sphere = builder.add_sphere((0.0, 0.0, radius - static + amplitude), radius, mat)
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), mat)
    model = builder.finalize(device)
    period = 2 * math.pi * math.sqrt(m / k)
    steps_per_period = 400
    state = model.state()
    solver = Solver(model, dt=period / steps_per_period, damping=gamma, steps_per_block=steps_per_period)
    i = model.body_index(sphere)
    z = []
    for _ in range(5 * steps_per_period):
        solver.advance(state, 1)
        z.append(state.body_q.numpy()[i, 2] - (radius - static))
    z = np.asarray(z)
    peaks = []
    for k0 in range(1, len(z) - 1):
        if z[k0] > z[k0 - 1] and z[k0] >= z[k0 + 1] and z[k0] > 0:
            a, b, c = z[k0 - 1], z[k0], z[k0 + 1]
            peaks.append(b - 0.125 * (a - c) ** 2 / (a - 2 * b + c))  # parabolic peak value
    ratios = np.array(peaks[1:]) / np.array(peaks[:-1])
    expected = (1 - gamma) / (1 + gamma)
    # The method's error: the time stepping at 400 steps per period and the damping's switch of sign at
    # a step rather than at the turning point. Measured (2026-12-17, CPU): mean 2.45e-6, worst cycle
    # 8.03e-6 at 400 steps; 2.16e-5 and 6.84e-5 at 200 (x8.8: it falls as dt^3). About 4x the measured
    # errors, below the 200-step ones: gamma off by 1 % (a ratio error of 1.6e-3) fails.
    return [
        check_true(name, "at least three cycles observed", len(ratios) >= 3, len(ratios)),
        check_close(name, "amplitude ratio per cycle (mean)", expected, float(np.mean(ratios)), 1e-5),
        check_close(
            name,
            "amplitude ratio per cycle (worst)",
            expected,
            float(ratios[np.argmax(np.abs(ratios - expected))]),
            3e-5,
        ),
    ]


# ----------------------------------------------------------------------------------- timestep blow-up
def case_timestep_blowup(device: str = "cpu") -> list[Check]:
    """A pre-compressed chain of spheres between two walls, stepped at 1.2 x 2/omega_max, is caught by
    the blow-up check with a clear error; with the automatic step the same chain runs stably.

    omega_max of n equal masses and n + 1 equal springs with fixed ends is
    2 sqrt(k/m) sin(n pi / (2 (n + 1))); the case also checks it against the eigenvalues of the
    chain's stiffness matrix.
    """
    name = "timestep-blowup"
    n = 8
    radius = 1.33e-3
    mat_def = MORTAR_LIKE.with_friction(0.0)
    k = _series(mat_def.normal_stiffness(radius), mat_def.normal_stiffness(radius))
    m = mat_def.density * 4.0 / 3.0 * math.pi * radius**3
    omega_closed = 2 * math.sqrt(k / m) * math.sin(n * math.pi / (2 * (n + 1)))
    stiffness = k * (2 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1))
    omega_eig = math.sqrt(np.linalg.eigvalsh(stiffness / m).max())
    checks = [
        check_close(name, "omega_max closed form vs eigenvalues [rad/s]", omega_eig, omega_closed, 1e-12)
    ]

    rng = np.random.default_rng(5)
    preload = 1e-6  # each contact pre-compressed by 1 um
    spacing = 2 * radius - preload

    def chain(dt):
        builder = ModelBuilder()
        mat = builder.add_material(mat_def)
        xs = (np.arange(n) + 0.5) * spacing - 0.5 * n * spacing + (radius - 0.5 * spacing)
        xs = xs + rng.uniform(-0.2, 0.2, n) * preload
        for x in xs:
            builder.add_sphere((x, 0.0, 0.0), radius, mat)
        left = xs[0] - radius + 0.5 * preload
        right = xs[-1] + radius - 0.5 * preload
        builder.add_plane((left, 0, 0), (1, 0, 0), mat)
        builder.add_plane((right, 0, 0), (-1, 0, 0), mat)
        model = builder.finalize(device)
        return model, Solver(model, dt=dt, damping=0.0)

    model, solver = chain(1.2 * 2.0 / omega_closed)
    state = model.state()
    error = None
    try:
        solver.advance(state, 2000)
    except SimulationError as e:
        error = e
    checks.append(check_true(name, "stepping at 1.2 x 2/omega_max raises SimulationError", error is not None))
    message = str(error) if error else ""
    checks.append(
        check_true(name, "error message names the step and the body", "step" in message and "body" in message)
    )
    model, solver = chain(None)
    state = model.state()
    solver.advance(state, 2000)
    dt_auto = float(state.dt.numpy()[0])
    x = state.body_q.numpy()[:, 0]
    checks.append(
        check_true(
            name,
            "automatic step below 2/omega_max",
            dt_auto < 2.0 / omega_closed,
            dt_auto * omega_closed / 2.0,
        )
    )
    checks.append(
        check_true(name, "automatic step: 2000 steps stable and finite", bool(np.all(np.isfinite(x))))
    )
    return checks
