"""Solver: neighbour search, contact forces and leap-frog integration, advanced in blocks of steps.

The solver updates a :class:`~warpdem.model.State` in place. Steps run in *blocks* of
``steps_per_block`` (default 100). On CUDA a block is one CUDA graph launch (captured once), with the
neighbour rebuild inside it as a conditional node decided on the device; everything the host must
do (grow buffers, check for blow-up, write output) happens between blocks, from one device read
per block (the block report, kernels/report.py). The automatic timestep is
re-estimated at the start of every block whose first step is a multiple of ``steps_per_block``, so a
run that is stopped and resumed at a block boundary re-estimates at the same steps as one that was not.

Per step: (rebuild, if the previous step left the skin) -> pair contacts (bonded pairs skipped) -> bonds
-> [deterministic: gather per particle] -> wall contacts (near-wall particles only) -> [deterministic
with clumps: gather per chunk of a body's pebbles, then per body of several chunks] -> integrate bodies
(+ skin check; writes the step's force sums to the State and resets the accumulators to gravity for the
next step, so no clear-forces launch per step: it runs once per block) -> pebble positions (clumps,
+ skin check) -> clock (+ walls). Crack events are drained to the host after every block.

The Solver only composes its parts (docs/design.md): the :class:`~.neighbours.NeighbourList`, the
:class:`~.forces.ForcePipeline`, the :class:`~.integrator.Integrator`, the
:class:`~.timestep.TimestepEstimator`, the :class:`~.blocks.BlockRunner` and the
:class:`~.health.HealthCheck` (made by :func:`~.lifecycle.compose`). Changes to the model after the
Solver was made (``Model.assign``, ``Model.set_bonds``) are followed once per block
(:mod:`~.lifecycle`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from ..model import Model, State
from ..validation import require_range
from .bindings import Bindings
from .blocks import DEFAULT_GRAPH_SUPPORT, GraphSupport
from .lifecycle import ModelWatch, Parts, carry_over, check_bond_arrays, compose, refresh
from .options import SimulationError, SolverOptions
from .queries import SolverQueries


class Solver(SolverQueries):
    """Advances a State of ``model``: ``Solver(model).advance(state, steps)``.

    Args:
        model: the scene.
        options: a :class:`SolverOptions`; keyword arguments override its fields
            (``Solver(model, dt=1e-7, damping=0.0)``).
        graph_support: the registry of devices that refused the conditional rebuild (default: the
            process's, :data:`~.blocks.DEFAULT_GRAPH_SUPPORT`).
    """

    def __init__(self, model: Model, options: SolverOptions | None = None,
                 graph_support: GraphSupport | None = None, **overrides):  # fmt: skip
        self.model = model
        self.options = dataclasses.replace(options or SolverOptions(), **overrides)
        self.device = model.device
        self._graph_support = graph_support or DEFAULT_GRAPH_SUPPORT
        self._watch = ModelWatch(model)
        self._use(compose(model, self.options, self._graph_support))
        self._dt_stale = False  # the model's masses or stiffnesses changed: estimate dt again
        #: (step, intact, residual, broken) after every block; the failures of every single step
        #: follow from crack_events()["step"].
        self.bond_history: list[tuple[int, int, int, int]] = []
        self._frequency_step = -1  # step of the last omega_max estimate (timestep="frequency")
        #: (state, report, boundary fraction) of the last block that passed its checks, for
        #: advance(unchanged=True); None once anything may have changed the state's clock or timestep
        #: behind the report.
        self._last_block = None

    def _use(self, parts: Parts) -> None:
        self._parts = parts
        self.features, self._binder = parts.features, parts.binder
        self.neighbours, self.forces, self.integrator = parts.neighbours, parts.forces, parts.integrator
        self.timestep, self.health, self.blocks = parts.timestep, parts.health, parts.blocks
        self.recovery = parts.recovery

    def _follow_model(self) -> None:
        """Refresh the parts for the model's changes since the last look (solver/lifecycle.py); the
        caller, prepare(), then prepares the state for them."""
        changed = self._watch.changes()
        if changed:
            self._last_block = None  # the parts (and perhaps dt) change: read the device again
        if "bonds" in changed:
            parts = compose(self.model, self.options, self._graph_support)
            carry_over(self._parts, parts)
            self._use(parts)
            self._dt_stale = self.options.dt is None
        elif changed:
            self._dt_stale |= refresh(self._parts, changed) and self.options.dt is None

    # -- running --------------------------------------------------------------------------------------
    def prepare(self, state: State) -> None:
        """Build the neighbour list (unless the state carries a valid one) and set the timestep."""
        self._prepare(state, None)

    def _prepare(self, state: State, last) -> None:
        """prepare(); ``last``: the report of the last block, where the caller vouches that ``state`` is
        as that block left it: its timestep and rebuild flag then come from the report, not the device."""
        self._follow_model()
        if self._last_block is None:
            last = None
        check_bond_arrays(self.model, state)
        nl = self.neighbours
        nl.fit_pairs(state)
        if not state.neighbour_list_valid:
            capacity = state.pair_capacity
            nl.build(state)
            if state.pair_capacity != capacity:
                self.blocks.forget_graphs()
            state.neighbour_list_valid = True
        else:
            nl.build_grid(state)  # its first build outside any graph capture (NeighbourList.build_grid)
            nl.ensure_columns(state)  # derived from the pair list a loaded state carries
        self.forces.fit_pairs(state)
        # Whether the next step must rebuild: normally raised by the last integration, recomputed here so
        # that a state loaded from a checkpoint continues exactly as the uninterrupted run would.
        nl.rebuild_flag.zero_()
        nl.flag_boundary_rebuild(state)
        # The report's flag is the boundary check's (on top of the steps' own): clear there (with the same
        # fraction of the skin, which follows use_graph), it is clear here too, and host-decided rebuilds
        # need not read it.
        same_rule = last is not None and nl.boundary_fraction == self._last_block[2]
        known_clear = same_rule and not last.rebuild_next
        self.blocks.rebuild_pending = False if known_clear else None
        if self.options.dt is not None:
            if last is not None and last.dt != self.options.dt:
                self._last_block = None  # a recovery left another step: the state's is options.dt again
            state.dt.fill_(self.options.dt)
        elif self._dt_stale or (last.dt if last is not None else float(state.dt.numpy()[0])) <= 0.0:
            # a loaded state keeps its step
            self._dt_stale = False
            self._last_block = None  # the report's dt is not the state's any more
            if self._by_frequency:
                self._estimate_frequency(state)
            else:
                self.timestep.estimate(state)

    def advance(self, state: State, steps: int, callback: Callable[[State, int], None] | None = None,
                unchanged: bool = False) -> None:  # fmt: skip
        """Advance ``state`` by ``steps`` steps in place.

        Args:
            callback: called as ``callback(state, steps_done)`` after every block (progress, output).
            unchanged: the caller vouches that nothing wrote ``state`` since this solver's last
                advance() on it ended (a loading run between measurements): the step, the timestep and
                the rebuild flag then come from the last block report instead of device reads, and the
                prescribed-motion check of velocities changed in between is not repeated (it still runs
                whenever dt falls below half the checked one). Ignored after another state, a failed
                block, or a prepare() that set the timestep.

        Raises:
            SimulationError: the run went unstable; the message names the step and the body.
        """
        require_range("steps", steps, low=0)
        last = None
        if unchanged and self._last_block is not None and self._last_block[0] is state:
            last = self._last_block[1]
        self._prepare(state, last)
        if self._last_block is None:
            last = None
        if last is None:
            self.health.check_motion_resolution(state, float(state.dt.numpy()[0]), force=True)
        step = last.step if last is not None else state.step
        done = 0
        block = self.options.steps_per_block
        while done < steps:
            if self._watch.stale:  # the callback changed the model
                self.prepare(state)
                self.health.check_motion_resolution(state, float(state.dt.numpy()[0]), force=True)
            # Blocks end at multiples of steps_per_block so re-estimation happens at the same steps
            # whatever the calls were (bit-identical resume).
            n = min(steps - done, block - step % block)
            estimate = self.options.dt is None and step % block == 0
            if estimate and self._by_frequency:
                # Between blocks, at fixed steps (a resumed run re-estimates at the same ones).
                estimate = False
                if step % self.options.frequency_every == 0 and step != self._frequency_step:
                    self._estimate_frequency(state)
            self.recovery.before_block()
            self._last_block = None
            report = self.blocks.run_block(state, n, estimate)
            try:
                self.health.check_block(state, n, report)
            except SimulationError as exc:
                if not self.recovery.recover(state, report, n, exc):
                    raise
                continue  # the same block again, from its start, at half the step
            self._last_block = (state, report, self.neighbours.boundary_fraction)
            if self.features.bonds:
                self.bond_history.append((report.step, *report.bond_counts))
            step += n
            done += n
            if callback is not None:
                callback(state, done)

    @property
    def _by_frequency(self) -> bool:
        return self.options.dt is None and self.options.timestep == "frequency"

    def _estimate_frequency(self, state: State) -> None:
        self.timestep.estimate_frequency(state)
        self._frequency_step = state.step

    # -- what other parts of warpdem bind to ----------------------------------------------------------
    def bindings(self, state: State) -> Bindings:
        """The Warp structs (particles, bodies, pairs, walls, bonds) of ``state`` that this solver's
        kernels take, for kernels launched on its state from outside (measurements)."""
        return self._bound(state)

    def _bound(self, state: State) -> Bindings:
        """The structs of ``state``, after following a model changed since the last block."""
        if self._watch.stale:
            self.prepare(state)
        return self._binder(state)

    @property
    def use_graph(self) -> bool:
        """Whether blocks run as captured graphs (off after a failed capture; may be switched)."""
        return self.blocks.use_graph

    @use_graph.setter
    def use_graph(self, on: bool) -> None:
        self.blocks.use_graph = on

    @property
    def rebuild_in_graph(self) -> bool:
        """True: the neighbour rebuild is a conditional node of the block graph; False: the host
        decides between blocks (set when the device refuses the conditional node; may be switched)."""
        return self.blocks.rebuild_in_graph

    @rebuild_in_graph.setter
    def rebuild_in_graph(self, on: bool) -> None:
        self.blocks.rebuild_in_graph = bool(on)

    @property
    def graph_error(self) -> str | None:
        """Why graph capture or the conditional rebuild was switched off, if it was."""
        return self.blocks.graph_error
