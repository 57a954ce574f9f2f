"""The block report as the host sees it: what one device read after a block tells (kernels/report.py
fills the array on the device)."""

from __future__ import annotations

import dataclasses

from warpdem.kernels import report as block_report


@dataclasses.dataclass(frozen=True)
class BlockReport:
    """What the host learns after a block, from one device read (kernels/report.py)."""

    pair_overflow: bool  # a rebuild ran out of pair slots: grow and redo the block
    event_count: int  # crack events appended in the block (may exceed the buffer)
    event_overflow: bool  # the crack-event buffer overflowed: grow and redo the block
    bad_step: int  # step of the first unstable body, -1 if none
    bad_body: int  # that body, -1 if none
    step: int  # the clock's step after the block
    rebuild_in_block: bool  # a particle passed half its skin inside the block
    rebuild_next: bool  # the next block starts with a rebuild
    bond_counts: tuple  # (intact, residual, broken)
    dt: float  # the timestep [s]
    kinetic: float  # kinetic energy of the free bodies [J] (fixed-order sum)

    @classmethod
    def from_array(cls, r) -> BlockReport:
        """Decode the report array (``kernels/report.py`` names its slots)."""
        counts = (block_report.BONDS_INTACT, block_report.BONDS_RESIDUAL, block_report.BONDS_BROKEN)
        return cls(
            pair_overflow=bool(r[block_report.PAIR_OVERFLOW]),
            event_count=int(r[block_report.EVENT_COUNT]),
            event_overflow=bool(r[block_report.EVENT_OVERFLOW]),
            bad_step=int(r[block_report.BAD_STEP]),
            bad_body=int(r[block_report.BAD_BODY]),
            step=int(r[block_report.STEP]),
            rebuild_in_block=bool(r[block_report.REBUILD_IN_BLOCK]),
            rebuild_next=bool(r[block_report.REBUILD_NEXT]),
            bond_counts=tuple(int(r[k]) for k in counts),
            dt=float(r[block_report.DT]),
            kinetic=float(r[block_report.KINETIC]),
        )
