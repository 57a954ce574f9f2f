"""Verification cases of bonded structures (docs/spec.md §3, §10): many bonds, chains, a block pulled apart.

Where :mod:`warpdem.verification.bond` checks one bond between two kinematic balls, these cases check
what follows from many bonds acting together, against closed forms or exact discrete solutions:

* ``bond-variation`` — the seeded 3 % variation of strengths and modulus over ~10⁵ installed bonds;
* ``cantilever-tip`` — a clamped chain of 21 bonded balls: tip flexibility against the exact discrete
  chain (stiffness matrix assembled from the bond law) and Timoshenko beam theory;
* ``chain-wave-speed`` — the axial front speed along 200 bonded balls, ℓ√(k̄_nĀ/m);
* ``crack-records`` — the crack events of a bonded lattice pulled apart: one per failed bond, finite,
  in range, and located on the segment between the two centres.

The geometry (R = 1.33 mm Group-CA mortar balls, ``MORTAR_CA``), the bond model without variation and
the generic frame (n0, t0, b0) are those of the two-ball rig of :mod:`warpdem.verification.bond`.
Every case is ``case_<name>(device) -> list[Check]``; :data:`STRUCTURE_CASES` lists them by name.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from warpdem.bond_params import BOND_CA, ContactClass
from warpdem.bonds import install_bonds
from warpdem.builder import ModelBuilder
from warpdem.materials import MORTAR_CA
from warpdem.model import Phase
from warpdem.solver import Solver

from .bond import (
    BINORMAL,
    BOND,
    MODE_TENSION,
    MODES,
    MORTAR,
    NORMAL,
    RADIUS,
    STATUS_INTACT,
    STATUS_RESIDUAL,
    TANGENT,
    _max_rel,
)
from .core import Check, check_below, check_close, check_true

SPACING = 2.0 * RADIUS  #: ℓ, centre distance of touching equal balls [m]


def _chain_scene(device: str, count: int, chains: int, kinematic, bond_model, origin_step=None):
    """``chains`` straight chains of ``count`` touching mortar balls along n0, each bonded in a line.

    ``kinematic(k)`` says whether ball k of a chain is kinematic. Returns (model, state, index) with
    index[c, k] the stored body index of ball k of chain c (a sphere's particle has the same index).
    """
    builder = ModelBuilder()
    mat = builder.add_material(MORTAR_CA)
    step = np.zeros(3) if origin_step is None else np.asarray(origin_step, dtype=np.float64)
    handles = [
        [
            builder.add_sphere(
                c * step + k * SPACING * NORMAL, RADIUS, mat, phase=Phase.MORTAR, kinematic=kinematic(k)
            )
            for k in range(count)
        ]
        for c in range(chains)
    ]
    model = builder.finalize(device)
    state = model.state()
    index = np.array([[model.body_index(h) for h in row] for row in handles])
    start = model.body_particle_start.numpy()
    pairs = np.concatenate([np.stack([start[row[:-1]], start[row[1:]]], axis=1) for row in index])
    install_bonds(model, state, bond_model, pairs=pairs)
    return model, state, index


def _automatic_dt(model, state) -> float:
    """The engine's automatic step for this scene (docs/spec.md §6), to run it at a fixed step."""
    probe = Solver(model, damping=0.0)
    probe.prepare(state)
    return float(state.dt.numpy()[0])


# ------------------------------------------------------------------------------------- bond-variation
LATTICE_SIDE = 33  #: balls per edge of the cubic lattice: 3 · 33² · 32 = 104 544 bonds
SEED = 11
OTHER_SEED = 12


def _truncated_normal_sd(truncation: float) -> float:
    """Standard deviation of N(0, 1) truncated at ± ``truncation``: √(1 − 2 a φ(a) / (2 Φ(a) − 1))."""
    a = truncation
    pdf = math.exp(-0.5 * a * a) / math.sqrt(2.0 * math.pi)
    mass = math.erf(a / math.sqrt(2.0))
    return math.sqrt(1.0 - 2.0 * a * pdf / mass)


def _lattice_bonds(device: str, seed: int, pairs=None):
    """A touching simple-cubic lattice of LATTICE_SIDE³ mortar balls bonded with BOND_CA (3 % variation).

    Returns (bonds, pairs): the first call finds the touching pairs with the engine's neighbour search;
    passing ``pairs`` back bonds the same pairs (same order) without searching again.
    """
    side = LATTICE_SIDE
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    builder = ModelBuilder()
    mat = builder.add_material(MORTAR_CA)
    builder.add_spheres(grid * SPACING, RADIUS, mat, phase=Phase.MORTAR)
    model = builder.finalize(device)
    state = model.state()
    bonds = install_bonds(model, state, BOND_CA, seed=seed, pairs=pairs)
    return bonds, np.stack([bonds.i.numpy(), bonds.j.numpy()], axis=1)


def case_bond_variation(device: str = "cpu") -> list[Check]:
    """Per-bond strength and modulus factors of ~10⁵ installed bonds: mean 1, CoV 3 %, seeded.

    A touching 33³ cubic lattice (104 544 mortar-mortar bonds, BOND_CA: ℵ_s = ℵ_e = 0.03, truncated at
    ± 3 σ) is bonded by :func:`~warpdem.bonds.install_bonds`. The factors are read back from what was
    installed: strength factor = σ̄_t / σ_t (and σ̄_c / σ_c, c̄ / c, which must be the same factor),
    modulus factor = k̄_n / (E/L) (and k̄_s / (E/(2(1+ν)L))). Checked: mean 1 ± 0.002, CoV 0.03 ± 0.001
    (the truncation lowers the CoV to 0.0296, checked to 1 % — the sampling error is 0.2 %), truncation,
    independence of the two factors (|correlation| < 0.02, 6 sampling standard errors), equality with
    ``BondModel.random_factors`` drawn from the same seed, and reproducibility: the same pairs bonded
    again with the same seed give identical arrays, with another seed different ones.
    """
    name = "bond-variation"
    bm = BOND_CA
    bonds, pairs = _lattice_bonds(device, SEED)
    count = bonds.count
    kn0, ks0 = bm.stiffness(RADIUS, RADIUS, ContactClass.MORTAR)
    classes = bonds.contact_class.numpy()
    arrays = {k: getattr(bonds, k).numpy().copy() for k in ("kn", "ks", "tensile", "compressive", "cohesion")}
    strength = arrays["tensile"] / bm.tensile_strength
    modulus = arrays["kn"] / kn0
    expected_strength, expected_modulus = bm.random_factors(count, np.random.default_rng(SEED))
    sd_truncated = _truncated_normal_sd(bm.variation_truncation)
    checks = [
        check_true(name, "installed bonds >= 1e5", count >= 100_000, count),
        check_true(
            name, "all bonds mortar-mortar", bool(np.all(classes == int(ContactClass.MORTAR))), len(classes)
        ),
    ]
    for label, f, cv in (("strength", strength, bm.strength_cv), ("modulus", modulus, bm.modulus_cv)):
        mean = float(f.mean())
        cov = float(f.std() / mean)
        checks += [
            check_close(name, f"{label} factor: mean", 1.0, mean, 0.002),
            check_close(name, f"{label} factor: CoV (0.03 ± 0.001)", cv, cov, 0.001 / cv),
            check_close(name, f"{label} factor: CoV vs ±3σ-truncated normal", cv * sd_truncated, cov, 0.01),
            check_below(
                name,
                f"{label} factor: max |f - 1| / (3 cv) - 1 (truncation at ±3σ)",
                1e-12,
                max(0.0, float(np.max(np.abs(f - 1.0))) / (bm.variation_truncation * cv) - 1.0),
            ),
        ]
    corr = float(np.corrcoef(strength, modulus)[0, 1])
    checks += [
        check_below(name, "|correlation(strength factor, modulus factor)|", 0.02, abs(corr)),
        check_below(
            name,
            "σ̄_c / σ_c and c̄ / c vs σ̄_t / σ_t (one strength factor per bond)",
            1e-14,
            max(
                _max_rel(arrays["compressive"] / bm.compressive_strength, strength),
                _max_rel(arrays["cohesion"] / bm.cohesion, strength),
            ),
        ),
        check_below(
            name,
            "k̄_s / k̄_s0 vs k̄_n / k̄_n0 (one modulus factor per bond)",
            1e-14,
            _max_rel(arrays["ks"] / ks0, modulus),
        ),
        check_below(
            name,
            "installed σ̄_t, σ̄_c, c̄ vs base × random_factors(same seed) (max rel.)",
            1e-14,
            max(
                _max_rel(arrays["tensile"], bm.tensile_strength * expected_strength),
                _max_rel(arrays["compressive"], bm.compressive_strength * expected_strength),
                _max_rel(arrays["cohesion"], bm.cohesion * expected_strength),
            ),
        ),
        check_below(
            name,
            "installed k̄_n, k̄_s vs base × random_factors(same seed) (max rel.)",
            1e-14,
            max(
                _max_rel(arrays["kn"], kn0 * expected_modulus), _max_rel(arrays["ks"], ks0 * expected_modulus)
            ),
        ),
    ]
    again, _ = _lattice_bonds(device, SEED, pairs)
    other, _ = _lattice_bonds(device, OTHER_SEED, pairs)
    same = all(np.array_equal(getattr(again, k).numpy(), v) for k, v in arrays.items())
    equal_fraction = max(float(np.mean(getattr(other, k).numpy() == v)) for k, v in arrays.items())
    checks += [
        check_true(name, f"same seed ({SEED}), same pairs: identical k̄_n, k̄_s, σ̄_t, σ̄_c, c̄", same),
        check_below(
            name,
            f"other seed ({OTHER_SEED}): fraction of bonds with an unchanged value (worst array)",
            1e-3,
            equal_fraction,
        ),
    ]
    return checks


# ------------------------------------------------------------------------------------- cantilever-tip
CANTILEVER_BALLS = 21  #: balls per chain: ball 0 clamped, ball 20 the tip, N = 20 bonds, L = N ℓ
TIP_DEFLECTION = 5.0e-7  #: prescribed tip deflection along t0 [m] (tip rotation ~ 1.4e-5 rad)
TIP_ROTATION = 2.5e-5  #: prescribed tip rotation about b0 [rad]
RAMP_STEPS = 1000
RELAX_CHUNK = 5000
RELAX_MAX = 200_000
RELAX_TOLERANCE = 1.0e-8  #: stop when the tip reactions change less than this (relative) over a chunk
#: The bond of the rig, strengths × 1e3: the dynamic ramp cannot break anything.
STRONG = dataclasses.replace(
    BOND,
    tensile_strength=BOND.tensile_strength * 1e3,
    compressive_strength=BOND.compressive_strength * 1e3,
    cohesion=BOND.cohesion * 1e3,
)


def _chain_stiffness(bonds: int, ks_area: float, kn_inertia: float, radius: float) -> np.ndarray:
    """In-plane stiffness matrix of a straight chain of ``bonds`` bonds (nodes 0..bonds), DOFs
    (u_k, θ_k) = (deflection along t0, rotation about b0 = n0 × t0) of each ball, from the bond law.

    Each bond (a, b = a + 1) has its contact point at mid-length, lever arms R from both centres, so its
    sliding is s = u_b − u_a − R (θ_a + θ_b) and its relative rotation θ_b − θ_a; the bond's energy is
    ½ k̄_sĀ s² + ½ k̄_nĪ (θ_b − θ_a)² (F_s = −k̄_sĀ s on b, M_b = −k̄_nĪ (θ_b − θ_a), torque about b's
    centre −R F_s + M_b: kernels/bonds.py). The axial and twisting DOFs decouple at small deflection.
    """
    dofs = 2 * (bonds + 1)
    k = np.zeros((dofs, dofs))
    for a in range(bonds):
        b = a + 1
        sliding = np.zeros(dofs)
        sliding[[2 * b, 2 * a, 2 * a + 1, 2 * b + 1]] = (1.0, -1.0, -radius, -radius)
        rotation = np.zeros(dofs)
        rotation[[2 * b + 1, 2 * a + 1]] = (1.0, -1.0)
        k += ks_area * np.outer(sliding, sliding) + kn_inertia * np.outer(rotation, rotation)
    return k


def case_cantilever_tip(device: str = "cpu") -> list[Check]:
    """Tip flexibility of a clamped chain of bonded balls: exact discrete chain and Timoshenko theory.

    Formulation (exact, and free of any external-force API): two identical straight chains of 21 bonded
    balls along n0 (N = 20 bonds, L = N ℓ, ℓ = 2R), ball 0 kinematic at rest (the clamp: no
    translation, no spin), the tip ball kinematic too. The tip of chain A is moved along t0 by δ (spin
    zero), the tip of chain B rotated about b0 by θ (no translation), over 1000 steps; then both tips are
    held and the 19 free balls relax to static equilibrium (local damping γ = 0.7, which does not change
    the equilibrium). The reactions of the chains on the tips (``state.body_force`` / ``body_torque`` of
    the kinematic tip, which include the levers (c − x) × F) give the 2 × 2 tip stiffness K (load
    (F, M) = −reaction per unit δ, θ), and its inverse C = K⁻¹ is the tip flexibility: the deflection and
    rotation under a tip force (C[:, 0]) and under a tip moment (C[:, 1]) of the free-tip cantilever.

    Compared with: (1) the exact discrete chain — the stiffness matrix of :func:`_chain_stiffness`
    statically condensed onto the tip — to 1e-4, and its interior deflection profile; (2) Timoshenko
    beam theory, EI = k̄_nĪℓ, GA_s = k̄_sĀℓ: tip force δ = FL³/(3EI) + FL/(GA_s), θ = FL²/(2EI); tip
    moment δ = ML²/(2EI), θ = ML/EI, within 2 % (the discrete chain differs by 1/(4N²) = 6e-4 in δ/F:
    its bending is a midpoint rule over the bonds). Also: reciprocity (K symmetric), equilibrium of the
    free balls, no out-of-plane reaction, no failure. Group-CA bond stiffness, strengths × 1e3, no
    variation.

    Amplitudes: the engine is geometrically exact, the comparison linear. A deflected chain whose tip
    keeps its axial position stretches (second order in δ), and that membrane tension stiffens it by a
    relative ~(δ/δ₀)² with δ₀ ≈ 1.4e-3 m (measured 2e-6 at δ = 2e-6 m, 2e-4 at 2e-5 m); at the δ = 5e-7 m,
    θ = 2.5e-5 rad used here it is ~1e-7. The floor of the equilibrium checks is float64 rounding of the
    positions (k̄_nĀ × ulp(x) ≈ 3e-10 N, ~1e-7 of the tip force).
    """
    name = "cantilever-tip"
    n_bonds = CANTILEVER_BALLS - 1
    tip = n_bonds
    model, state, index = _chain_scene(
        device, CANTILEVER_BALLS, 2, lambda k: k in (0, tip), STRONG, origin_step=10.0 * RADIUS * BINORMAL
    )
    dt = _automatic_dt(model, state)
    solver = Solver(model, dt=dt, damping=0.7)
    x0 = state.body_q.numpy().copy()
    tip_a, tip_b = index[0, tip], index[1, tip]

    def prescribe(v_a, w_b):
        v = state.body_v.numpy().copy()
        w = state.body_w.numpy().copy()
        v[tip_a] = v_a
        w[tip_b] = w_b
        state.body_v.assign(v)
        state.body_w.assign(w)

    prescribe(TIP_DEFLECTION / (RAMP_STEPS * dt) * TANGENT, TIP_ROTATION / (RAMP_STEPS * dt) * BINORMAL)
    solver.advance(state, RAMP_STEPS)
    prescribe(np.zeros(3), np.zeros(3))

    def reactions() -> np.ndarray:
        f = state.body_force.numpy()
        t = state.body_torque.numpy()
        return np.array([f[tip_a] @ TANGENT, t[tip_a] @ BINORMAL, f[tip_b] @ TANGENT, t[tip_b] @ BINORMAL])

    previous = reactions()
    change = math.inf
    relaxed = 0
    while relaxed < RELAX_MAX and change > RELAX_TOLERANCE:
        solver.advance(state, RELAX_CHUNK)
        relaxed += RELAX_CHUNK
        current = reactions()
        change = float(np.max(np.abs(current - previous) / np.abs(current)))
        previous = current

    x = state.body_q.numpy()
    f = state.body_force.numpy()
    t = state.body_torque.numpy()
    delta = float((x[tip_a] - x0[tip_a]) @ TANGENT)
    theta = TIP_ROTATION  # ω Δt × ramp steps (spheres carry no orientation; the bond integrates the spin)
    # Load on the tip = minus the chain's reaction; columns: per unit δ (chain A), per unit θ (chain B).
    k_engine = -np.array(
        [[previous[0] / delta, previous[2] / theta], [previous[1] / delta, previous[3] / theta]]
    )
    c_engine = np.linalg.inv(k_engine)

    cf = MORTAR
    k_full = _chain_stiffness(n_bonds, cf["ks_area"], cf["kn_inertia"], RADIUS)
    free = np.arange(2, 2 * tip)
    end = np.array([2 * tip, 2 * tip + 1])
    k_ff = k_full[np.ix_(free, free)]
    k_fe = k_full[np.ix_(free, end)]
    k_exact = k_full[np.ix_(end, end)] - k_full[np.ix_(end, free)] @ np.linalg.solve(k_ff, k_fe)
    c_exact = np.linalg.inv(k_exact)
    length = n_bonds * SPACING
    ei = cf["kn_inertia"] * SPACING
    ga = cf["ks_area"] * SPACING
    c_timo = np.array(
        [[length**3 / (3 * ei) + length / ga, length**2 / (2 * ei)], [length**2 / (2 * ei), length / ei]]
    )
    labels = (
        ("tip force: deflection δ/F [m/N]", 0, 0),
        ("tip force: rotation θ/F [rad/N]", 1, 0),
        ("tip moment: deflection δ/M [m/(N m)]", 0, 1),
        ("tip moment: rotation θ/M [rad/(N m)]", 1, 1),
    )
    checks = [
        check_close(name, f"{label} vs exact discrete chain", c_exact[r, c], c_engine[r, c], 1e-4)
        for label, r, c in labels
    ]
    checks += [
        check_close(
            name, f"{label} vs Timoshenko (EI = k̄_nĪℓ, GA_s = k̄_sĀℓ)", c_timo[r, c], c_engine[r, c], 0.02
        )
        for label, r, c in labels
    ]
    # Interior deflection profile of both chains against the exact discrete solution.
    profile = []
    expected_profile = []
    for chain, load in ((0, (delta, 0.0)), (1, (0.0, theta))):
        u = -np.linalg.solve(k_ff, k_fe @ np.asarray(load))
        expected_profile.append(u[0::2])
        profile.append((x[index[chain, 1:tip]] - x0[index[chain, 1:tip]]) @ TANGENT)
    profile_error = max(
        float(np.max(np.abs(p - e)) / np.max(np.abs(e)))
        for p, e in zip(profile, expected_profile, strict=True)
    )
    interior = index[:, 1:tip].ravel()
    tips = np.array([tip_a, tip_b])
    in_plane = np.array([abs(previous[0]), abs(previous[2])])
    # Out of the bending plane (n0, t0): force along b0, moments about n0 and t0. (The axial force along n0
    # is the chain's membrane tension, second order in the deflection: ~1 % of the tip force for chain A.)
    out_force = np.abs(f[tips] @ BINORMAL) / in_plane
    out_torque = np.abs(np.stack([t[tips] @ NORMAL, t[tips] @ TANGENT], axis=1)).max(axis=1) / (
        in_plane * length
    )
    checks += [
        check_below(
            name,
            "interior deflections vs exact discrete chain (max |error| / max |u|, both chains)",
            1e-4,
            profile_error,
        ),
        check_below(
            name,
            "reciprocity: |K_Fθ - K_Mδ| / |K_Mδ| (tip stiffness symmetric)",
            1e-4,
            abs(k_engine[0, 1] - k_engine[1, 0]) / abs(k_engine[1, 0]),
        ),
        check_below(
            name,
            f"relaxation: relative change of the tip reactions over the last {RELAX_CHUNK} steps",
            1e-6,
            change,
        ),
        check_below(
            name,
            "equilibrium: max |force on a free ball| / |tip force|",
            1e-5,
            float(np.max(np.linalg.norm(f[interior], axis=1)) / in_plane.min()),
        ),
        check_below(
            name,
            "out of plane: tip force along b0 / in-plane, tip moment about n0, t0 / (in-plane force × L)",
            1e-5,
            float(max(out_force.max(), out_torque.max())),
        ),
        check_close(name, "crack events (strengths × 1e3)", 0.0, len(solver.crack_events()["bond"]), 0.0),
    ]
    return checks


# ----------------------------------------------------------------------------------- chain-wave-speed
WAVE_BALLS = 200
WAVE_STATIONS = (20, 180)
WAVE_STEP = 1.0e-8  #: displacement step imposed on ball 0 in one time step [m]
#: docs/spec.md §10: long-wave speed of a bonded chain of CA mortar balls [m/s] (printed to 5 digits).
TABLE_WAVE_SPEED = 3729.5


def case_chain_wave_speed(device: str = "cpu") -> list[Check]:
    """Axial front speed along a chain of 200 bonded balls = ℓ√(k̄_nĀ/m) within 1 %.

    Ball 0 (kinematic) is moved along the chain axis n0 by a = 1e-8 m in one step and held: a
    displacement step at the end of a free chain of Group-CA mortar balls (automatic Δt, no damping).
    Far from the source the discrete chain spreads the step into an Airy front that travels at the
    long-wave speed c₀ = ℓ ω₀, ω₀ = √(k̄_nĀ/m): u_k(t) ≈ a ∫_ξ^∞ Ai, ξ = (k − ω₀t) / (ω₀t/8)^⅓, so the
    front crosses a/3 (∫₀^∞ Ai = 1/3) at t = k/ω₀ independent of its widening. The arrival at a ball is
    the first time (linearly interpolated between steps) its axial displacement reaches a/3; the speed
    is (k₂ − k₁) ℓ / (t₂ − t₁) between stations 20 and 180 (before the reflection from the free end
    arrives). The same speed from the a/2 crossings (shifted by the widening, ~0.4 %) shows the result
    does not hinge on the threshold. c₀ is also checked against docs/spec.md §10's 3729.5 m/s.
    """
    name = "chain-wave-speed"
    model, state, index = _chain_scene(device, WAVE_BALLS, 1, lambda k: k == 0, BOND)
    index = index[0]
    c0 = MORTAR["chain_wave_speed"]
    solver = Solver(model, damping=0.0, steps_per_block=100)
    solver.prepare(state)
    dt = float(state.dt.numpy()[0])
    far = max(WAVE_STATIONS)
    steps = int(math.ceil(1.15 * far * SPACING / c0 / dt))
    x0 = state.body_q.numpy()[index] @ NORMAL
    record = np.zeros((steps + 1, len(index)))
    times = np.zeros(steps + 1)
    for step in range(steps):
        if step in (0, 1):
            v = state.body_v.numpy().copy()
            v[index[0]] = (WAVE_STEP / dt) * NORMAL if step == 0 else np.zeros(3)
            state.body_v.assign(v)
        solver.advance(state, 1)
        record[step + 1] = state.body_q.numpy()[index] @ NORMAL - x0
        times[step + 1] = state.time

    def arrival(ball: int, fraction: float) -> float:
        u = record[:, ball]
        level = fraction * WAVE_STEP
        above = np.flatnonzero(u >= level)
        if len(above) == 0 or above[0] == 0:
            return math.nan
        i = above[0]
        return float(times[i - 1] + (level - u[i - 1]) / (u[i] - u[i - 1]) * (times[i] - times[i - 1]))

    k1, k2 = WAVE_STATIONS
    speeds = {}
    for fraction in (1.0 / 3.0, 0.5):
        t1, t2 = arrival(k1, fraction), arrival(k2, fraction)
        speeds[fraction] = (k2 - k1) * SPACING / (t2 - t1)
    held = record[-1, 0]
    return [
        check_close(name, "long-wave speed ℓ√(k̄_nĀ/m) vs docs/spec.md §10 [m/s]", TABLE_WAVE_SPEED, c0, 2e-5),
        check_close(
            name, f"front speed, a/3 crossings at balls {k1} and {k2} [m/s]", c0, speeds[1 / 3], 0.01
        ),
        check_close(name, f"front speed, a/2 crossings at balls {k1} and {k2} [m/s]", c0, speeds[0.5], 0.01),
        check_close(name, "imposed step at ball 0 [m]", WAVE_STEP, held, 1e-9),
        check_close(name, "crack events", 0.0, len(solver.crack_events()["bond"]), 0.0),
    ]


# -------------------------------------------------------------------------------------- crack-records
BLOCK_SHAPE = (6, 6, 10)  #: balls along x, y, z of the pulled block
PULL_SPEED = 0.1  #: top layer velocity along +z [m/s]
PULL_STEPS = 3000  #: ~1.6e-5 m of opening, ~40 δ* per bond layer
AGGREGATE_FRACTION = 0.2  #: balls made fine aggregate, so their bonds are ITZ (break with no residual)
CRACK_SEED = 5
SEGMENT_TOLERANCE = 1.0e-9  #: [m]


def case_crack_records(device: str = "cpu") -> list[Check]:
    """Crack events of a bonded block pulled apart: one per failed bond, finite, in range, well placed.

    A touching 6 × 6 × 10 simple-cubic block of R = 1.33 mm balls, 20 % of them fine aggregate (their
    bonds ITZ: a tensile failure breaks them outright) and the rest mortar (a tensile failure enters the
    residual state), bonded with BOND_CA (3 % variation, seed 5). The bottom layer is kinematic at rest,
    the top layer kinematic moving up at 0.1 m/s; 3000 steps (automatic Δt, no damping) open the block
    by ~1.6e-5 m, ~40 tensile failure openings per bond layer. The run goes one step per block, keeping
    the positions at the start of every step in which bonds failed (a bond's contact point is computed
    from those).

    Checked: #events = #residual + #broken (``bond_counts``) and both occur; each bond has at most one
    event and the failed bonds are exactly the non-intact ones; every field finite; mode in {0, 1, 2},
    class in {0, 1, 2} and equal to the bond's; residual bonds failed in tension and are mortar; the
    event's strengths are the bond's; its step is one in which bonds failed and its time the clock at
    the start of that step; its position lies on the segment between the two centres (within 1e-9 m)
    and its normal is the unit vector from the first centre to the second.
    """
    name = "crack-records"
    nx, ny, nz = BLOCK_SHAPE
    rng = np.random.default_rng(CRACK_SEED)
    builder = ModelBuilder()
    mat = builder.add_material(MORTAR_CA)
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                aggregate = rng.random() < AGGREGATE_FRACTION
                builder.add_sphere(
                    np.array([i, j, k]) * SPACING,
                    RADIUS,
                    mat,
                    velocity=(0.0, 0.0, PULL_SPEED if k == nz - 1 else 0.0),
                    phase=Phase.FINE_AGGREGATE if aggregate else Phase.MORTAR,
                    kinematic=k in (0, nz - 1),
                )
    model = builder.finalize(device)
    state = model.state()
    bonds = install_bonds(model, state, BOND_CA, seed=CRACK_SEED)
    solver = Solver(model, damping=0.0)
    at_failure: dict[int, tuple[np.ndarray, float]] = {}
    intact = bonds.count
    for _ in range(PULL_STEPS):
        x = state.particle_x.numpy().copy()
        time, step = state.time, state.step
        solver.advance(state, 1)
        now = solver.bond_history[-1][1]
        if now < intact:
            at_failure[step] = (x, time)
        intact = now

    ev = solver.crack_events()
    counts = solver.bond_counts(state)
    status = state.bond_status.numpy()
    bi, bj = bonds.i.numpy(), bonds.j.numpy()
    bond_class = bonds.contact_class.numpy()
    count = len(ev["bond"])
    b = ev["bond"].astype(np.int64)
    in_range = bool(np.all((b >= 0) & (b < bonds.count)))
    b = np.clip(b, 0, bonds.count - 1)
    finite = all(np.all(np.isfinite(np.asarray(v, dtype=np.float64))) for v in ev.values())
    failed = set(np.flatnonzero(status != STATUS_INTACT).tolist())
    residual = status[b] == STATUS_RESIDUAL
    radius = model.particle_radius.numpy()

    # Geometry at the start of each event's step.
    recorded = np.array([int(s) in at_failure for s in ev["step"]], dtype=bool)
    segment = np.full(count, math.inf)
    normal_error = np.full(count, math.inf)
    point_error = np.full(count, math.inf)
    time_error = np.full(count, math.inf)
    for e in np.flatnonzero(recorded):
        x, time = at_failure[int(ev["step"][e])]
        xi, xj = x[bi[b[e]]], x[bj[b[e]]]
        d = xj - xi
        dist = float(np.linalg.norm(d))
        n = d / dist
        c = ev["position"][e]
        along = float(np.clip((c - xi) @ n, 0.0, dist))
        segment[e] = float(np.linalg.norm(c - (xi + along * n)))
        normal_error[e] = float(np.linalg.norm(ev["normal"][e] - n))
        overlap = radius[bi[b[e]]] + radius[bj[b[e]]] - dist
        point_error[e] = float(np.linalg.norm(c - (xi + n * (radius[bi[b[e]]] - 0.5 * overlap))))
        time_error[e] = abs(float(ev["time"][e]) - time) / max(time, 1e-300)

    def worst(a: np.ndarray) -> float:
        return float(a.max()) if len(a) else 0.0

    return [
        check_true(name, "bonds failed (events > 0)", count > 0, count),
        check_true(
            name, "residual bonds occurred (mortar, tension)", counts["residual"] > 0, counts["residual"]
        ),
        check_true(name, "broken bonds occurred (ITZ, tension)", counts["broken"] > 0, counts["broken"]),
        check_close(
            name, "events = residual + broken bonds", counts["residual"] + counts["broken"], count, 0.0
        ),
        check_close(
            name, "distinct bonds among the events (at most one event per bond)", count, len(set(b)), 0.0
        ),
        check_true(name, "event bond indices in range", in_range),
        check_true(name, "bonds with an event = bonds not intact", set(b.tolist()) == failed, len(failed)),
        check_true(name, "every event field finite", finite),
        check_true(name, f"modes in range ({MODES})", bool(np.all(np.isin(ev["mode"], (0, 1, 2))))),
        check_true(
            name,
            "classes in range (0 mortar, 1 ITZ, 2 wall) and equal to the bond's",
            bool(
                np.all(np.isin(ev["contact_class"], (0, 1, 2)))
                and np.all(ev["contact_class"] == bond_class[b])
            ),
        ),
        check_true(
            name,
            "residual bonds failed in tension and are mortar",
            bool(np.all(ev["mode"][residual] == MODE_TENSION) and np.all(bond_class[b[residual]] == 0)),
            int(residual.sum()),
        ),
        check_below(
            name,
            "event strengths vs the bond's σ̄_t, σ̄_c (max rel.)",
            1e-15,
            max(
                _max_rel(ev["tensile"], bonds.tensile.numpy()[b]),
                _max_rel(ev["compressive"], bonds.compressive.numpy()[b]),
            )
            if count
            else 0.0,
        ),
        check_true(
            name, "every event step is a step in which bonds failed", bool(np.all(recorded)), len(at_failure)
        ),
        check_below(
            name, "|event time - clock at the start of its step| / time (worst)", 1e-15, worst(time_error)
        ),
        check_below(
            name,
            "distance of the event position from the segment x_i x_j [m] (worst)",
            SEGMENT_TOLERANCE,
            worst(segment),
        ),
        check_below(
            name, "|event position - (x_i + n (R_i - U_n/2))| [m] (worst)", 1e-15, worst(point_error)
        ),
        check_below(name, "|event normal - (x_j - x_i)/|x_j - x_i|| (worst)", 1e-12, worst(normal_error)),
    ]


#: The bonded-structure verification cases by their fixed names.
STRUCTURE_CASES = {
    "bond-variation": case_bond_variation,
    "cantilever-tip": case_cantilever_tip,
    "chain-wave-speed": case_chain_wave_speed,
    "crack-records": case_crack_records,
}
