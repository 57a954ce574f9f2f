"""The block runner: steps run in blocks, each one graph launch where it can be (captured once per
buffer layout and block length), with the neighbour rebuild as a conditional node decided on the device;
a snapshot at the start of every block to redo it when a buffer overflowed; and the block report, the one
device read per block (kernels/report.py).

Where a device refuses the rebuild inside a conditional graph node, blocks are captured without it and
the host decides rebuilds between blocks (:meth:`BlockRunner._launch_without_conditional`); the device is
remembered in a :class:`GraphSupport`, so that later solvers on it start that way.

The runner is handed the parts a step is made of (neighbour list, force pipeline, integrator, timestep
estimator, health check's kinetic-energy sum); a step is their named calls (:meth:`BlockRunner.step`).
"""

from __future__ import annotations

import warnings

import numpy as np
import warp as wp

from warpdem.kernels import report as block_report
from warpdem.kernels.bodies import NO_BAD_BODY

from ..model import Model, State
from .bindings import Binder
from .forces import ForcePipeline
from .health import HealthCheck
from .integrator import Integrator
from .neighbours import NeighbourList
from .report import BlockReport
from .timestep import TimestepEstimator


class GraphSupport:
    """Devices (by name) that refused a neighbour rebuild inside a conditional graph node. Solvers share
    one (:data:`DEFAULT_GRAPH_SUPPORT` unless given another), so that those made later on a refusing
    device start with host-decided rebuilds instead of failing the same way again."""

    def __init__(self):
        self._refused: set[str] = set()

    def conditional_rebuild(self, device) -> bool:
        """Whether the rebuild may be captured as a conditional node on ``device`` (as far as known)."""
        return str(device) not in self._refused

    def refuse_conditional_rebuild(self, device) -> None:
        self._refused.add(str(device))


#: The registry of this process (a solver takes another where one is passed to it, as tests do).
DEFAULT_GRAPH_SUPPORT = GraphSupport()


class BlockRunner:
    """Advances a state by blocks of steps (see the module docstring).

    Args:
        use_graph: capture blocks as graphs (switched off, with a warning, if capture fails).
        graph_support: the registry of devices that refused the conditional rebuild.
    """

    def __init__(self, model: Model, binder: Binder, neighbours: NeighbourList,
                 forces: ForcePipeline, integrator: Integrator, timestep: TimestepEstimator,
                 health: HealthCheck, use_graph: bool, graph_support: GraphSupport):  # fmt: skip
        self.model = model
        self.features = forces.features
        self.binder = binder
        self.neighbours = neighbours
        self.forces = forces
        self.integrator = integrator
        self.timestep = timestep
        self.health = health
        self.device = dev = model.device
        self.graph_support = graph_support
        self.use_graph = use_graph
        self.graph_error: str | None = None  # why graph capture was switched off, if it was
        #: True: the neighbour rebuild is a conditional node of the block graph; False: the host decides
        #: between blocks (set automatically when the device refuses the conditional node).
        self.rebuild_in_graph = graph_support.conditional_rebuild(dev)
        self._graphs: dict = {}
        self._snapshot: State | None = None
        self._snapshot_rebuild_flag = wp.zeros(1, dtype=wp.int32, device=dev)
        self._snapshot_rebuild_count = wp.zeros(1, dtype=wp.int32, device=dev)
        self._report = wp.zeros(block_report.REPORT_SIZE, dtype=wp.float64, device=dev)
        #: Host copy of the rebuild flag as the last block report left it; None: unknown, read the device
        #: (after prepare(), a restored snapshot).
        self.rebuild_pending: bool | None = None
        #: Where the time goes (reported by the loading runs): blocks advanced, blocks run a second time
        #: with direct launches because a particle left its skin inside a graph block (host-decided
        #: rebuild mode), and graph captures (a new buffer layout or block length).
        self.stats = {"blocks": 0, "replayed_blocks": 0, "graph_captures": 0}

    @property
    def use_graph(self) -> bool:
        return self._use_graph

    @use_graph.setter
    def use_graph(self, on: bool) -> None:
        self._use_graph = bool(on)
        # The boundary-rebuild rule follows whether graphs are used (NeighbourList.flag_boundary_rebuild).
        self.neighbours.boundary_fraction = 0.25 if self._use_graph else 0.5

    # -- one block ------------------------------------------------------------------------------------
    def run_block(self, state: State, n: int, estimate: bool) -> BlockReport:
        """Run ``n`` steps (re-estimating dt first if ``estimate``), redoing the block from its snapshot
        until no buffer overflowed; returns the block report."""
        self.stats["blocks"] += 1
        self._take_snapshot(state)
        events = self.forces.events
        while True:
            self.integrator.clear_forces(self.binder(state))
            self.neighbours.overflow_flag.zero_()
            if self.features.bonds:
                events.reset()
            if self.use_graph:
                report = self._launch_graph(state, n, estimate)
                if report is None:
                    continue  # the device refused the conditional rebuild: nothing ran
            else:
                self.block(state, n, estimate)
                report = self._read_block_report(state)
            grew_pairs = report.pair_overflow
            if grew_pairs:
                self._grow_pairs(state)
            grew_events = self.features.bonds and report.event_overflow
            if grew_events:
                events.grow(report.event_count)
                self._graphs.clear()
            if not (grew_pairs or grew_events):
                break
            # A buffer was too small somewhere in the block: redo the block from its start.
            self._restore(state)
        self.rebuild_pending = report.rebuild_next
        if self.features.bonds:
            events.drain(report.event_count)
        return report

    def _launch_graph(self, state: State, n: int, estimate: bool) -> BlockReport | None:
        """The block as a graph launch (captured on first use); None if the device refused it."""
        key = (self.binder(state).key, self.forces.events.struct.bond.ptr, n, estimate)
        graph = self._graphs.get(key)
        if graph is None:
            self.stats["graph_captures"] += 1
            graph = self._capture_block(state, n, estimate)
            if graph is not None:
                self._graphs = {k: g for k, g in self._graphs.items() if k[:2] == key[:2]}
                self._graphs[key] = graph
        if graph is None:
            self.block(state, n, estimate)
            return self._read_block_report(state)
        if not self.rebuild_in_graph:
            return self._launch_without_conditional(state, graph, n, estimate)
        try:
            wp.capture_launch(graph)
        except RuntimeError as exc:
            # Measured on an H100 (warp 1.19): the capture records, but instantiating a graph whose
            # conditional body holds the hash-grid build (a CUB radix sort) fails with "invalid
            # argument". Nothing ran; the caller retries this block with host-decided rebuilds.
            self._refuse_conditional_rebuild(exc)
            return None
        return self._read_block_report(state)

    def block(self, state: State, n: int, estimate: bool) -> None:
        """The block's launches: the timestep estimate (if due), then ``n`` steps."""
        if estimate:
            self.timestep.estimate(state)
        for _ in range(n):
            self.step(state)

    def step(self, state: State) -> None:
        """One step: (rebuild, if the previous step left the skin) -> forces -> integration."""
        # The flag was raised by the previous step's integration (or when the run was prepared).
        if self.rebuild_in_graph or not self._capturing():
            wp.capture_if(self.neighbours.rebuild_flag, on_true=lambda: self.neighbours.rebuild(state))
        bound = self.binder(state)
        self.forces.apply(state, bound)
        self.integrator.step(state, bound)

    def _grow_pairs(self, state: State) -> None:
        """Grow the pair buffers to the last rebuild's needs; graphs of the old buffers are dropped."""
        self.neighbours.grow_pairs(state)
        self.forces.fit_pairs(state)
        self._graphs.clear()

    # -- the block report -----------------------------------------------------------------------------
    def _read_block_report(self, state: State) -> BlockReport:
        """What the host checks after a block, in one device read (kernels/report.py): stage 0 records
        what the steps left, then the boundary rebuild check, the bond counts and the kinetic-energy sum
        run, stage 1 records them, and the report comes back."""
        nl = self.neighbours
        events = self.forces.events.struct  # without bonds: a one-entry buffer that stays empty
        args = [
            nl.overflow_flag,
            events.count,
            events.overflow,
            self.integrator.first_bad,
            state.clock_step,
            nl.rebuild_flag,
            self.forces.bond_count_sums,
            state.dt,
            self.health.kinetic,
            self._report,
        ]
        wp.launch(block_report.fill_block_report, 1, [0, *args], device=self.device)
        nl.flag_boundary_rebuild(state)
        if self.features.bonds:
            self.forces.count_bonds(self.binder(state))
        self.health.sum_kinetic_energy(self.binder(state))
        wp.launch(block_report.fill_block_report, 1, [1, *args], device=self.device)
        return BlockReport.from_array(self._report.numpy())

    # -- graphs ---------------------------------------------------------------------------------------
    def _capturing(self) -> bool:
        """Whether a graph capture is being recorded on this solver's device now."""
        if self.device.is_cuda:
            return self.device.captures.get(self.device.stream) is not None
        return wp._src.context._get_apic_capture_for_device(self.device) is not None

    def _launch_without_conditional(self, state: State, graph, n: int, estimate: bool) -> BlockReport:
        """Graph mode for devices that refuse the rebuild inside a conditional node: the host rebuilds
        between blocks, and a block whose particles left their skin is redone without the graph.

        A rebuild requested by the previous block's last step is done first. If the flag rises inside
        the block, the steps after it may have missed contacts, so the block is run again from its
        snapshot with direct launches (which rebuild where needed). Quasi-static runs rebuild rarely, so
        almost every block runs as one graph launch. Returns the block report.
        """
        pending = self.rebuild_pending
        if pending is None:
            pending = self.neighbours.rebuild_pending()
        if pending:
            grew = self.neighbours.rebuild_until_it_fits(state)
            if grew:
                self.forces.fit_pairs(state)
                self._graphs.clear()
            self.rebuild_pending = False
            self._take_snapshot(state)
            if grew:  # the captured graph points at the old buffers: run this block directly
                self.block(state, n, estimate)
                return self._read_block_report(state)
        wp.capture_launch(graph)
        report = self._read_block_report(state)
        if report.rebuild_in_block:
            self.stats["replayed_blocks"] += 1
            self._restore(state)
            self.neighbours.overflow_flag.zero_()
            if self.features.bonds:
                self.forces.events.reset()
            self.block(state, n, estimate)
            report = self._read_block_report(state)
        return report

    def _capture_block(self, state: State, n: int, estimate: bool):
        """Capture a block as a graph, with the neighbour rebuild as a conditional node; if the device
        refuses that, capture it without the rebuild (see :meth:`_launch_without_conditional`); if
        capture fails altogether, warn, switch graphs off and return None.

        Only this solver's kernel modules are loaded before capture (loading modules is not allowed
        while capturing, and ``force_module_load`` would compile every module in the process). They are
        loaded for the block size the launches use: Warp launches CPU kernels with block_dim 1, and a load
        with the module's default (256) is another build (measured: every module compiled twice on the
        CPU, once for nothing).
        """
        kernel_sets = (self.integrator.kernels, self.forces.contact_kernels, self.forces.gather_kernels,
                       self.neighbours.grid_kernels, self.forces.bond_kernels)  # fmt: skip
        block_dim = 1 if self.device.is_cpu else None
        for kernels in kernel_sets:
            if kernels is not None:
                next(iter(vars(kernels).values())).module.load(self.device, block_dim=block_dim)
        while True:
            try:
                with wp.ScopedCapture(self.device, force_module_load=False) as capture:
                    self.block(state, n, estimate)
                return capture.graph
            except Exception as exc:  # conditional nodes unsupported, an allocation inside one, ...
                if self.rebuild_in_graph:
                    # Measured on an H100 (warp 1.19): "Conditional body graph contains an unsupported
                    # operation (memory allocation)". Retry with the rebuild decided by the host.
                    self._refuse_conditional_rebuild(exc)
                    continue
                warnings.warn(
                    f"warpdem: graph capture failed on {self.device} ({exc}); running without graphs",
                    RuntimeWarning,
                    stacklevel=4,
                )
                self.use_graph = False
                self.graph_error = f"{type(exc).__name__}: {exc}"
                return None

    def _refuse_conditional_rebuild(self, exc: Exception) -> None:
        """Switch this runner (and later solvers on this device) to host-decided rebuilds."""
        self.graph_support.refuse_conditional_rebuild(self.device)
        self.rebuild_in_graph = False
        self.graph_error = f"{type(exc).__name__}: {exc}"
        self._graphs.clear()

    # -- snapshots ------------------------------------------------------------------------------------
    def _take_snapshot(self, state: State) -> None:
        """Keep a copy of ``state`` at the start of a block (to redo the block), reusing the buffers."""
        if self._snapshot is None or self._snapshot.pair_capacity != state.pair_capacity:
            self._snapshot = state.clone()
        else:
            self._snapshot.assign(state)
        # The flag belongs to the state: a redone block must rebuild exactly where the first try did.
        wp.copy(self._snapshot_rebuild_flag, self.neighbours.rebuild_flag)
        # The count too, so that a redone block's rebuilds are counted once.
        wp.copy(self._snapshot_rebuild_count, self.neighbours.rebuild_counter)

    def _restore(self, state: State) -> None:
        """Put back the block's starting state, its pair list included, into the (regrown) buffers, and
        (deterministic mode) the columns of that pair list."""
        snap = self._snapshot
        pair_names = ("pair_i", "pair_j", "pair_shear", "pair_bond")
        for name in state.array_names:
            if name not in pair_names:
                wp.copy(getattr(state, name), getattr(snap, name))
        if self.model.features.clumps:
            wp.copy(state.particle_x, snap.particle_x)
        count = snap.pair_count
        for name in pair_names if self.features.bonds else pair_names[:3]:
            wp.copy(getattr(state, name), getattr(snap, name), count=count)
        wp.copy(self.neighbours.rebuild_flag, self._snapshot_rebuild_flag)
        wp.copy(self.neighbours.rebuild_counter, self._snapshot_rebuild_count)
        if self.features.deterministic:
            # The columns still describe the last list the redone attempt built: the steps before the
            # block's first rebuild would gather the pair results through another list's columns.
            self.neighbours.build_columns(state)
        self.rebuild_pending = None
        # The attempt being redone may have run on a pair list cut short by an overflow and flagged a
        # body on the forces it lacked; the block start had no unstable body, or the run would have
        # stopped there.
        self.integrator.first_bad.fill_(NO_BAD_BODY)
        self._take_snapshot(state)

    def block_start_is_finite(self) -> bool:
        """Whether the last block started from finite positions and velocities (a device read)."""
        snap = self._snapshot
        return all(np.isfinite(getattr(snap, name).numpy()).all() for name in ("body_q", "body_v", "body_w"))

    def restore_block(self, state: State) -> None:
        """Put back the state the last block started from (to redo it, e.g. at a smaller step)."""
        self._restore(state)

    def forget_graphs(self) -> None:
        """Drop the captured graphs (the state's buffers were reallocated)."""
        self._graphs.clear()
