"""Neighbour search: hash-grid candidate pairs with a Verlet skin, shear history carried across rebuilds.

Candidate pairs are stored as a CSR list ordered by the first particle: ``pair_offsets[i]`` ..
``pair_offsets[i + 1]`` hold the partners ``j > i`` of particle ``i`` whose gap is below the skin.
Two passes (count, exclusive scan, fill) make the list deterministic and spatially coherent (it
follows the particle order, which the builder sorts along a Morton curve), and let a new pair find
its old shear force by scanning the old row of ``i`` (pair-key matching). A particle that has escaped
(geometry.has_escaped: beyond SolverOptions.escape_radius from the axis, moving away) is in no pair.

The grid is built on the float64 positions themselves: warp-lang 1.19's ``wp.HashGrid`` takes
``dtype=wp.float64`` and then accepts ``vec3d`` points and queries. (docs/spec.md §8 describes the trap
of querying a float32 grid with a ``vec3d`` point, which finds nothing; the ``grid-pairs`` case
would catch it.)
"""

from __future__ import annotations

from types import SimpleNamespace

import warp as wp

from .arrays import PairArrays, ParticleArrays
from .features import Features, specialised
from .geometry import has_escaped


@specialised("grid", "clumps", "bonds")
def make_grid_kernels(features: Features, module: str) -> SimpleNamespace:
    """Build the neighbour-search kernels specialised on ``features``."""
    clumps = features.clumps
    bonds_on = features.bonds

    def skin_exceeded(
        particle_x: wp.array(dtype=wp.vec3d),
        particle_x_at_build: wp.array(dtype=wp.vec3d),
        threshold: wp.float64,
        rebuild: wp.array(dtype=wp.int32),
    ):
        """Ask for a rebuild once any point has moved more than ``threshold`` [m] since the last one (the
        solver launches it on the moving walls' points; particles go through particle_skin_exceeded).

        With threshold = skin/2, two particles approaching each other by at most skin/2 each cannot
        close a gap larger than the skin, so no contact is missed until this flag fires; the solver
        also uses a smaller threshold to rebuild early at block boundaries (Solver._boundary_skin).
        """
        p = wp.tid()
        if wp.length(particle_x[p] - particle_x_at_build[p]) > threshold:
            rebuild[0] = 1

    def particle_skin_exceeded(
        particle_x: wp.array(dtype=wp.vec3d),
        particle_x_at_build: wp.array(dtype=wp.vec3d),
        threshold: wp.float64,
        particle_body: wp.array(dtype=wp.int32),
        particle_radius: wp.array(dtype=wp.float64),
        body_v: wp.array(dtype=wp.vec3d),
        escape_radius: wp.float64,
        rebuild: wp.array(dtype=wp.int32),
    ):
        """:func:`skin_exceeded` for particles, ignoring those that have escaped (they are in no pair)."""
        p = wp.tid()
        x = particle_x[p]
        if wp.length(x - particle_x_at_build[p]) > threshold:
            if not has_escaped(x, body_v[particle_body[p]], particle_radius[p], escape_radius):
                rebuild[0] = 1

    @wp.func(module=module)
    def is_candidate(
        particles: ParticleArrays, i: int, j: int, xi: wp.vec3d, ri: wp.float64, skin: wp.float64
    ):
        """j > i, of another body (pebbles of one clump never pair), gap below the skin."""
        if j <= i:
            return False
        if wp.static(clumps):
            if particles.body[i] == particles.body[j]:
                return False
        return wp.length(particles.x[j] - xi) < ri + particles.radius[j] + skin

    @wp.func(module=module)
    def escaped(
        particles: ParticleArrays, body_v: wp.array(dtype=wp.vec3d), p: int, escape_radius: wp.float64
    ):
        """geometry.has_escaped for particle p (its body's velocity)."""
        return has_escaped(particles.x[p], body_v[particles.body[p]], particles.radius[p], escape_radius)

    def count_candidates(
        grid: wp.uint64,
        particles: ParticleArrays,
        radius_max: wp.float64,
        skin: wp.float64,
        body_v: wp.array(dtype=wp.vec3d),
        escape_radius: wp.float64,
        counts: wp.array(dtype=wp.int32),
    ):
        """Number of partners j > i within gap < skin (none for an escaped particle, none escaped)."""
        i = wp.tid()
        xi = particles.x[i]
        ri = particles.radius[i]
        n = int(0)
        if not escaped(particles, body_v, i, escape_radius):
            query = wp.hash_grid_query(grid, xi, ri + radius_max + skin)
            j = int(0)  # int(...) makes a dynamic variable in Warp (a literal would be a constant)
            while wp.hash_grid_query_next(query, j):
                if is_candidate(particles, i, j, xi, ri, skin):
                    if not escaped(particles, body_v, j, escape_radius):
                        n += 1
        counts[i] = n

    def fill_candidates(
        grid: wp.uint64,
        particles: ParticleArrays,
        radius_max: wp.float64,
        skin: wp.float64,
        body_v: wp.array(dtype=wp.vec3d),
        escape_radius: wp.float64,
        old_pair_offsets: wp.array(dtype=wp.int32),
        old_pair_j: wp.array(dtype=wp.int32),
        old_pair_shear: wp.array(dtype=wp.vec3d),
        pairs: PairArrays,
        overflow: wp.array(dtype=wp.int32),
        bond_row_offsets: wp.array(dtype=wp.int32),
        bond_j: wp.array(dtype=wp.int32),
    ):
        """Write the partners of i in query order (the order count_candidates saw); a pair that existed
        before keeps its shear force; a bonded pair records its bond (rows of bonds sorted by i, j)."""
        i = wp.tid()
        capacity = pairs.j.shape[0]
        xi = particles.x[i]
        ri = particles.radius[i]
        slot = pairs.offsets[i]
        old_start = old_pair_offsets[i]
        # The old list may have overflowed (its offsets then run past its buffers): read inside them only.
        old_end = wp.min(old_pair_offsets[i + 1], old_pair_j.shape[0])
        if escaped(particles, body_v, i, escape_radius):
            return
        query = wp.hash_grid_query(grid, xi, ri + radius_max + skin)
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            if is_candidate(particles, i, j, xi, ri, skin) and not escaped(
                particles, body_v, j, escape_radius
            ):
                if slot < capacity:
                    shear = wp.vec3d()
                    for s in range(old_start, old_end):
                        if old_pair_j[s] == j:
                            shear = old_pair_shear[s]
                    pairs.i[slot] = i
                    pairs.j[slot] = j
                    pairs.shear[slot] = shear
                    if wp.static(bonds_on):
                        bond = int(-1)
                        for k in range(bond_row_offsets[i], bond_row_offsets[i + 1]):
                            if bond_j[k] == j:
                                bond = k
                        pairs.bond[slot] = bond
                else:
                    overflow[0] = 1
                slot += 1

    def count_columns(pairs: PairArrays, column_counts: wp.array(dtype=wp.int32)):
        """Deterministic mode: how many pairs each particle is the second member of."""
        t = wp.tid()
        if t < pairs.offsets[pairs.particle_count]:
            wp.atomic_add(column_counts, pairs.j[t], 1)

    def fill_columns(
        pairs: PairArrays,
        column_offsets: wp.array(dtype=wp.int32),
        column_fill: wp.array(dtype=wp.int32),
        column_pairs: wp.array(dtype=wp.int32),
    ):
        """Deterministic mode: list each particle's pairs as second member (order fixed by sort_columns)."""
        t = wp.tid()
        if t < pairs.offsets[pairs.particle_count]:
            j = pairs.j[t]
            column_pairs[column_offsets[j] + wp.atomic_add(column_fill, j, 1)] = t

    def sort_columns(column_offsets: wp.array(dtype=wp.int32), column_pairs: wp.array(dtype=wp.int32)):
        """Insertion sort of each particle's column by pair index (columns are short: ~10 entries)."""
        p = wp.tid()
        start = column_offsets[p]
        end = column_offsets[p + 1]
        for a in range(start + 1, end):
            key = column_pairs[a]
            b = int(a - 1)
            while b >= start:
                if column_pairs[b] <= key:
                    break
                column_pairs[b + 1] = column_pairs[b]
                b -= 1
            column_pairs[b + 1] = key

    def count_rebuild(overflow: wp.array(dtype=wp.int32), counter: wp.array(dtype=wp.int32)):
        """Count rebuilds on the device (the decision to rebuild is taken there too). One that overflowed
        the pair buffers is thrown away and redone, so it does not count."""
        if overflow[0] == 0:
            counter[0] = counter[0] + 1

    kernels = {
        fn.__name__: wp.kernel(fn, enable_backward=False, module=module)
        for fn in (
            skin_exceeded,
            particle_skin_exceeded,
            count_candidates,
            fill_candidates,
            count_columns,
            fill_columns,
            sort_columns,
            count_rebuild,
        )
    }
    return SimpleNamespace(**kernels)


# -- exclusive scan without temporary allocations ------------------------------------------------------
# wp.utils.array_scan allocates scratch memory, which a CUDA conditional graph node (the neighbour
# rebuild inside a captured block) may not contain. Rebuilds are rare, so a simple three-pass scan in
# fixed chunks is fast enough, deterministic, and runs unchanged on the CPU.
SCAN_CHUNK = 256


@wp.kernel(enable_backward=False)
def scan_chunk_sums(values: wp.array(dtype=wp.int32), count: int, chunk_sums: wp.array(dtype=wp.int32)):
    """Sum of each chunk of SCAN_CHUNK values."""
    c = wp.tid()
    start = c * SCAN_CHUNK
    end = wp.min(start + SCAN_CHUNK, count)
    total = int(0)
    for k in range(start, end):
        total += values[k]
    chunk_sums[c] = total


@wp.kernel(enable_backward=False)
def scan_chunk_offsets(chunk_sums: wp.array(dtype=wp.int32), chunks: int):
    """Exclusive scan of the chunk sums in place, by one thread (a few thousand chunks at most)."""
    running = int(0)
    for c in range(chunks):
        value = chunk_sums[c]
        chunk_sums[c] = running
        running += value


@wp.kernel(enable_backward=False)
def scan_chunks(
    values: wp.array(dtype=wp.int32),
    count: int,
    chunk_offsets: wp.array(dtype=wp.int32),
    out: wp.array(dtype=wp.int32),
):
    """Exclusive scan inside each chunk, starting from the chunk's offset."""
    c = wp.tid()
    start = c * SCAN_CHUNK
    end = wp.min(start + SCAN_CHUNK, count)
    running = chunk_offsets[c]
    for k in range(start, end):
        value = values[k]
        out[k] = running
        running += value
