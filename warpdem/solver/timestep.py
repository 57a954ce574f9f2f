"""The automatic timestep. Conservative (docs/spec.md §6): dt = safety x min over free bodies of
sqrt(m / K_t) and sqrt(I / K_r), from the stiffness of every contact and bond a body has now, on the
device. Frequency: dt = safety x 2 / (sqrt(1 + damping) omega_max), omega_max of the linearised system
(a Lanczos iteration on the device, solver/spectrum.py)."""

from __future__ import annotations

import warp as wp

from ..model import Model, State
from .bindings import Binder
from .forces import ForcePipeline
from .integrator import Integrator
from .options import DT_ROUND_BITS
from .spectrum import DeviceSpectrum, NothingConnected


class TimestepEstimator:
    """Writes the estimated step into ``state.dt`` (rounded to DT_ROUND_BITS significant bits).

    Args:
        safety: the safety factor f; dt_max: the largest step [s].
        forces, integrator: the parts whose kernel modules hold the stiffness and timestep kernels.
    """

    def __init__(self, model: Model, safety: float, dt_max: float, binder: Binder, forces: ForcePipeline,
                 integrator: Integrator, damping: float = 0.0):  # fmt: skip
        self.model = model
        self.safety = safety
        self.damping = damping
        #: the omega_max estimator (``timestep="frequency"``), made at its first use; ``spectrum.last`` is
        #: its last estimate
        self.spectrum: DeviceSpectrum | None = None
        self.dt_max = dt_max
        self.binder = binder
        self.forces = forces
        self.integrator = integrator
        self.device = dev = model.device
        self.body_kt = wp.zeros(model.body_count, dtype=wp.float64, device=dev)
        self.body_kr = wp.zeros(model.body_count, dtype=wp.float64, device=dev)
        self.dt_min = wp.zeros(1, dtype=wp.float64, device=dev)
        #: frequency estimates that found no stiffness and took the conservative step instead
        self.fallbacks = 0

    def estimate(self, state: State) -> None:
        m = self.model
        dev = self.device
        kc = self.forces.contact_kernels
        kb = self.integrator.kernels
        features = self.forces.features
        self.body_kt.zero_()
        self.body_kr.zero_()
        self.dt_min.fill_(1.0e30)
        bound = self.binder(state)
        sums = [self.body_kt, self.body_kr]
        status, _ = self.forces.pair_bond_arrays(state)
        pairs = [bound.pairs, bound.particles, bound.bodies, *sums, status]
        wp.launch(kc.pair_stiffness, state.pair_capacity, pairs, device=dev)
        if features.bonds:
            bonds = [bound.bonds, bound.particles, bound.bodies, *sums]
            wp.launch(self.forces.bond_kernels.bond_stiffness, m.bonds.count, bonds, device=dev)
        if features.walls:
            walls = [bound.walls, bound.particles, bound.bodies, *sums]
            wp.launch(kc.wall_stiffness, m.particle_count, walls, device=dev)
        wp.launch(kb.critical_timestep, m.body_count, [bound.statics, *sums, self.dt_min], device=dev)
        rule = [self.dt_min, self.safety, self.dt_max, DT_ROUND_BITS, state.dt]
        wp.launch(kb.apply_timestep, 1, rule, device=dev)

    def estimate_frequency(self, state: State) -> bool:
        """dt = safety x the critical step of the linearised system at ``state``, warm-started from the
        previous estimate's mode (a few small reads of the Lanczos coefficients). With no stiffness at all
        (nothing touches a free body: a scene that starts at zero overlap, or bodies in flight) there is
        no omega_max, and this estimate takes the conservative rule's step instead (its per-body floors,
        e.g. the clumps' nominal contact; counted in ``fallbacks``); the next frequency estimate tries
        again. A warm start that finds no stiffness is first retried from a cold (random) start. Any
        other failure of the estimate (no convergence) still raises.

        Returns:
            whether the frequency estimate set the step (False: the conservative fallback did)."""
        if self.spectrum is None:
            self.spectrum = DeviceSpectrum(self.model)
        try:
            estimate = self.spectrum.estimate(state, self.binder(state), self.damping)
        except NothingConnected:
            # A warm start lies on the bodies of the last mode; if those are now free (bonds broken,
            # bodies in flight) the Krylov space has no stiffness although others may: start cold once.
            estimate = None
            if self.spectrum.has_mode:
                self.spectrum.has_mode = False
                try:
                    estimate = self.spectrum.estimate(state, self.binder(state), self.damping)
                except NothingConnected:
                    pass
            if estimate is None:
                self.spectrum.last = None  # no omega_max at this state
                self.fallbacks += 1
                self.estimate(state)
                return False
        self.dt_min.fill_(estimate.critical_dt)
        rule = [self.dt_min, self.safety, self.dt_max, DT_ROUND_BITS, state.dt]
        wp.launch(self.integrator.kernels.apply_timestep, 1, rule, device=self.device)
        return True
