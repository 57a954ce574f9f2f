"""Linear contact with series stiffness and Coulomb slip (MODEL.md §4.1, Eq. 2-7 and 18-19).

One thread per candidate pair (particle-particle) or per particle (particle-wall). Forces and moments
go straight into the bodies with atomics: a pebble's force acts on its clump with the lever arm from
the clump's centre of mass to the contact point, so no separate pebble -> clump reduction is needed.

Entity stiffnesses are precomputed per particle at ``finalize`` (k_n = 4 E R, k_s = 2 E R / (1 + nu),
Eq. 18-19). A wall is an entity of its own material with the touching particle's radius, in series
with the particle (so a wall of the particle's material halves the particle's stiffness, as a like
particle would).
"""

from __future__ import annotations

import functools
from types import SimpleNamespace

import warp as wp

from .features import Features
from .laws import (
    FOUR,
    HALF,
    ONE,
    TWO,
    WALL_CYLINDER,
    ZERO,
    linear_contact_shear,
    point_velocity,
    series_stiffness,
)


@wp.func
def wall_contact_geometry(kind: int, point: wp.vec3d, axis: wp.vec3d, radius: wp.float64, x: wp.vec3d):
    """Distance [m] from a particle centre to a wall and the unit normal from the particle to the wall.

    Plane: ``point`` on it, ``axis`` the unit normal pointing to the side where particles live.
    Cylinder: ``point`` on the axis, ``axis`` its unit direction, ``radius`` its radius; particles live
    inside.
    """
    if kind == WALL_CYLINDER:
        rel = x - point
        radial = rel - wp.dot(rel, axis) * axis
        s = wp.length(radial)
        n = wp.vec3d(ONE, ZERO, ZERO)
        if s > ZERO:
            n = radial / s
        return radius - s, n
    return wp.dot(x - point, axis), -axis


@functools.cache
def make_contact_kernels(features: Features) -> SimpleNamespace:
    """Build the contact kernels specialised on ``features``."""
    clumps = features.clumps
    track_energy = features.track_energy
    deterministic = features.deterministic
    module = f"warpdem_contacts_c{int(clumps)}w{int(features.walls)}e{int(track_energy)}x{int(deterministic)}"

    def pair_contact_forces(
        particle_count: int,
        pair_offsets: wp.array(dtype=wp.int32),
        pair_i: wp.array(dtype=wp.int32),
        pair_j: wp.array(dtype=wp.int32),
        particle_x: wp.array(dtype=wp.vec3d),
        particle_radius: wp.array(dtype=wp.float64),
        particle_body: wp.array(dtype=wp.int32),
        particle_kn: wp.array(dtype=wp.float64),
        particle_ks: wp.array(dtype=wp.float64),
        particle_friction: wp.array(dtype=wp.float64),
        body_q: wp.array(dtype=wp.vec3d),
        body_v: wp.array(dtype=wp.vec3d),
        body_w: wp.array(dtype=wp.vec3d),
        dt_array: wp.array(dtype=wp.float64),
        pair_shear: wp.array(dtype=wp.vec3d),
        body_force: wp.array(dtype=wp.vec3d),
        body_torque: wp.array(dtype=wp.vec3d),
        energy: wp.array(dtype=wp.float64),
        pair_force: wp.array(dtype=wp.vec3d),
        pair_torque_i: wp.array(dtype=wp.vec3d),
        pair_torque_j: wp.array(dtype=wp.vec3d),
    ):
        """Linear contact of one candidate pair; a pair that is apart forgets its shear force.

        Fast path: atomics into the two bodies. Deterministic path: the force on j and the torques on
        both bodies are stored per pair, and :func:`gather_particle_forces` sums them in a fixed order.
        """
        t = wp.tid()
        if t >= pair_offsets[particle_count]:
            return
        if wp.static(deterministic):
            pair_force[t] = wp.vec3d(ZERO, ZERO, ZERO)
            pair_torque_i[t] = wp.vec3d(ZERO, ZERO, ZERO)
            pair_torque_j[t] = wp.vec3d(ZERO, ZERO, ZERO)
        i = pair_i[t]
        j = pair_j[t]
        xi = particle_x[i]
        xj = particle_x[j]
        ri = particle_radius[i]
        rj = particle_radius[j]
        d = xj - xi
        distance = wp.length(d)
        overlap = ri + rj - distance
        if overlap <= ZERO:
            pair_shear[t] = wp.vec3d(ZERO, ZERO, ZERO)
            return
        n = d / distance
        # Contact point at the middle of the overlap, on the line of centres (MODEL.md §2).
        c = xi + n * (ri - HALF * overlap)
        bi = i
        bj = j
        if wp.static(clumps):
            bi = particle_body[i]
            bj = particle_body[j]
        xbi = body_q[bi]
        xbj = body_q[bj]
        v_rel = point_velocity(body_v[bj], body_w[bj], xbj, c) - point_velocity(
            body_v[bi], body_w[bi], xbi, c
        )
        kn = series_stiffness(particle_kn[i], particle_kn[j])
        ks = series_stiffness(particle_ks[i], particle_ks[j])
        friction = wp.min(particle_friction[i], particle_friction[j])
        normal_force = kn * overlap
        shear = linear_contact_shear(pair_shear[t], n, v_rel, ks, normal_force, friction, dt_array[0])
        pair_shear[t] = shear
        force_on_j = normal_force * n + shear
        if wp.static(deterministic):
            pair_force[t] = force_on_j
            pair_torque_i[t] = -wp.cross(c - xbi, force_on_j)
            pair_torque_j[t] = wp.cross(c - xbj, force_on_j)
        else:
            wp.atomic_add(body_force, bj, force_on_j)
            wp.atomic_sub(body_force, bi, force_on_j)
            wp.atomic_add(body_torque, bj, wp.cross(c - xbj, force_on_j))
            wp.atomic_sub(body_torque, bi, wp.cross(c - xbi, force_on_j))
        if wp.static(track_energy):
            potential = HALF * normal_force * overlap
            if ks > ZERO:
                potential = potential + HALF * wp.dot(shear, shear) / ks
            wp.atomic_add(energy, 1, potential)

    def wall_contact_forces(
        wall_count: int,
        wall_kind: wp.array(dtype=wp.int32),
        wall_point: wp.array(dtype=wp.vec3d),
        wall_axis: wp.array(dtype=wp.vec3d),
        wall_radius: wp.array(dtype=wp.float64),
        wall_velocity: wp.array(dtype=wp.vec3d),
        wall_youngs_modulus: wp.array(dtype=wp.float64),
        wall_poisson_ratio: wp.array(dtype=wp.float64),
        wall_friction: wp.array(dtype=wp.float64),
        particle_x: wp.array(dtype=wp.vec3d),
        particle_radius: wp.array(dtype=wp.float64),
        particle_body: wp.array(dtype=wp.int32),
        particle_kn: wp.array(dtype=wp.float64),
        particle_ks: wp.array(dtype=wp.float64),
        particle_friction: wp.array(dtype=wp.float64),
        body_q: wp.array(dtype=wp.vec3d),
        body_v: wp.array(dtype=wp.vec3d),
        body_w: wp.array(dtype=wp.vec3d),
        dt_array: wp.array(dtype=wp.float64),
        wall_shear: wp.array(dtype=wp.vec3d),
        body_force: wp.array(dtype=wp.vec3d),
        body_torque: wp.array(dtype=wp.vec3d),
        energy: wp.array(dtype=wp.float64),
        particle_wall_force: wp.array(dtype=wp.vec3d),
        particle_wall_torque: wp.array(dtype=wp.vec3d),
    ):
        """Linear contact of one particle with every wall (walls are few: a loop, not a search).

        The particle's wall forces are summed in wall order, then added to its body: with an atomic
        (fast path), directly (deterministic, no clumps: the thread owns its body), or stored per
        particle for :func:`gather_body_forces` (deterministic with clumps).
        """
        p = wp.tid()
        x = particle_x[p]
        r = particle_radius[p]
        b = p
        if wp.static(clumps):
            b = particle_body[p]
        xb = body_q[b]
        total_force = wp.vec3d(ZERO, ZERO, ZERO)
        total_torque = wp.vec3d(ZERO, ZERO, ZERO)
        for w in range(wall_count):
            slot = p * wall_count + w
            distance, n = wall_contact_geometry(wall_kind[w], wall_point[w], wall_axis[w], wall_radius[w], x)
            overlap = r - distance
            if overlap <= ZERO:
                wall_shear[slot] = wp.vec3d(ZERO, ZERO, ZERO)
                continue
            c = x + n * (r - HALF * overlap)
            # The wall is body B of the pair (normal from the particle to the wall).
            v_rel = wall_velocity[w] - point_velocity(body_v[b], body_w[b], xb, c)
            e_wall = wall_youngs_modulus[w]
            kn = series_stiffness(particle_kn[p], FOUR * e_wall * r)
            ks = series_stiffness(particle_ks[p], TWO * e_wall * r / (ONE + wall_poisson_ratio[w]))
            friction = wp.min(particle_friction[p], wall_friction[w])
            normal_force = kn * overlap
            shear = linear_contact_shear(wall_shear[slot], n, v_rel, ks, normal_force, friction, dt_array[0])
            wall_shear[slot] = shear
            force_on_particle = -(normal_force * n + shear)
            total_force = total_force + force_on_particle
            total_torque = total_torque + wp.cross(c - xb, force_on_particle)
            if wp.static(track_energy):
                potential = HALF * normal_force * overlap
                if ks > ZERO:
                    potential = potential + HALF * wp.dot(shear, shear) / ks
                wp.atomic_add(energy, 1, potential)
        if wp.static(deterministic and clumps):
            particle_wall_force[p] = total_force
            particle_wall_torque[p] = total_torque
        elif wp.static(deterministic):
            body_force[b] = body_force[b] + total_force
            body_torque[b] = body_torque[b] + total_torque
        else:
            wp.atomic_add(body_force, b, total_force)
            wp.atomic_add(body_torque, b, total_torque)

    def gather_particle_forces(
        pair_offsets: wp.array(dtype=wp.int32),
        column_offsets: wp.array(dtype=wp.int32),
        column_pairs: wp.array(dtype=wp.int32),
        pair_force: wp.array(dtype=wp.vec3d),
        pair_torque_i: wp.array(dtype=wp.vec3d),
        pair_torque_j: wp.array(dtype=wp.vec3d),
        body_force: wp.array(dtype=wp.vec3d),
        body_torque: wp.array(dtype=wp.vec3d),
        particle_force: wp.array(dtype=wp.vec3d),
        particle_torque: wp.array(dtype=wp.vec3d),
    ):
        """Deterministic sum of a particle's pair forces: its row (it is i) then its column (it is j),
        each in pair order. Without clumps the particle is its body and owns its force entry."""
        p = wp.tid()
        force = wp.vec3d(ZERO, ZERO, ZERO)
        torque = wp.vec3d(ZERO, ZERO, ZERO)
        for t in range(pair_offsets[p], pair_offsets[p + 1]):
            force = force - pair_force[t]
            torque = torque + pair_torque_i[t]
        for k in range(column_offsets[p], column_offsets[p + 1]):
            t = column_pairs[k]
            force = force + pair_force[t]
            torque = torque + pair_torque_j[t]
        if wp.static(clumps):
            particle_force[p] = force
            particle_torque[p] = torque
        else:
            body_force[p] = body_force[p] + force
            body_torque[p] = body_torque[p] + torque

    def gather_body_forces(
        body_particle_start: wp.array(dtype=wp.int32),
        body_particle_count: wp.array(dtype=wp.int32),
        particle_force: wp.array(dtype=wp.vec3d),
        particle_torque: wp.array(dtype=wp.vec3d),
        particle_wall_force: wp.array(dtype=wp.vec3d),
        particle_wall_torque: wp.array(dtype=wp.vec3d),
        body_force: wp.array(dtype=wp.vec3d),
        body_torque: wp.array(dtype=wp.vec3d),
    ):
        """Deterministic pebble -> clump reduction, in pebble order (deterministic mode with clumps)."""
        b = wp.tid()
        force = body_force[b]
        torque = body_torque[b]
        start = body_particle_start[b]
        for p in range(start, start + body_particle_count[b]):
            force = force + particle_force[p]
            torque = torque + particle_torque[p]
            if wp.static(features.walls):
                force = force + particle_wall_force[p]
                torque = torque + particle_wall_torque[p]
        body_force[b] = force
        body_torque[b] = torque

    def pair_stiffness(
        particle_count: int,
        pair_offsets: wp.array(dtype=wp.int32),
        pair_i: wp.array(dtype=wp.int32),
        pair_j: wp.array(dtype=wp.int32),
        particle_x: wp.array(dtype=wp.vec3d),
        particle_radius: wp.array(dtype=wp.float64),
        particle_body: wp.array(dtype=wp.int32),
        particle_kn: wp.array(dtype=wp.float64),
        particle_ks: wp.array(dtype=wp.float64),
        body_q: wp.array(dtype=wp.vec3d),
        body_translational_stiffness: wp.array(dtype=wp.float64),
        body_rotational_stiffness: wp.array(dtype=wp.float64),
    ):
        """Sum each body's contact stiffness for the timestep estimate (MODEL.md §6).

        K_t gets k_n + k_s of every touching contact, K_r gets (k_n + k_s) |c - x|^2: an upper bound of
        the largest eigenvalue of each contact's stiffness, so the estimate errs on the safe side.
        """
        t = wp.tid()
        if t >= pair_offsets[particle_count]:
            return
        i = pair_i[t]
        j = pair_j[t]
        xi = particle_x[i]
        ri = particle_radius[i]
        d = particle_x[j] - xi
        distance = wp.length(d)
        overlap = ri + particle_radius[j] - distance
        if overlap <= ZERO:
            return
        c = xi + d * ((ri - HALF * overlap) / distance)
        k = series_stiffness(particle_kn[i], particle_kn[j]) + series_stiffness(
            particle_ks[i], particle_ks[j]
        )
        bi = i
        bj = j
        if wp.static(clumps):
            bi = particle_body[i]
            bj = particle_body[j]
        arm_i = c - body_q[bi]
        arm_j = c - body_q[bj]
        wp.atomic_add(body_translational_stiffness, bi, k)
        wp.atomic_add(body_translational_stiffness, bj, k)
        wp.atomic_add(body_rotational_stiffness, bi, k * wp.dot(arm_i, arm_i))
        wp.atomic_add(body_rotational_stiffness, bj, k * wp.dot(arm_j, arm_j))

    def wall_stiffness(
        wall_count: int,
        wall_kind: wp.array(dtype=wp.int32),
        wall_point: wp.array(dtype=wp.vec3d),
        wall_axis: wp.array(dtype=wp.vec3d),
        wall_radius: wp.array(dtype=wp.float64),
        wall_youngs_modulus: wp.array(dtype=wp.float64),
        wall_poisson_ratio: wp.array(dtype=wp.float64),
        particle_x: wp.array(dtype=wp.vec3d),
        particle_radius: wp.array(dtype=wp.float64),
        particle_body: wp.array(dtype=wp.int32),
        particle_kn: wp.array(dtype=wp.float64),
        particle_ks: wp.array(dtype=wp.float64),
        body_q: wp.array(dtype=wp.vec3d),
        body_translational_stiffness: wp.array(dtype=wp.float64),
        body_rotational_stiffness: wp.array(dtype=wp.float64),
    ):
        """Wall contacts' share of each body's stiffness (see :func:`pair_stiffness`)."""
        p = wp.tid()
        x = particle_x[p]
        r = particle_radius[p]
        b = p
        if wp.static(clumps):
            b = particle_body[p]
        for w in range(wall_count):
            distance, n = wall_contact_geometry(wall_kind[w], wall_point[w], wall_axis[w], wall_radius[w], x)
            overlap = r - distance
            if overlap > ZERO:
                e_wall = wall_youngs_modulus[w]
                k = series_stiffness(particle_kn[p], FOUR * e_wall * r) + series_stiffness(
                    particle_ks[p], TWO * e_wall * r / (ONE + wall_poisson_ratio[w])
                )
                arm = x + n * (r - HALF * overlap) - body_q[b]
                wp.atomic_add(body_translational_stiffness, b, k)
                wp.atomic_add(body_rotational_stiffness, b, k * wp.dot(arm, arm))

    def count_touching_pairs(
        particle_count: int,
        pair_offsets: wp.array(dtype=wp.int32),
        pair_i: wp.array(dtype=wp.int32),
        pair_j: wp.array(dtype=wp.int32),
        particle_x: wp.array(dtype=wp.vec3d),
        particle_radius: wp.array(dtype=wp.float64),
        touching: wp.array(dtype=wp.int32),
    ):
        """Count the candidate pairs that overlap now (diagnostics and benchmarks)."""
        t = wp.tid()
        if t >= pair_offsets[particle_count]:
            return
        i = pair_i[t]
        j = pair_j[t]
        if wp.length(particle_x[j] - particle_x[i]) < particle_radius[i] + particle_radius[j]:
            wp.atomic_add(touching, 0, 1)

    kernels = {
        fn.__name__: wp.kernel(fn, enable_backward=False, module=module)
        for fn in (
            pair_contact_forces,
            wall_contact_forces,
            pair_stiffness,
            wall_stiffness,
            count_touching_pairs,
            gather_particle_forces,
            gather_body_forces,
        )
    }
    return SimpleNamespace(**kernels)
