"""Measurement kernels of the loading tests (docs/spec.md §7): where the platens touch the specimen, and how
far the free bodies are from equilibrium. They run once per measurement (every M steps), not per step.

``platen_slot[body]`` is 0 for the bottom platen, 1 for the top one, -1 for every other body. Each
platen–specimen contact appends its row (``count[0]`` is the next free one): ``key``
(i * particle_count + j), ``z`` of its contact point [m] and ``end`` (0 bottom, 1 top). Appending
keeps the copy to the host to the few thousand platen contacts instead of one row per candidate pair
and bond; the row order varies from run to run, and the host sorts by key. The host follows contacts
by key from one measurement to the next.
"""

import warp as wp

from .arrays import PairArrays, ParticleArrays
from .bonds import BOND_INTACT, BondArrays
from .geometry import failed_bond_overlap, pair_geometry


@wp.func
def _platen_contact_row(
    i: int,
    j: int,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int32),
    key: wp.array(dtype=wp.int64),
    z: wp.array(dtype=wp.float64),
    end: wp.array(dtype=wp.int32),
):
    """Append the row of pair (i, j) if exactly one side is a platen pebble, with the contact point of
    :func:`pair_geometry` (as for crack events, docs/spec.md §3). The buffers hold one row per candidate pair
    and bond, so they cannot overflow."""
    si = platen_slot[particles.body[i]]
    sj = platen_slot[particles.body[j]]
    if (si >= 0) == (sj >= 0):
        return
    overlap, n, point = pair_geometry(particles, i, j)
    slot = si
    if slot < 0:
        slot = sj
    row = wp.atomic_add(count, 0, 1)
    if row < key.shape[0]:
        key[row] = wp.int64(i) * wp.int64(particles.x.shape[0]) + wp.int64(j)
        z[row] = point[2]
        end[row] = slot


@wp.kernel
def platen_pair_contacts(
    pairs: PairArrays,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int32),
    key: wp.array(dtype=wp.int64),
    z: wp.array(dtype=wp.float64),
    end: wp.array(dtype=wp.int32),
):
    """Touching (overlapping) unbonded candidate pairs between a platen and the specimen."""
    t = wp.tid()
    if t >= pairs.offsets[pairs.particle_count]:
        return
    if pairs.bond.shape[0] > 1:
        if pairs.bond[t] >= 0:
            return  # its bond's row (platen_bond_contacts)
    i = pairs.i[t]
    j = pairs.j[t]
    overlap, n, point = pair_geometry(particles, i, j)
    if overlap > wp.float64(0.0):
        _platen_contact_row(i, j, particles, platen_slot, count, key, z, end)


@wp.kernel
def platen_bond_contacts(
    bonds: BondArrays,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int32),
    key: wp.array(dtype=wp.int64),
    z: wp.array(dtype=wp.float64),
    end: wp.array(dtype=wp.int32),
):
    """Bonds between a platen and the specimen: intact ones (tension tests glue the platens on), and
    failed ones while their contact pushes (compression tests install the platen contacts as failed
    bonds, which push beyond their installed overlap; see BondModel.broken_contact_reference)."""
    b = wp.tid()
    i = bonds.i[b]
    j = bonds.j[b]
    if bonds.status[b] != BOND_INTACT:
        # At its installed overlap (the start of a compression test) the contact touches: count it, so the
        # gauge follows the platen contacts from the first interval (1 nm tolerance for rounding).
        overlap, n, point = pair_geometry(particles, i, j)
        if failed_bond_overlap(overlap, bonds.overlap0[b], bonds.contact_offset_weight) < wp.float64(-1.0e-9):
            return
    _platen_contact_row(i, j, particles, platen_slot, count, key, z, end)


@wp.kernel
def free_body_force_magnitude(
    body_force: wp.array(dtype=wp.vec3d),
    body_flags: wp.array(dtype=wp.int32),
    kinematic_flag: int,
    magnitude: wp.array(dtype=wp.float64),
):
    """|net force| [N] of each free body, 0 for kinematic ones. The host sums it in a fixed order
    (wp.utils.array_sum), so the unbalanced-force ratio is the same from run to run on a GPU too."""
    b = wp.tid()
    if body_flags[b] & kinematic_flag:
        magnitude[b] = wp.float64(0.0)
        return
    magnitude[b] = wp.length(body_force[b])
