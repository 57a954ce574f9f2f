"""Pair and wall contacts (docs/spec.md §4.1): the kernels that apply the contact law
(kernels/contact_law.py) to every candidate pair and every particle near a wall, and the stiffness sums
of the timestep estimate.

One thread per candidate pair (particle-particle) or per particle (particle-wall). On the fast path
forces and moments go straight into the bodies with atomics: a pebble's force acts on its clump with
the lever arm from the clump's centre of mass to the contact point, so no separate pebble -> clump
pass is needed. The deterministic path stores per-pair results, which kernels/gathers.py sums in a
fixed order.

Entity stiffnesses are precomputed per particle at ``finalize`` (k_n = 4 E R, k_s = 2 E R / (1 + nu),
Eq. 18-19). A wall is an entity of its own material with the touching particle's radius, in series
with the particle (contact_law.wall_stiffnesses).
"""

from __future__ import annotations

from types import SimpleNamespace

import warp as wp

from .arrays import BodyArrays, ItemResults, PairArrays, ParticleArrays, ParticleSums, WallArrays
from .bonds import BOND_BROKEN, BOND_INTACT
from .contact_law import (
    contact_energy,
    contact_friction,
    contact_law,
    contact_tangent_stiffness,
    pair_stiffnesses,
    wall_stiffnesses,
)
from .features import Features, specialised
from .gathers import BODY_GATHER_CHUNK, body_gather_chunks  # noqa: F401 (re-exported)
from .geometry import (
    add_body_action_spread,
    apply_pair_action,
    apply_pair_action_spread,
    failed_bond_overlap,
    pair_geometry,
    wall_geometry,
)
from .laws import ZERO, lever_rotational_stiffness, point_velocity


@specialised("contacts", "clumps", "bonds", "track_energy", "deterministic")
def make_contact_kernels(features: Features, module: str) -> SimpleNamespace:
    """Build the contact kernels specialised on ``features``."""
    clumps = features.clumps
    bonds_on = features.bonds
    track_energy = features.track_energy
    deterministic = features.deterministic
    spread = features.spread_sums

    def pair_contact_forces(
        pairs: PairArrays,
        particles: ParticleArrays,
        bodies: BodyArrays,
        dt_array: wp.array(dtype=wp.float64),
        energy: wp.array(dtype=wp.float64),
        pair_results: ItemResults,
        bond_status: wp.array(dtype=wp.int32),
        bond_overlap0: wp.array(dtype=wp.float64),
        contact_offset_weight: wp.float64,
    ):
        """Linear contact of one candidate pair; a pair that is apart forgets its shear force.

        A pair joined by an intact or residual bond is the bond's alone (docs/spec.md §3): skipped here. A
        pair whose bond has failed counts its overlap from ``contact_offset_weight * max(U_n0, 0)`` (the
        overlap it was bonded at; see ``BondModel.broken_contact_reference``).

        Fast path: atomics into the two bodies. Deterministic path: the force on j and the torques on
        both bodies are stored per pair, and :func:`gather_particle_forces` sums them in a fixed order.
        """
        t = wp.tid()
        if t >= pairs.offsets[pairs.particle_count]:
            return
        if wp.static(deterministic):
            pair_results.force[t] = wp.vec3d(ZERO, ZERO, ZERO)
            pair_results.torque_i[t] = wp.vec3d(ZERO, ZERO, ZERO)
            pair_results.torque_j[t] = wp.vec3d(ZERO, ZERO, ZERO)
        i = pairs.i[t]
        j = pairs.j[t]
        if wp.static(bonds_on):
            bond = pairs.bond[t]
            if bond >= 0:
                if bond_status[bond] != BOND_BROKEN:
                    return
        overlap, n, c = pair_geometry(particles, i, j)
        if wp.static(bonds_on):
            if bond >= 0:
                overlap = failed_bond_overlap(overlap, bond_overlap0[bond], contact_offset_weight)
        if overlap <= ZERO:
            pairs.shear[t] = wp.vec3d(ZERO, ZERO, ZERO)
            return
        bi = i  # without clumps a particle is its own body
        bj = j
        if wp.static(clumps):
            bi = particles.body[i]
            bj = particles.body[j]
        xbi = bodies.q[bi]
        xbj = bodies.q[bj]
        v_rel = point_velocity(bodies.v[bj], bodies.w[bj], xbj, c) - point_velocity(
            bodies.v[bi], bodies.w[bi], xbi, c
        )
        kn, ks = pair_stiffnesses(particles, i, j)
        friction = contact_friction(particles.friction[i], particles.friction[j])
        force_on_j, normal_force, shear = contact_law(
            overlap, n, v_rel, kn, ks, friction, pairs.shear[t], dt_array[0]
        )
        pairs.shear[t] = shear
        if wp.static(deterministic):
            pair_results.force[t] = force_on_j
            pair_results.torque_i[t] = -wp.cross(c - xbi, force_on_j)
            pair_results.torque_j[t] = wp.cross(c - xbj, force_on_j)
        elif wp.static(spread):
            apply_pair_action_spread(
                bodies, bi, bj, force_on_j, -wp.cross(c - xbi, force_on_j), wp.cross(c - xbj, force_on_j), t
            )
        else:
            apply_pair_action(
                bodies, bi, bj, force_on_j, -wp.cross(c - xbi, force_on_j), wp.cross(c - xbj, force_on_j)
            )
        if wp.static(track_energy):
            wp.atomic_add(energy, 1, contact_energy(normal_force, overlap, shear, ks))

    def wall_contact_forces(
        walls: WallArrays,
        particles: ParticleArrays,
        bodies: BodyArrays,
        dt_array: wp.array(dtype=wp.float64),
        energy: wp.array(dtype=wp.float64),
        particle_sums: ParticleSums,
    ):
        """Linear contact of one particle with every wall (walls are few: a loop, not a search).

        The particle's wall forces are summed in wall order, then added to its body: with an atomic
        (fast path), directly (deterministic, no clumps: the thread owns its body), or stored per
        particle for :func:`gather_chunk_forces` (deterministic with clumps).
        """
        p = wp.tid()
        if walls.near[p] == 0:
            if wp.static(deterministic and clumps):
                # The gather reads every particle's slot: clear it, or a block redone after a buffer
                # overflow would keep the wall force of its failed attempt (bit-identical resume).
                particle_sums.wall_force[p] = wp.vec3d(ZERO, ZERO, ZERO)
                particle_sums.wall_torque[p] = wp.vec3d(ZERO, ZERO, ZERO)
            return  # farther than the skin from every wall at the last rebuild: cannot touch one yet
        x = particles.x[p]
        r = particles.radius[p]
        b = p
        if wp.static(clumps):
            b = particles.body[p]
        xb = bodies.q[b]
        total_force = wp.vec3d(ZERO, ZERO, ZERO)
        total_torque = wp.vec3d(ZERO, ZERO, ZERO)
        for w in range(walls.count):
            slot = p * walls.count + w
            overlap, n, c = wall_geometry(walls, w, x, r)
            if overlap <= ZERO:
                walls.shear[slot] = wp.vec3d(ZERO, ZERO, ZERO)
                continue
            # The wall is body B of the pair (normal from the particle to the wall).
            v_rel = walls.velocity[w] - point_velocity(bodies.v[b], bodies.w[b], xb, c)
            kn, ks = wall_stiffnesses(walls, w, particles, p)
            friction = contact_friction(particles.friction[p], walls.friction[w])
            force_on_wall, normal_force, shear = contact_law(
                overlap, n, v_rel, kn, ks, friction, walls.shear[slot], dt_array[0]
            )
            walls.shear[slot] = shear
            force_on_particle = -force_on_wall
            total_force = total_force + force_on_particle
            total_torque = total_torque + wp.cross(c - xb, force_on_particle)
            if wp.static(track_energy):
                wp.atomic_add(energy, 1, contact_energy(normal_force, overlap, shear, ks))
        if wp.static(deterministic and clumps):
            particle_sums.wall_force[p] = total_force
            particle_sums.wall_torque[p] = total_torque
        elif wp.static(deterministic):
            bodies.force[b] = bodies.force[b] + total_force
            bodies.torque[b] = bodies.torque[b] + total_torque
        elif wp.static(spread):
            add_body_action_spread(bodies, b, total_force, total_torque, p)
        else:
            wp.atomic_add(bodies.force, b, total_force)
            wp.atomic_add(bodies.torque, b, total_torque)

    def pair_stiffness(
        pairs: PairArrays,
        particles: ParticleArrays,
        bodies: BodyArrays,
        body_translational_stiffness: wp.array(dtype=wp.float64),
        body_rotational_stiffness: wp.array(dtype=wp.float64),
        bond_status: wp.array(dtype=wp.int32),
    ):
        """Sum each body's contact stiffness for the timestep estimate (docs/spec.md §6).

        K_t gets k_n + k_s of every touching contact, K_r gets k_n |a x n|^2 + k_s |a|^2 with a = c - x
        (:func:`lever_rotational_stiffness`): upper bounds of the largest eigenvalue of each contact's
        stiffness, so the estimate errs on the safe side.
        A pair with an intact bond is not a contact (the bond is its only interaction; its stiffness
        comes from ``bond_stiffness``): counting it here too made every overlapping bonded pair of a
        packed specimen count twice. Residual and broken bonds still count (their pair pushes as a
        linear contact in compression).
        """
        t = wp.tid()
        if t >= pairs.offsets[pairs.particle_count]:
            return
        if wp.static(bonds_on):
            bond = pairs.bond[t]
            if bond >= 0:
                if bond_status[bond] == BOND_INTACT:
                    return
        i = pairs.i[t]
        j = pairs.j[t]
        overlap, n, c = pair_geometry(particles, i, j)
        if overlap <= ZERO:
            return
        kn_pair, ks_pair = pair_stiffnesses(particles, i, j)
        kn, ks = contact_tangent_stiffness(kn_pair, ks_pair, overlap)
        bi = i  # without clumps a particle is its own body
        bj = j
        if wp.static(clumps):
            bi = particles.body[i]
            bj = particles.body[j]
        arm_i = c - bodies.q[bi]
        arm_j = c - bodies.q[bj]
        wp.atomic_add(body_translational_stiffness, bi, kn + ks)
        wp.atomic_add(body_translational_stiffness, bj, kn + ks)
        wp.atomic_add(body_rotational_stiffness, bi, lever_rotational_stiffness(kn, ks, arm_i, n))
        wp.atomic_add(body_rotational_stiffness, bj, lever_rotational_stiffness(kn, ks, arm_j, n))

    def wall_stiffness(
        walls: WallArrays,
        particles: ParticleArrays,
        bodies: BodyArrays,
        body_translational_stiffness: wp.array(dtype=wp.float64),
        body_rotational_stiffness: wp.array(dtype=wp.float64),
    ):
        """Wall contacts' share of each body's stiffness (see :func:`pair_stiffness`)."""
        p = wp.tid()
        if walls.near[p] == 0:
            return
        x = particles.x[p]
        r = particles.radius[p]
        b = p
        if wp.static(clumps):
            b = particles.body[p]
        for w in range(walls.count):
            overlap, n, c = wall_geometry(walls, w, x, r)
            if overlap > ZERO:
                kn_wall, ks_wall = wall_stiffnesses(walls, w, particles, p)
                kn, ks = contact_tangent_stiffness(kn_wall, ks_wall, overlap)
                arm = c - bodies.q[b]
                wp.atomic_add(body_translational_stiffness, b, kn + ks)
                wp.atomic_add(body_rotational_stiffness, b, lever_rotational_stiffness(kn, ks, arm, n))

    def mark_near_walls(walls: WallArrays, particles: ParticleArrays, skin: wp.float64):
        """At a rebuild: which particles are within the skin of some wall. The others skip the wall
        kernel until the next rebuild (particles move < skin/2 and walls < skin/2 in between, so their
        gap cannot close), and lose any wall shear history (they are not touching)."""
        p = wp.tid()
        x = particles.x[p]
        r = particles.radius[p]
        near = int(0)
        for w in range(walls.count):
            overlap, n, c = wall_geometry(walls, w, x, r)
            if overlap > -skin:
                near = 1
            else:
                walls.shear[p * walls.count + w] = wp.vec3d(ZERO, ZERO, ZERO)
        walls.near[p] = near

    def count_touching_pairs(
        pairs: PairArrays, particles: ParticleArrays, touching: wp.array(dtype=wp.int32)
    ):
        """Count the candidate pairs that overlap now (diagnostics and benchmarks)."""
        t = wp.tid()
        if t >= pairs.offsets[pairs.particle_count]:
            return
        overlap, n, c = pair_geometry(particles, pairs.i[t], pairs.j[t])
        if overlap > ZERO:
            wp.atomic_add(touching, 0, 1)

    kernels = {
        fn.__name__: wp.kernel(fn, enable_backward=False, module=module)
        for fn in (
            pair_contact_forces,
            wall_contact_forces,
            pair_stiffness,
            wall_stiffness,
            count_touching_pairs,
            mark_near_walls,
        )
    }
    return SimpleNamespace(**kernels)
