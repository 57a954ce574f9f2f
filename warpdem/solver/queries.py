"""What one can ask a :class:`~.facade.Solver` about its state and its parts: energies, sums, counts,
crack events and its settings. Kept apart from the facade, which composes the parts and runs them;
every query here reads through the parts the facade set up (``forces``, ``health``, ``neighbours``,
``integrator``, ``blocks``, ``options``) and binds the state through ``_bound`` (which first follows a
changed model)."""

from __future__ import annotations

import numpy as np

from ..model import State


class SolverQueries:
    """The read-only side of the Solver (mixed into :class:`~.facade.Solver`)."""

    def energy_terms(self) -> dict:
        """Energies [J] of the last step (needs ``track_energy=True``).

        ``kinetic`` is 1/2 m v(n-1/2).v(n+1/2) summed over free bodies (translation and rotation),
        ``contact`` the elastic energy of all contacts at x(n), ``gravity`` -m g.x(n); their sum is the
        quantity leap-frog conserves for linear contacts without friction and damping.
        """
        if not self.options.track_energy:
            raise RuntimeError("energy_terms() needs Solver(..., track_energy=True)")
        e = self.forces.energy.numpy()
        return {
            "kinetic": float(e[0]),
            "contact": float(e[1]),
            "gravity": float(e[2]),
            "total": float(e[0] + e[1] + e[2]),
        }

    def kinetic_energy(self, state: State) -> float:
        """Kinetic energy [J] of the free bodies at the current half step: a fixed-order sum (the same on
        every run, also on a GPU), not an atomic one."""
        bound = self._bound(state)  # first: following the model may replace the parts
        self.health.sum_kinetic_energy(bound)
        return float(self.health.kinetic.numpy()[0])

    def device_sums(self, state: State) -> tuple:
        """Launch the kinetic-energy sum and the bond counts of ``state`` without reading them, for a
        measurement that copies them with its other values in one read: (kinetic energy [J] float64[1]
        (fixed-order sum), bonds by status int32[3] (intact, residual, broken; zeros without bonds))."""
        bound = self._bound(state)  # first: following the model may replace the parts
        self.health.sum_kinetic_energy(bound)
        if self.features.bonds:
            self.forces.count_bonds(bound)
        return self.health.kinetic, self.forces.bond_count_sums

    def contact_count(self, state: State) -> int:
        """Particle-particle pairs that overlap now (wall contacts not included)."""
        bound = self._bound(state)
        return self.forces.contact_count(state, bound)

    def candidate_pairs(self, state: State) -> np.ndarray:
        """The candidate pairs (k, 2) of particle indices (i < j), as listed now."""
        count = state.pair_count
        return np.stack([state.pair_i.numpy()[:count], state.pair_j.numpy()[:count]], axis=1)

    def crack_events(self, clear: bool = False) -> dict:
        """All bond failures so far, as numpy arrays by field (one row per failure): bond, step, time [s],
        position [m], normal, mode (0 tension, 1 compression, 2 shear), contact_class (0 mortar, 1 ITZ,
        2 wall), sigma_max, sigma_min, tau_max [Pa] and the strengths at failure tensile, compressive,
        shear_strength [Pa] (see :mod:`warpdem.events`). ``clear`` empties the host list afterwards."""
        return self.forces.events.events(clear)

    def bond_counts(self, state: State) -> dict:
        """Bonds by state now: {"intact": n, "residual": n, "broken": n}."""
        bound = self._bound(state)
        return self.forces.bond_counts(bound)

    @property
    def rebuild_count(self) -> int:
        """Neighbour-list rebuilds so far (including the first)."""
        return self.neighbours.rebuild_count

    @property
    def skin(self) -> float:
        """Verlet skin [m]."""
        return self.neighbours.skin

    @property
    def total_mass(self) -> float:
        """Mass [kg] of the free (not kinematic) bodies."""
        return self.health.total_mass

    @property
    def body_kernels(self):
        """The body kernel module of this feature set (kernels/bodies.py)."""
        return self.integrator.kernels

    @property
    def split_body_count(self) -> int:
        """Deterministic mode with clumps: bodies whose pebbles are gathered in more than one chunk."""
        return self.forces.chunks.split_body_count if self.forces.chunks is not None else 0

    @property
    def stats(self) -> dict:
        """Blocks advanced, blocks replayed with direct launches, graph captures (BlockRunner.stats)."""
        return self.blocks.stats
