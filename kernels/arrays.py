"""Warp structs that bundle the arrays a contact kernel reads, so kernels take a few named groups
instead of twenty loose arrays (the solver binds them once per State, see ``Solver._bind``).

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
