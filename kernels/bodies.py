"""Body-level kernels: force reset, integration, pebble positions, clock, timestep estimate, checks.

Integration is the explicit central-difference (leap-frog) scheme of PFC (MODEL.md §5): velocities
live at half steps, positions at whole steps. Translation of every body and rotation of spheres:

    v(n+1/2) = v(n-1/2) + (F + F_d) / m dt,     x(n+1) = x(n) + v(n+1/2) dt,

with F_d the local damping of Eq. 34-35 (sign taken from v(n-1/2)). Clumps integrate Euler's
equations in the conservation form: the world angular momentum is kicked by the torque,
L(n+1/2) = L(n-1/2) + (T + T_d) dt, and the orientation follows the free rotor in the principal
frame by an exact splitting (:func:`warpdem.kernels.laws.free_rotor_step`).
"""

from __future__ import annotations

from types import SimpleNamespace

import warp as wp

from .features import Features, specialised
from .geometry import SPREAD_WAYS
from .laws import BODY_CLUMP, BODY_KINEMATIC, HALF, ZERO, free_rotor_step, local_damping

# Key of the first failing body: step * 2^32 + body, reduced by atomic_min; NO_BAD_BODY when none.
NO_BAD_BODY = 9223372036854775807
STEP_SHIFT = wp.constant(wp.int64(4294967296))


@specialised("bodies", "clumps", "moving_walls", "kinematic", "damping", "track_energy", "deterministic")
def make_body_kernels(features: Features, module: str) -> SimpleNamespace:
    """Build the body kernels specialised on ``features`` (``deterministic`` only through spread_sums;
    the solver builds them with it off: integration does not depend on how forces were summed)."""
    clumps = features.clumps
    kinematic = features.kinematic
    damping = features.damping
    track_energy = features.track_energy
    moving_walls = features.moving_walls
    spread = features.spread_sums

    def clear_forces(
        body_mass: wp.array(dtype=wp.float64),
        body_flags: wp.array(dtype=wp.int32),
        gravity: wp.vec3d,
        force_sum: wp.array(dtype=wp.vec3d),
        torque_sum: wp.array(dtype=wp.vec3d),
        spread_slot: wp.array(dtype=wp.int32),
        spread_force: wp.array(dtype=wp.vec3d),
        spread_torque: wp.array(dtype=wp.vec3d),
    ):
        """Set the force accumulators to their start-of-step value: gravity (none on kinematic bodies:
        they only record), zero torque, a crowded body's partial sums zero (Features.spread_sums).
        Launched once before each block: within a block, integrate_bodies resets them for the next step."""
        b = wp.tid()
        f = body_mass[b] * gravity
        if wp.static(kinematic):
            if body_flags[b] & BODY_KINEMATIC:
                f = wp.vec3d(ZERO, ZERO, ZERO)
        force_sum[b] = f
        torque_sum[b] = wp.vec3d(ZERO, ZERO, ZERO)
        if wp.static(spread):
            slot = spread_slot[b]
            if slot >= 0:
                for k in range(SPREAD_WAYS):
                    spread_force[slot * SPREAD_WAYS + k] = wp.vec3d(ZERO, ZERO, ZERO)
                    spread_torque[slot * SPREAD_WAYS + k] = wp.vec3d(ZERO, ZERO, ZERO)

    def integrate_bodies(
        body_mass: wp.array(dtype=wp.float64),
        body_inv_mass: wp.array(dtype=wp.float64),
        body_inertia: wp.array(dtype=wp.vec3d),
        body_inv_inertia: wp.array(dtype=wp.vec3d),
        body_flags: wp.array(dtype=wp.int32),
        body_min_radius: wp.array(dtype=wp.float64),
        force_sum: wp.array(dtype=wp.vec3d),
        torque_sum: wp.array(dtype=wp.vec3d),
        spread_slot: wp.array(dtype=wp.int32),
        spread_force: wp.array(dtype=wp.vec3d),
        spread_torque: wp.array(dtype=wp.vec3d),
        body_force: wp.array(dtype=wp.vec3d),
        body_torque: wp.array(dtype=wp.vec3d),
        gravity: wp.vec3d,
        damping_gamma: wp.float64,
        dt_array: wp.array(dtype=wp.float64),
        clock_step: wp.array(dtype=wp.int64),
        body_q: wp.array(dtype=wp.vec3d),
        body_rot: wp.array(dtype=wp.quatd),
        body_v: wp.array(dtype=wp.vec3d),
        body_w: wp.array(dtype=wp.vec3d),
        body_momentum: wp.array(dtype=wp.vec3d),
        particle_x_at_build: wp.array(dtype=wp.vec3d),
        half_skin: wp.float64,
        rebuild: wp.array(dtype=wp.int32),
        first_bad: wp.array(dtype=wp.int64),
        energy: wp.array(dtype=wp.float64),
    ):
        """Leap-frog step of one body; flags the first non-finite or runaway body of the run.

        Forces: ``force_sum`` / ``torque_sum`` (+ the partial sums of a crowded body) are what the force
        kernels accumulated this step. Their totals go to ``body_force`` / ``body_torque`` (the State's
        record: reactions, equilibrium checks), and the accumulators are reset for the next step here,
        which saves a clear-forces launch per step (this thread is the last to touch them this step).

        Without clumps a body is its particle, so this kernel also asks for the next step's neighbour
        rebuild when the body has left its skin (with clumps, :func:`update_particle_positions` does).
        """
        b = wp.tid()
        dt = dt_array[0]
        flags = body_flags[b]
        v_old = body_v[b]
        w_old = body_w[b]
        v_new = v_old
        w_new = w_old
        is_free = True
        if wp.static(kinematic):
            if flags & BODY_KINEMATIC:
                is_free = False
        force = force_sum[b]
        torque = torque_sum[b]
        if wp.static(spread):
            # A crowded body's partial sums fold into its sums (a kinematic body's reaction included).
            slot = spread_slot[b]
            if slot >= 0:
                for k in range(SPREAD_WAYS):
                    force = force + spread_force[slot * SPREAD_WAYS + k]
                    torque = torque + spread_torque[slot * SPREAD_WAYS + k]
                    spread_force[slot * SPREAD_WAYS + k] = wp.vec3d(ZERO, ZERO, ZERO)
                    spread_torque[slot * SPREAD_WAYS + k] = wp.vec3d(ZERO, ZERO, ZERO)
        body_force[b] = force
        body_torque[b] = torque
        # The next step starts from gravity, as clear_forces sets it.
        start_force = body_mass[b] * gravity
        if not is_free:
            start_force = wp.vec3d(ZERO, ZERO, ZERO)
        force_sum[b] = start_force
        torque_sum[b] = wp.vec3d(ZERO, ZERO, ZERO)
        if is_free:
            if wp.static(damping):
                force = force + local_damping(force, v_old, damping_gamma)
                torque = torque + local_damping(torque, w_old, damping_gamma)
            v_new = v_old + force * (body_inv_mass[b] * dt)
            is_clump = False
            if wp.static(clumps):
                if flags & BODY_CLUMP:
                    is_clump = True
            if is_clump:
                if wp.static(clumps):
                    momentum = body_momentum[b] + torque * dt
                    rot, w_new = free_rotor_step(body_rot[b], momentum, body_inv_inertia[b], dt)
                    body_momentum[b] = momentum
                    body_rot[b] = rot
            else:
                # A sphere's inertia is isotropic: omega changes by T / I, orientation is not tracked.
                w_new = w_old + torque * (body_inv_inertia[b][0] * dt)
            body_v[b] = v_new
            body_w[b] = w_new
        elif wp.static(clumps):
            # Prescribed spin of a kinematic clump: rotate at its angular velocity.
            if flags & BODY_CLUMP:
                angle = wp.length(w_old) * dt
                if angle > ZERO:
                    spin = wp.quat_from_axis_angle(w_old / wp.length(w_old), angle)
                    body_rot[b] = wp.normalize(spin * body_rot[b])
        x_old = body_q[b]
        x_new = x_old + v_new * dt
        body_q[b] = x_new
        if wp.static(not clumps):
            if wp.length(x_new - particle_x_at_build[b]) > half_skin:
                rebuild[0] = 1
        if wp.static(track_energy):
            # 1/2 m v(n-1/2).v(n+1/2) pairs with the potential at x(n) into the quantity that leap-frog
            # conserves exactly for linear springs (see docs/verification.md, energy-drift).
            if is_free:
                inertia = body_inertia[b]
                kinetic = HALF * body_mass[b] * wp.dot(v_old, v_new)
                if wp.static(clumps):
                    if flags & BODY_CLUMP:
                        kinetic = kinetic + HALF * wp.dot(body_momentum[b], HALF * (w_old + w_new))
                    else:
                        kinetic = kinetic + HALF * inertia[0] * wp.dot(w_old, w_new)
                else:
                    kinetic = kinetic + HALF * inertia[0] * wp.dot(w_old, w_new)
                wp.atomic_add(energy, 0, kinetic)
                wp.atomic_add(energy, 2, -body_mass[b] * wp.dot(gravity, x_old))
        # Blow-up guard (MODEL.md §6): a body must stay finite and move less than half its radius a step.
        speed = wp.length(v_new)
        bad = not (wp.isfinite(x_new) and wp.isfinite(v_new) and wp.isfinite(w_new))
        if is_free and speed * dt > HALF * body_min_radius[b]:
            bad = True
        if bad:
            wp.atomic_min(first_bad, 0, clock_step[0] * STEP_SHIFT + wp.int64(b))

    @wp.func
    def clock_thread(
        t: int,
        dt_array: wp.array(dtype=wp.float64),
        wall_velocity: wp.array(dtype=wp.vec3d),
        clock_time: wp.array(dtype=wp.float64),
        clock_step: wp.array(dtype=wp.int64),
        wall_point: wp.array(dtype=wp.vec3d),
        wall_point_at_build: wp.array(dtype=wp.vec3d),
        half_skin: wp.float64,
        rebuild: wp.array(dtype=wp.int32),
    ):
        """Thread t's share of the end of a step: thread 0 advances time and step count, thread w moves
        prescribed wall w; a wall that has moved half the skin since the last rebuild asks for the next
        one (near-wall lists)."""
        dt = dt_array[0]
        if t == 0:
            clock_time[0] = clock_time[0] + dt
            clock_step[0] = clock_step[0] + wp.int64(1)
        if wp.static(moving_walls):
            if t < wall_point.shape[0]:
                point = wall_point[t] + wall_velocity[t] * dt
                wall_point[t] = point
                if wp.length(point - wall_point_at_build[t]) > half_skin:
                    rebuild[0] = 1

    def advance_clock(
        dt_array: wp.array(dtype=wp.float64),
        wall_velocity: wp.array(dtype=wp.vec3d),
        clock_time: wp.array(dtype=wp.float64),
        clock_step: wp.array(dtype=wp.int64),
        wall_point: wp.array(dtype=wp.vec3d),
        wall_point_at_build: wp.array(dtype=wp.vec3d),
        half_skin: wp.float64,
        rebuild: wp.array(dtype=wp.int32),
    ):
        """End of step in scenes without clumps (one thread per wall, at least one): :func:`clock_thread`."""
        clock_thread(
            wp.tid(), dt_array, wall_velocity, clock_time, clock_step, wall_point, wall_point_at_build,
            half_skin, rebuild,
        )  # fmt: skip

    def update_particle_positions(
        particle_body: wp.array(dtype=wp.int32),
        particle_offset: wp.array(dtype=wp.vec3d),
        body_q: wp.array(dtype=wp.vec3d),
        body_rot: wp.array(dtype=wp.quatd),
        particle_x_at_build: wp.array(dtype=wp.vec3d),
        half_skin: wp.float64,
        particle_x: wp.array(dtype=wp.vec3d),
        rebuild: wp.array(dtype=wp.int32),
        dt_array: wp.array(dtype=wp.float64),
        wall_velocity: wp.array(dtype=wp.vec3d),
        clock_time: wp.array(dtype=wp.float64),
        clock_step: wp.array(dtype=wp.int64),
        wall_point: wp.array(dtype=wp.vec3d),
        wall_point_at_build: wp.array(dtype=wp.vec3d),
    ):
        """World position of each pebble from its body's pose (clump scenes only); asks for the next
        step's neighbour rebuild when a pebble has left its skin (see grid.skin_exceeded). Also the end
        of the step (:func:`clock_thread`: nothing here reads the clock or the walls), so that clump
        scenes launch one kernel fewer per step. Launched with max(particles, walls) threads."""
        t = wp.tid()
        if t < particle_x.shape[0]:
            b = particle_body[t]
            x = body_q[b] + wp.quat_rotate(body_rot[b], particle_offset[t])
            particle_x[t] = x
            if wp.length(x - particle_x_at_build[t]) > half_skin:
                rebuild[0] = 1
        clock_thread(
            t, dt_array, wall_velocity, clock_time, clock_step, wall_point, wall_point_at_build, half_skin,
            rebuild,
        )  # fmt: skip

    def critical_timestep(
        body_mass: wp.array(dtype=wp.float64),
        body_inertia: wp.array(dtype=wp.vec3d),
        body_flags: wp.array(dtype=wp.int32),
        body_nominal_stiffness: wp.array(dtype=wp.float64),
        body_translational_stiffness: wp.array(dtype=wp.float64),
        body_rotational_stiffness: wp.array(dtype=wp.float64),
        dt_min: wp.array(dtype=wp.float64),
    ):
        """PFC's estimate (MODEL.md §6): min over free bodies of sqrt(m / K_t) and sqrt(I_min / K_r).

        A body with no contacts yet still counts one contact with a like particle (its nominal
        stiffness), so that two spheres about to collide get a step that resolves the collision. A clump
        also counts that contact rotationally, at its farthest reach: K_r >= nominal x 1.5 (I_1 + I_2 +
        I_3) / m (the squared half-length of a rod, and more than the squared radius of a solid sphere).
        Without it a long clump that chatters on a wall gets the translational step whenever it is out
        of contact at an estimate, and strikes with it (a 32-pebble needle never settled).
        """
        b = wp.tid()
        if wp.static(kinematic):
            if body_flags[b] & BODY_KINEMATIC:
                return
        nominal = body_nominal_stiffness[b]
        k_t = wp.max(body_translational_stiffness[b], nominal)
        dt_b = wp.sqrt(body_mass[b] / k_t)
        k_r = body_rotational_stiffness[b]
        if wp.static(clumps):
            if body_flags[b] & BODY_CLUMP:
                moments = body_inertia[b]
                reach_squared = wp.float64(1.5) * (moments[0] + moments[1] + moments[2]) / body_mass[b]
                k_r = wp.max(k_r, nominal * reach_squared)
        if k_r > ZERO:
            inertia = body_inertia[b]
            i_min = wp.min(inertia[0], wp.min(inertia[1], inertia[2]))
            dt_b = wp.min(dt_b, wp.sqrt(i_min / k_r))
        wp.atomic_min(dt_min, 0, dt_b)

    def apply_timestep(
        dt_min: wp.array(dtype=wp.float64),
        safety: wp.float64,
        dt_cap: wp.float64,
        round_bits: int,
        dt_array: wp.array(dtype=wp.float64),
    ):
        """dt = safety x the critical estimate, capped (the cap also serves scenes with no free body).

        ``round_bits`` > 0 (the solver uses 20) rounds dt down to that many significant bits (20 bits: a
        change below 1e-6). The stiffness sums
        behind the estimate are atomic, so on CUDA their last bits depend on the order of the additions,
        and a resumed run could otherwise step with a dt one unit in the last place apart (measured on an
        H100: the clock of a resumed run differed by 1 ulp).
        """
        dt = wp.min(safety * dt_min[0], dt_cap)
        if round_bits > 0:
            unit = wp.pow(wp.float64(2.0), wp.floor(wp.log2(dt)) - wp.float64(round_bits))
            dt = wp.floor(dt / unit) * unit
        dt_array[0] = dt

    def kinetic_energy(
        body_mass: wp.array(dtype=wp.float64),
        body_inertia: wp.array(dtype=wp.vec3d),
        body_flags: wp.array(dtype=wp.int32),
        body_v: wp.array(dtype=wp.vec3d),
        body_w: wp.array(dtype=wp.vec3d),
        body_momentum: wp.array(dtype=wp.vec3d),
        out: wp.array(dtype=wp.float64),
    ):
        """Each body's kinetic energy [J] at the current half step (0 for kinematic bodies). The total is a
        fixed-order sum of this array (Solver.kinetic_energy), not an atomic one, so it is the same from run
        to run on a GPU too (deterministic mode, resume)."""
        b = wp.tid()
        flags = body_flags[b]
        if wp.static(kinematic):
            if flags & BODY_KINEMATIC:
                out[b] = ZERO
                return
        v = body_v[b]
        w = body_w[b]
        e = HALF * body_mass[b] * wp.dot(v, v)
        rotational = HALF * body_inertia[b][0] * wp.dot(w, w)
        if wp.static(clumps):
            if flags & BODY_CLUMP:
                rotational = HALF * wp.dot(body_momentum[b], w)
        out[b] = e + rotational

    kernels = {}
    for fn in (
        clear_forces,
        integrate_bodies,
        advance_clock,
        critical_timestep,
        apply_timestep,
        kinetic_energy,
    ):
        kernels[fn.__name__] = wp.kernel(fn, enable_backward=False, module=module)
    if clumps:
        kernels["update_particle_positions"] = wp.kernel(
            update_particle_positions, enable_backward=False, module=module
        )
    return SimpleNamespace(**kernels)


@wp.kernel(enable_backward=False)
def gather_body_rows(
    index: wp.array(dtype=wp.int32),
    first: wp.array(dtype=wp.vec3d),
    second: wp.array(dtype=wp.vec3d),
    out_first: wp.array(dtype=wp.vec3d),
    out_second: wp.array(dtype=wp.vec3d),
):
    """Copy rows ``index`` of two per-body arrays (e.g. positions [m] and velocities [m/s] of the
    kinematic bodies, or the platens' positions and forces [N]) into small arrays, so that host
    checks and measurements read a few rows instead of every body's.

    A kernel rather than ``wp.indexedarray(...).numpy()``: on CUDA that copy checks the runtime's last
    error, and after the H100 refuses a conditional graph node (solver) that stale "invalid argument"
    made it fail.
    """
    k = wp.tid()
    b = index[k]
    out_first[k] = first[b]
    out_second[k] = second[b]


__all__ = ["make_body_kernels", "gather_body_rows", "NO_BAD_BODY"]
