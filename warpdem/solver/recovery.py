"""Recovery from an instability: redo the block from its snapshot at half the step.

The automatic step is an estimate. When a block goes unstable anyway (a runaway body, a non-finite value
or a kinetic-energy jump, :class:`~.health.HealthCheck`), the :class:`Recovery` puts back the state the
block started from, discards the block's crack events, halves the timestep rule's safety factor (so every
later estimate is halved too) and lets the Solver run the block again. It gives up, and the
SimulationError stands, after ``limit`` recoveries, and never touches a fixed step (``SolverOptions.dt``):
a fixed step is the user's to choose, nor a block that started from non-finite values.
"""

from __future__ import annotations

import warnings

from .blocks import BlockRunner
from .health import HealthCheck
from .options import SimulationError
from .timestep import TimestepEstimator


class Recovery:
    """Redo unstable blocks at half the step, up to ``limit`` times per Solver.

    Attributes:
        records: one dict per recovery: step (the block's first step), dt [s] before and after, reason.
    """

    def __init__(self, limit: int, blocks: BlockRunner, health: HealthCheck, timestep: TimestepEstimator,
                 events=None):  # fmt: skip
        self.limit = limit
        self.blocks, self.health, self.timestep, self.events = blocks, health, timestep, events
        self.records: list[dict] = []
        self._mark = None

    def before_block(self) -> None:
        """Remember what a redo must put back (host-side only: no device read)."""
        chunks = self.events.chunk_count() if self.events is not None else 0
        self._mark = (chunks, self.health.kinetic_previous)

    def recover(self, state, report, steps: int, error: SimulationError) -> bool:
        """Undo the block that raised ``error`` and halve the step; False if no recovery is left."""
        if len(self.records) >= self.limit or not self.blocks.block_start_is_finite():
            return False  # none left, or the block began broken (a smaller step cannot mend that)
        chunks, kinetic = self._mark
        self.blocks.restore_block(state)
        if self.events is not None:
            self.events.discard_after(chunks)
        self.health.kinetic_previous = kinetic
        self.timestep.safety *= 0.5
        self.blocks.forget_graphs()  # captured estimates hold the old safety factor
        state.dt.fill_(0.5 * report.dt)
        first = int(report.step) - int(steps)
        record = {"step": first, "dt": report.dt, "new_dt": 0.5 * report.dt, "reason": str(error)}
        self.records.append(record)
        warnings.warn(
            f"unstable block at step {first} (dt = {report.dt:.4g} s): redone at half the step "
            f"(recovery {len(self.records)} of at most {self.limit}): {error}",
            stacklevel=3,
        )
        return True

    @property
    def safety_scale(self) -> float:
        """The factor the recoveries applied to the timestep rule's safety (0.5 per recovery)."""
        return 0.5 ** len(self.records)

    def restore(self, records: list[dict]) -> None:
        """Carry the recoveries of a run before a resume (the halved safety factor with them)."""
        for _ in range(len(records) - len(self.records)):
            self.timestep.safety *= 0.5
        self.records = [dict(r) for r in records]
