"""The modified parallel bond (MPB, docs/spec.md §3-4): intact law, failure, residual state, crack events.

One thread per bond. A bond is the only interaction of its pair while it is intact or residual (the
pair-contact kernel skips such pairs); once broken the pair is an ordinary linear contact.

Conventions (docs/spec.md §3): n points from particle i (A) to j (B); relative motion is that of j with
respect to i; F_n is the bond's normal force, tension positive; the bond acts on j with
F_j = -F_n n + F_s and moment M_b + M_t n, and on i with the opposite; each body also receives
(c - x_body) x F. Shear force and bending moment are stored as global vectors and carried onto the
current contact plane each step; the twisting moment is stored as its signed component along n.
"""

from __future__ import annotations

from types import SimpleNamespace

import warp as wp

from .arrays import BodyArrays, Clock, ItemResults, ParticleArrays
from .contact_law import contact_normal_force, pair_stiffnesses
from .enums import BondStatus, FailureMode
from .features import Features, specialised
from .geometry import apply_pair_action, apply_pair_action_spread, failed_bond_overlap, pair_geometry
from .laws import (
    ONE,
    ZERO,
    lever_rotational_stiffness,
    point_velocity,
    rotate_shear_onto_plane,
)

BOND_INTACT = wp.constant(int(BondStatus.INTACT))
BOND_RESIDUAL = wp.constant(int(BondStatus.RESIDUAL))
BOND_BROKEN = wp.constant(int(BondStatus.BROKEN))

MODE_TENSION = wp.constant(int(FailureMode.TENSION))
MODE_COMPRESSION = wp.constant(int(FailureMode.COMPRESSION))
MODE_SHEAR = wp.constant(int(FailureMode.SHEAR))

INFINITE_RATIO = wp.constant(wp.float64(1.0e300))


@wp.struct
class BondArrays:
    """Bond constants (Model) and bond state (State); SI units, stiffnesses per unit area [Pa/m]."""

    count: int
    i: wp.array(dtype=wp.int32)  # first particle (A), i < j
    j: wp.array(dtype=wp.int32)  # second particle (B)
    contact_class: wp.array(dtype=wp.int32)  # 0 mortar, 1 ITZ, 2 wall (warpdem.bond_params.ContactClass)
    kn: wp.array(dtype=wp.float64)  # normal stiffness k_n [Pa/m] (Eq. 20)
    ks: wp.array(dtype=wp.float64)  # shear stiffness k_s [Pa/m] (Eq. 21)
    # R [m] (Eq. 1); the section's A, I and J follow from it (bond_section): derived in the kernel, not
    # stored, because the bond kernel is bound by memory traffic (docs/performance.md)
    radius: wp.array(dtype=wp.float64)
    tensile: wp.array(dtype=wp.float64)  # sigma_t [Pa]
    compressive: wp.array(dtype=wp.float64)  # sigma_c [Pa]
    cohesion: wp.array(dtype=wp.float64)  # c [Pa]
    overlap0: wp.array(dtype=wp.float64)  # U_n at installation [m]
    residual_allowed: wp.array(dtype=wp.int32)  # 1: tensile failure enters the residual state (mortar)
    tan_phi: wp.float64  # tan of the friction angle (Eq. 36)
    residual_exponent: wp.float64  # attenuation exponent (0.7, Eq. 8)
    removal_fraction: wp.float64  # residual bond removed when F_im < this x A sigma_t
    # 1: a failed bond's contact counts overlap beyond max(U_n0, 0) (the packing's own overlap is the
    # zero-force point); 0: the literal F_n = k U_n of docs/spec.md §4.1 (BondModel.broken_contact_reference)
    contact_offset_weight: wp.float64
    # state
    status: wp.array(dtype=wp.int32)  # BOND_INTACT / BOND_RESIDUAL / BOND_BROKEN
    shear: wp.array(dtype=wp.vec3d)  # shear force on j [N]
    bending: wp.array(dtype=wp.vec3d)  # bending moment on j [N m]
    twisting: wp.array(dtype=wp.float64)  # twisting moment on j along n [N m]
    opening_at_failure: wp.array(dtype=wp.float64)  # delta_p [m]
    opening_max: wp.array(dtype=wp.float64)  # delta_max [m]
    force_at_max: wp.array(dtype=wp.float64)  # F_im [N], tension positive


@wp.struct
class CrackEvents:
    """Growable device buffer of bond failures, drained to the host between blocks."""

    count: wp.array(dtype=wp.int32)  # [1]
    overflow: wp.array(dtype=wp.int32)  # [1]
    bond: wp.array(dtype=wp.int32)
    step: wp.array(dtype=wp.int64)
    time: wp.array(dtype=wp.float64)
    position: wp.array(dtype=wp.vec3d)  # contact point [m]
    normal: wp.array(dtype=wp.vec3d)  # unit bond normal
    mode: wp.array(dtype=wp.int32)  # MODE_TENSION / MODE_COMPRESSION / MODE_SHEAR
    contact_class: wp.array(dtype=wp.int32)
    sigma_max: wp.array(dtype=wp.float64)  # [Pa]
    sigma_min: wp.array(dtype=wp.float64)  # [Pa]
    tau_max: wp.array(dtype=wp.float64)  # [Pa]
    tensile: wp.array(dtype=wp.float64)  # strengths at failure [Pa]
    compressive: wp.array(dtype=wp.float64)
    shear_strength: wp.array(dtype=wp.float64)  # Mohr-Coulomb tau at the bond's mean stress [Pa]


@wp.func
def bond_section(radius: wp.float64):
    """The bond's circular cross-section (Eq. 2-4): area A = pi R^2 [m^2], second moment I = pi R^4 / 4
    and polar moment J = 2 I [m^4]."""
    area = wp.float64(wp.pi) * radius * radius
    inertia = wp.float64(0.25) * area * radius * radius
    return area, inertia, wp.float64(2.0) * inertia


@wp.func
def mohr_coulomb(cohesion: wp.float64, mean_compression: wp.float64, tan_phi: wp.float64) -> wp.float64:
    """Shear strength, Eq. 36: tau = c + sigma tan(phi), sigma compression positive, tau >= 0 [choice]."""
    return wp.max(cohesion + mean_compression * tan_phi, ZERO)


@wp.func
def failure_ratio(stress: wp.float64, strength: wp.float64) -> wp.float64:
    """stress / strength, with a zero strength failing any positive stress."""
    if strength > ZERO:
        return stress / strength
    if stress > ZERO:
        return INFINITE_RATIO
    return ZERO


@specialised("bonds", "clumps", "deterministic")
def make_bond_kernels(features: Features, module: str) -> SimpleNamespace:
    """Build the bond kernels specialised on ``features``."""
    clumps = features.clumps
    deterministic = features.deterministic
    spread = features.spread_sums

    def update_bonds(
        bonds: BondArrays,
        particles: ParticleArrays,
        bodies: BodyArrays,
        clock: Clock,
        events: CrackEvents,
        bond_results: ItemResults,
    ):
        """Advance one bond: forces and moments (intact or residual), failure test, crack event."""
        b = wp.tid()
        status = bonds.status[b]
        if wp.static(deterministic):
            bond_results.force[b] = wp.vec3d(ZERO, ZERO, ZERO)
            bond_results.torque_i[b] = wp.vec3d(ZERO, ZERO, ZERO)
            bond_results.torque_j[b] = wp.vec3d(ZERO, ZERO, ZERO)
        if status == BOND_BROKEN:
            return
        i = bonds.i[b]
        j = bonds.j[b]
        overlap, n, c = pair_geometry(particles, i, j)
        bi = i
        bj = j
        if wp.static(clumps):
            bi = particles.body[i]
            bj = particles.body[j]
        xbi = bodies.q[bi]
        xbj = bodies.q[bj]
        dt = clock.dt[0]
        v_rel = point_velocity(bodies.v[bj], bodies.w[bj], xbj, c) - point_velocity(
            bodies.v[bi], bodies.w[bi], xbi, c
        )
        sliding = v_rel - wp.dot(v_rel, n) * n
        w_rel = bodies.w[bj] - bodies.w[bi]
        twist_rate = wp.dot(w_rel, n)
        bend_rate = w_rel - twist_rate * n

        radius = bonds.radius[b]
        area, inertia, polar = bond_section(radius)
        kn = bonds.kn[b]
        ks = bonds.ks[b]
        opening = bonds.overlap0[b] - overlap  # delta > 0 in tension
        shear = rotate_shear_onto_plane(bonds.shear[b], n) - (ks * area * dt) * sliding
        bending = rotate_shear_onto_plane(bonds.bending[b], n)
        twisting = bonds.twisting[b]
        normal_force = ZERO  # tension positive

        if status == BOND_INTACT:
            # Eq. 22-25, 31-33: normal force from the total elongation, increments for the rest.
            normal_force = kn * area * opening
            bending = bending - (kn * inertia * dt) * bend_rate
            twisting = twisting - ks * polar * twist_rate * dt
            bend_stress = wp.length(bending) * radius / inertia
            sigma_max = normal_force / area + bend_stress
            sigma_min = -normal_force / area + bend_stress
            tau_max = wp.length(shear) / area + wp.abs(twisting) * radius / polar
            tau_strength = mohr_coulomb(bonds.cohesion[b], -normal_force / area, bonds.tan_phi)
            r_t = failure_ratio(sigma_max, bonds.tensile[b])
            r_c = failure_ratio(sigma_min, bonds.compressive[b])
            r_s = failure_ratio(tau_max, tau_strength)
            if r_t >= ONE or r_c >= ONE or r_s >= ONE:
                mode = MODE_TENSION
                worst = r_t
                if r_c > worst:
                    mode = MODE_COMPRESSION
                    worst = r_c
                if r_s > worst:
                    mode = MODE_SHEAR
                k = wp.atomic_add(events.count, 0, 1)
                if k < events.bond.shape[0]:
                    events.bond[k] = b
                    events.step[k] = clock.step[0]
                    events.time[k] = clock.time[0]
                    events.position[k] = c
                    events.normal[k] = n
                    events.mode[k] = mode
                    events.contact_class[k] = bonds.contact_class[b]
                    events.sigma_max[k] = sigma_max
                    events.sigma_min[k] = sigma_min
                    events.tau_max[k] = tau_max
                    events.tensile[k] = bonds.tensile[b]
                    events.compressive[k] = bonds.compressive[b]
                    events.shear_strength[k] = tau_strength
                else:
                    events.overflow[0] = 1
                if mode == MODE_TENSION and bonds.residual_allowed[b] == 1:
                    # Eq. 8-11: enter the residual state at the opening reached now; the force that step
                    # is the intact one. [choice] A failure driven by bending can happen at a small or
                    # negative opening: delta_p is at least the pure-tension threshold sigma_t / k_n, so
                    # the power law stays finite and never pulls while the pair is still closed.
                    delta_p = wp.max(opening, bonds.tensile[b] / kn)
                    bonds.status[b] = BOND_RESIDUAL
                    bonds.opening_at_failure[b] = delta_p
                    bonds.opening_max[b] = delta_p
                    bonds.force_at_max[b] = area * bonds.tensile[b]
                else:
                    bonds.status[b] = BOND_BROKEN
        else:
            # Residual state of a mortar bond after tensile failure (docs/spec.md §4.2, Eq. 8-11).
            delta_p = bonds.opening_at_failure[b]
            sigma_t = bonds.tensile[b]
            force_at_max = bonds.force_at_max[b]
            if opening >= bonds.opening_max[b]:
                normal_force = area * sigma_t * wp.pow(opening / delta_p, -bonds.residual_exponent)
                bonds.opening_max[b] = opening
                force_at_max = normal_force
                bonds.force_at_max[b] = force_at_max
            elif opening < ZERO:
                # Closed into compression: the linear contact of §4.1 carries it (no tension).
                contact_overlap = failed_bond_overlap(overlap, bonds.overlap0[b], bonds.contact_offset_weight)
                if contact_overlap > ZERO:
                    k_contact, ks_contact = pair_stiffnesses(particles, i, j)
                    normal_force = -contact_normal_force(k_contact, contact_overlap)
            # Secant stiffness for bending (Eq. 11) and the same reduction for twisting [choice].
            secant = wp.abs(force_at_max) / (area * bonds.opening_max[b])
            bending = bending - (secant * inertia * dt) * bend_rate
            twisting = twisting - (secant / kn) * ks * polar * twist_rate * dt
            cap = bonds.cohesion[b] / sigma_t * wp.abs(force_at_max)  # Eq. 9-10 with tau = c [choice]
            magnitude = wp.length(shear)
            if magnitude > cap:
                shear = shear * (cap / magnitude)
            # [choice] The moments are capped by the same residual capacity at the periphery: bending
            # |M_b| <= |F_im| I / (A R) (sigma = F_im / A), twisting |M_t| <= (c / sigma_t) |F_im| J / (A R).
            bending_cap = wp.abs(force_at_max) * inertia / (area * radius)
            bending_magnitude = wp.length(bending)
            if bending_magnitude > bending_cap:
                bending = bending * (bending_cap / bending_magnitude)
            twisting_cap = cap * polar / (area * radius)
            twisting = wp.clamp(twisting, -twisting_cap, twisting_cap)
            if wp.abs(force_at_max) < bonds.removal_fraction * area * sigma_t:
                bonds.status[b] = BOND_BROKEN  # [choice] the residual bond is removed: linear contact

        bonds.shear[b] = shear
        bonds.bending[b] = bending
        bonds.twisting[b] = twisting
        force_on_j = -normal_force * n + shear
        moment_on_j = bending + twisting * n
        torque_j = wp.cross(c - xbj, force_on_j) + moment_on_j
        torque_i = -wp.cross(c - xbi, force_on_j) - moment_on_j
        if wp.static(deterministic):
            bond_results.force[b] = force_on_j
            bond_results.torque_i[b] = torque_i
            bond_results.torque_j[b] = torque_j
        elif wp.static(spread):
            apply_pair_action_spread(bodies, bi, bj, force_on_j, torque_i, torque_j, b)
        else:
            apply_pair_action(bodies, bi, bj, force_on_j, torque_i, torque_j)

    def bond_stiffness(
        bonds: BondArrays,
        particles: ParticleArrays,
        bodies: BodyArrays,
        body_translational_stiffness: wp.array(dtype=wp.float64),
        body_rotational_stiffness: wp.array(dtype=wp.float64),
    ):
        """Intact bonds' share of the timestep estimate (docs/spec.md §6): K_t += (k_n + k_s) A,
        K_r += k_n I + k_s J + k_n A |a x n|^2 + k_s A |a|^2 with a = c - x (lever_rotational_stiffness)."""
        b = wp.tid()
        if bonds.status[b] != BOND_INTACT:
            return
        i = bonds.i[b]
        j = bonds.j[b]
        overlap, n, c = pair_geometry(particles, i, j)
        area, inertia, polar = bond_section(bonds.radius[b])
        kn_area = bonds.kn[b] * area
        ks_area = bonds.ks[b] * area
        k_t = kn_area + ks_area
        k_r = bonds.kn[b] * inertia + bonds.ks[b] * polar
        bi = i
        bj = j
        if wp.static(clumps):
            bi = particles.body[i]
            bj = particles.body[j]
        arm_i = c - bodies.q[bi]
        arm_j = c - bodies.q[bj]
        wp.atomic_add(body_translational_stiffness, bi, k_t)
        wp.atomic_add(body_translational_stiffness, bj, k_t)
        lever_i = lever_rotational_stiffness(kn_area, ks_area, arm_i, n)
        lever_j = lever_rotational_stiffness(kn_area, ks_area, arm_j, n)
        wp.atomic_add(body_rotational_stiffness, bi, k_r + lever_i)
        wp.atomic_add(body_rotational_stiffness, bj, k_r + lever_j)

    def count_bonds_by_status(bonds: BondArrays, counts: wp.array(dtype=wp.int32)):
        """counts[status] += 1 (intact, residual, broken)."""
        b = wp.tid()
        wp.atomic_add(counts, bonds.status[b], 1)

    kernels = {
        fn.__name__: wp.kernel(fn, enable_backward=False, module=module)
        for fn in (update_bonds, bond_stiffness, count_bonds_by_status)
    }
    return SimpleNamespace(**kernels)
