"""What the kernels of a step are handed: the body force accumulators, the stand-ins for absent
features, and the Warp structs that group a State's and the Model's arrays (:class:`Bindings`).

Other parts of warpdem that launch kernels on a solver's state (the platen gauge of the loading tests)
take :meth:`warpdem.solver.Solver.bindings` rather than building the structs themselves.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from warpdem.kernels.arrays import (
    BodyArrays,
    BodyMotion,
    BodyStatics,
    Clock,
    ForceSums,
    PairArrays,
    ParticleArrays,
    WallArrays,
)
from warpdem.kernels.bonds import BondArrays
from warpdem.kernels.features import Features
from warpdem.kernels.geometry import SPREAD_WAYS

from ..bond_list import bond_struct
from ..model import Model, State

#: Bodies of at least this many pebbles get SPREAD_WAYS partial force sums (Features.spread_sums): those
#: are the ones that many bonds and contacts add into at once (the CA specimen: 241 aggregates above 32
#: pebbles, the two platens of 2,713).
SPREAD_MIN_PARTICLES = 16


class Absent:
    """The empty arrays that kernel arguments of absent features are bound to (bond rows and status
    without bonds, the per-pair, per-bond and per-particle results that only the deterministic mode
    keeps): the kernels compile those reads and writes out (``wp.static`` on the feature flags), so an
    empty array is enough, and one place makes them for every part."""

    def __init__(self, device):
        self.int32 = wp.empty(0, dtype=wp.int32, device=device)
        self.float64 = wp.empty(0, dtype=wp.float64, device=device)
        self.vec3 = wp.empty(0, dtype=wp.vec3d, device=device)


def _struct(cls, **fields):
    """A Warp struct instance with its fields set from keyword arguments."""
    instance = cls()
    for name, value in fields.items():
        setattr(instance, name, value)
    return instance


class BodySums:
    """The force kernels' accumulators per body [N, N m] and a crowded body's partial sums
    (Features.spread_sums, kernels/geometry.py SPREAD_WAYS). The force pipeline adds into them; the
    integrator writes their totals to ``state.body_force`` / ``body_torque`` and resets them."""

    def __init__(self, model: Model, features: Features):
        dev = model.device
        self.force = wp.zeros(model.body_count, dtype=wp.vec3d, device=dev)
        self.torque = wp.zeros(model.body_count, dtype=wp.vec3d, device=dev)
        slot = np.full(max(model.body_count, 1), -1, dtype=np.int32)
        if features.spread_sums:
            crowded = np.flatnonzero(model.body_particle_count.numpy() >= SPREAD_MIN_PARTICLES)
            slot[crowded] = np.arange(crowded.size, dtype=np.int32)
        count = int(slot.max()) + 1
        self.spread_slot = wp.array(slot, dtype=wp.int32, device=dev)
        self.spread_force = wp.zeros(max(count, 1) * int(SPREAD_WAYS), dtype=wp.vec3d, device=dev)
        self.spread_torque = wp.zeros(max(count, 1) * int(SPREAD_WAYS), dtype=wp.vec3d, device=dev)

    def spread(self) -> tuple:
        """(slot, partial forces, partial torques): the kernels' spread-sum arguments."""
        return (self.spread_slot, self.spread_force, self.spread_torque)


@dataclasses.dataclass(frozen=True)
class Bindings:
    """The Warp structs of one State: for the contact kernels ``particles``, ``bodies`` (with the force
    accumulators), ``pairs``, ``walls`` and ``bonds`` (None without bonds); for the body kernels
    ``statics``, ``motion``, ``sums`` and ``clock``. ``key`` changes whenever one of the bound arrays
    was reallocated (a new state, grown pair buffers, a load), so a captured graph keyed on it always
    points at the same memory as the structs."""

    particles: ParticleArrays
    bodies: BodyArrays
    pairs: PairArrays
    walls: WallArrays
    bonds: BondArrays | None
    statics: BodyStatics
    motion: BodyMotion
    sums: ForceSums
    clock: Clock
    key: tuple


class Binder:
    """Makes the :class:`Bindings` of a state, again only when its arrays changed."""

    def __init__(self, model: Model, features: Features, sums: BodySums):
        self.model = model
        self.features = features
        self.sums = sums
        self._bound: Bindings | None = None
        m = model
        self._statics = _struct(
            BodyStatics, mass=m.body_mass, inv_mass=m.body_inv_mass, inertia=m.body_inertia,
            inv_inertia=m.body_inv_inertia, flags=m.body_flags, min_radius=m.body_min_radius,
            nominal_stiffness=m.body_nominal_stiffness,
        )  # fmt: skip

    def forget(self) -> None:
        """Bind again at the next call (the model changed: an array or the bond model's scalars)."""
        self._bound = None

    def __call__(self, state: State) -> Bindings:
        # Every bound State array: a load or a regrown buffer reallocates some of them, not all.
        key = (id(state), state.particle_x.ptr, *(getattr(state, name).ptr for name in state.array_names))
        if self._bound is not None and self._bound.key == key:
            return self._bound
        m = self.model
        s = self.sums
        self._bound = Bindings(
            particles=_struct(
                ParticleArrays, x=state.particle_x, radius=m.particle_radius, body=m.particle_body,
                kn=m.particle_kn, ks=m.particle_ks, friction=m.particle_friction,
            ),
            bodies=_struct(
                BodyArrays, q=state.body_q, v=state.body_v, w=state.body_w, force=s.force, torque=s.torque,
                spread_slot=s.spread_slot, spread_force=s.spread_force, spread_torque=s.spread_torque,
            ),
            pairs=_struct(
                PairArrays, particle_count=m.particle_count, offsets=state.pair_offsets, i=state.pair_i,
                j=state.pair_j, shear=state.pair_shear, bond=state.pair_bond,
            ),
            walls=_struct(
                WallArrays, count=m.wall_count, kind=m.wall_kind, point=state.wall_point, axis=m.wall_axis,
                radius=m.wall_radius, velocity=m.wall_velocity, youngs_modulus=m.wall_youngs_modulus,
                poisson_ratio=m.wall_poisson_ratio, friction=m.wall_friction, shear=state.wall_shear,
                near=state.wall_near,
            ),
            bonds=bond_struct(m.bonds, state) if self.features.bonds else None,
            statics=self._statics,
            motion=_struct(
                BodyMotion, q=state.body_q, rot=state.body_rot, v=state.body_v, w=state.body_w,
                momentum=state.body_momentum,
            ),
            sums=_struct(
                ForceSums, force=s.force, torque=s.torque, spread_slot=s.spread_slot,
                spread_force=s.spread_force, spread_torque=s.spread_torque, body_force=state.body_force,
                body_torque=state.body_torque,
            ),
            clock=_struct(
                Clock, dt=state.dt, time=state.clock_time, step=state.clock_step,
                wall_velocity=m.wall_velocity, wall_point=state.wall_point,
                wall_point_at_build=state.wall_point_at_build,
            ),
            key=key,
        )  # fmt: skip
        return self._bound
