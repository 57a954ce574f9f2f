"""The block report: everything the host checks between two blocks, gathered on the device into one small
float64 array so that a block costs one device read instead of about ten.

Why: on a GPU every read waits for the device and costs a round trip (tens of µs with Warp's Python
overhead), while the device idles. A block of 100 loading steps took about 6.5 ms on an H100, and its
host checks made some ten reads (the overflow flags, the crack-event count, the first unstable body,
the clock, the rebuild flag, the bond counts, the timestep, the kinetic energy).

Every value in the report is an integer below 2^53 or a float64, so one float64 array holds them all
exactly. The first unstable body's key (step * 2^32 + body, kernels/bodies.py) is split into step and
body for that reason. :func:`fill_block_report` runs twice per block: stage 0 right after the block's
steps (what the steps left: flags, counts, the rebuild flag raised inside the block), stage 1 after the
between-block kernels (the boundary rebuild check, bond counts, kinetic energy).
"""

import warp as wp

from .bodies import NO_BAD_BODY

# Slots of the report (float64 array of REPORT_SIZE).
PAIR_OVERFLOW = wp.constant(0)  # the pair buffer overflowed in a rebuild (1) or not (0)
EVENT_COUNT = wp.constant(1)  # crack events appended in the block (may exceed the buffer)
EVENT_OVERFLOW = wp.constant(2)  # the crack-event buffer overflowed
BAD_STEP = wp.constant(3)  # step of the first unstable body, -1 if none
BAD_BODY = wp.constant(4)  # that body, -1 if none
STEP = wp.constant(5)  # the clock's step after the block
REBUILD_IN_BLOCK = wp.constant(6)  # the rebuild flag as the steps left it (a particle passed half its skin)
REBUILD_NEXT = wp.constant(7)  # the flag after the boundary check: the next block starts with a rebuild
BONDS_INTACT = wp.constant(8)
BONDS_RESIDUAL = wp.constant(9)
BONDS_BROKEN = wp.constant(10)
DT = wp.constant(11)  # the timestep [s]
KINETIC = wp.constant(12)  # kinetic energy of the free bodies [J] (fixed-order sum)
REPORT_SIZE = 13


@wp.kernel(enable_backward=False)
def fill_block_report(
    stage: int,
    pair_overflow: wp.array(dtype=wp.int32),
    event_count: wp.array(dtype=wp.int32),
    event_overflow: wp.array(dtype=wp.int32),
    first_bad: wp.array(dtype=wp.int64),
    clock_step: wp.array(dtype=wp.int64),
    rebuild_flag: wp.array(dtype=wp.int32),
    bond_counts: wp.array(dtype=wp.int32),
    dt: wp.array(dtype=wp.float64),
    kinetic: wp.array(dtype=wp.float64),
    report: wp.array(dtype=wp.float64),
):
    """One thread: copy the block's flags and counts into ``report`` (module docstring)."""
    if stage == 0:
        report[PAIR_OVERFLOW] = wp.float64(pair_overflow[0])
        report[EVENT_COUNT] = wp.float64(event_count[0])
        report[EVENT_OVERFLOW] = wp.float64(event_overflow[0])
        bad = first_bad[0]
        if bad == wp.int64(NO_BAD_BODY):
            report[BAD_STEP] = wp.float64(-1.0)
            report[BAD_BODY] = wp.float64(-1.0)
        else:
            report[BAD_STEP] = wp.float64(bad >> wp.int64(32))
            report[BAD_BODY] = wp.float64(bad & wp.int64(4294967295))
        report[STEP] = wp.float64(clock_step[0])
        report[REBUILD_IN_BLOCK] = wp.float64(rebuild_flag[0])
    else:
        report[REBUILD_NEXT] = wp.float64(rebuild_flag[0])
        report[BONDS_INTACT] = wp.float64(bond_counts[0])
        report[BONDS_RESIDUAL] = wp.float64(bond_counts[1])
        report[BONDS_BROKEN] = wp.float64(bond_counts[2])
        report[DT] = dt[0]
        report[KINETIC] = kinetic[0]
