"""Kernels of the device estimate of omega_max (warpdem/solver/spectrum.py): the product of the scene's
tangent stiffness with a vector, matrix-free, and the vector operations of a Lanczos iteration.

A vector holds 6 DOF per body as two vec3d entries: ``[2 b]`` the translation, ``[2 b + 1]`` the rotation
(world frame), in mass-weighted coordinates (the operator is M^-1/2 K M^-1/2, whose eigenvalues are the
squared angular frequencies). The stiffness is the one :mod:`warpdem.frequency` assembles on the host, term
by term: intact and residual bonds (normal k_n A, shear k_s A at the contact point with lever arms,
bending k_n I, twist k_s J), touching pairs without a live bond and particle-wall contacts (the tangent
stiffness of kernels/contact_law.py, so a new contact law reaches the estimate), kinematic bodies held
fixed (their rows and columns are zero). Units: SI.

One module for every feature set: the kernels read what a scene lacks only behind runtime checks
(``has_bonds``, ``walls.count``), so the estimate adds one compilation, not one per variant.

The dot products are deterministic (fixed chunks summed in order, then the chunks in order); the
stiffness product adds with atomics, so on CUDA its last bits depend on the order of the additions (the
solver rounds the step to DT_ROUND_BITS bits, which hides that).
"""

from __future__ import annotations

import warp as wp

from .arrays import BodyStatics, PairArrays, ParticleArrays, WallArrays
from .bonds import BOND_BROKEN, BondArrays, bond_section
from .contact_law import contact_tangent_stiffness, pair_stiffnesses, wall_stiffnesses
from .geometry import pair_geometry, wall_geometry
from .laws import BODY_KINEMATIC, ONE, ZERO

#: entries of a vector that one thread of a dot product sums (in order)
DOT_CHUNK = wp.constant(256)


@wp.func
def _restoring(kn: wp.float64, ks: wp.float64, n: wp.vec3d, d: wp.vec3d):
    """(k_n n n^T + k_s (1 - n n^T)) d."""
    normal = wp.dot(n, d)
    return kn * normal * n + ks * (d - normal * n)


@wp.func
def _add_body(y: wp.array(dtype=wp.vec3d), b: int, force: wp.vec3d, moment: wp.vec3d):
    wp.atomic_add(y, 2 * b, force)
    wp.atomic_add(y, 2 * b + 1, moment)


@wp.func
def _pair_product(
    u: wp.array(dtype=wp.vec3d),
    y: wp.array(dtype=wp.vec3d),
    ba: int,
    bb: int,
    arm_a: wp.vec3d,
    arm_b: wp.vec3d,
    n: wp.vec3d,
    kn: wp.float64,
    ks: wp.float64,
    k_bend: wp.float64,
    k_twist: wp.float64,
):
    """Adds one pair's K u to y: d = u_B + theta_B x r_B - u_A - theta_A x r_A at the contact point,
    f = (k_n nn^T + k_s (1 - nn^T)) d, m = (k_t nn^T + k_b (1 - nn^T)) (theta_B - theta_A); B gets
    (f, r_B x f + m), A gets (-f, -r_A x f - m) (warpdem.frequency._pair_blocks, applied)."""
    d = u[2 * bb] + wp.cross(u[2 * bb + 1], arm_b) - u[2 * ba] - wp.cross(u[2 * ba + 1], arm_a)
    f = _restoring(kn, ks, n, d)
    m = _restoring(k_twist, k_bend, n, u[2 * bb + 1] - u[2 * ba + 1])
    _add_body(y, bb, f, wp.cross(arm_b, f) + m)
    _add_body(y, ba, -f, -wp.cross(arm_a, f) - m)


@wp.kernel(enable_backward=False)
def mass_scale(
    statics: BodyStatics,
    rot: wp.array(dtype=wp.quatd),
    v: wp.array(dtype=wp.vec3d),
    out: wp.array(dtype=wp.vec3d),
):
    """out = M^-1/2 v per body (m^-1/2 on the translation, R diag(I^-1/2) R^T on the rotation); zero for
    kinematic bodies, which the estimate holds fixed."""
    b = wp.tid()
    if statics.flags[b] & BODY_KINEMATIC:
        out[2 * b] = wp.vec3d(ZERO, ZERO, ZERO)
        out[2 * b + 1] = wp.vec3d(ZERO, ZERO, ZERO)
        return
    out[2 * b] = v[2 * b] / wp.sqrt(statics.mass[b])
    q = rot[b]
    local = wp.quat_rotate_inv(q, v[2 * b + 1])
    moments = statics.inertia[b]
    local = wp.vec3d(
        local[0] / wp.sqrt(moments[0]), local[1] / wp.sqrt(moments[1]), local[2] / wp.sqrt(moments[2])
    )
    out[2 * b + 1] = wp.quat_rotate(q, local)


@wp.kernel(enable_backward=False)
def bond_product(
    bonds: BondArrays,
    particles: ParticleArrays,
    body_q: wp.array(dtype=wp.vec3d),
    u: wp.array(dtype=wp.vec3d),
    y: wp.array(dtype=wp.vec3d),
):
    """y += K u of every intact or residual bond (a residual bond with its intact stiffness: an upper
    bound of its secant stiffness, so the estimate errs on the safe side)."""
    t = wp.tid()
    if bonds.status[t] == BOND_BROKEN:
        return
    i = bonds.i[t]
    j = bonds.j[t]
    overlap, n, c = pair_geometry(particles, i, j)
    area, inertia, polar = bond_section(bonds.radius[t])
    ba = particles.body[i]
    bb = particles.body[j]
    kn = bonds.kn[t]
    ks = bonds.ks[t]
    arm_a = c - body_q[ba]
    arm_b = c - body_q[bb]
    _pair_product(u, y, ba, bb, arm_a, arm_b, n, kn * area, ks * area, kn * inertia, ks * polar)


@wp.kernel(enable_backward=False)
def pair_product(
    pairs: PairArrays,
    particles: ParticleArrays,
    body_q: wp.array(dtype=wp.vec3d),
    bond_status: wp.array(dtype=wp.int32),
    has_bonds: int,
    u: wp.array(dtype=wp.vec3d),
    y: wp.array(dtype=wp.vec3d),
):
    """y += K u of every touching candidate pair of two bodies that no live bond joins (a linear contact,
    counted whether or not it slips)."""
    t = wp.tid()
    if t >= pairs.offsets[pairs.particle_count]:
        return
    if has_bonds:
        bond = pairs.bond[t]
        if bond >= 0:
            if bond_status[bond] != BOND_BROKEN:
                return
    i = pairs.i[t]
    j = pairs.j[t]
    ba = particles.body[i]
    bb = particles.body[j]
    if ba == bb:
        return
    overlap, n, c = pair_geometry(particles, i, j)
    if overlap <= ZERO:
        return
    kn, ks = pair_stiffnesses(particles, i, j)
    kn, ks = contact_tangent_stiffness(kn, ks, overlap)
    _pair_product(u, y, ba, bb, c - body_q[ba], c - body_q[bb], n, kn, ks, ZERO, ZERO)


@wp.kernel(enable_backward=False)
def wall_product(
    walls: WallArrays,
    particles: ParticleArrays,
    body_q: wp.array(dtype=wp.vec3d),
    u: wp.array(dtype=wp.vec3d),
    y: wp.array(dtype=wp.vec3d),
):
    """y += K u of every particle-wall contact (the wall is a fixed partner)."""
    p = wp.tid()
    if walls.near[p] == 0:
        return
    x = particles.x[p]
    b = particles.body[p]
    for w in range(walls.count):
        overlap, n, c = wall_geometry(walls, w, x, particles.radius[p])
        if overlap > ZERO:
            kn, ks = wall_stiffnesses(walls, w, particles, p)
            kn, ks = contact_tangent_stiffness(kn, ks, overlap)
            arm = c - body_q[b]
            f = _restoring(kn, ks, n, u[2 * b] + wp.cross(u[2 * b + 1], arm))
            _add_body(y, b, f, wp.cross(arm, f))


@wp.kernel(enable_backward=False)
def random_start(seed: int, statics: BodyStatics, q: wp.array(dtype=wp.vec3d)):
    """A reproducible random vector, zero on kinematic bodies (not normalised)."""
    e = wp.tid()
    state = wp.rand_init(seed, e)
    value = wp.vec3d(wp.float64(wp.randn(state)), wp.float64(wp.randn(state)), wp.float64(wp.randn(state)))
    if statics.flags[e // 2] & BODY_KINEMATIC:
        value = wp.vec3d(ZERO, ZERO, ZERO)
    q[e] = value


@wp.kernel(enable_backward=False)
def chunk_dots(
    basis: wp.array2d(dtype=wp.vec3d),
    w: wp.array(dtype=wp.vec3d),
    length: int,
    partial: wp.array2d(dtype=wp.float64),
):
    """partial[k, c] = sum over chunk c (DOT_CHUNK entries, in order) of basis[k] . w."""
    k, c = wp.tid()
    total = ZERO
    start = c * DOT_CHUNK
    for e in range(start, wp.min(start + DOT_CHUNK, length)):
        total += wp.dot(basis[k, e], w[e])
    partial[k, c] = total


@wp.kernel(enable_backward=False)
def sum_chunks(partial: wp.array2d(dtype=wp.float64), chunks: int, out: wp.array(dtype=wp.float64)):
    """out[k] = the chunks of row k added in order."""
    k = wp.tid()
    total = ZERO
    for c in range(chunks):
        total += partial[k, c]
    out[k] = total


@wp.kernel(enable_backward=False)
def subtract_projection(
    basis: wp.array2d(dtype=wp.vec3d),
    coefficients: wp.array(dtype=wp.float64),
    count: int,
    w: wp.array(dtype=wp.vec3d),
):
    """w -= sum over k < count of coefficients[k] basis[k] (one Gram-Schmidt pass)."""
    e = wp.tid()
    value = w[e]
    for k in range(count):
        value = value - coefficients[k] * basis[k, e]
    w[e] = value


@wp.kernel(enable_backward=False)
def add_diagonal(coefficients: wp.array(dtype=wp.float64), k: int, tridiagonal: wp.array(dtype=wp.float64)):
    """The Lanczos alpha_k (the component of A q_k along q_k) accumulates over the Gram-Schmidt passes."""
    tridiagonal[2 * k] = tridiagonal[2 * k] + coefficients[k]


@wp.kernel(enable_backward=False)
def normalise_into(
    w: wp.array(dtype=wp.vec3d),
    norm_squared: wp.array(dtype=wp.float64),
    basis: wp.array2d(dtype=wp.vec3d),
    k: int,
    tridiagonal: wp.array(dtype=wp.float64),
):
    """basis[k] = w / |w| (zero if w vanished: an invariant subspace); tridiagonal[2 k - 1] = |w| (beta)."""
    e = wp.tid()
    norm = wp.sqrt(norm_squared[0])
    if e == 0 and k > 0:
        tridiagonal[2 * k - 1] = norm
    scale = ZERO
    if norm > ZERO:
        scale = ONE / norm
    basis[k, e] = scale * w[e]


@wp.kernel(enable_backward=False)
def combine(
    basis: wp.array2d(dtype=wp.vec3d),
    weights: wp.array(dtype=wp.float64),
    count: int,
    out: wp.array(dtype=wp.vec3d),
):
    """out = sum over k < count of weights[k] basis[k] (the Ritz vector)."""
    e = wp.tid()
    value = wp.vec3d(ZERO, ZERO, ZERO)
    for k in range(count):
        value = value + weights[k] * basis[k, e]
    out[e] = value
