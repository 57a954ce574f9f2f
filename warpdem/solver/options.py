"""Solver options, the error a run raises when it goes unstable, and the constants of the step rules."""

from __future__ import annotations

import dataclasses

from ..validation import ValidationError, require_range

#: The automatic timestep is rounded down to this many significant bits, so that it does not depend on the
#: order of the atomic stiffness sums behind it (kernels/bodies.py, apply_timestep), and the atomic and
#: deterministic modes step with the same dt.
DT_ROUND_BITS = 20

#: Allowed values of :attr:`SolverOptions.timestep`.
TIMESTEP_RULES = ("conservative", "frequency")

#: Largest relative error that rounding may cause in the travel of a prescribed-velocity body (a kinematic
#: body or a moving wall). Its position advances by v dt each step, and each addition rounds to the float64
#: spacing of the coordinate: an error of up to half a spacing per step, in the same direction every step
#: for a constant v dt. 1e-3 asks for a step of at least 500 spacings (docs/stability.md); at the paper's
#: platen speed (2.5e-4 m/s, dt ~ 4e-8 s, z ~ 0.16 m) the step is ~4e5 spacings.
MOTION_ROUNDING_TOLERANCE = 1.0e-3


class SimulationError(RuntimeError):
    """The run went unstable (non-finite values, a runaway body or a kinetic-energy jump)."""

    def __init__(self, message: str, step: int, body: int | None):
        super().__init__(message)
        self.step = step
        self.body = body


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Options of :class:`~warpdem.solver.Solver` (validated; see the field notes for units and ranges).

    Attributes:
        dt: fixed timestep [s]; ``None`` selects the automatic step (``timestep``).
        timestep: how the automatic step is set: ``"conservative"`` (docs/spec.md §6: f x min over bodies
            of sqrt(m / K_t), sqrt(I / K_r), on the device every block) or ``"frequency"`` (``safety`` x
            the leap-frog limit 2 / (sqrt(1 + damping) omega_max) of the linearised system,
            a Lanczos iteration on the device every ``frequency_every`` steps, solver/spectrum.py;
            docs/stability.md).
        safety: safety factor of the automatic step, in (0, 1] (f of the conservative bound, or the
            fraction of the critical step).
        frequency_every: steps between two estimates of omega_max (``timestep="frequency"``), a multiple
            of ``steps_per_block``; the step stays fixed in between.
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
            (from a level above a floor, see :meth:`warpdem.solver.health.HealthCheck.check_block`).
        deterministic: sum contact forces in a fixed order instead of with atomics, so that two runs
            (and a run resumed from a checkpoint) are bit-identical on CUDA as well as on the CPU.
        recover: how many times a block that goes unstable at an automatic step is redone from its
            snapshot at half the step (:mod:`warpdem.solver.recovery`), >= 0; 0 stops at the first
            instability. A fixed ``dt`` is never changed.
        escape_radius: distance from the z axis [m] beyond which a particle has escaped once it is
            wholly outside it (its centre farther than this plus its radius) and moves away from the
            axis: it is listed in no pair and the skin checks ignore it, so it flies on without forcing
            neighbour rebuilds (a fragment thrown off a failing specimen would otherwise force one every
            few hundred steps). Meant for scenes whose bodies stay within the radius, with no lateral
            gravity: an escaped particle can touch nothing inside it, and its straight path only takes
            it farther away. ``None``: nothing escapes.
    """

    dt: float | None = None
    timestep: str = "conservative"
    safety: float = 0.5
    frequency_every: int = 20_000
    dt_max: float = 1.0e-3
    damping: float = 0.08
    skin: float | None = None
    steps_per_block: int = 100
    track_energy: bool = False
    use_graph: bool | None = None
    ke_jump_factor: float = 1.0e3
    deterministic: bool = False
    recover: int = 3
    escape_radius: float | None = None

    def __post_init__(self):
        if self.dt is not None:
            require_range("dt [s]", self.dt, low=0.0, low_inclusive=False)
        if self.timestep not in TIMESTEP_RULES:
            raise ValidationError(f"timestep = {self.timestep!r} is not one of {', '.join(TIMESTEP_RULES)}")
        require_range("safety", self.safety, low=0.0, high=1.0, low_inclusive=False)
        require_range("frequency_every", self.frequency_every, low=self.steps_per_block)
        if self.frequency_every % self.steps_per_block:
            raise ValidationError(
                f"frequency_every = {self.frequency_every} is not a multiple of steps_per_block = "
                f"{self.steps_per_block}; allowed: k x steps_per_block"
            )
        require_range("dt_max [s]", self.dt_max, low=0.0, low_inclusive=False)
        require_range("damping", self.damping, low=0.0, high=1.0, high_inclusive=False)
        if self.skin is not None:
            require_range("skin [m]", self.skin, low=0.0, low_inclusive=False)
        require_range("steps_per_block", self.steps_per_block, low=1)
        require_range("recover", self.recover, low=0)
        if self.escape_radius is not None:
            require_range("escape_radius [m]", self.escape_radius, low=0.0, low_inclusive=False)
        require_range("ke_jump_factor", self.ke_jump_factor, low=1.0, low_inclusive=False)
