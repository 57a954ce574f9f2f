"""Contact geometry shared by the contact and bond kernels (docs/spec.md §2), and how a pair's action
reaches its two bodies."""

import warp as wp

from .arrays import BodyArrays, ParticleArrays, WallArrays
from .laws import HALF, ONE, WALL_CYLINDER, ZERO


@wp.func
def pair_geometry(particles: ParticleArrays, i: int, j: int):
    """Overlap U_n [m] (> 0 touching), unit normal from i to j, and the contact point at the middle of
    the overlap on the line of centres (docs/spec.md §2)."""
    xi = particles.x[i]
    ri = particles.radius[i]
    d = particles.x[j] - xi
    distance = wp.length(d)
    overlap = ri + particles.radius[j] - distance
    n = wp.vec3d(ONE, ZERO, ZERO)
    if distance > ZERO:
        n = d / distance
    return overlap, n, xi + n * (ri - HALF * overlap)


@wp.func
def has_escaped(x: wp.vec3d, v: wp.vec3d, radius: wp.float64, escape_radius: wp.float64):
    """Whether a particle of ``radius`` [m] at ``x`` [m] moving at ``v`` [m/s] has left the region it can
    still act in: its centre farther than ``escape_radius`` + ``radius`` from the z axis (clear of
    everything within ``escape_radius``), and moving away from the axis (SolverOptions.escape_radius; inf:
    never). Such a particle is no longer listed in pairs nor watched by the skin check."""
    reach = escape_radius + radius
    return x[0] * x[0] + x[1] * x[1] > reach * reach and x[0] * v[0] + x[1] * v[1] > ZERO


@wp.func
def failed_bond_overlap(overlap: wp.float64, overlap0: wp.float64, offset_weight: wp.float64):
    """Overlap [m] a failed bond's linear contact pushes with: beyond ``offset_weight * max(U_n0, 0)``, the
    overlap the pair was bonded at (BondModel.broken_contact_reference: weight 1 "installed", 0 the
    literal F = k U_n of docs/spec.md §4.1)."""
    return overlap - offset_weight * wp.max(overlap0, ZERO)


@wp.func
def wall_geometry(walls: WallArrays, w: int, x: wp.vec3d, r: wp.float64):
    """Overlap [m] of a particle (centre x, radius r) with wall w, the unit normal from the particle to
    the wall, and the contact point. Plane: ``point`` on it, ``axis`` its normal towards the particles.
    Cylinder: ``point`` on its axis, ``axis`` its direction, particles inside."""
    point = walls.point[w]
    axis = walls.axis[w]
    distance = wp.dot(x - point, axis)
    n = -axis
    if walls.kind[w] == WALL_CYLINDER:
        rel = x - point
        radial = rel - wp.dot(rel, axis) * axis
        s = wp.length(radial)
        n = wp.vec3d(ONE, ZERO, ZERO)
        if s > ZERO:
            n = radial / s
        distance = walls.radius[w] - s
    overlap = r - distance
    return overlap, n, x + n * (r - HALF * overlap)


#: Partial sums per crowded body. Thousands of bonds and contacts of one platen (or hundreds of one
#: large clump) adding into the same six float64 addresses serialise at the GPU's L2; spread over 16
#: sums by thread index, at most two threads of a warp hit the same address. Measured on the H100
#: before this: the tension test's 5,100 platen bonds (6 % more bonds) made the bond kernel 33 % slower.
#: 16, not 32: Warp unrolls loops of up to 16 (wp.config.max_unroll), so integrate_bodies folds the
#: sums in with independent loads instead of a serial loop of 32.
SPREAD_WAYS = wp.constant(16)


@wp.func
def apply_pair_action(
    bodies: BodyArrays, bi: int, bj: int, force_on_j: wp.vec3d, torque_i: wp.vec3d, torque_j: wp.vec3d
):
    """Atomically add a pair's force (on j; the opposite on i) and the torques it exerts on both bodies."""
    wp.atomic_add(bodies.force, bj, force_on_j)
    wp.atomic_sub(bodies.force, bi, force_on_j)
    wp.atomic_add(bodies.torque, bj, torque_j)
    wp.atomic_add(bodies.torque, bi, torque_i)


@wp.func
def add_body_action_spread(bodies: BodyArrays, b: int, force: wp.vec3d, torque: wp.vec3d, thread: int):
    """Add a force [N] and torque [N m] to body b: into one of its SPREAD_WAYS partial sums (picked by
    ``thread``) if it is crowded, else straight into its sums. integrate_bodies folds the partial sums in."""
    slot = bodies.spread_slot[b]
    if slot >= 0:
        k = slot * SPREAD_WAYS + thread % SPREAD_WAYS
        wp.atomic_add(bodies.spread_force, k, force)
        wp.atomic_add(bodies.spread_torque, k, torque)
    else:
        wp.atomic_add(bodies.force, b, force)
        wp.atomic_add(bodies.torque, b, torque)


@wp.func
def apply_pair_action_spread(
    bodies: BodyArrays,
    bi: int,
    bj: int,
    force_on_j: wp.vec3d,
    torque_i: wp.vec3d,
    torque_j: wp.vec3d,
    thread: int,
):
    """:func:`apply_pair_action` with crowded bodies' sums spread (Features.spread_sums)."""
    add_body_action_spread(bodies, bj, force_on_j, torque_j, thread)
    add_body_action_spread(bodies, bi, -force_on_j, torque_i, thread)
