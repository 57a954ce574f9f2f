"""Measurement kernels of the loading tests (docs/spec.md §7): where the platens touch the specimen, and how
far the free bodies are from equilibrium. They run once per measurement (every M steps), not per step.

Everything a measurement needs on the host goes into one float64 array, the *measurement record*, so a
measurement costs one device read instead of about fifteen (on a GPU each read waits for the device:
0.1-0.2 ms with Warp's Python overhead). Every value is an integer below 2^53 or a float64, so float64
holds them all exactly. The layout (slots below, defined here only):

* the header, slots ``REC_*`` (``RECORD_HEADER`` of them);
* one row of ``BODY_ROW`` values per gauge body (the two platens, then the bodies glued rigidly to them):
  z of its position [m], z of its net force [N];
* one row of ``CONTACT_ROW`` values per platen–specimen contact, from :func:`contact_rows_start` on:
  ``key`` (i * particle_count + j, exact in float64 below 94 million particles), ``z`` of its contact
  point [m] and ``end`` (0 bottom, 1 top).

``platen_slot[body]`` is 0 for the bottom platen, 1 for the top one, -1 for every other body. Each
platen–specimen contact appends its row (``count[0]`` is the next free one). Appending keeps the copy to
the host to the few thousand platen contacts instead of one row per candidate pair and bond; the row
order varies from run to run, and the host sorts by key. The host follows contacts by key from one
measurement to the next, and reads the header, the body rows and as many contact rows as the last
measurement had (with a margin) in one read; more rows than that take a second read.
"""

import warp as wp

from .arrays import PairArrays, ParticleArrays
from .bonds import BOND_INTACT, BondArrays
from .geometry import failed_bond_overlap, pair_geometry

# Header slots of the measurement record (module docstring).
REC_STEP = wp.constant(0)  # the clock's step
REC_TIME = wp.constant(1)  # simulated time [s]
REC_DT = wp.constant(2)  # the timestep [s]
REC_KINETIC = wp.constant(3)  # kinetic energy of the free bodies [J] (fixed-order sum)
REC_BONDS_INTACT = wp.constant(4)
REC_BONDS_RESIDUAL = wp.constant(5)
REC_BONDS_BROKEN = wp.constant(6)
REC_FORCE_MAGNITUDE = wp.constant(7)  # sum of |net force| over the free bodies [N] (fixed-order sum)
REC_ROW_COUNT = wp.constant(8)  # platen-contact rows appended (the rows buffer cannot overflow)
RECORD_HEADER = wp.constant(9)
BODY_ROW = wp.constant(2)  # z [m], force z [N]
CONTACT_ROW = wp.constant(3)  # key, z [m], end


def contact_rows_start(gauge_bodies: int) -> int:
    """Slot of the first contact row in the record of a gauge with ``gauge_bodies`` body rows."""
    return RECORD_HEADER + BODY_ROW * gauge_bodies


def record_size(gauge_bodies: int, contact_rows: int) -> int:
    """Slots of a record with ``gauge_bodies`` body rows and room for ``contact_rows`` contact rows."""
    return contact_rows_start(gauge_bodies) + CONTACT_ROW * contact_rows


@wp.func
def _platen_contact_row(
    i: int,
    j: int,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int32),
    rows_start: int,
    record: wp.array(dtype=wp.float64),
):
    """Append the row of pair (i, j) to the record's contact rows if exactly one side is a platen pebble,
    with the contact point of :func:`pair_geometry` (as for crack events, docs/spec.md §3). The record
    has room for one row per candidate pair and bond, so it cannot overflow."""
    si = platen_slot[particles.body[i]]
    sj = platen_slot[particles.body[j]]
    if (si >= 0) == (sj >= 0):
        return
    overlap, n, point = pair_geometry(particles, i, j)
    slot = si
    if slot < 0:
        slot = sj
    row = wp.atomic_add(count, 0, 1)
    at = rows_start + CONTACT_ROW * row
    if at + CONTACT_ROW <= record.shape[0]:
        record[at] = wp.float64(wp.int64(i) * wp.int64(particles.x.shape[0]) + wp.int64(j))
        record[at + 1] = point[2]
        record[at + 2] = wp.float64(slot)


@wp.kernel
def platen_pair_contacts(
    pairs: PairArrays,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int32),
    rows_start: int,
    record: wp.array(dtype=wp.float64),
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
        _platen_contact_row(i, j, particles, platen_slot, count, rows_start, record)


@wp.kernel
def platen_bond_contacts(
    bonds: BondArrays,
    particles: ParticleArrays,
    platen_slot: wp.array(dtype=wp.int32),
    count: wp.array(dtype=wp.int32),
    rows_start: int,
    record: wp.array(dtype=wp.float64),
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
    _platen_contact_row(i, j, particles, platen_slot, count, rows_start, record)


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


@wp.kernel(enable_backward=False)
def fill_measurement_record(
    body_index: wp.array(dtype=wp.int32),
    body_q: wp.array(dtype=wp.vec3d),
    body_force: wp.array(dtype=wp.vec3d),
    clock_step: wp.array(dtype=wp.int64),
    clock_time: wp.array(dtype=wp.float64),
    dt: wp.array(dtype=wp.float64),
    kinetic: wp.array(dtype=wp.float64),
    bond_counts: wp.array(dtype=wp.int32),
    force_magnitude: wp.array(dtype=wp.float64),
    row_count: wp.array(dtype=wp.int32),
    record: wp.array(dtype=wp.float64),
):
    """One thread per gauge body: its row (z, force z); thread 0 also fills the header (module
    docstring). Runs after the contact rows, the force-magnitude, kinetic-energy and bond-count sums."""
    g = wp.tid()
    b = body_index[g]
    record[RECORD_HEADER + BODY_ROW * g] = body_q[b][2]
    record[RECORD_HEADER + BODY_ROW * g + 1] = body_force[b][2]
    if g != 0:
        return
    record[REC_STEP] = wp.float64(clock_step[0])
    record[REC_TIME] = clock_time[0]
    record[REC_DT] = dt[0]
    record[REC_KINETIC] = kinetic[0]
    record[REC_BONDS_INTACT] = wp.float64(bond_counts[0])
    record[REC_BONDS_RESIDUAL] = wp.float64(bond_counts[1])
    record[REC_BONDS_BROKEN] = wp.float64(bond_counts[2])
    record[REC_FORCE_MAGNITUDE] = force_magnitude[0]
    record[REC_ROW_COUNT] = wp.float64(row_count[0])
