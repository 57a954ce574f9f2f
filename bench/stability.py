"""Stability on stiff and extreme cases (issue 6, part 3): the longer cases, one JSON line per case.

    python bench/stability.py --device cpu            # ~15 s on a 2-core CPU (warm kernel cache)
    python bench/stability.py --device cuda --case safety-sweep-lattice

Warp may print its own start-up lines too; ``grep '^{'`` keeps the results. Each JSON line: case, device,
outcome ("stable", "error", "measured"), steps, dt [s], the case's numbers
(energy ratio, measured / predicted limits, ...) or the error message, and wall seconds. The fast
versions of these cases are tests (tests/test_stability.py); docs/stability.md explains each.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import numpy as np
import warp as wp

from warpdem import MORTAR_CA, ModelBuilder, Phase, Solver
from warpdem.bond_params import BOND_CA
from warpdem.bonds import find_bond_pairs, install_bonds
from warpdem.materials import AGGREGATE_BASALT, Material
from warpdem.scenes import basalt_dimer_lattice, landing_needle
from warpdem.solver import SimulationError, SolverOptions
from warpdem.validation import ValidationError

R = 1.33e-3  # m, mortar sphere radius
GAMMA = 0.08
PAPER_SPEED = {"tension": 2.5e-4, "compression": 2.5e-3}  # m/s per platen (docs/spec.md §7)
#: Bonds that never fail and have no random variation: linear springs for the closed forms.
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


def _sphere_mass(material: Material, radius: float) -> float:
    return material.density * 4.0 / 3.0 * math.pi * radius**3


def _axial_bond_stiffness(radius: float, factor: float = 1.0) -> float:
    """k̄_n Ā [N/m] of an ELASTIC_BOND between two spheres of ``radius`` [m]."""
    return factor * ELASTIC_BOND.youngs_modulus / (2 * radius) * math.pi * radius**2


def _dt(state) -> float:
    return float(state.dt.numpy()[0])


# ------------------------------------------------------------------------------------------ scenes
def bonded_chain(
    device, free, bond=ELASTIC_BOND, platen_speed=0.0, platen_phase=Phase.PLATEN, velocities=None
):
    """Kinematic sphere - ``free`` spheres - kinematic sphere along x, touching and bonded."""
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    left = builder.add_sphere(
        (0, 0, 0), R, mortar, velocity=(-platen_speed, 0, 0), phase=platen_phase, kinematic=True
    )
    v = np.zeros((free, 3)) if velocities is None else velocities
    for k in range(free):
        builder.add_sphere((2 * R * (k + 1), 0, 0), R, mortar, velocity=v[k], phase=Phase.MORTAR)
    right = builder.add_sphere(
        (2 * R * (free + 1), 0, 0),
        R,
        mortar,
        velocity=(platen_speed, 0, 0),
        phase=platen_phase,
        kinematic=True,
    )
    model = builder.finalize(device)
    state = model.state()
    install_bonds(model, state, bond)
    return model, state, model.body_index(left), model.body_index(right)


def bonded_lattice(device, side=3, seed=0, speed=0.01, spin=10.0, material=MORTAR_CA, bond=ELASTIC_BOND):
    """Touching cubic lattice of spheres, all neighbours bonded (MORTAR class), bottom layer kinematic,
    random velocities [m/s] and spins [rad/s] on the others (every degree of freedom excited)."""
    rng = np.random.default_rng(seed)
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    builder = ModelBuilder()
    m = builder.add_material(material)
    for p in grid:
        fixed = p[2] == 0
        builder.add_sphere(
            p * 2.0 * R,
            R,
            m,
            velocity=(0, 0, 0) if fixed else rng.normal(0, speed, 3),
            angular_velocity=(0, 0, 0) if fixed else rng.normal(0, spin, 3),
            phase=Phase.MORTAR,
            kinematic=bool(fixed),
        )
    model = builder.finalize(device)
    state = model.state()
    install_bonds(model, state, bond)
    return model, state


def lattice_omega_max(model, state) -> float:
    """Largest angular frequency [rad/s] of the linearised bonded system (free bodies, 6 DOF each).

    Each intact bond between spheres i, j with normal n and contact point c contributes the energy
    1/2 δᵀ(k̄_nĀ nnᵀ + k̄_sĀ (1 - nnᵀ))δ + 1/2 Δθᵀ(k̄_sJ̄ nnᵀ + k̄_nĪ (1 - nnᵀ))Δθ, with δ the
    relative displacement of j with respect to i at c (rotations included) and Δθ the relative rotation:
    the small-motion form of the bond law of docs/model.md. Kinematic bodies are held fixed.
    """
    b = model.bonds
    i, j = b.i.numpy(), b.j.numpy()
    kn, ks = b.kn.numpy(), b.ks.numpy()
    area, inertia, polar = b.section()
    x = state.particle_x.numpy()
    r = model.particle_radius.numpy()
    n_body = model.body_count
    stiffness = np.zeros((6 * n_body, 6 * n_body))

    def cross_matrix(v):
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

    for k in range(b.count):
        d = x[j[k]] - x[i[k]]
        n = d / np.linalg.norm(d)
        overlap = r[i[k]] + r[j[k]] - np.linalg.norm(d)
        c = x[i[k]] + n * (r[i[k]] - 0.5 * overlap)
        nn = np.outer(n, n)
        tangential = np.eye(3) - nn
        d_trans = kn[k] * area[k] * nn + ks[k] * area[k] * tangential
        d_rot = ks[k] * polar[k] * nn + kn[k] * inertia[k] * tangential
        link = np.zeros((3, 12))
        link[:, 0:3] = -np.eye(3)
        link[:, 3:6] = cross_matrix(c - x[i[k]])
        link[:, 6:9] = np.eye(3)
        link[:, 9:12] = -cross_matrix(c - x[j[k]])
        twist = np.zeros((3, 12))
        twist[:, 3:6] = -np.eye(3)
        twist[:, 9:12] = np.eye(3)
        local = link.T @ d_trans @ link + twist.T @ d_rot @ twist
        dofs = np.r_[6 * i[k] : 6 * i[k] + 6, 6 * j[k] : 6 * j[k] + 6]  # spheres: particle = body
        stiffness[np.ix_(dofs, dofs)] += local
    free = (model.body_flags.numpy() & 1) == 0
    mass = model.body_mass.numpy()
    moment = model.body_inertia.numpy()[:, 0]
    diag = np.repeat(np.stack([mass, mass, mass, moment, moment, moment], 1)[free], 1, axis=0).ravel()
    keep = np.repeat(free, 6)
    k_ff = stiffness[np.ix_(keep, keep)]
    scaled = k_ff / np.sqrt(np.outer(diag, diag))
    return float(math.sqrt(np.linalg.eigvalsh(scaled).max()))


# ------------------------------------------------------------------------------------------ helpers
def kinetic_series(solver, state, steps):
    energies = []
    solver.advance(state, steps, callback=lambda s, done: energies.append(solver.kinetic_energy(s)))
    return np.asarray(energies)


def run_bounded(make, dt, damping, steps, growth=10.0):
    """True if ``steps`` steps at fixed ``dt`` stay bounded: no SimulationError and the kinetic energy of
    the last tenth never above ``growth`` x the first block's."""
    model, state = make()
    solver = Solver(model, dt=dt, damping=damping, steps_per_block=50)
    try:
        energies = kinetic_series(solver, state, steps)
    except SimulationError:
        return False
    tail = energies[-max(1, len(energies) // 10) :]
    return bool(np.all(np.isfinite(energies)) and tail.max() <= growth * max(energies[0], 1e-300))


def bisect_limit(bounded, low, high, iterations=14):
    """Largest x in [low, high] with bounded(x) (bounded(low) must hold, bounded(high) must not)."""
    if not bounded(low):
        return None, f"unstable already at {low}"
    if bounded(high):
        return None, f"still bounded at {high}"
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        if bounded(mid):
            low = mid
        else:
            high = mid
    return 0.5 * (low + high), f"+-{0.5 * (high - low):.2g}"


def estimate_scale(model, state) -> float:
    """The solver's critical estimate min sqrt(m/K_t), sqrt(I/K_r) [s] (its automatic dt at safety 1)."""
    probe = Solver(model, safety=1.0)
    probe.prepare(state)
    return _dt(state)


# ------------------------------------------------------------------------------------------ cases
def _measured_limits(make, scale: float, omega_max: float, steps: int) -> dict:
    """For gamma = 0.08 and 0: the largest safety factor f (fixed dt = f x ``scale``) whose run of
    ``steps`` stays bounded, against the prediction f = 2 / (sqrt(1 + gamma) omega_max scale)."""
    out = {}
    for gamma in (GAMMA, 0.0):
        limit = 2.0 / math.sqrt(1.0 + gamma)
        predicted = limit / (omega_max * scale)
        found, resolution = bisect_limit(
            lambda f, g=gamma: run_bounded(make, f * scale, g, steps), 0.5 * predicted, 1.5 * predicted
        )
        out[f"gamma_{gamma:g}"] = {
            "f_measured": found,
            "resolution": resolution,
            "f_predicted": predicted,
            "omega_dt_measured": None if found is None else found * scale * omega_max,
            "omega_dt_predicted": limit,
        }
    return out


def case_safety_sweep_chain(device):
    """Axial bonded chain (8 free spheres between fixed ones, motion along the chain only): the largest
    safety factor f (fixed dt = f x the solver's estimate) that stays bounded, with and without damping,
    against the prediction f = (2 / sqrt(1 + gamma)) / (omega_max x estimate)."""
    n = 8
    rng = np.random.default_rng(1)
    velocities = np.zeros((n, 3))
    velocities[:, 0] = rng.normal(0, 0.01, n)

    def make():
        model, state, _, _ = bonded_chain(device, n, platen_phase=Phase.MORTAR, velocities=velocities)
        return model, state

    model, state = make()
    scale = estimate_scale(model, state)
    k = _axial_bond_stiffness(R)
    omega_max = 2 * math.sqrt(k / _sphere_mass(MORTAR_CA, R)) * math.sin(n * math.pi / (2 * (n + 1)))
    out = {"omega_max": omega_max, "estimate_s": scale, "omega_max_x_estimate": omega_max * scale}
    out.update(_measured_limits(make, scale, omega_max, 3000))
    return "measured", 3000, scale, out


def case_safety_sweep_lattice(device):
    """3x3x3 bonded lattice, bottom layer fixed, all six DOF of the others excited, gamma = 0.08: the
    largest f (fixed dt = f x the solver's estimate) that stays bounded, against the prediction from the
    largest eigenfrequency of the linearised bond network (lattice_omega_max) and 2 / sqrt(1 + gamma)."""

    def make():
        return bonded_lattice(device, 3, seed=2)

    model, state = make()
    scale = estimate_scale(model, state)
    omega_max = lattice_omega_max(model, state)
    out = {"omega_max": omega_max, "estimate_s": scale, "omega_max_x_estimate": omega_max * scale}
    out.update(_measured_limits(make, scale, omega_max, 4000))
    # The default run for comparison: automatic dt (f = 0.5), gamma = 0.08.
    model, state = make()
    solver = Solver(model)
    e = kinetic_series(solver, state, 4000)
    out["default_f_0.5"] = {"max_kinetic_ratio": float(e.max() / e[0]), "omega_dt": omega_max * _dt(state)}
    return "measured", 4000, scale, out


def reaction_deviation(solver, state, right: int, rate: float, start: int, steps: int = 300) -> np.ndarray:
    """From step ``start`` on, ``steps`` values of the platen reaction on body ``right`` [N] less its
    quasi-static value ``rate`` x time (``rate`` [N/s]): the oscillation about the closed form."""
    solver.advance(state, start - state.step)
    deviation = []
    for _ in range(steps):
        solver.advance(state, 1)
        deviation.append(-state.body_force.numpy()[right][0] - rate * state.time)
    return np.asarray(deviation)


def case_platen_bond_1000x_rate_100x(device):
    """Chain with platen bonds 1000x stiffer, pulled at 100x the paper's tension speed, 20,000 steps:
    bounded? Amplitude of the platen-reaction oscillation early and late against k_w v / omega."""
    speed = 100 * PAPER_SPEED["tension"]
    stiff = dataclasses.replace(ELASTIC_BOND, wall_stiffness_factor=1000.0)
    model, state, _, right = bonded_chain(device, 2, stiff, platen_speed=speed)
    solver = Solver(model)
    k_m, k_w = _axial_bond_stiffness(R), _axial_bond_stiffness(R, 1000.0)
    mass = _sphere_mass(MORTAR_CA, R)
    omega = math.sqrt((k_w + 2 * k_m) / mass)
    k_total = 1.0 / (1.0 / k_m + 2.0 / k_w)
    amplitude = k_w * speed / omega
    windows = {}
    for start in (1000, 19_000):
        deviation = reaction_deviation(solver, state, right, k_total * 2 * speed, start)
        windows[f"steps_{start}"] = {
            "half_range_over_amplitude": float(0.5 * np.ptp(deviation) / amplitude),
            "mid_over_amplitude": float(0.5 * (deviation.max() + deviation.min()) / amplitude),
        }
    paper_amplitude = math.sqrt(_axial_bond_stiffness(R, 10.0) * mass) * PAPER_SPEED["tension"]
    out = {
        "omega_dt": omega * _dt(state),
        "amplitude_N": amplitude,
        "quasi_static_N_at_end": k_total * 2 * speed * state.time,
        **windows,
        "paper_rate_factor10_amplitude_N": paper_amplitude,
        "bond_strength_N": math.pi * R**2 * BOND_CA.tensile_strength,
    }
    return "stable", state.step, _dt(state), out


def _block_between_platens(device, platen_modulus_factor, speed, nx=3, nz=6):
    """Bonded cubic block (nx x nx x nz mortar spheres) between two kinematic layers of platen spheres
    of E x ``platen_modulus_factor``, unbonded to the block (compression), moving together at ``speed``."""
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    platen_material = dataclasses.replace(
        MORTAR_CA,
        name="platen",
        youngs_modulus=MORTAR_CA.youngs_modulus * platen_modulus_factor,
        friction=0.15,
    )
    platen = builder.add_material(platen_material)
    xy = np.stack(np.meshgrid(np.arange(nx), np.arange(nx), indexing="ij"), -1).reshape(-1, 2) * 2 * R
    for layer in range(-1, nz + 1):
        z = layer * 2 * R
        is_platen = layer in (-1, nz)
        v = 0.0 if not is_platen else (speed if layer == -1 else -speed)
        positions = np.column_stack([xy, np.full(len(xy), z)])
        velocities = np.tile([0.0, 0.0, v], (len(xy), 1))
        builder.add_spheres(
            positions,
            R,
            platen if is_platen else mortar,
            velocities=velocities,
            phase=Phase.PLATEN if is_platen else Phase.MORTAR,
            kinematic=is_platen,
        )
    model = builder.finalize(device)
    state = model.state()
    pairs = find_bond_pairs(model, state, ELASTIC_BOND.bond_gap_tolerance)
    phase = model.particle_phase.numpy()
    inside = (phase[pairs[:, 0]] != Phase.PLATEN) & (phase[pairs[:, 1]] != Phase.PLATEN)
    install_bonds(model, state, ELASTIC_BOND, pairs=pairs[inside])
    top = np.flatnonzero((model.body_flags.numpy() & 1) & (state.body_q.numpy()[:, 2] > 0))
    return model, state, top


def case_platen_contact_1000x(device):
    """Compression through frictional contacts with platens of 1000x the specimen's modulus, at 100x
    the paper's compression speed: the contact stiffness is in series, k = k_p k_s / (k_p + k_s), so it
    rises only from E R (like on like) to ~2 E R: dt falls by ~sqrt(2), not sqrt(1000)."""
    results = {}
    for factor in (1.0, 1000.0):
        speed = 100 * PAPER_SPEED["compression"]
        model, state, top = _block_between_platens(device, factor, speed)
        solver = Solver(model)
        nz, columns = 6, 9
        energies = kinetic_series(solver, state, 3000)
        k_bond = _axial_bond_stiffness(R)
        k_sphere = MORTAR_CA.normal_stiffness(R)
        k_contact = 1.0 / (1.0 / k_sphere + 1.0 / (k_sphere * factor))
        k_column = 1.0 / ((nz - 1) / k_bond + 2.0 / k_contact)
        expected = columns * k_column * 2 * speed * state.time
        reaction = state.body_force.numpy()[top][:, 2].sum()  # the block pushes the top platen up
        results[f"E_x{factor:g}"] = {
            "dt": _dt(state),
            "reaction_over_series_closed_form": float(reaction / expected),
            "max_kinetic_J": float(energies.max()),
        }
    ratio = results["E_x1"]["dt"] / results["E_x1000"]["dt"]
    return "stable", 3000, results["E_x1000"]["dt"], {**results, "dt_ratio_soft_over_stiff": ratio}


def case_basalt_bonds_small_pebbles(device):
    """Two-pebble basalt clumps of 0.45 mm pebbles on a 4x5x5 lattice, bonded with E = 73 GPa, random
    velocities and spins, default solver, 5000 steps; then the real limit of f (fixed dt = f x the
    initial estimate) against the default 0.5."""
    r = 0.45e-3
    bond = dataclasses.replace(
        ELASTIC_BOND, youngs_modulus=AGGREGATE_BASALT.youngs_modulus, poisson_ratio=0.25
    )

    def make():
        return basalt_dimer_lattice(device, (4, 5, 5), bond, anchor="bottom", radius=r)

    model, state = make()
    solver = Solver(model)
    solver.prepare(state)
    dt0 = _dt(state)
    e0 = solver.kinetic_energy(state)
    energies = kinetic_series(solver, state, 5000)
    scale = dt0 / 0.5
    found, resolution = bisect_limit(lambda f: run_bounded(make, f * scale, GAMMA, 2000), 0.5, 10.0, 8)
    out = {
        "bonds": model.bonds.count,
        "dt_initial": dt0,
        "dt_final": _dt(state),
        "max_kinetic_ratio": float(energies.max() / e0),
        "final_kinetic_ratio": float(energies[-1] / e0),
        "f_limit_measured": found,
        "resolution": resolution,
    }
    return "stable", 5000, dt0, out


def case_needle_clump(device):
    """Needles of 16 and 32 pebbles (inertia ratios ~190 and ~750) landing on a plane, spinning about
    their axis: stable? steps to rest; dt against the translational estimate alone sqrt(m / K_t)."""
    out = {}
    for pebbles in (16, 32):
        r = 0.5e-3
        g = 1.0e4
        model, body = landing_needle(device, pebbles, radius=r, gravity=g)
        i = model.body_index(body)
        moments = model.body_inertia.numpy()[i]
        state = model.state()
        solver = Solver(model, damping=0.7)
        mass = model.body_mass.numpy()[i]
        static = mass * g / (pebbles * 0.5 * AGGREGATE_BASALT.normal_stiffness(r))
        settled_at = None
        for _ in range(60):
            solver.advance(state, 500)
            z = state.particle_x.numpy()[:, 2]
            if abs(np.mean(r - z) / static - 1) < 1e-4 and np.ptp(z) < 1e-3 * static:
                settled_at = state.step
                break
        k_t = (
            pebbles
            * 2
            * (0.5 * AGGREGATE_BASALT.normal_stiffness(r) + 0.5 * AGGREGATE_BASALT.shear_stiffness(r))
        )
        out[f"pebbles_{pebbles}"] = {
            "inertia_ratio": float(moments.max() / moments.min()),
            "dt": _dt(state),
            "dt_translational_only": 0.5 * math.sqrt(mass / k_t),
            "settled_at_step": settled_at,
            "mean_overlap_over_closed_form": float(np.mean(r - z) / static),
        }
    return "stable", state.step, _dt(state), out


def case_overlap_through(device):
    """A bonded kinematic pair driven through each other to a centre distance of 0 and beyond: forces at
    overlaps 0.5 R, 1.0 R, 1.9 R, 1.999 R, and after the centres have crossed."""
    speed = 50.0
    dt = 1e-8
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    a = builder.add_sphere((0.0, 0.0, 0.0), R, mortar, kinematic=True)
    b = builder.add_sphere((2 * R, 0.0, 0.0), R, mortar, velocity=(-speed, 0, 0), kinematic=True)
    model = builder.finalize(device)
    a, b = model.body_index(a), model.body_index(b)
    state = model.state()
    install_bonds(model, state, ELASTIC_BOND, pairs=[(a, b)])
    solver = Solver(model, dt=dt, steps_per_block=10)
    k = _axial_bond_stiffness(R)
    rows = []
    for target in (0.5, 1.0, 1.9, 1.999, 2.001, 2.5):
        solver.advance(state, round(target * R / (speed * dt)) - state.step)
        x = state.body_q.numpy().copy()
        x[b, 0] += speed * dt  # the forces were computed one step back
        separation = x[b, 0] - x[a, 0]
        force = state.body_force.numpy()[a].copy()
        rows.append(
            {
                "centre_offset_over_R": float(separation / R),
                "force_on_fixed_x_N": float(force[0]),
                "linear_law_N": float(-k * (2 * R - abs(separation)) * np.sign(separation)),
                "finite": bool(np.all(np.isfinite(force))),
            }
        )
    return "stable", state.step, dt, {"rows": rows, "bond_state": solver.bond_counts(state)}


def case_rejections(device):
    """The build-time rejections and the messages a user sees."""
    messages = {}
    attempts = {
        "zero_modulus": lambda: Material("m", 2200.0, 0.0, 0.2, 0.5),
        "negative_modulus": lambda: Material("m", 2200.0, -1e9, 0.2, 0.5),
        "zero_bond_modulus": lambda: dataclasses.replace(BOND_CA, youngs_modulus=0.0),
        "zero_itz_factor": lambda: dataclasses.replace(BOND_CA, itz_stiffness_factor=0.0),
        "zero_wall_factor": lambda: dataclasses.replace(BOND_CA, wall_stiffness_factor=0.0),
        "safety_above_1": lambda: SolverOptions(safety=1.5),
    }

    def near_zero_mass():
        builder = ModelBuilder()
        builder.add_sphere(
            (0, 0, 0), R, builder.add_material(Material("placeholder", 1e-15, 20.4e9, 0.2, 0.5))
        )
        builder.finalize(device)

    attempts["near_zero_mass"] = near_zero_mass
    for name, attempt in attempts.items():
        try:
            attempt()
            messages[name] = None
        except ValidationError as exc:
            messages[name] = str(exc)
    return "error", 0, None, messages


def case_float32_paper_rate(device):
    """What float32 positions would do at the paper's rate: a platen step v dt = 2.5e-4 m/s x 4e-8 s
    added 100,000 times at coordinates 0.005, 0.08, 0.156 m; the bond-force quantum k̄_nĀ x spacing
    against the bond strength; and the float64 guard's message for a dt too small to resolve."""
    step = PAPER_SPEED["tension"] * 4e-8
    rows = {}
    for x0 in (0.005, 0.08, 0.156):
        x32, x64 = np.float32(x0), np.float64(x0)
        for _ in range(100_000):
            x32 = np.float32(x32 + np.float32(step))
            x64 = x64 + step
        travel = 100_000 * step
        rows[f"x0_{x0:g}"] = {
            "float32_spacing_m": float(np.spacing(np.float32(x0))),
            "float64_spacing_m": float(np.spacing(np.float64(x0))),
            "float32_travel_over_exact": float((np.float64(x32) - np.float64(np.float32(x0))) / travel),
            "float64_travel_error": float((x64 - x0) / travel - 1.0),
        }
    k = _axial_bond_stiffness(R)
    strength = math.pi * R**2 * BOND_CA.tensile_strength
    quantum = k * float(np.spacing(np.float32(0.08)))
    model, state, _, _ = bonded_chain(device, 2, platen_speed=PAPER_SPEED["tension"])
    try:
        Solver(model, dt=1e-14).advance(state, 10)
        guard = None
    except SimulationError as exc:
        guard = str(exc)
    out = {
        "travel": rows,
        "bond_force_quantum_float32_N": quantum,
        "bond_strength_N": strength,
        "quantum_over_strength": quantum / strength,
        "guard_message_dt_1e-14": guard,
    }
    return "measured", 100_000, 4e-8, out


CASES = {
    "safety-sweep-chain": case_safety_sweep_chain,
    "safety-sweep-lattice": case_safety_sweep_lattice,
    "platen-bond-1000x-rate-100x": case_platen_bond_1000x_rate_100x,
    "platen-contact-1000x-rate-100x": case_platen_contact_1000x,
    "basalt-bonds-small-pebbles": case_basalt_bonds_small_pebbles,
    "needle-clumps": case_needle_clump,
    "overlap-through": case_overlap_through,
    "build-time-rejections": case_rejections,
    "float32-paper-rate": case_float32_paper_rate,
}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default=None, help="cpu, cuda, cuda:0 (default: Warp's)")
    parser.add_argument("--case", nargs="*", choices=sorted(CASES), help="run only these cases")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device)
    name = device.name if device.is_cuda else "cpu"
    for case in args.case or CASES:
        start = time.perf_counter()
        try:
            outcome, steps, dt, numbers = CASES[case](str(device))
        except Exception as exc:  # a case that fails unexpectedly is reported, not hidden
            outcome, steps, dt, numbers = "failed", None, None, f"{type(exc).__name__}: {exc}"
        line = {
            "case": case,
            "device": name,
            "outcome": outcome,
            "steps": steps,
            "dt": dt,
            "result": numbers,
            "wall_s": round(time.perf_counter() - start, 2),
        }
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
