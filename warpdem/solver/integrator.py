"""The integrator: the leap-frog step of every body from the accumulated forces, the pebble positions of
clumps, the clock and the walls (kernels/bodies.py, MODEL.md §5)."""

from __future__ import annotations

import dataclasses

import warp as wp

from warpdem.kernels.bodies import NO_BAD_BODY, make_body_kernels
from warpdem.kernels.features import Features

from ..model import Model, State
from .bindings import BodySums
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

    def clear_forces(self) -> None:
        """Start-of-step accumulators (gravity; kernels/bodies.py clear_forces), once per block: every
        step's integration resets them for the next, so the steps themselves launch no clear."""
        m = self.model
        s = self.sums
        wp.launch(
            self.kernels.clear_forces,
            m.body_count,
            [m.body_mass, m.body_flags, wp.vec3d(*m.gravity), s.force, s.torque, *s.spread()],
            device=self.device,
        )

    def step(self, state: State) -> None:
        """Integrate the bodies, then move the pebbles (clumps) and the clock and walls."""
        self.integrate_bodies(state)
        self.advance_particles_and_clock(state)

    def integrate_bodies(self, state: State) -> None:
        """Leap-frog step; writes the step's force sums to the State and resets the accumulators to
        gravity for the next step (kernels/bodies.py integrate_bodies)."""
        m = self.model
        s = self.sums
        nl = self.neighbours
        statics = [m.body_mass, m.body_inv_mass, m.body_inertia, m.body_inv_inertia, m.body_flags,
                   m.body_min_radius]  # fmt: skip
        sums = [s.force, s.torque, *s.spread(), state.body_force, state.body_torque]
        motion = [state.body_q, state.body_rot, state.body_v, state.body_w, state.body_momentum]
        skin_check = [state.particle_x_at_build, 0.5 * nl.skin, nl.rebuild_flag]
        wp.launch(
            self.kernels.integrate_bodies,
            m.body_count,
            [*statics, *sums, wp.vec3d(*m.gravity), self.damping, state.dt, state.clock_step, *motion,
             *skin_check, self.first_bad, self.energy],
            device=self.device,
        )  # fmt: skip

    def advance_particles_and_clock(self, state: State) -> None:
        """Pebble positions (clumps, + skin check) and the clock (+ walls), in one launch with clumps."""
        m = self.model
        nl = self.neighbours
        clock = [state.dt, m.wall_velocity, state.clock_time, state.clock_step, state.wall_point,
                 state.wall_point_at_build]  # fmt: skip
        if self.features.clumps:
            pebbles = [m.particle_body, m.particle_offset, state.body_q, state.body_rot,
                       state.particle_x_at_build, 0.5 * nl.skin, state.particle_x,
                       nl.rebuild_flag]  # fmt: skip
            count = max(m.particle_count, m.wall_count)
            wp.launch(self.kernels.update_particle_positions, count, [*pebbles, *clock], device=self.device)
        else:
            clock_args = [*clock, 0.5 * nl.skin, nl.rebuild_flag]
            wp.launch(self.kernels.advance_clock, max(1, m.wall_count), clock_args, device=self.device)
