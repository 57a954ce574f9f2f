"""The neighbour list: a hash grid over the particles, the candidate pairs within contact distance plus a
Verlet skin (with their shear history carried over), when to rebuild them, and growing their buffers.

The list lives in the State (``pair_offsets``, ``pair_i``, ``pair_j``, ``pair_shear``, ``pair_bond``);
this part owns the grid, the skin, the rebuild flag the steps raise, and (deterministic mode) the list
transposed by second particle. :func:`candidate_pairs` lists the pairs of a state without a solver.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import warp as wp

from warpdem.kernels.contacts import make_contact_kernels
from warpdem.kernels.features import Features
from warpdem.kernels.grid import (
    SCAN_CHUNK,
    make_grid_kernels,
    scan_chunk_offsets,
    scan_chunk_sums,
    scan_chunks,
)

from ..model import Model, State
from .bindings import Absent, Binder, BodySums


class NeighbourList:
    """Candidate pairs of a model's particles (see the module docstring).

    Args:
        model, features: the scene and the solver's feature set.
        binder: makes the state's kernel structs.
        absent: stand-ins for absent features' arrays.
        skin: Verlet skin [m]; ``None``: 0.2 x the smallest particle radius.
        escape_radius: distance from the z axis [m] beyond which a particle (its centre farther than this
            plus its radius) moving away from the axis is in no pair and ignored by the skin checks
            (SolverOptions.escape_radius); ``None``: never.
    """

    def __init__(self, model: Model, features: Features, binder: Binder, absent: Absent, skin: float | None,
                 escape_radius: float | None = None):  # fmt: skip
        self.model = model
        self.features = features
        self.binder = binder
        self.absent = absent
        self.device = dev = model.device
        self.grid_kernels = make_grid_kernels(features)
        self._mark_near_walls = make_contact_kernels(features).mark_near_walls
        r_min = float(model.particle_radius.numpy().min())
        self.skin = float(skin) if skin is not None else 0.2 * r_min
        self.cell_size = 2.0 * model.radius_max + self.skin
        #: The kernels' form of it (kernels/geometry.py has_escaped): inf when nothing escapes.
        self.escape_radius = math.inf if escape_radius is None else float(escape_radius)
        dim = int(np.clip(round(model.particle_count ** (1.0 / 3.0) * 1.5), 8, 256))
        self.grid = wp.HashGrid(dim, dim, dim, device=dev, dtype=wp.float64)
        self.grid.reserve(model.particle_count)
        self._grid_built = False  # whether this process has built the grid once (build_grid)
        n = model.particle_count
        self.candidate_counts = wp.zeros(n + 1, dtype=wp.int32, device=dev)
        #: Raised (on the device) by a step whose particles left half the skin: the next step rebuilds.
        self.rebuild_flag = wp.zeros(1, dtype=wp.int32, device=dev)
        self.overflow_flag = wp.zeros(1, dtype=wp.int32, device=dev)
        self.rebuild_counter = wp.zeros(1, dtype=wp.int32, device=dev)
        self._old_pair_offsets = wp.zeros(n + 1, dtype=wp.int32, device=dev)
        self._scratch_capacity = 0
        # Chunk sums of the allocation-free scan, sized for the largest scan (particles + 1).
        self._scan_sums = wp.zeros((n + 1 + SCAN_CHUNK - 1) // SCAN_CHUNK + 1, dtype=wp.int32, device=dev)
        # Deterministic mode: the pair list transposed by second particle.
        det = features.deterministic
        self.column_counts = wp.zeros(n + 1 if det else 1, dtype=wp.int32, device=dev)
        self.column_offsets = wp.zeros(n + 1 if det else 1, dtype=wp.int32, device=dev)
        self.column_fill = wp.zeros(n + 1 if det else 1, dtype=wp.int32, device=dev)
        self.column_pairs = absent.int32
        self._columns_built_for = None
        #: Fraction of the skin a particle may move before the rebuild is done at the next block boundary
        #: (see :meth:`flag_boundary_rebuild`); the block runner sets it from whether blocks run as graphs.
        self.boundary_fraction = 0.5

    # -- buffers --------------------------------------------------------------------------------------
    def fit_pairs(self, state: State) -> None:
        """Buffers sized like the state's pair list (the old list for history matching, the columns)."""
        if self._scratch_capacity != state.pair_capacity:
            cap = state.pair_capacity
            self._old_pair_j = wp.zeros(cap, dtype=wp.int32, device=self.device)
            self._old_pair_shear = wp.zeros(cap, dtype=wp.vec3d, device=self.device)
            if self.features.deterministic:
                self.column_pairs = wp.zeros(cap, dtype=wp.int32, device=self.device)
            self._scratch_capacity = cap

    def grow_pairs(self, state: State) -> None:
        """Grow the state's pair buffers to the last rebuild's needs (it overflowed); the caller redoes
        what the overflowed list was used for."""
        needed = int(state.pair_offsets.numpy()[-1])
        state.grow_pairs(max(int(needed * 1.25) + 64, state.pair_capacity * 2))
        self.fit_pairs(state)

    def overflowed(self) -> bool:
        """Whether a rebuild since the flag was last cleared ran out of pair slots (reads the device)."""
        return bool(int(self.overflow_flag.numpy()[0]))

    # -- building -------------------------------------------------------------------------------------
    def build(self, state: State) -> None:
        """Build the list for the state's positions, growing the buffers until it fits, then fit the
        buffer to the scene (pair kernels run one thread per slot; it grows again if the contact network
        densifies)."""
        self.fit_pairs(state)
        self.rebuild_until_it_fits(state)
        needed = state.pair_count
        if state.pair_capacity > 2 * needed + 1024:
            counted = wp.clone(self.rebuild_counter)
            state.grow_pairs(int(1.5 * needed) + 1024)
            self.fit_pairs(state)
            self.rebuild(state)
            wp.copy(self.rebuild_counter, counted)  # the same rebuild in smaller buffers: counted once

    def rebuild_until_it_fits(self, state: State) -> bool:
        """Rebuild, growing the pair buffers as needed; True if they grew."""
        grew = False
        while True:
            self.overflow_flag.zero_()
            self.rebuild(state)
            if not self.overflowed():
                return grew
            self.grow_pairs(state)
            grew = True

    def rebuild(self, state: State) -> None:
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
        self._grid_built = True
        bound = self.binder(state)
        if self.features.walls:
            wp.copy(state.wall_point_at_build, state.wall_point)
            near = [bound.walls, bound.particles, self.skin]
            wp.launch(self._mark_near_walls, m.particle_count, near, device=dev)
        reach = [self.grid.id, bound.particles, m.radius_max, self.skin, state.body_v, self.escape_radius]
        wp.launch(kg.count_candidates, m.particle_count, [*reach, self.candidate_counts], device=dev)
        self._exclusive_scan(self.candidate_counts, state.pair_offsets)
        old = [self._old_pair_offsets, self._old_pair_j, self._old_pair_shear]
        bond_rows = (m.bonds.row_offsets, m.bonds.j) if self.features.bonds else (self.absent.int32,) * 2
        wp.launch(
            kg.fill_candidates,
            m.particle_count,
            [*reach, *old, bound.pairs, self.overflow_flag, *bond_rows],
            device=dev,
        )
        if self.features.deterministic:
            self.build_columns(state)
        wp.launch(kg.count_rebuild, 1, [self.overflow_flag, self.rebuild_counter], device=dev)

    def build_columns(self, state: State) -> None:
        """Deterministic mode: the pair list transposed by second particle, each column in pair order."""
        self._columns_built_for = (state, state.pair_revision)
        dev = self.device
        kg = self.grid_kernels
        self.column_counts.zero_()
        self.column_fill.zero_()
        pairs = self.binder(state).pairs
        wp.launch(kg.count_columns, state.pair_capacity, [pairs, self.column_counts], device=dev)
        self._exclusive_scan(self.column_counts, self.column_offsets)
        fill = [pairs, self.column_offsets, self.column_fill, self.column_pairs]
        wp.launch(kg.fill_columns, state.pair_capacity, fill, device=dev)
        count = self.model.particle_count
        wp.launch(kg.sort_columns, count, [self.column_offsets, self.column_pairs], device=dev)

    def build_grid(self, state: State) -> None:
        """Build the hash grid from the current positions, leaving the pair list as it is.

        For a state that arrives with a valid list (a checkpoint): without it the process's first grid
        build would be recorded inside a CUDA graph capture. Measured on an H100 (warp 1.19,
        bench/resume_identity.py): such a resumed run left the straight run's results at its first
        block and broke 3x more bonds per measurement. Warp sets the grid's sort scratch memory up on its
        first build, and memory allocated while a graph is being captured is the graph's, so the likely
        cause is that scratch memory lost with the failed capture. A fresh run builds its grid outside
        any capture (in ``build``). Once per NeighbourList: later builds reuse what the first set up."""
        if not self._grid_built:
            self.grid.build(state.particle_x, self.cell_size)
            self._grid_built = True

    def ensure_columns(self, state: State) -> None:
        """Deterministic mode: derive the columns from the pair list a state carries, unless they were
        built for this very list (the same State, and no pair list copied into it since)."""
        built = self._columns_built_for
        fresh = built is not None and built[0] is state and built[1] == state.pair_revision
        if self.features.deterministic and not fresh:
            self.build_columns(state)

    def _exclusive_scan(self, values: wp.array, out: wp.array) -> None:
        """out[k] = sum(values[:k]) without scratch allocations (capturable in a conditional node)."""
        count = values.shape[0]
        chunks = (count + SCAN_CHUNK - 1) // SCAN_CHUNK
        if self._scan_sums.shape[0] < chunks:
            self._scan_sums = wp.zeros(chunks, dtype=wp.int32, device=self.device)
        wp.launch(scan_chunk_sums, chunks, [values, count, self._scan_sums], device=self.device)
        wp.launch(scan_chunk_offsets, 1, [self._scan_sums, chunks], device=self.device)
        wp.launch(scan_chunks, chunks, [values, count, self._scan_sums, out], device=self.device)

    # -- rebuild decisions ----------------------------------------------------------------------------
    def flag_boundary_rebuild(self, state: State) -> None:
        """Raise the rebuild flag if a particle moved more than ``boundary_fraction`` of the skin since
        the last rebuild: after every block (all modes) and when a run is prepared, so the schedule does
        not depend on how the steps were split into advance() calls, and a resumed run rebuilds at the
        same steps as an uninterrupted one. A moving wall past half the skin raises it too (the clock
        kernel's rule, which preparing would otherwise forget when it recomputes the flag).

        Why a quarter of the skin when blocks run as graphs (half otherwise): where the device refuses
        the rebuild as a conditional graph node (the H100), the host decides between blocks, and a
        particle that passes half the skin inside a block makes the whole block run again with direct
        launches (several times the cost of the graph launch). Rebuilding at a block boundary once a
        particle has used half its margin leaves the other half for the next block. Measured on the CPU
        after the peak of a CA compression test (x 10): 3 of 30 blocks were run twice without it. The
        rule depends only on whether graphs are used (not on whether the device has refused the
        conditional node yet), so a run resumed in a new process rebuilds at the same steps.
        """
        kg = self.grid_kernels
        moved = [state.particle_x, state.particle_x_at_build, self.boundary_fraction * self.skin,
                 self.model.particle_body, self.model.particle_radius, state.body_v,
                 self.escape_radius]  # fmt: skip
        count = self.model.particle_count
        wp.launch(kg.particle_skin_exceeded, count, [*moved, self.rebuild_flag], device=self.device)
        if self.features.moving_walls:
            walls = [state.wall_point, state.wall_point_at_build, 0.5 * self.skin, self.rebuild_flag]
            wp.launch(kg.skin_exceeded, self.model.wall_count, walls, device=self.device)

    def rebuild_pending(self) -> bool:
        """Whether the next step rebuilds (reads the device)."""
        return bool(int(self.rebuild_flag.numpy()[0]))

    @property
    def rebuild_count(self) -> int:
        """Rebuilds so far (including the first), not counting those of attempts that were thrown away
        (an overflowed rebuild, a block redone from its snapshot)."""
        return int(self.rebuild_counter.numpy()[0])


def candidate_pairs(model: Model, state: State, skin: float) -> np.ndarray:
    """The pairs (k, 2) of particle indices (i < j, of different bodies) within ``skin`` [m] of touching
    in ``state``, listed by the engine's own neighbour search (it scales like a simulation step and runs
    on the model's device); ``state`` itself is not changed."""
    features = dataclasses.replace(model.features, damping=False, track_energy=False, deterministic=False)
    binder = Binder(model, features, BodySums(model, features))
    neighbours = NeighbourList(model, features, binder, Absent(model.device), skin)
    probe = state.clone()
    neighbours.build(probe)
    count = probe.pair_count
    return np.stack([probe.pair_i.numpy()[:count], probe.pair_j.numpy()[:count]], axis=1)
