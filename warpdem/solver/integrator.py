"""The integrator: the leap-frog step of every body from the accumulated forces, the pebble positions of
clumps, the clock and the walls (kernels/bodies.py, docs/spec.md §5)."""

from __future__ import annotations

import dataclasses

import warp as wp

from warpdem.kernels.arrays import SkinCheck
from warpdem.kernels.bodies import NO_BAD_BODY, make_body_kernels
from warpdem.kernels.features import Features

from ..model import Model, State
from .bindings import Bindings, BodySums
from .neighbours import NeighbourList


class Integrator:
    """Moves the bodies by one step; raises the rebuild flag when a particle leaves half its skin and
    records the first non-finite or runaway body (``first_bad``: step * 2^32 + body, or NO_BAD_BODY).

    Args:
        damping: local damping constant gamma (Eq. 34-35).
        energy: the energy terms the force pipeline accumulates (kinetic and gravity terms added here).
    """

    def __init__(
        self,
        model: Model,
        features: Features,
        damping: float,
        sums: BodySums,
        neighbours: NeighbourList,
        energy: wp.array,
    ):
        self.model = model
        self.features = features
        self.damping = damping
        self.sums = sums
        self.neighbours = neighbours
        self.energy = energy
        self.device = model.device
        # Body kernels do not depend on how contact forces are summed: one module serves both modes.
        self.kernels = make_body_kernels(dataclasses.replace(features, deterministic=False))
        self.first_bad = wp.full(1, NO_BAD_BODY, dtype=wp.int64, device=self.device)
        self._skin: SkinCheck | None = None

    def clear_forces(self, bound: Bindings) -> None:
        """Start-of-step accumulators (gravity; kernels/bodies.py clear_forces), once per block: every
        step's integration resets them for the next, so the steps themselves launch no clear."""
        gravity = wp.vec3d(*self.model.gravity)
        args = [bound.statics, gravity, bound.sums]
        wp.launch(self.kernels.clear_forces, self.model.body_count, args, device=self.device)

    def step(self, state: State, bound: Bindings) -> None:
        """Integrate the bodies, then move the pebbles (clumps) and the clock and walls."""
        self.integrate_bodies(bound, self._skin_check(state))
        self.advance_particles_and_clock(state, bound, self._skin_check(state))

    def _skin_check(self, state: State) -> SkinCheck:
        """The neighbour list's rebuild trigger at half the skin, for ``state``'s rebuild positions."""
        nl = self.neighbours
        if self._skin is None or self._skin.x_at_build.ptr != state.particle_x_at_build.ptr:
            self._skin = SkinCheck()
            self._skin.x_at_build = state.particle_x_at_build
            self._skin.half_skin = 0.5 * nl.skin
            self._skin.rebuild = nl.rebuild_flag
            self._skin.escape_radius = nl.escape_radius
            self._skin.particle_radius = self.model.particle_radius
        return self._skin

    def integrate_bodies(self, bound: Bindings, skin: SkinCheck) -> None:
        """Leap-frog step; writes the step's force sums to the State and resets the accumulators to
        gravity for the next step (kernels/bodies.py integrate_bodies)."""
        gravity = wp.vec3d(*self.model.gravity)
        wp.launch(
            self.kernels.integrate_bodies,
            self.model.body_count,
            [bound.statics, bound.sums, bound.motion, bound.clock, skin, gravity, self.damping,
             self.first_bad, self.energy],
            device=self.device,
        )  # fmt: skip

    def advance_particles_and_clock(self, state: State, bound: Bindings, skin: SkinCheck) -> None:
        """Pebble positions (clumps, + skin check) and the clock (+ walls), in one launch with clumps."""
        m = self.model
        if self.features.clumps:
            pebbles = [m.particle_body, m.particle_offset, state.particle_x, bound.motion, skin, bound.clock]
            count = max(m.particle_count, m.wall_count)
            wp.launch(self.kernels.update_particle_positions, count, pebbles, device=self.device)
        else:
            count = max(1, m.wall_count)
            wp.launch(self.kernels.advance_clock, count, [bound.clock, skin], device=self.device)
