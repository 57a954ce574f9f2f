"""Health checks between blocks: blow-up (a non-finite or runaway body, a kinetic-energy jump) and
prescribed motions too small for float64 to resolve; and the fixed-order kinetic-energy sum they use."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warpdem.kernels.bodies import gather_body_rows
from warpdem.kernels.enums import BodyFlag
from warpdem.kernels.features import Features

from ..model import Model, State
from .bindings import Bindings
from .integrator import Integrator
from .options import MOTION_ROUNDING_TOLERANCE, SimulationError
from .report import BlockReport


class HealthCheck:
    """Stops a run that went unstable with a :class:`SimulationError` naming the step and the body.

    Args:
        ke_jump_factor: blow-up if kinetic energy grows by more than this within one block.
        integrator: whose kernel module holds the kinetic-energy kernel.
    """

    def __init__(self, model: Model, features: Features, ke_jump_factor: float, integrator: Integrator):
        self.model = model
        self.features = features
        self.ke_jump_factor = ke_jump_factor
        self.integrator = integrator
        self.device = dev = model.device
        self.kinetic = wp.zeros(1, dtype=wp.float64, device=dev)
        self.kinetic_per_body = wp.zeros(model.body_count, dtype=wp.float64, device=dev)
        self._kinetic_previous = None
        self._smallest_body_radius = float(model.body_min_radius.numpy().min())
        self.read_bodies()
        self._motion_checked_dt = None  # dt at the last prescribed-motion resolution check

    def read_bodies(self) -> None:
        """Read the free mass and the kinematic bodies from the model (again after its masses changed)."""
        model, dev = self.model, self.device
        kinematic = (model.body_flags.numpy() & BodyFlag.KINEMATIC) != 0
        #: Mass [kg] of the free bodies (the floor of the kinetic-energy jump check).
        self.total_mass = float(model.body_mass.numpy()[~kinematic].sum())
        self._kinematic_bodies = np.flatnonzero(kinematic)
        # Device indices of the kinematic bodies: the motion check gathers their poses on the device
        # instead of copying every body's to the host at each advance().
        if self._kinematic_bodies.size:
            count = self._kinematic_bodies.size
            index = self._kinematic_bodies.astype(np.int32)
            self._kinematic_index = wp.array(index, dtype=wp.int32, device=dev)
            self._kinematic_q = wp.empty(count, dtype=wp.vec3d, device=dev)
            self._kinematic_v = wp.empty(count, dtype=wp.vec3d, device=dev)

    @property
    def kinetic_previous(self) -> float | None:
        """The last block's kinetic energy [J] (the jump check's reference), None before the first block."""
        return self._kinetic_previous

    @kinetic_previous.setter
    def kinetic_previous(self, value: float | None) -> None:
        self._kinetic_previous = value

    def sum_kinetic_energy(self, bound: Bindings) -> None:
        """Launch the kinetic-energy sum [J] into ``self.kinetic`` (no read): a fixed-order sum (the same
        on every run, also on a GPU), not an atomic one."""
        kernel = self.integrator.kernels.kinetic_energy
        args = [bound.statics, bound.motion, self.kinetic_per_body]
        wp.launch(kernel, self.model.body_count, args, device=self.device)
        with wp.ScopedDevice(self.device):  # Warp's reduction runs on the current device, not the array's
            wp.utils.array_sum(self.kinetic_per_body, out=self.kinetic)

    def check_block(self, state: State, n: int, report: BlockReport) -> None:
        """Stop with a clear error if the block went unstable (from the block report: no device read)."""
        if report.bad_step >= 0:
            self.raise_unstable(
                state, report.bad_step, report.bad_body,
                "is not finite or moved more than half its radius in one step",
            )  # fmt: skip
        self.check_motion_resolution(state, report.dt)
        kinetic = report.kinetic
        if not math.isfinite(kinetic):
            self.raise_unstable(state, report.step, None, "kinetic energy is not finite")
        previous = self._kinetic_previous
        self._kinetic_previous = kinetic
        if previous is not None:
            # Floor: every free body at 1 % of the runaway speed (half its radius per step); below it a
            # jump is just a scene starting to move.
            dt = report.dt
            r_min = self._smallest_body_radius
            floor = 0.5 * self.total_mass * (0.01 * 0.5 * r_min / dt) ** 2
            if kinetic > self.ke_jump_factor * max(previous, floor):
                v = np.linalg.norm(state.body_v.numpy(), axis=1)
                self.raise_unstable(
                    state,
                    report.step,
                    int(np.argmax(v)),
                    f"kinetic energy jumped from {previous:.4g} J to {kinetic:.4g} J within {n} steps",
                )

    def check_motion_resolution(self, state: State, dt: float, force: bool = False) -> None:
        """Stop if a prescribed motion is too small a step for float64 to resolve (docs/stability.md).

        A kinematic body or moving wall advances by v dt per step; where that is not large against the
        float64 spacing of its coordinates, rounding changes its travel systematically (below half a
        spacing it does not move at all), and the loading is silently wrong. Checked at the start of
        every advance() (velocities may have been changed in between) and whenever the automatic dt has
        fallen below half the dt of the last check.
        """
        if not force and self._motion_checked_dt is not None and dt >= 0.5 * self._motion_checked_dt:
            return
        self._motion_checked_dt = dt
        movers = []  # (label, positions (k, 3) [m], velocities (k, 3) [m/s], builder indices or None)
        if self._kinematic_bodies.size:
            wp.launch(
                gather_body_rows,
                self._kinematic_bodies.size,
                [self._kinematic_index, state.body_q, state.body_v, self._kinematic_q, self._kinematic_v],
                device=self.device,
            )
            ids = self.model.body_input_index[self._kinematic_bodies]
            movers.append(("kinematic body", self._kinematic_q.numpy(), self._kinematic_v.numpy(), ids))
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

    def raise_unstable(self, state: State, step: int, body: int | None, what: str) -> None:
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
