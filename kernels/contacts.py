"""Linear contact with series stiffness and Coulomb slip (docs/spec.md §4.1, Eq. 2-7 and 18-19).

One thread per candidate pair (particle-particle) or per particle (particle-wall). On the fast path
forces and moments go straight into the bodies with atomics: a pebble's force acts on its clump with
the lever arm from the clump's centre of mass to the contact point, so no separate pebble -> clump
pass is needed. The deterministic path stores per-pair results and gathers them in a fixed order:
per particle over its pairs and bonds, then per body over its pebbles in chunks of
``BODY_GATHER_CHUNK`` (see :func:`body_gather_chunks`).

Entity stiffnesses are precomputed per particle at ``finalize`` (k_n = 4 E R, k_s = 2 E R / (1 + nu),
Eq. 18-19). A wall is an entity of its own material with the touching particle's radius, in series
with the particle (a wall of the particle's material acts like a like particle).
"""

from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import warp as wp

from .arrays import BodyArrays, PairArrays, ParticleArrays, WallArrays
from .bonds import BOND_BROKEN, BOND_INTACT
from .features import Features, specialised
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

#: Pebbles summed by one thread of the deterministic pebble -> clump reduction. One thread walking all
#: pebbles of a large clump in turn (a loading platen has ~2,700) is a serial chain of thousands of
#: iterations, each waiting for its loads: invisible on a CPU, it made the deterministic mode ~9x slower
#: on a GPU. Chunks are summed in parallel and a clump's chunk sums then added in chunk order, so the
#: order stays fixed; with 32 a 2,700-pebble platen takes 32 + 85 additions in a row.
BODY_GATHER_CHUNK = 32


def body_gather_chunks(
    body_particle_start: np.ndarray, body_particle_count: np.ndarray, chunk: int = BODY_GATHER_CHUNK
) -> SimpleNamespace:
    """Fixed split of every body's pebble range into chunks of at most ``chunk`` pebbles, listed body by
    body in pebble order (host side, once per solver).

    Returns int32 arrays per chunk: ``chunk_particle_start``, ``chunk_particle_count`` and
    ``chunk_body``: the body a chunk adds its sum to itself when it is the body's only chunk, else -1
    (its sum is a partial for :func:`gather_split_body_forces`); and per body of more than one chunk:
    ``split_body``, ``split_chunk_start``, ``split_chunk_count`` (its chunks are consecutive).
    """
    starts = np.asarray(body_particle_start, dtype=np.int64)
    counts = np.asarray(body_particle_count, dtype=np.int64)
    chunks_per_body = (counts + chunk - 1) // chunk
    first_chunk = np.concatenate(([0], np.cumsum(chunks_per_body)[:-1]))
    body = np.repeat(np.arange(counts.size), chunks_per_body)
    rank = np.arange(body.size) - first_chunk[body]  # position of each chunk within its body
    chunk_start = starts[body] + rank * chunk
    chunk_count = np.minimum(chunk, starts[body] + counts[body] - chunk_start)
    split = np.flatnonzero(chunks_per_body > 1)
    chunk_body = np.where(chunks_per_body[body] == 1, body, -1)
    as32 = functools.partial(np.asarray, dtype=np.int32)
    return SimpleNamespace(
        chunk_particle_start=as32(chunk_start),
        chunk_particle_count=as32(chunk_count),
        chunk_body=as32(chunk_body),
        split_body=as32(split),
        split_chunk_start=as32(first_chunk[split]),
        split_chunk_count=as32(chunks_per_body[split]),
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


@specialised("contacts", "clumps", "bonds", "walls", "track_energy", "deterministic")
def make_contact_kernels(features: Features, module: str) -> SimpleNamespace:
    """Build the contact kernels specialised on ``features``."""
    clumps = features.clumps
    bonds_on = features.bonds
    walls_on = features.walls
    track_energy = features.track_energy
    deterministic = features.deterministic
    spread = features.spread_sums

    def pair_contact_forces(
        pairs: PairArrays,
        particles: ParticleArrays,
        bodies: BodyArrays,
        dt_array: wp.array(dtype=wp.float64),
        energy: wp.array(dtype=wp.float64),
        pair_force: wp.array(dtype=wp.vec3d),
        pair_torque_i: wp.array(dtype=wp.vec3d),
        pair_torque_j: wp.array(dtype=wp.vec3d),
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
            pair_force[t] = wp.vec3d(ZERO, ZERO, ZERO)
            pair_torque_i[t] = wp.vec3d(ZERO, ZERO, ZERO)
            pair_torque_j[t] = wp.vec3d(ZERO, ZERO, ZERO)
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
            pair_force[t] = force_on_j
            pair_torque_i[t] = -wp.cross(c - xbi, force_on_j)
            pair_torque_j[t] = wp.cross(c - xbj, force_on_j)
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
        particle_wall_force: wp.array(dtype=wp.vec3d),
        particle_wall_torque: wp.array(dtype=wp.vec3d),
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
                particle_wall_force[p] = wp.vec3d(ZERO, ZERO, ZERO)
                particle_wall_torque[p] = wp.vec3d(ZERO, ZERO, ZERO)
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
            particle_wall_force[p] = total_force
            particle_wall_torque[p] = total_torque
        elif wp.static(deterministic):
            bodies.force[b] = bodies.force[b] + total_force
            bodies.torque[b] = bodies.torque[b] + total_torque
        elif wp.static(spread):
            add_body_action_spread(bodies, b, total_force, total_torque, p)
        else:
            wp.atomic_add(bodies.force, b, total_force)
            wp.atomic_add(bodies.torque, b, total_torque)

    def gather_particle_forces(
        pairs: PairArrays,
        column_offsets: wp.array(dtype=wp.int32),
        column_pairs: wp.array(dtype=wp.int32),
        pair_force: wp.array(dtype=wp.vec3d),
        pair_torque_i: wp.array(dtype=wp.vec3d),
        pair_torque_j: wp.array(dtype=wp.vec3d),
        bodies: BodyArrays,
        particle_force: wp.array(dtype=wp.vec3d),
        particle_torque: wp.array(dtype=wp.vec3d),
        bond_row_offsets: wp.array(dtype=wp.int32),
        bond_column_offsets: wp.array(dtype=wp.int32),
        bond_column: wp.array(dtype=wp.int32),
        bond_force: wp.array(dtype=wp.vec3d),
        bond_torque_i: wp.array(dtype=wp.vec3d),
        bond_torque_j: wp.array(dtype=wp.vec3d),
    ):
        """Deterministic sum of a particle's pair (and bond) forces: its row (it is i) then its column
        (it is j), each in index order. Without clumps the particle is its body and owns its entry."""
        p = wp.tid()
        force = wp.vec3d(ZERO, ZERO, ZERO)
        torque = wp.vec3d(ZERO, ZERO, ZERO)
        if wp.static(bonds_on):
            for k in range(bond_row_offsets[p], bond_row_offsets[p + 1]):
                force = force - bond_force[k]
                torque = torque + bond_torque_i[k]
            for m in range(bond_column_offsets[p], bond_column_offsets[p + 1]):
                k = bond_column[m]
                force = force + bond_force[k]
                torque = torque + bond_torque_j[k]
        for t in range(pairs.offsets[p], pairs.offsets[p + 1]):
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
            bodies.force[p] = bodies.force[p] + force
            bodies.torque[p] = bodies.torque[p] + torque

    @wp.func(module=module)
    def sum_pebble_forces(
        start: int,
        count: int,
        force: wp.vec3d,
        torque: wp.vec3d,
        particle_force: wp.array(dtype=wp.vec3d),
        particle_torque: wp.array(dtype=wp.vec3d),
        particle_wall_force: wp.array(dtype=wp.vec3d),
        particle_wall_torque: wp.array(dtype=wp.vec3d),
    ):
        """(force [N], torque [N m]) plus the pair, bond (and wall) sums of pebbles start .. start +
        count - 1, added in pebble order."""
        for p in range(start, start + count):
            force = force + particle_force[p]
            torque = torque + particle_torque[p]
            if wp.static(walls_on):
                force = force + particle_wall_force[p]
                torque = torque + particle_wall_torque[p]
        return force, torque

    def gather_chunk_forces(
        chunk_particle_start: wp.array(dtype=wp.int32),
        chunk_particle_count: wp.array(dtype=wp.int32),
        chunk_body: wp.array(dtype=wp.int32),
        particle_force: wp.array(dtype=wp.vec3d),
        particle_torque: wp.array(dtype=wp.vec3d),
        particle_wall_force: wp.array(dtype=wp.vec3d),
        particle_wall_torque: wp.array(dtype=wp.vec3d),
        chunk_force: wp.array(dtype=wp.vec3d),
        chunk_torque: wp.array(dtype=wp.vec3d),
        bodies: BodyArrays,
    ):
        """Deterministic pebble -> clump reduction, first pass: one thread per chunk of a body's pebbles
        (:func:`body_gather_chunks`). A body's only chunk adds to the body's force itself, in the order
        of the former one-thread-per-body sum (body force first, then pebble by pebble); a chunk of a
        larger body stores its sum for :func:`gather_split_body_forces`."""
        c = wp.tid()
        b = chunk_body[c]
        force = wp.vec3d(ZERO, ZERO, ZERO)
        torque = wp.vec3d(ZERO, ZERO, ZERO)
        if b >= 0:
            force = bodies.force[b]
            torque = bodies.torque[b]
        force, torque = sum_pebble_forces(
            chunk_particle_start[c],
            chunk_particle_count[c],
            force,
            torque,
            particle_force,
            particle_torque,
            particle_wall_force,
            particle_wall_torque,
        )
        if b >= 0:
            bodies.force[b] = force
            bodies.torque[b] = torque
        else:
            chunk_force[c] = force
            chunk_torque[c] = torque

    def gather_split_body_forces(
        split_body: wp.array(dtype=wp.int32),
        split_chunk_start: wp.array(dtype=wp.int32),
        split_chunk_count: wp.array(dtype=wp.int32),
        chunk_force: wp.array(dtype=wp.vec3d),
        chunk_torque: wp.array(dtype=wp.vec3d),
        bodies: BodyArrays,
    ):
        """Deterministic pebble -> clump reduction, second pass: one thread per body of more than one
        chunk adds its chunk sums to the body's force [N] and torque [N m] in chunk order."""
        k = wp.tid()
        b = split_body[k]
        force = bodies.force[b]
        torque = bodies.torque[b]
        start = split_chunk_start[k]
        for c in range(start, start + split_chunk_count[k]):
            force = force + chunk_force[c]
            torque = torque + chunk_torque[c]
        bodies.force[b] = force
        bodies.torque[b] = torque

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
            gather_particle_forces,
            gather_chunk_forces,
            gather_split_body_forces,
            pair_stiffness,
            wall_stiffness,
            count_touching_pairs,
            mark_near_walls,
        )
    }
    return SimpleNamespace(**kernels)
