"""The force pipeline of a step: pair contacts (bonded pairs skipped), bonds, wall contacts, and in
deterministic mode the fixed-order gathers that replace the atomic sums.

Fast path: each force kernel adds into the body accumulators (:class:`~.bindings.BodySums`) with
atomics (a crowded body's into its spread partial sums). Deterministic path: per-pair and per-bond
results are stored and gathered per particle (row, then column, in index order), and with clumps per
fixed chunk of a body's pebbles, then per body of several chunks (kernels/gathers.py).
"""

from __future__ import annotations

import warp as wp

from warpdem.kernels.arrays import ItemResults, ParticleSums
from warpdem.kernels.bonds import make_bond_kernels
from warpdem.kernels.contacts import make_contact_kernels
from warpdem.kernels.features import Features
from warpdem.kernels.gathers import body_gather_chunks, make_gather_kernels

from ..events import CrackEventBuffer
from ..model import Model, State
from .bindings import Absent, Bindings
from .neighbours import NeighbourList


class _BodyGatherChunks:
    """Deterministic mode with clumps: the fixed chunks of the pebble -> body reduction
    (kernels/gathers.py, body_gather_chunks) and their partial sums."""

    def __init__(self, model: Model):
        dev = model.device
        chunks = body_gather_chunks(model.body_particle_start.numpy(), model.body_particle_count.numpy())

        def upload(values):
            # The split-body arrays are empty when no body exceeds one chunk: one unused entry then.
            return wp.array(values if values.size else [0], dtype=wp.int32, device=dev)

        self.count = int(chunks.chunk_body.size)
        self.particle_start = upload(chunks.chunk_particle_start)
        self.particle_count = upload(chunks.chunk_particle_count)
        self.body = upload(chunks.chunk_body)
        self.force = wp.zeros(self.count, dtype=wp.vec3d, device=dev)
        self.torque = wp.zeros(self.count, dtype=wp.vec3d, device=dev)
        self.split_body_count = int(chunks.split_body.size)
        self.split_body = upload(chunks.split_body)
        self.split_chunk_start = upload(chunks.split_chunk_start)
        self.split_chunk_count = upload(chunks.split_chunk_count)


class ForcePipeline:
    """Contact, bond and wall forces of a step into the body accumulators (see the module docstring).

    Also owns what the force kernels write besides forces: the energy terms (``track_energy``), the
    crack-event buffer and the bond counts by status.
    """

    def __init__(self, model: Model, features: Features, neighbours: NeighbourList, absent: Absent):
        self.model = model
        self.features = features
        self.neighbours = neighbours
        self.absent = absent
        self.device = dev = model.device
        self.contact_kernels = make_contact_kernels(features)
        self.bond_kernels = make_bond_kernels(features) if features.bonds else None
        self.gather_kernels = make_gather_kernels(features) if features.deterministic else None
        #: kinetic, contact, gravity energy [J] of the last step (track_energy).
        self.energy = wp.zeros(4, dtype=wp.float64, device=dev)
        det = features.deterministic
        bonds = model.bonds
        self._pair_capacity = 0
        self.pair_results = self._item_results(0)
        self.bond_results = self._item_results(bonds.count if det and features.bonds else 0)
        self.chunks = _BodyGatherChunks(model) if det and features.clumps else None
        self.particle_sums = ParticleSums()
        per_particle = model.particle_count if self.chunks is not None else 0
        for name in ("force", "torque", "wall_force", "wall_torque"):
            value = wp.zeros(per_particle, dtype=wp.vec3d, device=dev) if per_particle else absent.vec3
            setattr(self.particle_sums, name, value)
        self._contact_offset_weight = bonds.bond_model.contact_offset_weight if bonds is not None else 0.0
        #: Bond failures: one block's on the device, all drained ones on the host.
        self.events = CrackEventBuffer(dev, max(256, bonds.count // 100) if bonds is not None else 1)
        self.bond_count_sums = wp.zeros(3, dtype=wp.int32, device=dev)

    def _item_results(self, count: int) -> ItemResults:
        """Per-item results for ``count`` pairs or bonds (the empty stand-ins for 0)."""
        results = ItemResults()
        for name in ("force", "torque_i", "torque_j"):
            value = wp.zeros(count, dtype=wp.vec3d, device=self.device) if count else self.absent.vec3
            setattr(results, name, value)
        return results

    def fit_pairs(self, state: State) -> None:
        """Deterministic mode: per-pair results sized like the state's pair buffers."""
        if self.features.deterministic and self._pair_capacity != state.pair_capacity:
            self.pair_results = self._item_results(state.pair_capacity)
            self._pair_capacity = state.pair_capacity

    # -- the step -------------------------------------------------------------------------------------
    def apply(self, state: State, bound: Bindings) -> None:
        """All forces of one step into the body accumulators."""
        if self.features.track_energy:
            self.energy.zero_()
        self.pair_contacts(state, bound)
        if self.features.bonds:
            self.bond_forces(state, bound)
        if self.features.deterministic:
            self.gather_particle_forces(bound)
        if self.features.walls:
            self.wall_contacts(state, bound)
        if self.chunks is not None:
            self.gather_body_forces(bound)

    def pair_bond_arrays(self, state: State) -> tuple:
        """(bond status, overlap at installation [m]) as the pair kernels read them; stand-ins without
        bonds."""
        if self.features.bonds:
            return (state.bond_status, self.model.bonds.overlap0)
        return (self.absent.int32, self.absent.float64)

    def pair_contacts(self, state: State, bound: Bindings) -> None:
        status, overlap0 = self.pair_bond_arrays(state)
        wp.launch(
            self.contact_kernels.pair_contact_forces,
            state.pair_capacity,
            [bound.pairs, bound.particles, bound.bodies, state.dt, self.energy, self.pair_results, status,
             overlap0, self._contact_offset_weight],
            device=self.device,
        )  # fmt: skip

    def bond_forces(self, state: State, bound: Bindings) -> None:
        wp.launch(
            self.bond_kernels.update_bonds,
            self.model.bonds.count,
            [bound.bonds, bound.particles, bound.bodies, bound.clock, self.events.struct, self.bond_results],
            device=self.device,
        )

    def gather_particle_forces(self, bound: Bindings) -> None:
        """Deterministic: a particle's pair and bond results, row then column, in index order."""
        nl = self.neighbours
        if self.features.bonds:
            b = self.model.bonds
            bond_rows = [b.row_offsets, b.column_offsets, b.column]
        else:
            bond_rows = [self.absent.int32] * 3
        wp.launch(
            self.gather_kernels.gather_particle_forces,
            self.model.particle_count,
            [bound.pairs, nl.column_offsets, nl.column_pairs, self.pair_results, *bond_rows,
             self.bond_results, bound.bodies, self.particle_sums],
            device=self.device,
        )  # fmt: skip

    def wall_contacts(self, state: State, bound: Bindings) -> None:
        wp.launch(
            self.contact_kernels.wall_contact_forces,
            self.model.particle_count,
            [bound.walls, bound.particles, bound.bodies, state.dt, self.energy, self.particle_sums],
            device=self.device,
        )

    def gather_body_forces(self, bound: Bindings) -> None:
        """Deterministic with clumps: pebble -> body in fixed chunks, then the chunk sums of bodies above
        one chunk in order."""
        c = self.chunks
        kc = self.gather_kernels
        wp.launch(
            kc.gather_chunk_forces,
            c.count,
            [c.particle_start, c.particle_count, c.body, self.particle_sums, c.force, c.torque,
             bound.bodies],
            device=self.device,
        )  # fmt: skip
        if c.split_body_count:
            wp.launch(
                kc.gather_split_body_forces,
                c.split_body_count,
                [c.split_body, c.split_chunk_start, c.split_chunk_count, c.force, c.torque, bound.bodies],
                device=self.device,
            )

    # -- what the force kernels leave -----------------------------------------------------------------
    def count_bonds(self, bound: Bindings) -> None:
        """Launch the count of bonds by status into ``bond_count_sums`` (no read)."""
        self.bond_count_sums.zero_()
        wp.launch(
            self.bond_kernels.count_bonds_by_status,
            self.model.bonds.count,
            [bound.bonds, self.bond_count_sums],
            device=self.device,
        )

    def bond_counts(self, bound: Bindings) -> dict:
        """Bonds by state now: {"intact": n, "residual": n, "broken": n}."""
        if not self.features.bonds:
            return {"intact": 0, "residual": 0, "broken": 0}
        self.count_bonds(bound)
        c = self.bond_count_sums.numpy()
        return {"intact": int(c[0]), "residual": int(c[1]), "broken": int(c[2])}

    def contact_count(self, state: State, bound: Bindings) -> int:
        """Particle-particle pairs that overlap now (wall contacts not included)."""
        touching = wp.zeros(1, dtype=wp.int32, device=self.device)
        wp.launch(
            self.contact_kernels.count_touching_pairs,
            state.pair_capacity,
            [bound.pairs, bound.particles, touching],
            device=self.device,
        )
        return int(touching.numpy()[0])
