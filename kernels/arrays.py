"""Warp structs that bundle the arrays a kernel reads, so kernels take a few named groups instead of
twenty loose arrays (the solver binds them once per State: warpdem/solver/bindings.py).

All lengths in m, velocities in m/s and rad/s, forces in N, stiffnesses in N/m.
"""

import warp as wp


@wp.struct
class ParticleArrays:
    """Collision spheres: centres (State), and per-particle constants (Model)."""

    x: wp.array(dtype=wp.vec3d)  # centre [m]
    radius: wp.array(dtype=wp.float64)  # [m]
    body: wp.array(dtype=wp.int32)  # owning body
    kn: wp.array(dtype=wp.float64)  # entity normal stiffness 4 E R [N/m] (Eq. 18)
    ks: wp.array(dtype=wp.float64)  # entity shear stiffness 2 E R / (1 + nu) [N/m] (Eq. 19)
    friction: wp.array(dtype=wp.float64)  # Coulomb coefficient


@wp.struct
class BodyArrays:
    """Rigid bodies as contacts see them: pose and velocities in, force and torque sums out."""

    q: wp.array(dtype=wp.vec3d)  # centre of mass [m]
    v: wp.array(dtype=wp.vec3d)  # velocity [m/s] (half step)
    w: wp.array(dtype=wp.vec3d)  # angular velocity [rad/s], world frame (half step)
    force: wp.array(dtype=wp.vec3d)  # [N]
    torque: wp.array(dtype=wp.vec3d)  # [N m]
    # Crowded bodies (Features.spread_sums): spread_slot[body] is the body's block of SPREAD_WAYS partial
    # sums in spread_force / spread_torque [N, N m], or -1. One-entry placeholders when not used.
    spread_slot: wp.array(dtype=wp.int32)
    spread_force: wp.array(dtype=wp.vec3d)
    spread_torque: wp.array(dtype=wp.vec3d)


@wp.struct
class PairArrays:
    """Candidate pairs in CSR order by first particle; ``offsets[particle_count]`` is their number."""

    particle_count: int
    offsets: wp.array(dtype=wp.int32)
    i: wp.array(dtype=wp.int32)
    j: wp.array(dtype=wp.int32)
    shear: wp.array(dtype=wp.vec3d)  # shear force on j [N], global frame (history)
    bond: wp.array(dtype=wp.int32)  # bond joining the pair, or -1 (bond scenes; else one placeholder)


@wp.struct
class WallArrays:
    """Planes and cylinders (see ``warpdem.model.WallKind``) and the particle-wall shear history."""

    count: int
    kind: wp.array(dtype=wp.int32)
    point: wp.array(dtype=wp.vec3d)  # current reference point [m] (State)
    axis: wp.array(dtype=wp.vec3d)  # plane normal into the domain / cylinder axis (unit)
    radius: wp.array(dtype=wp.float64)  # cylinder radius [m]
    velocity: wp.array(dtype=wp.vec3d)  # prescribed translation [m/s]
    youngs_modulus: wp.array(dtype=wp.float64)  # [Pa]
    poisson_ratio: wp.array(dtype=wp.float64)
    friction: wp.array(dtype=wp.float64)
    shear: wp.array(dtype=wp.vec3d)  # [particle * count + wall], force on the wall [N]
    near: wp.array(dtype=wp.int32)  # per particle: 1 if within the skin of a wall at the last rebuild


@wp.struct
class BodyStatics:
    """Per-body constants of the Model, as the body kernels (integration, timestep, energy) read them."""

    mass: wp.array(dtype=wp.float64)  # [kg]
    inv_mass: wp.array(dtype=wp.float64)  # [1/kg]; 0 for kinematic bodies
    inertia: wp.array(dtype=wp.vec3d)  # principal moments [kg m^2]
    inv_inertia: wp.array(dtype=wp.vec3d)  # [1/(kg m^2)]
    flags: wp.array(dtype=wp.int32)  # BodyFlag bits (kernels/enums.py)
    min_radius: wp.array(dtype=wp.float64)  # smallest pebble radius [m] (runaway check)
    nominal_stiffness: wp.array(dtype=wp.float64)  # one contact with a like particle [N/m] (timestep)


@wp.struct
class BodyMotion:
    """Per-body motion of the State: pose and the half-step velocities."""

    q: wp.array(dtype=wp.vec3d)  # centre of mass [m]
    rot: wp.array(dtype=wp.quatd)  # principal frame -> world (clumps)
    v: wp.array(dtype=wp.vec3d)  # [m/s]
    w: wp.array(dtype=wp.vec3d)  # [rad/s], world frame
    momentum: wp.array(dtype=wp.vec3d)  # world angular momentum of clumps [kg m^2/s]


@wp.struct
class ForceSums:
    """What integration reads and resets: the force kernels' accumulators [N, N m] (as in BodyArrays),
    and the State's record of the step's totals (``body_force`` / ``body_torque``)."""

    force: wp.array(dtype=wp.vec3d)
    torque: wp.array(dtype=wp.vec3d)
    spread_slot: wp.array(dtype=wp.int32)
    spread_force: wp.array(dtype=wp.vec3d)
    spread_torque: wp.array(dtype=wp.vec3d)
    body_force: wp.array(dtype=wp.vec3d)
    body_torque: wp.array(dtype=wp.vec3d)


@wp.struct
class Clock:
    """The step, the simulated time and the prescribed walls, which advance with them."""

    dt: wp.array(dtype=wp.float64)  # [1]: the current step [s]
    time: wp.array(dtype=wp.float64)  # [1]: [s]
    step: wp.array(dtype=wp.int64)  # [1]
    wall_velocity: wp.array(dtype=wp.vec3d)  # [m/s] (Model)
    wall_point: wp.array(dtype=wp.vec3d)  # [m]
    wall_point_at_build: wp.array(dtype=wp.vec3d)  # at the last neighbour rebuild [m]


@wp.struct
class SkinCheck:
    """The neighbour list's rebuild trigger: a particle farther than ``half_skin`` from where it was at the
    last rebuild raises ``rebuild[0]``, unless it has escaped (geometry.has_escaped)."""

    x_at_build: wp.array(dtype=wp.vec3d)  # particle centres at the last rebuild [m]
    half_skin: wp.float64  # [m]
    rebuild: wp.array(dtype=wp.int32)  # [1]
    escape_radius: wp.float64  # [m]; inf: no particle escapes
    particle_radius: wp.array(dtype=wp.float64)  # [m] (the model's)


@wp.struct
class ItemResults:
    """Deterministic mode: what each pair (or bond) adds, stored per item for the fixed-order gathers
    (kernels/gathers.py) instead of being added atomically. Empty arrays in the atomic mode."""

    force: wp.array(dtype=wp.vec3d)  # force on particle j (-force on i) [N]
    torque_i: wp.array(dtype=wp.vec3d)  # torque on i's body [N m]
    torque_j: wp.array(dtype=wp.vec3d)  # torque on j's body [N m]


@wp.struct
class ParticleSums:
    """Deterministic mode with clumps: each particle's gathered pair and bond sum, and its wall sum, which
    the chunked pebble -> body gather adds up. Empty arrays otherwise."""

    force: wp.array(dtype=wp.vec3d)  # [N]
    torque: wp.array(dtype=wp.vec3d)  # [N m]
    wall_force: wp.array(dtype=wp.vec3d)  # [N]
    wall_torque: wp.array(dtype=wp.vec3d)  # [N m]
