"""Body-level kernels: force reset, integration, pebble positions, clock, timestep estimate, checks.

Integration is the explicit central-difference (leap-frog) scheme of PFC (docs/spec.md §5): velocities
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

from .arrays import BodyMotion, BodyStatics, Clock, ForceSums, SkinCheck
from .features import Features, specialised
from .geometry import SPREAD_WAYS, has_escaped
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
        statics: BodyStatics,
        gravity: wp.vec3d,
        sums: ForceSums,
    ):
        """Set the force accumulators to their start-of-step value: gravity (none on kinematic bodies:
        they only record), zero torque, a crowded body's partial sums zero (Features.spread_sums).
        Launched once before each block: within a block, integrate_bodies resets them for the next step."""
        b = wp.tid()
        f = statics.mass[b] * gravity
        if wp.static(kinematic):
            if statics.flags[b] & BODY_KINEMATIC:
                f = wp.vec3d(ZERO, ZERO, ZERO)
        sums.force[b] = f
        sums.torque[b] = wp.vec3d(ZERO, ZERO, ZERO)
        if wp.static(spread):
            slot = sums.spread_slot[b]
            if slot >= 0:
                for k in range(SPREAD_WAYS):
                    sums.spread_force[slot * SPREAD_WAYS + k] = wp.vec3d(ZERO, ZERO, ZERO)
                    sums.spread_torque[slot * SPREAD_WAYS + k] = wp.vec3d(ZERO, ZERO, ZERO)

    def integrate_bodies(
        statics: BodyStatics,
        sums: ForceSums,
        motion: BodyMotion,
        clock: Clock,
        skin: SkinCheck,
        gravity: wp.vec3d,
        damping_gamma: wp.float64,
        first_bad: wp.array(dtype=wp.int64),
        energy: wp.array(dtype=wp.float64),
    ):
        """Leap-frog step of one body; flags the first non-finite or runaway body of the run.

        Forces: ``force_sum`` / ``torque_sum`` (+ the partial sums of a crowded body) are what the force
        kernels accumulated this step. Their totals go to ``body_force`` / ``body_torque`` (the State's
        record: reactions, equilibrium checks), and the accumulators are reset for the next step here,
        which saves a clear-forces launch per step (this thread is the last to touch them this step).

        Without clumps a body is its particle, so this kernel also asks for the next step's neighbour
        rebuild when the body has left its skin and has not escaped (with clumps,
        :func:`update_particle_positions` does).
        """
        b = wp.tid()
        dt = clock.dt[0]
        flags = statics.flags[b]
        v_old = motion.v[b]
        w_old = motion.w[b]
        v_new = v_old
        w_new = w_old
        is_free = True
        if wp.static(kinematic):
            if flags & BODY_KINEMATIC:
                is_free = False
        force = sums.force[b]
        torque = sums.torque[b]
        if wp.static(spread):
            # A crowded body's partial sums fold into its sums (a kinematic body's reaction included).
            slot = sums.spread_slot[b]
            if slot >= 0:
                for k in range(SPREAD_WAYS):
                    force = force + sums.spread_force[slot * SPREAD_WAYS + k]
                    torque = torque + sums.spread_torque[slot * SPREAD_WAYS + k]
                    sums.spread_force[slot * SPREAD_WAYS + k] = wp.vec3d(ZERO, ZERO, ZERO)
                    sums.spread_torque[slot * SPREAD_WAYS + k] = wp.vec3d(ZERO, ZERO, ZERO)
        sums.body_force[b] = force
        sums.body_torque[b] = torque
        # The next step starts from gravity, as clear_forces sets it.
        start_force = statics.mass[b] * gravity
        if not is_free:
            start_force = wp.vec3d(ZERO, ZERO, ZERO)
        sums.force[b] = start_force
        sums.torque[b] = wp.vec3d(ZERO, ZERO, ZERO)
        if is_free:
            if wp.static(damping):
                force = force + local_damping(force, v_old, damping_gamma)
                torque = torque + local_damping(torque, w_old, damping_gamma)
            v_new = v_old + force * (statics.inv_mass[b] * dt)
            is_clump = False
            if wp.static(clumps):
                if flags & BODY_CLUMP:
                    is_clump = True
            if is_clump:
                if wp.static(clumps):
                    momentum = motion.momentum[b] + torque * dt
                    rot, w_new = free_rotor_step(motion.rot[b], momentum, statics.inv_inertia[b], dt)
                    motion.momentum[b] = momentum
                    motion.rot[b] = rot
            else:
                # A sphere's inertia is isotropic: omega changes by T / I, orientation is not tracked.
                w_new = w_old + torque * (statics.inv_inertia[b][0] * dt)
            motion.v[b] = v_new
            motion.w[b] = w_new
        elif wp.static(clumps):
            # Prescribed spin of a kinematic clump: rotate at its angular velocity.
            if flags & BODY_CLUMP:
                angle = wp.length(w_old) * dt
                if angle > ZERO:
                    spin = wp.quat_from_axis_angle(w_old / wp.length(w_old), angle)
                    motion.rot[b] = wp.normalize(spin * motion.rot[b])
        x_old = motion.q[b]
        x_new = x_old + v_new * dt
        motion.q[b] = x_new
        if wp.static(not clumps):
            if wp.length(x_new - skin.x_at_build[b]) > skin.half_skin:
                if not has_escaped(x_new, v_new, skin.particle_radius[b], skin.escape_radius):
                    skin.rebuild[0] = 1
        if wp.static(track_energy):
            # 1/2 m v(n-1/2).v(n+1/2) pairs with the potential at x(n) into the quantity that leap-frog
            # conserves exactly for linear springs (see docs/verification.md, energy-drift).
            if is_free:
                inertia = statics.inertia[b]
                kinetic = HALF * statics.mass[b] * wp.dot(v_old, v_new)
                if wp.static(clumps):
                    if flags & BODY_CLUMP:
                        kinetic = kinetic + HALF * wp.dot(motion.momentum[b], HALF * (w_old + w_new))
                    else:
                        kinetic = kinetic + HALF * inertia[0] * wp.dot(w_old, w_new)
                else:
                    kinetic = kinetic + HALF * inertia[0] * wp.dot(w_old, w_new)
                wp.atomic_add(energy, 0, kinetic)
                wp.atomic_add(energy, 2, -statics.mass[b] * wp.dot(gravity, x_old))
        # Blow-up guard (docs/spec.md §6): a body must stay finite and move less than half its radius a step.
        speed = wp.length(v_new)
        bad = not (wp.isfinite(x_new) and wp.isfinite(v_new) and wp.isfinite(w_new))
        if is_free and speed * dt > HALF * statics.min_radius[b]:
            bad = True
        if bad:
            wp.atomic_min(first_bad, 0, clock.step[0] * STEP_SHIFT + wp.int64(b))

    @wp.func
    def clock_thread(
        t: int,
        clock: Clock,
        skin: SkinCheck,
    ):
        """Thread t's share of the end of a step: thread 0 advances time and step count, thread w moves
        prescribed wall w; a wall that has moved half the skin since the last rebuild asks for the next
        one (near-wall lists)."""
        dt = clock.dt[0]
        if t == 0:
            clock.time[0] = clock.time[0] + dt
            clock.step[0] = clock.step[0] + wp.int64(1)
        if wp.static(moving_walls):
            if t < clock.wall_point.shape[0]:
                point = clock.wall_point[t] + clock.wall_velocity[t] * dt
                clock.wall_point[t] = point
                if wp.length(point - clock.wall_point_at_build[t]) > skin.half_skin:
                    skin.rebuild[0] = 1

    def advance_clock(
        clock: Clock,
        skin: SkinCheck,
    ):
        """End of step in scenes without clumps (one thread per wall, at least one): :func:`clock_thread`."""
        clock_thread(wp.tid(), clock, skin)

    def update_particle_positions(
        particle_body: wp.array(dtype=wp.int32),
        particle_offset: wp.array(dtype=wp.vec3d),
        particle_x: wp.array(dtype=wp.vec3d),
        motion: BodyMotion,
        skin: SkinCheck,
        clock: Clock,
    ):
        """World position of each pebble from its body's pose (clump scenes only); asks for the next
        step's neighbour rebuild when a pebble that has not escaped has left its skin (see
        grid.particle_skin_exceeded). Also the end
        of the step (:func:`clock_thread`: nothing here reads the clock or the walls), so that clump
        scenes launch one kernel fewer per step. Launched with max(particles, walls) threads."""
        t = wp.tid()
        if t < particle_x.shape[0]:
            b = particle_body[t]
            x = motion.q[b] + wp.quat_rotate(motion.rot[b], particle_offset[t])
            particle_x[t] = x
            if wp.length(x - skin.x_at_build[t]) > skin.half_skin:
                if not has_escaped(x, motion.v[b], skin.particle_radius[t], skin.escape_radius):
                    skin.rebuild[0] = 1
        clock_thread(t, clock, skin)

    def critical_timestep(
        statics: BodyStatics,
        body_translational_stiffness: wp.array(dtype=wp.float64),
        body_rotational_stiffness: wp.array(dtype=wp.float64),
        dt_min: wp.array(dtype=wp.float64),
    ):
        """PFC's estimate (docs/spec.md §6): min over free bodies of sqrt(m / K_t) and sqrt(I_min / K_r).

        A body with no contacts yet still counts one contact with a like particle (its nominal
        stiffness), so that two spheres about to collide get a step that resolves the collision. A clump
        also counts that contact rotationally, at its farthest reach: K_r >= nominal x 1.5 (I_1 + I_2 +
        I_3) / m (the squared half-length of a rod, and more than the squared radius of a solid sphere).
        Without it a long clump that chatters on a wall gets the translational step whenever it is out
        of contact at an estimate, and strikes with it (a 32-pebble needle never settled).
        """
        b = wp.tid()
        if wp.static(kinematic):
            if statics.flags[b] & BODY_KINEMATIC:
                return
        nominal = statics.nominal_stiffness[b]
        k_t = wp.max(body_translational_stiffness[b], nominal)
        dt_b = wp.sqrt(statics.mass[b] / k_t)
        k_r = body_rotational_stiffness[b]
        if wp.static(clumps):
            if statics.flags[b] & BODY_CLUMP:
                moments = statics.inertia[b]
                reach_squared = wp.float64(1.5) * (moments[0] + moments[1] + moments[2]) / statics.mass[b]
                k_r = wp.max(k_r, nominal * reach_squared)
        if k_r > ZERO:
            inertia = statics.inertia[b]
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
        statics: BodyStatics,
        motion: BodyMotion,
        out: wp.array(dtype=wp.float64),
    ):
        """Each body's kinetic energy [J] at the current half step (0 for kinematic bodies). The total is a
        fixed-order sum of this array (Solver.kinetic_energy), not an atomic one, so it is the same from run
        to run on a GPU too (deterministic mode, resume)."""
        b = wp.tid()
        flags = statics.flags[b]
        if wp.static(kinematic):
            if flags & BODY_KINEMATIC:
                out[b] = ZERO
                return
        v = motion.v[b]
        w = motion.w[b]
        e = HALF * statics.mass[b] * wp.dot(v, v)
        rotational = HALF * statics.inertia[b][0] * wp.dot(w, w)
        if wp.static(clumps):
            if flags & BODY_CLUMP:
                rotational = HALF * wp.dot(motion.momentum[b], w)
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
