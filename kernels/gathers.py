"""Deterministic mode's fixed-order sums (the replacement of the atomic force sums): per particle over
its pairs and bonds (its row, then its column, in index order), then per body over its pebbles in
chunks of ``BODY_GATHER_CHUNK`` (:func:`body_gather_chunks`), then per body of several chunks in chunk
order. The per-pair and per-bond results come from kernels/contacts.py and kernels/bonds.py.
"""

from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import warp as wp

from .arrays import BodyArrays, ItemResults, PairArrays, ParticleSums
from .features import Features, specialised
from .laws import ZERO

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


@specialised("gathers", "clumps", "bonds", "walls")
def make_gather_kernels(features: Features, module: str) -> SimpleNamespace:
    """Build the gather kernels specialised on ``features`` (used in deterministic mode only)."""
    clumps = features.clumps
    bonds_on = features.bonds
    walls_on = features.walls

    def gather_particle_forces(
        pairs: PairArrays,
        column_offsets: wp.array(dtype=wp.int32),
        column_pairs: wp.array(dtype=wp.int32),
        pair_results: ItemResults,
        bond_row_offsets: wp.array(dtype=wp.int32),
        bond_column_offsets: wp.array(dtype=wp.int32),
        bond_column: wp.array(dtype=wp.int32),
        bond_results: ItemResults,
        bodies: BodyArrays,
        particle_sums: ParticleSums,
    ):
        """Deterministic sum of a particle's pair (and bond) forces: its row (it is i) then its column
        (it is j), each in index order. Without clumps the particle is its body and owns its entry."""
        p = wp.tid()
        force = wp.vec3d(ZERO, ZERO, ZERO)
        torque = wp.vec3d(ZERO, ZERO, ZERO)
        if wp.static(bonds_on):
            for k in range(bond_row_offsets[p], bond_row_offsets[p + 1]):
                force = force - bond_results.force[k]
                torque = torque + bond_results.torque_i[k]
            for m in range(bond_column_offsets[p], bond_column_offsets[p + 1]):
                k = bond_column[m]
                force = force + bond_results.force[k]
                torque = torque + bond_results.torque_j[k]
        # After a pair-buffer overflow the offsets count pairs the buffers have no slot for: the block is
        # redone with grown buffers, but until then a read must stay inside them (past the end it would
        # read whatever memory lies there, so that the thrown-away attempt, its rebuilds and the size the
        # buffers grow to would differ from run to run).
        row_end = wp.min(pairs.offsets[p + 1], pairs.j.shape[0])
        for t in range(pairs.offsets[p], row_end):
            force = force - pair_results.force[t]
            torque = torque + pair_results.torque_i[t]
        for k in range(column_offsets[p], column_offsets[p + 1]):
            t = column_pairs[k]
            force = force + pair_results.force[t]
            torque = torque + pair_results.torque_j[t]
        if wp.static(clumps):
            particle_sums.force[p] = force
            particle_sums.torque[p] = torque
        else:
            bodies.force[p] = bodies.force[p] + force
            bodies.torque[p] = bodies.torque[p] + torque

    @wp.func(module=module)
    def sum_pebble_forces(
        start: int,
        count: int,
        force: wp.vec3d,
        torque: wp.vec3d,
        particle_sums: ParticleSums,
    ):
        """(force [N], torque [N m]) plus the pair, bond (and wall) sums of pebbles start .. start +
        count - 1, added in pebble order."""
        for p in range(start, start + count):
            force = force + particle_sums.force[p]
            torque = torque + particle_sums.torque[p]
            if wp.static(walls_on):
                force = force + particle_sums.wall_force[p]
                torque = torque + particle_sums.wall_torque[p]
        return force, torque

    def gather_chunk_forces(
        chunk_particle_start: wp.array(dtype=wp.int32),
        chunk_particle_count: wp.array(dtype=wp.int32),
        chunk_body: wp.array(dtype=wp.int32),
        particle_sums: ParticleSums,
        chunk_force: wp.array(dtype=wp.vec3d),
        chunk_torque: wp.array(dtype=wp.vec3d),
        bodies: BodyArrays,
    ):
        """Deterministic pebble -> clump reduction, first pass: one thread per chunk of a body's pebbles
        (:func:`body_gather_chunks`). A body's only chunk adds to the body's force itself, in the order
        of a one-thread-per-body sum (body force first, then pebble by pebble); a chunk of a
        larger body stores its sum for :func:`gather_split_body_forces`."""
        c = wp.tid()
        b = chunk_body[c]
        force = wp.vec3d(ZERO, ZERO, ZERO)
        torque = wp.vec3d(ZERO, ZERO, ZERO)
        if b >= 0:
            force = bodies.force[b]
            torque = bodies.torque[b]
        start = chunk_particle_start[c]
        force, torque = sum_pebble_forces(start, chunk_particle_count[c], force, torque, particle_sums)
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

    kernels = {
        fn.__name__: wp.kernel(fn, enable_backward=False, module=module)
        for fn in (gather_particle_forces, gather_chunk_forces, gather_split_body_forces)
    }
    return SimpleNamespace(**kernels)
