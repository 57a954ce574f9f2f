"""Linear contact with series stiffness and Coulomb slip (docs/spec.md §4.1, Eq. 2-7 and 18-19).

One thread per candidate pair (particle-particle) or per particle (particle-wall). On the fast path
forces and moments go straight into the bodies with atomics: a pebble's force acts on its clump with
the lever arm from the clump's centre of mass to the contact point, so no separate pebble -> clump
pass is needed. The deterministic path stores per-pair results, which kernels/gathers.py sums in a
fixed order.

Entity stiffnesses are precomputed per particle at ``finalize`` (k_n = 4 E R, k_s = 2 E R / (1 + nu),
Eq. 18-19). A wall is an entity of its own material with the touching particle's radius, in series
with the particle (a wall of the particle's material acts like a like particle).
"""

from __future__ import annotations

from types import SimpleNamespace

import warp as wp

from .arrays import BodyArrays, ItemResults, PairArrays, ParticleArrays, ParticleSums, WallArrays
from .bonds import BOND_BROKEN, BOND_INTACT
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
from .laws import (
    FOUR,
    HALF,
    ONE,
    TWO,
    ZERO,
    lever_rotational_stiffness,
    linear_contact_shear,
    point_velocity,
    series_stiffness,
)


@wp.func
def wall_stiffnesses(walls: WallArrays, w: int, particles: ParticleArrays, p: int):
    """(k_n, k_s) [N/m] of particle p against wall w: the particle in series with a wall entity of the
    wall's material and the particle's radius (Eq. 4-5, 18-19)."""
    e_wall = walls.youngs_modulus[w]
    r = particles.radius[p]
    kn = series_stiffness(particles.kn[p], FOUR * e_wall * r)
    ks = series_stiffness(particles.ks[p], TWO * e_wall * r / (ONE + walls.poisson_ratio[w]))
    return kn, ks


@wp.func
def elastic_energy(normal_force: wp.float64, overlap: wp.float64, shear: wp.vec3d, ks: wp.float64):
    """Energy stored in a linear contact [J]: 1/2 F_n U_n + 1/2 |F_s|^2 / k_s."""
    energy = HALF * normal_force * overlap
    if ks > ZERO:
        energy = energy + HALF * wp.dot(shear, shear) / ks
    return energy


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
        kn = series_stiffness(particles.kn[i], particles.kn[j])
        ks = series_stiffness(particles.ks[i], particles.ks[j])
        friction = wp.min(particles.friction[i], particles.friction[j])
        normal_force = kn * overlap
        shear = linear_contact_shear(pairs.shear[t], n, v_rel, ks, normal_force, friction, dt_array[0])
        pairs.shear[t] = shear
        force_on_j = normal_force * n + shear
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
            wp.atomic_add(energy, 1, elastic_energy(normal_force, overlap, shear, ks))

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
            friction = wp.min(particles.friction[p], walls.friction[w])
            normal_force = kn * overlap
            shear = linear_contact_shear(walls.shear[slot], n, v_rel, ks, normal_force, friction, dt_array[0])
            walls.shear[slot] = shear
            force_on_particle = -(normal_force * n + shear)
            total_force = total_force + force_on_particle
            total_torque = total_torque + wp.cross(c - xb, force_on_particle)
            if wp.static(track_energy):
                wp.atomic_add(energy, 1, elastic_energy(normal_force, overlap, shear, ks))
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
        kn = series_stiffness(particles.kn[i], particles.kn[j])
        ks = series_stiffness(particles.ks[i], particles.ks[j])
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
                kn, ks = wall_stiffnesses(walls, w, particles, p)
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
