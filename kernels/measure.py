"""Measurement kernels of the loading tests (MODEL.md §7): where the platens touch the specimen, and how
far the free bodies are from equilibrium. They run once per measurement (every M steps), not per step.

``platen_slot[body]`` is 0 for the bottom platen, 1 for the top one, -1 for every other body. The sums
go into ``sums`` (float64, 2 slots x 2: Σ z of the contact points [m], number of contacts) so that the
host reads one small array per measurement.
"""

import warp as wp

from .arrays import PairArrays, ParticleArrays
from .bonds import BOND_INTACT, BondArrays


@wp.func
def _accumulate_platen_contact(
    i: int,
    j: int,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    sums: wp.array(dtype=wp.float64),
):
    """Add the contact point of pair (i, j) to its platen's sums if exactly one side is a platen pebble.
    The point is x_i + n (R_i - U_n / 2), as for crack events (MODEL.md §3)."""
    si = platen_slot[particles.body[i]]
    sj = platen_slot[particles.body[j]]
    if (si >= 0) == (sj >= 0):
        return
    xi = particles.x[i]
    xj = particles.x[j]
    d = xj - xi
    dist = wp.length(d)
    if dist <= wp.float64(0.0):
        return
    n = d / dist
    overlap = particles.radius[i] + particles.radius[j] - dist
    point = xi + n * (particles.radius[i] - wp.float64(0.5) * overlap)
    slot = si
    if slot < 0:
        slot = sj
    wp.atomic_add(sums, 2 * slot, point[2])
    wp.atomic_add(sums, 2 * slot + 1, wp.float64(1.0))


@wp.kernel
def platen_pair_contacts(
    pairs: PairArrays,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    sums: wp.array(dtype=wp.float64),
):
    """Touching (overlapping) unbonded candidate pairs between a platen and the specimen."""
    t = wp.tid()
    if t >= pairs.offsets[pairs.particle_count]:
        return
    if pairs.bond.shape[0] > 1:
        if pairs.bond[t] >= 0:
            return  # counted by platen_bond_contacts
    i = pairs.i[t]
    j = pairs.j[t]
    gap = wp.length(particles.x[j] - particles.x[i]) - particles.radius[i] - particles.radius[j]
    if gap < wp.float64(0.0):
        _accumulate_platen_contact(i, j, particles, platen_slot, sums)


@wp.kernel
def platen_bond_contacts(
    bonds: BondArrays,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    sums: wp.array(dtype=wp.float64),
):
    """Intact bonds between a platen and the specimen (tension tests bond the platens)."""
    b = wp.tid()
    if bonds.status[b] != BOND_INTACT:
        return
    _accumulate_platen_contact(bonds.i[b], bonds.j[b], particles, platen_slot, sums)


@wp.kernel
def unbalanced_force_sum(
    body_force: wp.array(dtype=wp.vec3d),
    body_flags: wp.array(dtype=wp.int32),
    kinematic_flag: int,
    sums: wp.array(dtype=wp.float64),
):
    """sums[0] += |net force| over free bodies, sums[1] += 1 per free body."""
    b = wp.tid()
    if body_flags[b] & kinematic_flag:
        return
    wp.atomic_add(sums, 0, wp.length(body_force[b]))
    wp.atomic_add(sums, 1, wp.float64(1.0))
