"""Physics laws as @wp.func: one function per law, its equation (docs/spec.md, the paper) in the docstring.

Everything is float64: a loading step moves a platen by ~1e-11 m, far below float32 resolution
of a coordinate near 0.1 m (docs/spec.md §8).
"""

import warp as wp

from .enums import BodyFlag, WallKind

ZERO = wp.constant(wp.float64(0.0))
HALF = wp.constant(wp.float64(0.5))
ONE = wp.constant(wp.float64(1.0))
TWO = wp.constant(wp.float64(2.0))
FOUR = wp.constant(wp.float64(4.0))

# Body flags (Model.body_flags, bit field).
BODY_KINEMATIC = wp.constant(int(BodyFlag.KINEMATIC))
BODY_CLUMP = wp.constant(int(BodyFlag.CLUMP))

# Wall kinds (Model.wall_kind).
WALL_PLANE = wp.constant(int(WallKind.PLANE))
WALL_CYLINDER = wp.constant(int(WallKind.CYLINDER))


@wp.func
def sign_or_zero(x: wp.float64) -> wp.float64:
    """sign(x) with sign(0) = 0, so that a body at rest feels no damping force (Eq. 35)."""
    if x > ZERO:
        return ONE
    if x < ZERO:
        return -ONE
    return ZERO


@wp.func
def local_damping(force: wp.vec3d, velocity: wp.vec3d, gamma: wp.float64) -> wp.vec3d:
    """Local non-viscous damping, Eq. 34-35: F_d(i) = -gamma |F(i)| sign(V(i)) per component.

    Args:
        force: unbalanced force [N] (or torque [N m]) on the body.
        velocity: matching velocity [m/s] (or angular velocity [rad/s]).
        gamma: damping constant (0.08 in the paper).
    """
    return wp.vec3d(
        -gamma * wp.abs(force[0]) * sign_or_zero(velocity[0]),
        -gamma * wp.abs(force[1]) * sign_or_zero(velocity[1]),
        -gamma * wp.abs(force[2]) * sign_or_zero(velocity[2]),
    )


@wp.func
def series_stiffness(k_a: wp.float64, k_b: wp.float64) -> wp.float64:
    """Two entity stiffnesses in series, Eq. 4-5: k = k_a k_b / (k_a + k_b) [N/m]."""
    return k_a * k_b / (k_a + k_b)


@wp.func
def lever_rotational_stiffness(kn: wp.float64, ks: wp.float64, arm: wp.vec3d, n: wp.vec3d) -> wp.float64:
    """Upper bound [N m/rad] of the rotational stiffness that a normal spring kn and a shear spring ks
    [N/m] at the contact point add to a body whose centre is ``-arm`` from it (n the contact normal).

    A rotation θ moves the contact point by θ × a: its normal part n·(θ × a) = θ·(a × n) loads the
    normal spring, with torque k_n (a × n)(a × n)ᵀ θ; the shear part is at most |θ||a| long, with torque
    at most k_s |a|² |θ|. So k_n |a × n|² + k_s |a|² bounds the largest eigenvalue. For a sphere a ∥ n,
    and the normal spring adds nothing: the earlier bound (k_n + k_s)|a|² overestimated a mortar
    sphere's rotational stiffness about 2x and set the automatic Δt of bonded specimens (docs/spec.md §6).
    """
    an = wp.cross(arm, n)
    return kn * wp.dot(an, an) + ks * wp.dot(arm, arm)


@wp.func
def rotate_shear_onto_plane(shear: wp.vec3d, normal: wp.vec3d) -> wp.vec3d:
    """Carry a stored shear vector onto the current contact plane (docs/spec.md §2).

    Removes the component along the new normal and rescales to keep the magnitude, so a contact
    that rolls or turns keeps its shear force instead of losing it to the projection.
    """
    magnitude = wp.length(shear)
    projected = shear - wp.dot(shear, normal) * normal
    projected_magnitude = wp.length(projected)
    if projected_magnitude > ZERO:
        return projected * (magnitude / projected_magnitude)
    return wp.vec3d(ZERO, ZERO, ZERO)


@wp.func
def linear_contact_shear(
    shear: wp.vec3d,
    normal: wp.vec3d,
    relative_velocity: wp.vec3d,
    shear_stiffness: wp.float64,
    normal_force: wp.float64,
    friction: wp.float64,
    dt: wp.float64,
) -> wp.vec3d:
    """Incremental shear force with Coulomb slip, Eq. 2-3 and 6-7, acting on body B.

    Args:
        shear: shear force of the previous step [N] (global frame).
        normal: unit contact normal from A to B.
        relative_velocity: velocity of B relative to A at the contact point [m/s].
        shear_stiffness: k_s^i [N/m].
        normal_force: compressive normal force F_n >= 0 [N].
        friction: friction coefficient mu.
        dt: time step [s].

    Returns:
        The new shear force on B [N]: rotated onto the plane, incremented by -k_s v_s dt, and scaled
        down to mu F_n where it exceeds it.
    """
    shear_new = rotate_shear_onto_plane(shear, normal)
    sliding_velocity = relative_velocity - wp.dot(relative_velocity, normal) * normal
    shear_new = shear_new - shear_stiffness * dt * sliding_velocity
    limit = friction * normal_force
    magnitude = wp.length(shear_new)
    if magnitude > limit:
        if magnitude > ZERO:
            shear_new = shear_new * (limit / magnitude)
    return shear_new


@wp.func
def point_velocity(linear: wp.vec3d, angular: wp.vec3d, center: wp.vec3d, point: wp.vec3d) -> wp.vec3d:
    """Velocity [m/s] of a rigid-body point: v + omega x (point - center) (docs/spec.md §2)."""
    return linear + wp.cross(angular, point - center)


@wp.func
def exact_axis_rotation(
    rotation: wp.quatd, momentum_body: wp.vec3d, inv_inertia: wp.vec3d, axis: int, tau: wp.float64
):
    """One exact sub-flow of the free rigid rotor about a principal axis (for :func:`free_rotor_step`).

    Rotating for a time ``tau`` about body axis ``axis`` at omega_k = pi_k / I_k keeps the world angular
    momentum fixed; in the body frame the angular momentum ``pi`` turns the opposite way.
    """
    e = wp.vec3d(ZERO, ZERO, ZERO)
    e[axis] = ONE
    angle = tau * momentum_body[axis] * inv_inertia[axis]
    step = wp.quat_from_axis_angle(e, angle)
    return rotation * step, wp.quat_rotate_inv(step, momentum_body)


@wp.func
def free_rotor_step(rotation: wp.quatd, momentum_world: wp.vec3d, inv_inertia: wp.vec3d, dt: wp.float64):
    """Advance a rigid body's orientation by Euler's equations for one step, torque already applied.

    Euler's equations of the free rotor are split into exact rotations about the principal axes,
    1(dt/2) 2(dt/2) 3(dt) 2(dt/2) 1(dt/2) (symmetric Strang splitting, Dullweber, Leimkuhler and
    McLachlan 1997). The splitting is symplectic and time-reversible: angular momentum is kept exactly
    and kinetic energy has no drift, which the ``clump-torque-free`` case checks.

    Args:
        rotation: orientation, principal (body) frame -> world.
        momentum_world: angular momentum in the world frame [kg m^2/s] (unchanged by the flow).
        inv_inertia: inverse principal moments of inertia [1/(kg m^2)].
        dt: time step [s].

    Returns:
        (new orientation, new world angular velocity [rad/s]).
    """
    pi = wp.quat_rotate_inv(rotation, momentum_world)
    q = rotation
    q, pi = exact_axis_rotation(q, pi, inv_inertia, 0, HALF * dt)
    q, pi = exact_axis_rotation(q, pi, inv_inertia, 1, HALF * dt)
    q, pi = exact_axis_rotation(q, pi, inv_inertia, 2, dt)
    q, pi = exact_axis_rotation(q, pi, inv_inertia, 1, HALF * dt)
    q, pi = exact_axis_rotation(q, pi, inv_inertia, 0, HALF * dt)
    q = wp.normalize(q)
    omega_body = wp.cw_mul(pi, inv_inertia)
    return q, wp.quat_rotate(q, omega_body)
