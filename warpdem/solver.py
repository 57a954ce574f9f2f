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

Where a device refuses the rebuild inside a conditional graph node, blocks are captured without it
and the host decides rebuilds between blocks (see ``Solver._launch_without_conditional``).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable
from types import SimpleNamespace

import numpy as np
import warp as wp

from warpdem.kernels import report as block_report
from warpdem.kernels.arrays import BodyArrays, PairArrays, ParticleArrays, WallArrays
from warpdem.kernels.bodies import NO_BAD_BODY, make_body_kernels
from warpdem.kernels.bonds import make_bond_kernels
from warpdem.kernels.contacts import body_gather_chunks, make_contact_kernels
from warpdem.kernels.geometry import SPREAD_WAYS
from warpdem.kernels.grid import (
    SCAN_CHUNK,
    make_grid_kernels,
    scan_chunk_offsets,
    scan_chunk_sums,
    scan_chunks,
)

from .bonds import bond_struct
from .events import CrackEventBuffer
from .model import Model, State
from .validation import require_range

#: Devices (by name) that refused a neighbour rebuild inside a conditional graph node; solvers made later
#: on them start with host-decided rebuilds instead of failing the same way again.
_CONDITIONAL_REBUILD_REFUSED: set[str] = set()

#: The automatic timestep is rounded down to this many significant bits, so that it does not depend on the
#: order of the atomic stiffness sums behind it (kernels/bodies.py, apply_timestep), and the atomic and
#: deterministic modes step with the same dt.
DT_ROUND_BITS = 20

#: Largest relative error that rounding may cause in the travel of a prescribed-velocity body (a kinematic
#: body or a moving wall). Its position advances by v dt each step, and each addition rounds to the float64
#: spacing of the coordinate: an error of up to half a spacing per step, in the same direction every step
#: for a constant v dt. 1e-3 asks for a step of at least 500 spacings (docs/stability.md); at the paper's
#: platen speed (2.5e-4 m/s, dt ~ 4e-8 s, z ~ 0.16 m) the step is ~4e5 spacings.
MOTION_ROUNDING_TOLERANCE = 1.0e-3

#: Bodies of at least this many pebbles get SPREAD_WAYS partial force sums (Features.spread_sums): those
#: are the ones that many bonds and contacts add into at once (the CA specimen: 241 aggregates above 32
#: pebbles, the two platens of 2,713).
SPREAD_MIN_PARTICLES = 16


def _struct(cls, **fields):
    """A Warp struct instance with its fields set from keyword arguments."""
    instance = cls()
    for name, value in fields.items():
        setattr(instance, name, value)
    return instance


class SimulationError(RuntimeError):
    """The run went unstable (non-finite values, a runaway body or a kinetic-energy jump)."""

    def __init__(self, message: str, step: int, body: int | None):
        super().__init__(message)
        self.step = step
        self.body = body


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Options of :class:`Solver` (validated; see the field notes for units and ranges).

    Attributes:
        dt: fixed timestep [s]; ``None`` selects the automatic step of docs/spec.md §6.
        safety: safety factor f of the automatic step, in (0, 1].
        dt_max: largest automatic step [s] (also the step of a scene with nothing to estimate from).
        damping: local damping constant gamma of Eq. 34-35, in [0, 1); 0 switches damping code off.
        skin: Verlet skin [m] added to contact distances when listing candidate pairs; ``None``:
            0.2 x the smallest particle radius.
        steps_per_block: steps per CUDA graph launch / host check, >= 1; also the re-estimation
            interval of the automatic step.
        track_energy: accumulate kinetic and potential energy each step (diagnostics; costs atomics).
        use_graph: capture blocks as graphs and replay them (CUDA graphs; Warp's CPU graphs on the CPU,
            about 10 % faster there). ``None``: on.
        ke_jump_factor: blow-up if kinetic energy grows by more than this factor within one block
            (from a level above a floor, see :meth:`Solver._check_block`).
        deterministic: sum contact forces in a fixed order instead of with atomics, so that two runs
            (and a run resumed from a checkpoint) are bit-identical on CUDA as well as on the CPU.
    """

    dt: float | None = None
    safety: float = 0.5
    dt_max: float = 1.0e-3
    damping: float = 0.08
    skin: float | None = None
    steps_per_block: int = 100
    track_energy: bool = False
    use_graph: bool | None = None
    ke_jump_factor: float = 1.0e3
    deterministic: bool = False

    def __post_init__(self):
        if self.dt is not None:
            require_range("dt [s]", self.dt, low=0.0, low_inclusive=False)
        require_range("safety", self.safety, low=0.0, high=1.0, low_inclusive=False)
        require_range("dt_max [s]", self.dt_max, low=0.0, low_inclusive=False)
        require_range("damping", self.damping, low=0.0, high=1.0, high_inclusive=False)
        if self.skin is not None:
            require_range("skin [m]", self.skin, low=0.0, low_inclusive=False)
        require_range("steps_per_block", self.steps_per_block, low=1)
        require_range("ke_jump_factor", self.ke_jump_factor, low=1.0, low_inclusive=False)


class Solver:
    """Advances a State of ``model``: ``Solver(model).advance(state, steps)``.

    Args:
        model: the scene.
        options: a :class:`SolverOptions`; keyword arguments override its fields
            (``Solver(model, dt=1e-7, damping=0.0)``).
    """

    def __init__(self, model: Model, options: SolverOptions | None = None, **overrides):
        options = dataclasses.replace(options or SolverOptions(), **overrides)
        self.model = model
        self.options = options
        self.device = model.device
        self.features = dataclasses.replace(
            model.features,
            damping=options.damping > 0.0,
            track_energy=options.track_energy,
            deterministic=bool(options.deterministic),
        )
        # Body kernels do not depend on how contact forces are summed: one module serves both modes.
        self.body_kernels = make_body_kernels(dataclasses.replace(self.features, deterministic=False))
        self.contact_kernels = make_contact_kernels(self.features)
        self.grid_kernels = make_grid_kernels(self.features)
        dev = self.device
        r_min = float(model.particle_radius.numpy().min())
        self.skin = float(options.skin) if options.skin is not None else 0.2 * r_min
        self.cell_size = 2.0 * model.radius_max + self.skin
        dim = int(np.clip(round(model.particle_count ** (1.0 / 3.0) * 1.5), 8, 256))
        self.grid = wp.HashGrid(dim, dim, dim, device=dev, dtype=wp.float64)
        self.grid.reserve(model.particle_count)
        n = model.particle_count
        self.candidate_counts = wp.zeros(n + 1, dtype=wp.int32, device=dev)
        self.rebuild_flag = wp.zeros(1, dtype=wp.int32, device=dev)
        self._snapshot_rebuild_flag = wp.zeros(1, dtype=wp.int32, device=dev)
        self.overflow_flag = wp.zeros(1, dtype=wp.int32, device=dev)
        self.rebuild_counter = wp.zeros(1, dtype=wp.int32, device=dev)
        self.first_bad = wp.full(1, NO_BAD_BODY, dtype=wp.int64, device=dev)
        self.energy = wp.zeros(4, dtype=wp.float64, device=dev)
        self.kinetic = wp.zeros(1, dtype=wp.float64, device=dev)
        self.kinetic_per_body = wp.zeros(model.body_count, dtype=wp.float64, device=dev)
        self.body_kt = wp.zeros(model.body_count, dtype=wp.float64, device=dev)
        self.body_kr = wp.zeros(model.body_count, dtype=wp.float64, device=dev)
        self.dt_min = wp.zeros(1, dtype=wp.float64, device=dev)
        self._old_pair_offsets = wp.zeros(n + 1, dtype=wp.int32, device=dev)
        self._scratch_capacity = 0
        self._columns_built_for = None
        self._bound_key = None
        self._bound = None
        # Chunk sums of the allocation-free scan, sized for the largest scan (particles + 1).
        self._scan_sums = wp.zeros((n + 1 + SCAN_CHUNK - 1) // SCAN_CHUNK + 1, dtype=wp.int32, device=dev)
        self.graph_error: str | None = None  # why graph capture was switched off, if it was
        #: True: the neighbour rebuild is a conditional node of the block graph; False: the host decides
        #: between blocks (set automatically when the device refuses the conditional node).
        self.rebuild_in_graph = str(dev) not in _CONDITIONAL_REBUILD_REFUSED
        # Deterministic mode: per-pair results, the pair list transposed by second particle, and (clumps)
        # per-particle sums; elsewhere one-element placeholders stand in for the unused kernel arguments.
        det = self.features.deterministic
        det_clumps = det and self.features.clumps
        self.column_counts = wp.zeros(n + 1 if det else 1, dtype=wp.int32, device=dev)
        self.column_offsets = wp.zeros(n + 1 if det else 1, dtype=wp.int32, device=dev)
        self.column_fill = wp.zeros(n + 1 if det else 1, dtype=wp.int32, device=dev)
        self._init_bond_buffers()
        size = n if det_clumps else 1
        self.particle_force = wp.zeros(size, dtype=wp.vec3d, device=dev)
        self.particle_torque = wp.zeros(size, dtype=wp.vec3d, device=dev)
        self.particle_wall_force = wp.zeros(size, dtype=wp.vec3d, device=dev)
        self.particle_wall_torque = wp.zeros(size, dtype=wp.vec3d, device=dev)
        if det_clumps:
            self._init_body_gather_chunks()
        self._init_spread_sums()
        # The force kernels' accumulators (BodyArrays.force / torque); integrate_bodies writes their totals
        # to state.body_force / body_torque and resets them for the next step.
        self.force_sum = wp.zeros(model.body_count, dtype=wp.vec3d, device=dev)
        self.torque_sum = wp.zeros(model.body_count, dtype=wp.vec3d, device=dev)
        self.use_graph = True if options.use_graph is None else bool(options.use_graph)
        self._graphs: dict = {}
        self._snapshot: State | None = None
        self._kinetic_previous = None
        #: The block report (kernels/report.py): the one device read per block.
        self._report = wp.zeros(block_report.REPORT_SIZE, dtype=wp.float64, device=dev)
        #: Host copy of the rebuild flag as the last block report left it; None: unknown, read the device
        #: (after prepare(), a restored snapshot).
        self._rebuild_pending: bool | None = None
        self._smallest_body_radius = float(model.body_min_radius.numpy().min())
        self.total_mass = float(model.body_mass.numpy()[(model.body_flags.numpy() & 1) == 0].sum())
        self._kinematic_bodies = np.flatnonzero(model.body_flags.numpy() & 1)
        # Device indices of the kinematic bodies: the motion check gathers their poses on the device
        # instead of copying every body's to the host at each advance().
        self._kinematic_index = None
        if self._kinematic_bodies.size:
            count = self._kinematic_bodies.size
            self._kinematic_index = wp.array(
                self._kinematic_bodies.astype(np.int32), dtype=wp.int32, device=self.device
            )
            self._kinematic_q = wp.empty(count, dtype=wp.vec3d, device=self.device)
            self._kinematic_v = wp.empty(count, dtype=wp.vec3d, device=self.device)
        self._motion_checked_dt = None  # dt at the last prescribed-motion resolution check
        #: Where the time goes (reported by the loading runs): blocks advanced, blocks run a second time
        #: with direct launches because a particle left its skin inside a graph block (host-decided
        #: rebuild mode), and graph captures (a new buffer layout or block length).
        self.stats = {"blocks": 0, "replayed_blocks": 0, "graph_captures": 0}

    def _init_spread_sums(self) -> None:
        """Crowded bodies' partial sums (Features.spread_sums, kernels/geometry.py SPREAD_WAYS): a slot for
        every body of at least SPREAD_MIN_PARTICLES pebbles (large aggregates, platens)."""
        m = self.model
        dev = self.device
        slot = np.full(max(m.body_count, 1), -1, dtype=np.int32)
        if self.features.spread_sums:
            crowded = np.flatnonzero(m.body_particle_count.numpy() >= SPREAD_MIN_PARTICLES)
            slot[crowded] = np.arange(crowded.size, dtype=np.int32)
        count = int(slot.max()) + 1
        self.spread_slot = wp.array(slot, dtype=wp.int32, device=dev)
        self.spread_force = wp.zeros(max(count, 1) * int(SPREAD_WAYS), dtype=wp.vec3d, device=dev)
        self.spread_torque = wp.zeros(max(count, 1) * int(SPREAD_WAYS), dtype=wp.vec3d, device=dev)

    def _spread_arrays(self) -> list:
        return [self.spread_slot, self.spread_force, self.spread_torque]

    def _init_body_gather_chunks(self) -> None:
        """Deterministic mode with clumps: the fixed chunks of the pebble -> body reduction
        (kernels/contacts.py, body_gather_chunks) and their partial sums."""
        m = self.model
        dev = self.device
        chunks = body_gather_chunks(m.body_particle_start.numpy(), m.body_particle_count.numpy())

        def upload(values):
            # The split-body arrays are empty when no body exceeds one chunk: one unused entry then.
            return wp.array(values if values.size else [0], dtype=wp.int32, device=dev)

        self.gather_chunk_count = int(chunks.chunk_body.size)
        self.chunk_particle_start = upload(chunks.chunk_particle_start)
        self.chunk_particle_count = upload(chunks.chunk_particle_count)
        self.chunk_body = upload(chunks.chunk_body)
        self.chunk_force = wp.zeros(self.gather_chunk_count, dtype=wp.vec3d, device=dev)
        self.chunk_torque = wp.zeros(self.gather_chunk_count, dtype=wp.vec3d, device=dev)
        self.split_body_count = int(chunks.split_body.size)
        self.split_body = upload(chunks.split_body)
        self.split_chunk_start = upload(chunks.split_chunk_start)
        self.split_chunk_count = upload(chunks.split_chunk_count)

    def _init_bond_buffers(self) -> None:
        """Bond kernels, the crack-event buffer and (deterministic mode) per-bond results."""
        dev = self.device
        bonds = self.model.bonds
        count = bonds.count if bonds is not None else 1
        self.bond_kernels = make_bond_kernels(self.features) if self.features.bonds else None
        det = self.features.deterministic and self.features.bonds
        self.bond_force = wp.zeros(count if det else 1, dtype=wp.vec3d, device=dev)
        self.bond_torque_i = wp.zeros(count if det else 1, dtype=wp.vec3d, device=dev)
        self.bond_torque_j = wp.zeros(count if det else 1, dtype=wp.vec3d, device=dev)
        self._placeholder_int = wp.zeros(2, dtype=wp.int32, device=dev)
        self._bond_status_placeholder = wp.zeros(1, dtype=wp.int32, device=dev)
        self._bond_overlap_placeholder = wp.zeros(1, dtype=wp.float64, device=dev)
        self._contact_offset_weight = bonds.bond_model.contact_offset_weight if bonds is not None else 0.0
        self._crack_events = CrackEventBuffer(dev, max(256, count // 100) if bonds is not None else 1)
        #: (step, intact, residual, broken) after every block; the failures of every single step
        #: follow from crack_events()["step"].
        self.bond_history: list[tuple[int, int, int, int]] = []
        self._bond_count_sums = wp.zeros(3, dtype=wp.int32, device=dev)

    # -- public ---------------------------------------------------------------------------------------
    def prepare(self, state: State) -> None:
        """Build the neighbour list (unless the state carries a valid one) and set the timestep."""
        if self.features.bonds != (self.model.bonds is not None):
            raise RuntimeError("the model's bonds changed after this Solver was made: make a new Solver")
        if self.model.bonds is not None and not hasattr(state, "bond_status"):
            state.add_bond_arrays()
        self._ensure_pair_scratch(state)
        if not state.neighbour_list_valid:
            while True:
                self.overflow_flag.zero_()
                self._rebuild(state)
                if not self._grow_if_overflowed(state):
                    break
            needed = state.pair_count
            if state.pair_capacity > 2 * needed + 1024:
                # Pair kernels run one thread per slot: fit the buffer to the scene (it grows again if
                # the contact network densifies).
                state.grow_pairs(int(1.5 * needed) + 1024)
                self._ensure_pair_scratch(state)
                self._rebuild(state)
            state.neighbour_list_valid = True
        elif self.features.deterministic and self._columns_built_for is not state:
            self._build_columns(state)  # derived from the pair list a loaded state carries
        # Whether the next step must rebuild: normally raised by the last integration, recomputed here so
        # that a state loaded from a checkpoint continues exactly as the uninterrupted run would.
        self.rebuild_flag.zero_()
        self._flag_boundary_rebuild(state)
        self._rebuild_pending = None
        if self.options.dt is not None:
            state.dt.fill_(self.options.dt)
        elif float(state.dt.numpy()[0]) <= 0.0:
            self._estimate_timestep(state)

    def advance(self, state: State, steps: int, callback: Callable[[State, int], None] | None = None) -> None:
        """Advance ``state`` by ``steps`` steps in place.

        Args:
            callback: called as ``callback(state, steps_done)`` after every block (progress, output).

        Raises:
            SimulationError: the run went unstable; the message names the step and the body.
        """
        require_range("steps", steps, low=0)
        self.prepare(state)
        self._check_motion_resolution(state, float(state.dt.numpy()[0]), force=True)
        step = state.step
        done = 0
        block = self.options.steps_per_block
        while done < steps:
            # Blocks end at multiples of steps_per_block so re-estimation happens at the same steps
            # whatever the calls were (bit-identical resume).
            n = min(steps - done, block - step % block)
            estimate = self.options.dt is None and step % block == 0
            self._run_block(state, n, estimate)
            step += n
            done += n
            if callback is not None:
                callback(state, done)

    def energy_terms(self) -> dict:
        """Energies [J] of the last step (needs ``track_energy=True``).

        ``kinetic`` is 1/2 m v(n-1/2).v(n+1/2) summed over free bodies (translation and rotation),
        ``contact`` the elastic energy of all contacts at x(n), ``gravity`` -m g.x(n); their sum is the
        quantity leap-frog conserves for linear contacts without friction and damping.
        """
        if not self.options.track_energy:
            raise RuntimeError("energy_terms() needs Solver(..., track_energy=True)")
        e = self.energy.numpy()
        return {
            "kinetic": float(e[0]),
            "contact": float(e[1]),
            "gravity": float(e[2]),
            "total": float(e[0] + e[1] + e[2]),
        }

    def kinetic_energy(self, state: State) -> float:
        """Kinetic energy [J] of the free bodies at the current half step: a fixed-order sum (the same on
        every run, also on a GPU), not an atomic one."""
        self._sum_kinetic_energy(state)
        return float(self.kinetic.numpy()[0])

    def _sum_kinetic_energy(self, state: State) -> None:
        """Launch the kinetic-energy sum into ``self.kinetic`` (no read)."""
        k = self.body_kernels
        m = self.model
        wp.launch(
            k.kinetic_energy,
            m.body_count,
            [
                m.body_mass,
                m.body_inertia,
                m.body_flags,
                state.body_v,
                state.body_w,
                state.body_momentum,
                self.kinetic_per_body,
            ],
            device=self.device,
        )
        with wp.ScopedDevice(self.device):  # Warp's reduction runs on the current device, not the array's
            wp.utils.array_sum(self.kinetic_per_body, out=self.kinetic)

    def contact_count(self, state: State) -> int:
        """Particle-particle pairs that overlap now (wall contacts not included)."""
        touching = wp.zeros(1, dtype=wp.int32, device=self.device)
        bound = self._bind(state)
        wp.launch(
            self.contact_kernels.count_touching_pairs,
            state.pair_capacity,
            [bound.pairs, bound.particles, touching],
            device=self.device,
        )
        return int(touching.numpy()[0])

    @property
    def rebuild_count(self) -> int:
        """Neighbour-list rebuilds so far (including the first)."""
        return int(self.rebuild_counter.numpy()[0])

    def candidate_pairs(self, state: State) -> np.ndarray:
        """The candidate pairs (k, 2) of particle indices (i < j), as listed now."""
        count = state.pair_count
        return np.stack([state.pair_i.numpy()[:count], state.pair_j.numpy()[:count]], axis=1)

    # -- blocks ---------------------------------------------------------------------------------------
    def _run_block(self, state: State, n: int, estimate: bool) -> None:
        self.stats["blocks"] += 1
        self._take_snapshot(state)
        while True:
            self._clear_force_sums()
            self.overflow_flag.zero_()
            if self.features.bonds:
                self._crack_events.reset()
            if self.use_graph:
                key = (self._bind(state).key, n, estimate)
                graph = self._graphs.get(key)
                if graph is None:
                    self.stats["graph_captures"] += 1
                    graph = self._capture_block(state, n, estimate)
                    if graph is not None:
                        self._graphs = {k: g for k, g in self._graphs.items() if k[0] == key[0]}
                        self._graphs[key] = graph
                if graph is not None and self.rebuild_in_graph:
                    try:
                        wp.capture_launch(graph)
                    except RuntimeError as exc:
                        # Measured on an H100 (warp 1.19): the capture records, but instantiating a graph
                        # whose conditional body holds the hash-grid build (a CUB radix sort) fails with
                        # "invalid argument". Nothing ran; retry this block with host-decided rebuilds.
                        self._refuse_conditional_rebuild(exc)
                        continue
                    report = self._read_block_report(state)
                elif graph is not None:
                    report = self._launch_without_conditional(state, graph, n, estimate)
                else:
                    self._block(state, n, estimate)
                    report = self._read_block_report(state)
            else:
                self._block(state, n, estimate)
                report = self._read_block_report(state)
            grew_pairs = report.pair_overflow and self._grow_pairs(state)
            grew_events = self.features.bonds and report.event_overflow
            if grew_events:
                self._crack_events.grow(report.event_count)
                self._graphs.clear()
            if not (grew_pairs or grew_events):
                break
            # A buffer was too small somewhere in the block: redo the block from its start.
            self._restore(state)
        self._rebuild_pending = report.rebuild_next
        if self.features.bonds:
            self._crack_events.drain(report.event_count)
            self.bond_history.append((report.step, *report.bond_counts))
        self._check_block(state, n, report)

    def _read_block_report(self, state: State) -> SimpleNamespace:
        """What the host checks after a block, in one device read (kernels/report.py): stage 0 records
        what the steps left, then the boundary rebuild check, the bond counts and the kinetic-energy sum
        run, stage 1 records them, and the report comes back."""
        events = self._crack_events.struct if self.features.bonds else None
        args = [
            self.overflow_flag,
            events.count if events is not None else self._placeholder_int,
            events.overflow if events is not None else self._placeholder_int,
            self.first_bad,
            state.clock_step,
            self.rebuild_flag,
            self._bond_count_sums,
            state.dt,
            self.kinetic,
            self._report,
        ]
        wp.launch(block_report.fill_block_report, 1, [0, *args], device=self.device)
        self._flag_boundary_rebuild(state)
        if self.features.bonds:
            self._count_bonds(state)
        self._sum_kinetic_energy(state)
        wp.launch(block_report.fill_block_report, 1, [1, *args], device=self.device)
        r = self._report.numpy()
        return SimpleNamespace(
            pair_overflow=bool(r[block_report.PAIR_OVERFLOW]),
            event_count=int(r[block_report.EVENT_COUNT]),
            event_overflow=bool(r[block_report.EVENT_OVERFLOW]),
            bad_step=int(r[block_report.BAD_STEP]),
            bad_body=int(r[block_report.BAD_BODY]),
            step=int(r[block_report.STEP]),
            rebuild_in_block=bool(r[block_report.REBUILD_IN_BLOCK]),
            rebuild_next=bool(r[block_report.REBUILD_NEXT]),
            bond_counts=tuple(
                int(r[k])
                for k in (block_report.BONDS_INTACT, block_report.BONDS_RESIDUAL, block_report.BONDS_BROKEN)
            ),
            dt=float(r[block_report.DT]),
            kinetic=float(r[block_report.KINETIC]),
        )

    def _clear_force_sums(self) -> None:
        """Start-of-step accumulators (gravity; kernels/bodies.py clear_forces), once per block: every
        step's integration resets them for the next, so the steps themselves launch no clear."""
        m = self.model
        wp.launch(
            self.body_kernels.clear_forces,
            m.body_count,
            [
                m.body_mass,
                m.body_flags,
                wp.vec3d(*m.gravity),
                self.force_sum,
                self.torque_sum,
                *self._spread_arrays(),
            ],
            device=self.device,
        )

    def _capturing(self) -> bool:
        """Whether a graph capture is being recorded on this solver's device now."""
        if self.device.is_cuda:
            return self.device.captures.get(self.device.stream) is not None
        return wp._src.context._get_apic_capture_for_device(self.device) is not None

    def _launch_without_conditional(self, state: State, graph, n: int, estimate: bool) -> SimpleNamespace:
        """Graph mode for devices that refuse the rebuild inside a conditional node: the host rebuilds
        between blocks, and a block whose particles left their skin is redone without the graph.

        A rebuild requested by the previous block's last step is done first. If the flag rises inside
        the block, the steps after it may have missed contacts, so the block is run again from its
        snapshot with direct launches (which rebuild where needed). Quasi-static runs rebuild rarely, so
        almost every block runs as one graph launch. Returns the block report.
        """
        pending = self._rebuild_pending
        if pending is None:
            pending = bool(int(self.rebuild_flag.numpy()[0]))
        if pending:
            grew = False
            while True:
                self.overflow_flag.zero_()
                self._rebuild(state)
                if not self._grow_if_overflowed(state):
                    break
                grew = True
            self._rebuild_pending = False
            self._take_snapshot(state)
            if grew:  # the captured graph points at the old buffers: run this block directly
                self._block(state, n, estimate)
                return self._read_block_report(state)
        wp.capture_launch(graph)
        report = self._read_block_report(state)
        if report.rebuild_in_block:
            self.stats["replayed_blocks"] += 1
            self._restore(state)
            self.overflow_flag.zero_()
            if self.features.bonds:
                self._crack_events.reset()
            self._block(state, n, estimate)
            report = self._read_block_report(state)
        return report

    def _boundary_skin(self) -> float:
        """Displacement [m] since the last rebuild above which the rebuild is done at the next block
        boundary: a quarter of the skin when blocks run as graphs, half of it otherwise.

        Why a quarter: where the device refuses the rebuild as a conditional graph node (the H100), the
        host decides between blocks, and a particle that passes half the skin inside a block makes the
        whole block run again with direct launches (several times the cost of the graph launch).
        Rebuilding at a block boundary once a particle has used half its margin leaves the other half
        for the next block. Measured on the CPU after the peak of a CA compression test (× 10): 3 of 30
        blocks were run twice without it. The rule depends only on whether graphs are used (not on
        whether the device has refused the conditional node yet), so a run resumed in a new process
        rebuilds at the same steps as the uninterrupted one. Moving walls keep the exact half-skin rule
        (:meth:`_flag_boundary_rebuild`).
        """
        return 0.25 * self.skin if self.use_graph else 0.5 * self.skin

    def _flag_boundary_rebuild(self, state: State) -> None:
        """Raise the rebuild flag if a particle moved more than :meth:`_boundary_skin` since the last
        rebuild: after every block (all modes) and in :meth:`prepare`, so the schedule does not depend
        on how the steps were split into advance() calls, and a resumed run rebuilds at the same steps
        as an uninterrupted one. A moving wall past half the skin raises it too (the clock kernel's rule,
        which prepare() would otherwise forget when it recomputes the flag)."""
        wp.launch(
            self.grid_kernels.skin_exceeded,
            self.model.particle_count,
            [state.particle_x, state.particle_x_at_build, self._boundary_skin(), self.rebuild_flag],
            device=self.device,
        )
        if self.features.moving_walls:
            wp.launch(
                self.grid_kernels.skin_exceeded,
                self.model.wall_count,
                [state.wall_point, state.wall_point_at_build, 0.5 * self.skin, self.rebuild_flag],
                device=self.device,
            )

    def _capture_block(self, state: State, n: int, estimate: bool):
        """Capture a block as a graph, with the neighbour rebuild as a conditional node; if the device
        refuses that, capture it without the rebuild (see :meth:`_launch_without_conditional`); if
        capture fails altogether, warn, switch graphs off and return None.

        Only this solver's kernel modules are loaded before capture (loading modules is not allowed
        while capturing, and ``force_module_load`` would compile every module in the process).
        """
        for kernels in (self.body_kernels, self.contact_kernels, self.grid_kernels, self.bond_kernels):
            if kernels is not None:
                next(iter(vars(kernels).values())).module.load(self.device)
        while True:
            try:
                with wp.ScopedCapture(self.device, force_module_load=False) as capture:
                    self._block(state, n, estimate)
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
                    stacklevel=3,
                )
                self.use_graph = False
                self.graph_error = f"{type(exc).__name__}: {exc}"
                return None

    def _refuse_conditional_rebuild(self, exc: Exception) -> None:
        """Switch this solver (and later solvers on this device) to host-decided rebuilds."""
        _CONDITIONAL_REBUILD_REFUSED.add(str(self.device))
        self.rebuild_in_graph = False
        self.graph_error = f"{type(exc).__name__}: {exc}"
        self._graphs.clear()

    def _exclusive_scan(self, values: wp.array, out: wp.array) -> None:
        """out[k] = sum(values[:k]) without scratch allocations (capturable in a conditional node)."""
        count = values.shape[0]
        chunks = (count + SCAN_CHUNK - 1) // SCAN_CHUNK
        if self._scan_sums is None or self._scan_sums.shape[0] < chunks:
            self._scan_sums = wp.zeros(chunks, dtype=wp.int32, device=self.device)
        wp.launch(scan_chunk_sums, chunks, [values, count, self._scan_sums], device=self.device)
        wp.launch(scan_chunk_offsets, 1, [self._scan_sums, chunks], device=self.device)
        wp.launch(scan_chunks, chunks, [values, count, self._scan_sums, out], device=self.device)

    def _bond_lookup_arrays(self) -> tuple:
        """fill_candidates' view of the bond rows (placeholders without bonds)."""
        if self.features.bonds:
            return (self.model.bonds.row_offsets, self.model.bonds.j)
        return (self._placeholder_int, self._placeholder_int)

    def _bond_gather_arrays(self) -> tuple:
        """gather_particle_forces' view of bond rows, columns and per-bond results."""
        if self.features.bonds:
            b = self.model.bonds
            return (
                b.row_offsets,
                b.column_offsets,
                b.column,
                self.bond_force,
                self.bond_torque_i,
                self.bond_torque_j,
            )
        return (
            self._placeholder_int,
            self._placeholder_int,
            self._placeholder_int,
            self.bond_force,
            self.bond_torque_i,
            self.bond_torque_j,
        )

    def crack_events(self, clear: bool = False) -> dict:
        """All bond failures so far, as numpy arrays by field (one row per failure): bond, step, time [s],
        position [m], normal, mode (0 tension, 1 compression, 2 shear), contact_class (0 mortar, 1 ITZ,
        2 wall), sigma_max, sigma_min, tau_max [Pa] and the strengths at failure tensile, compressive,
        shear_strength [Pa] (see :mod:`warpdem.events`). ``clear`` empties the host list afterwards."""
        return self._crack_events.events(clear)

    def bond_counts(self, state: State) -> dict:
        """Bonds by state now: {"intact": n, "residual": n, "broken": n}."""
        if not self.features.bonds:
            return {"intact": 0, "residual": 0, "broken": 0}
        self._count_bonds(state)
        c = self._bond_count_sums.numpy()
        return {"intact": int(c[0]), "residual": int(c[1]), "broken": int(c[2])}

    def _count_bonds(self, state: State) -> None:
        """Launch the count of bonds by status into ``self._bond_count_sums`` (no read)."""
        self._bond_count_sums.zero_()
        wp.launch(
            self.bond_kernels.count_bonds_by_status,
            self.model.bonds.count,
            [self._bind(state).bonds, self._bond_count_sums],
            device=self.device,
        )

    def _take_snapshot(self, state: State) -> None:
        """Keep a copy of ``state`` at the start of a block (to redo the block), reusing the buffers."""
        if self._snapshot is None or self._snapshot.pair_capacity != state.pair_capacity:
            self._snapshot = state.clone()
        else:
            self._snapshot.assign(state)
        # The flag belongs to the state: a redone block must rebuild exactly where the first try did.
        wp.copy(self._snapshot_rebuild_flag, self.rebuild_flag)

    def _restore(self, state: State) -> None:
        """Put back the block's starting state into the (regrown) buffers and rebuild its pair list."""
        snap = self._snapshot
        for name in state.array_names:
            if name in ("pair_i", "pair_j", "pair_shear", "pair_bond"):
                continue
            wp.copy(getattr(state, name), getattr(snap, name))
        if self.model.features.clumps:
            wp.copy(state.particle_x, snap.particle_x)
        count = snap.pair_count
        for name in (
            ("pair_i", "pair_j", "pair_shear", "pair_bond")
            if self.features.bonds
            else ("pair_i", "pair_j", "pair_shear")
        ):
            wp.copy(getattr(state, name), getattr(snap, name), count=count)
        wp.copy(self.rebuild_flag, self._snapshot_rebuild_flag)
        self._rebuild_pending = None
        # The block being redone may have read past an overflowed pair buffer (deterministic gathers do)
        # and flagged a body on garbage forces; the block start had no unstable body, or the run would
        # have stopped there.
        self.first_bad.fill_(NO_BAD_BODY)
        self._take_snapshot(state)

    def _block(self, state: State, n: int, estimate: bool) -> None:
        if estimate:
            self._estimate_timestep(state)
        for _ in range(n):
            self._step(state)

    def _step(self, state: State) -> None:
        m = self.model
        dev = self.device
        kb = self.body_kernels
        kc = self.contact_kernels
        bound = self._bind(state)
        # The flag was raised by the previous step's integration (or by prepare()).
        if self.rebuild_in_graph or not self._capturing():
            wp.capture_if(self.rebuild_flag, on_true=lambda: self._rebuild(state))
        gravity = wp.vec3d(*m.gravity)
        if self.features.track_energy:
            self.energy.zero_()
        wp.launch(
            kc.pair_contact_forces,
            state.pair_capacity,
            [
                bound.pairs,
                bound.particles,
                bound.bodies,
                state.dt,
                self.energy,
                self.pair_force,
                self.pair_torque_i,
                self.pair_torque_j,
                state.bond_status if self.features.bonds else self._bond_status_placeholder,
                self.model.bonds.overlap0 if self.features.bonds else self._bond_overlap_placeholder,
                self._contact_offset_weight,
            ],
            device=dev,
        )
        if self.features.bonds:
            wp.launch(
                self.bond_kernels.update_bonds,
                self.model.bonds.count,
                [
                    bound.bonds,
                    bound.particles,
                    bound.bodies,
                    state.dt,
                    state.clock_time,
                    state.clock_step,
                    self._crack_events.struct,
                    self.bond_force,
                    self.bond_torque_i,
                    self.bond_torque_j,
                ],
                device=dev,
            )
        if self.features.deterministic:
            wp.launch(
                kc.gather_particle_forces,
                m.particle_count,
                [
                    bound.pairs,
                    self.column_offsets,
                    self.column_pairs,
                    self.pair_force,
                    self.pair_torque_i,
                    self.pair_torque_j,
                    bound.bodies,
                    self.particle_force,
                    self.particle_torque,
                    *self._bond_gather_arrays(),
                ],
                device=dev,
            )
        if self.features.walls:
            wp.launch(
                kc.wall_contact_forces,
                m.particle_count,
                [
                    bound.walls,
                    bound.particles,
                    bound.bodies,
                    state.dt,
                    self.energy,
                    self.particle_wall_force,
                    self.particle_wall_torque,
                ],
                device=dev,
            )
        if self.features.deterministic and self.features.clumps:
            # Pebble -> body in fixed chunks, then the chunk sums of bodies above one chunk in order.
            wp.launch(
                kc.gather_chunk_forces,
                self.gather_chunk_count,
                [
                    self.chunk_particle_start,
                    self.chunk_particle_count,
                    self.chunk_body,
                    self.particle_force,
                    self.particle_torque,
                    self.particle_wall_force,
                    self.particle_wall_torque,
                    self.chunk_force,
                    self.chunk_torque,
                    bound.bodies,
                ],
                device=dev,
            )
            if self.split_body_count:
                wp.launch(
                    kc.gather_split_body_forces,
                    self.split_body_count,
                    [
                        self.split_body,
                        self.split_chunk_start,
                        self.split_chunk_count,
                        self.chunk_force,
                        self.chunk_torque,
                        bound.bodies,
                    ],
                    device=dev,
                )
        wp.launch(
            kb.integrate_bodies,
            m.body_count,
            [
                m.body_mass,
                m.body_inv_mass,
                m.body_inertia,
                m.body_inv_inertia,
                m.body_flags,
                m.body_min_radius,
                self.force_sum,
                self.torque_sum,
                *self._spread_arrays(),
                state.body_force,
                state.body_torque,
                gravity,
                self.options.damping,
                state.dt,
                state.clock_step,
                state.body_q,
                state.body_rot,
                state.body_v,
                state.body_w,
                state.body_momentum,
                state.particle_x_at_build,
                0.5 * self.skin,
                self.rebuild_flag,
                self.first_bad,
                self.energy,
            ],
            device=dev,
        )
        clock = [
            state.dt,
            m.wall_velocity,
            state.clock_time,
            state.clock_step,
            state.wall_point,
            state.wall_point_at_build,
        ]
        if self.features.clumps:  # pebble positions and the clock in one launch
            wp.launch(
                kb.update_particle_positions,
                max(m.particle_count, m.wall_count),
                [
                    m.particle_body,
                    m.particle_offset,
                    state.body_q,
                    state.body_rot,
                    state.particle_x_at_build,
                    0.5 * self.skin,
                    state.particle_x,
                    self.rebuild_flag,
                    *clock,
                ],
                device=dev,
            )
        else:
            clock_args = [*clock, 0.5 * self.skin, self.rebuild_flag]
            wp.launch(kb.advance_clock, max(1, m.wall_count), clock_args, device=dev)

    def _bind(self, state: State) -> SimpleNamespace:
        """The Warp structs that group this state's and the model's arrays for the contact kernels.

        Rebuilt only when the state's arrays changed (a new state, grown pair buffers, a load), so a
        captured graph and the structs always point at the same memory.
        """
        key = (
            id(state),
            state.body_q.ptr,
            state.pair_j.ptr,
            state.particle_x.ptr,
            state.wall_shear.ptr,
            state.bond_status.ptr if self.features.bonds else 0,
            self._crack_events.struct.bond.ptr,
        )
        if self._bound_key == key:
            return self._bound
        m = self.model
        particles = _struct(
            ParticleArrays,
            x=state.particle_x,
            radius=m.particle_radius,
            body=m.particle_body,
            kn=m.particle_kn,
            ks=m.particle_ks,
            friction=m.particle_friction,
        )
        bodies = _struct(
            BodyArrays,
            q=state.body_q,
            v=state.body_v,
            w=state.body_w,
            force=self.force_sum,
            torque=self.torque_sum,
            spread_slot=self.spread_slot,
            spread_force=self.spread_force,
            spread_torque=self.spread_torque,
        )
        pairs = _struct(
            PairArrays,
            particle_count=m.particle_count,
            offsets=state.pair_offsets,
            i=state.pair_i,
            j=state.pair_j,
            shear=state.pair_shear,
            bond=state.pair_bond,
        )
        walls = _struct(
            WallArrays,
            count=m.wall_count,
            kind=m.wall_kind,
            point=state.wall_point,
            axis=m.wall_axis,
            radius=m.wall_radius,
            velocity=m.wall_velocity,
            youngs_modulus=m.wall_youngs_modulus,
            poisson_ratio=m.wall_poisson_ratio,
            friction=m.wall_friction,
            shear=state.wall_shear,
            near=state.wall_near,
        )
        bonds = bond_struct(m.bonds, state) if self.features.bonds else None
        self._bound = SimpleNamespace(
            particles=particles, bodies=bodies, pairs=pairs, walls=walls, bonds=bonds, key=key
        )
        self._bound_key = key
        return self._bound

    # -- neighbour list -------------------------------------------------------------------------------
    def _ensure_pair_scratch(self, state: State) -> None:
        """Solver buffers sized like the pair list (old list for history matching, deterministic sums)."""
        if self._scratch_capacity != state.pair_capacity:
            cap = state.pair_capacity
            dev = self.device
            self._old_pair_j = wp.zeros(cap, dtype=wp.int32, device=dev)
            self._old_pair_shear = wp.zeros(cap, dtype=wp.vec3d, device=dev)
            det_cap = cap if self.features.deterministic else 1
            self.pair_force = wp.zeros(det_cap, dtype=wp.vec3d, device=dev)
            self.pair_torque_i = wp.zeros(det_cap, dtype=wp.vec3d, device=dev)
            self.pair_torque_j = wp.zeros(det_cap, dtype=wp.vec3d, device=dev)
            self.column_pairs = wp.zeros(det_cap, dtype=wp.int32, device=dev)
            self._scratch_capacity = cap

    def _rebuild(self, state: State) -> None:
        """Rebuild the candidate list from the current positions, carrying shear history over."""
        m = self.model
        dev = self.device
        kg = self.grid_kernels
        self.rebuild_flag.zero_()
        wp.copy(self._old_pair_offsets, state.pair_offsets)
        wp.copy(self._old_pair_j, state.pair_j)
        wp.copy(self._old_pair_shear, state.pair_shear)
        wp.copy(state.particle_x_at_build, state.particle_x)
        self.grid.build(state.particle_x, self.cell_size)
        bound = self._bind(state)
        if self.features.walls:
            wp.copy(state.wall_point_at_build, state.wall_point)
            wp.launch(
                self.contact_kernels.mark_near_walls,
                m.particle_count,
                [bound.walls, bound.particles, self.skin],
                device=dev,
            )
        wp.launch(
            kg.count_candidates,
            m.particle_count,
            [self.grid.id, bound.particles, m.radius_max, self.skin, self.candidate_counts],
            device=dev,
        )
        self._exclusive_scan(self.candidate_counts, state.pair_offsets)
        wp.launch(
            kg.fill_candidates,
            m.particle_count,
            [
                self.grid.id,
                bound.particles,
                m.radius_max,
                self.skin,
                self._old_pair_offsets,
                self._old_pair_j,
                self._old_pair_shear,
                bound.pairs,
                self.overflow_flag,
                *self._bond_lookup_arrays(),
            ],
            device=dev,
        )
        if self.features.deterministic:
            self._build_columns(state)
        wp.launch(kg.count_rebuild, 1, [self.rebuild_counter], device=dev)

    def _build_columns(self, state: State) -> None:
        """Deterministic mode: the pair list transposed by second particle, each column in pair order."""
        self._columns_built_for = state
        m = self.model
        dev = self.device
        kg = self.grid_kernels
        self.column_counts.zero_()
        self.column_fill.zero_()
        pairs = self._bind(state).pairs
        wp.launch(kg.count_columns, state.pair_capacity, [pairs, self.column_counts], device=dev)
        self._exclusive_scan(self.column_counts, self.column_offsets)
        wp.launch(
            kg.fill_columns,
            state.pair_capacity,
            [pairs, self.column_offsets, self.column_fill, self.column_pairs],
            device=dev,
        )
        wp.launch(kg.sort_columns, m.particle_count, [self.column_offsets, self.column_pairs], device=dev)

    def _grow_if_overflowed(self, state: State) -> bool:
        """Grow the pair buffers if the last rebuild overflowed; True if it did (the caller redoes)."""
        if not int(self.overflow_flag.numpy()[0]):
            return False
        return self._grow_pairs(state)

    def _grow_pairs(self, state: State) -> bool:
        """Grow the pair buffers to the last rebuild's needs (it overflowed); True (the caller redoes)."""
        needed = int(state.pair_offsets.numpy()[-1])
        capacity = max(int(needed * 1.25) + 64, state.pair_capacity * 2)
        state.grow_pairs(capacity)
        self._ensure_pair_scratch(state)
        self._graphs.clear()
        return True

    # -- timestep -------------------------------------------------------------------------------------
    def _estimate_timestep(self, state: State) -> None:
        """dt = safety x min over free bodies of sqrt(m/K_t), sqrt(I/K_r) (docs/spec.md §6), on the device."""
        m = self.model
        dev = self.device
        kc = self.contact_kernels
        kb = self.body_kernels
        self.body_kt.zero_()
        self.body_kr.zero_()
        self.dt_min.fill_(1.0e30)
        bound = self._bind(state)
        wp.launch(
            kc.pair_stiffness,
            state.pair_capacity,
            [
                bound.pairs,
                bound.particles,
                bound.bodies,
                self.body_kt,
                self.body_kr,
                state.bond_status if self.features.bonds else self._bond_status_placeholder,
            ],
            device=dev,
        )
        if self.features.bonds:
            wp.launch(
                self.bond_kernels.bond_stiffness,
                m.bonds.count,
                [bound.bonds, bound.particles, bound.bodies, self.body_kt, self.body_kr],
                device=dev,
            )
        if self.features.walls:
            wp.launch(
                kc.wall_stiffness,
                m.particle_count,
                [bound.walls, bound.particles, bound.bodies, self.body_kt, self.body_kr],
                device=dev,
            )
        wp.launch(
            kb.critical_timestep,
            m.body_count,
            [
                m.body_mass,
                m.body_inertia,
                m.body_flags,
                m.body_nominal_stiffness,
                self.body_kt,
                self.body_kr,
                self.dt_min,
            ],
            device=dev,
        )
        wp.launch(
            kb.apply_timestep,
            1,
            [
                self.dt_min,
                self.options.safety,
                self.options.dt_max,
                DT_ROUND_BITS,
                state.dt,
            ],
            device=dev,
        )

    # -- checks ---------------------------------------------------------------------------------------
    def _check_block(self, state: State, n: int, report: SimpleNamespace) -> None:
        """Stop with a clear error if the block went unstable (from the block report: no device read)."""
        if report.bad_step >= 0:
            self._raise_unstable(
                state, report.bad_step, report.bad_body,
                "is not finite or moved more than half its radius in one step",
            )  # fmt: skip
        self._check_motion_resolution(state, report.dt)
        kinetic = report.kinetic
        if not math.isfinite(kinetic):
            self._raise_unstable(state, report.step, None, "kinetic energy is not finite")
        previous = self._kinetic_previous
        self._kinetic_previous = kinetic
        if previous is not None:
            # Floor: every free body at 1 % of the runaway speed (half its radius per step); below it a
            # jump is just a scene starting to move.
            dt = report.dt
            r_min = self._smallest_body_radius
            floor = 0.5 * self.total_mass * (0.01 * 0.5 * r_min / dt) ** 2
            if kinetic > self.options.ke_jump_factor * max(previous, floor):
                v = np.linalg.norm(state.body_v.numpy(), axis=1)
                self._raise_unstable(
                    state,
                    report.step,
                    int(np.argmax(v)),
                    f"kinetic energy jumped from {previous:.4g} J to {kinetic:.4g} J within {n} steps",
                )

    def _check_motion_resolution(self, state: State, dt: float, force: bool = False) -> None:
        """Stop if a prescribed motion is too small a step for float64 to resolve (docs/stability.md).

        A kinematic body or moving wall advances by v dt per step; where that is not large against the
        float64 spacing of its coordinates, rounding changes its travel systematically (below half a
        spacing it does not move at all), and the loading is silently wrong. Checked at the start of
        every :meth:`advance` (velocities may have been changed in between) and whenever the automatic
        dt has fallen below half the dt of the last check.
        """
        if not force and self._motion_checked_dt is not None and dt >= 0.5 * self._motion_checked_dt:
            return
        self._motion_checked_dt = dt
        movers = []  # (label, positions (k, 3) [m], velocities (k, 3) [m/s], builder indices or None)
        if self._kinematic_bodies.size:
            wp.launch(
                self.body_kernels.gather_body_rows,
                self._kinematic_bodies.size,
                [self._kinematic_index, state.body_q, state.body_v, self._kinematic_q, self._kinematic_v],
                device=self.device,
            )
            movers.append(
                (
                    "kinematic body",
                    self._kinematic_q.numpy(),
                    self._kinematic_v.numpy(),
                    self.model.body_input_index[self._kinematic_bodies],
                )
            )
        if self.features.moving_walls:
            movers.append(("wall", state.wall_point.numpy(), self.model.wall_velocity.numpy(), None))
        for label, x, v, ids in movers:
            step = np.abs(v) * dt
            spacing = np.spacing(np.abs(x))
            with np.errstate(divide="ignore", invalid="ignore"):
                error = np.where(step > 0.0, 0.5 * spacing / np.where(step > 0.0, step, 1.0), 0.0)
            k, axis = np.unravel_index(int(np.argmax(error)), error.shape)
            if error[k, axis] > MOTION_ROUNDING_TOLERANCE:
                who = f"{label} {int(ids[k]) if ids is not None else int(k)}"
                name = "xyz"[axis]
                smallest_step = 0.5 * spacing[k, axis] / MOTION_ROUNDING_TOLERANCE
                raise SimulationError(
                    f"prescribed motion below float64 resolution at step {state.step}: {who} moves "
                    f"{step[k, axis]:.3g} m per step along {name} (v = {v[k, axis]:.4g} m/s, "
                    f"dt = {dt:.4g} s), but its {name} coordinate {x[k, axis]:.6g} m is resolved only to "
                    f"{spacing[k, axis]:.3g} m, so rounding would change its travel by up to "
                    f"{error[k, axis]:.3g} of it; allowed: <= {MOTION_ROUNDING_TOLERANCE:g} (a step of at "
                    f"least {smallest_step:.3g} m). Increase the speed or dt, or put the origin nearer the "
                    "moving body.",
                    state.step,
                    int(ids[k]) if ids is not None else None,
                )

    def _raise_unstable(self, state: State, step: int, body: int | None, what: str) -> None:
        dt = float(state.dt.numpy()[0])
        if body is not None:
            user_body = int(self.model.body_input_index[body])
            x = state.body_q.numpy()[body]
            v = state.body_v.numpy()[body]
            who = (
                f"body {user_body} (builder index) at x = {np.array2string(x, precision=5)} m, "
                f"v = {np.array2string(v, precision=4)} m/s"
            )
        else:
            who = "the scene"
            user_body = None
        raise SimulationError(
            f"unstable at step {step}: {who}: {what} (dt = {dt:.4g} s). Reduce dt or the safety factor "
            f"(automatic step: Solver(model, dt=None, safety=0.5)).",
            step,
            user_body,
        )
