"""The highest natural frequency of a scene's linearised system, and which bodies set it.

The automatic timestep (docs/engine.md) bounds each body by sqrt(m / K_t) and sqrt(I / K_r), a
Gershgorin-style bound that docs/stability.md measured 4-7x below the real stability limit of the
leap-frog with local damping, omega_max dt <= 2 / sqrt(1 + gamma). This module computes omega_max
itself: the square root of the largest eigenvalue of M^-1/2 K M^-1/2, with K the tangent stiffness of
what the kernels integrate at the current configuration:

* intact and residual bonds: normal k_n A n n^T and shear k_s A (1 - n n^T) acting on the relative
  displacement at the contact point (lever arms to each body's centre of mass), bending k_n I and
  twist k_s J on the relative rotation (docs/model.md). A residual bond is counted with its intact
  stiffness: its secant stiffnesses are lower, so omega_max is an upper bound there (safe);
* linear contacts (touching pairs without an intact or residual bond): k_n^i, k_s^i in series
  (Eq. 4-5, 18-19), counted whether or not they slip (safe);
* particle-wall contacts: the particle's entity stiffness in series with the wall's;
* kinematic bodies (platens) are held fixed: their springs count for their partners only;
* clumps are rigid bodies with their full world-frame inertia tensor R diag(I) R^T.

It runs on the host with numpy alone (a COO assembly and a Lanczos iteration with full
reorthogonalisation), so that it also runs where scipy is not installed; its cost is measured in
docs/stability.md. Units: SI (rad/s, N/m, kg, kg m^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from warpdem.model import Model, Phase, State, WallKind

#: bit of Model.body_flags for kinematic bodies, and for clumps (see Model)
_KINEMATIC = 1
_CLUMP = 2
#: bond status codes of State.bond_status (kernels/bonds.py)
_BOND_BROKEN = 2


@dataclass(frozen=True)
class Stiffness:
    """The assembled tangent stiffness of the free bodies, and their mass matrix.

    Attributes:
        rows, cols, values: K in coordinate form (duplicates add up) [N/m, N, N m/rad blocks], 6 DOF per
            free body (u_x, u_y, u_z, theta_x, theta_y, theta_z; world frame), in ``free_bodies`` order.
        size: 6 x the number of free bodies.
        free_bodies: stored body index of each 6-DOF block (numpy int64).
        mass_inv_sqrt: (free bodies, 6, 6) blocks of M^-1/2 (m^-1/2 on translations, R diag(I^-1/2) R^T
            on rotations).
        bonds, contacts, wall_contacts: how many of each were assembled.
    """

    rows: np.ndarray
    cols: np.ndarray
    values: np.ndarray
    size: int
    free_bodies: np.ndarray
    mass_inv_sqrt: np.ndarray
    bonds: int
    contacts: int
    wall_contacts: int

    def matvec(self, v: np.ndarray) -> np.ndarray:
        """K v."""
        return np.bincount(self.rows, weights=self.values * v[self.cols], minlength=self.size)

    def scaled_matvec(self, v: np.ndarray) -> np.ndarray:
        """M^-1/2 K M^-1/2 v (its eigenvalues are the squared angular frequencies)."""

        def scale(u):
            return np.einsum("kij,kj->ki", self.mass_inv_sqrt, u.reshape(-1, 6)).ravel()

        return scale(self.matvec(scale(v)))

    def dense(self, scaled: bool = False) -> np.ndarray:
        """K (or M^-1/2 K M^-1/2) as a dense matrix: for small scenes and tests."""
        k = np.zeros((self.size, self.size))
        np.add.at(k, (self.rows, self.cols), self.values)
        if scaled:
            s = np.zeros((self.size, self.size))
            for b, block in enumerate(self.mass_inv_sqrt):
                s[6 * b : 6 * b + 6, 6 * b : 6 * b + 6] = block
            k = s @ k @ s
        return k


@dataclass(frozen=True)
class FrequencyEstimate:
    """omega_max [rad/s] and the mode that has it.

    Attributes:
        omega_max: largest angular frequency of the linearised free system [rad/s].
        critical_dt: 2 / (sqrt(1 + damping) omega_max) [s], the leap-frog limit with local damping
            (docs/stability.md).
        damping: the local damping gamma the limit was computed for.
        body_share: per free body, its share of the mode's kinetic energy (sums to 1), with
            ``free_bodies`` giving the stored body indices.
        rotation_share: share of the mode's kinetic energy in rotations (0 = pure translation).
        free_bodies: stored body index of each entry of ``body_share``.
        stiffness: the assembled :class:`Stiffness`.
    """

    omega_max: float
    critical_dt: float
    damping: float
    body_share: np.ndarray
    rotation_share: float
    free_bodies: np.ndarray
    stiffness: Stiffness

    def top_bodies(self, count: int = 10) -> np.ndarray:
        """Stored indices of the ``count`` bodies with the largest share of the mode, largest first."""
        order = np.argsort(-self.body_share)[:count]
        return self.free_bodies[order]


def _cross_matrices(v: np.ndarray) -> np.ndarray:
    """[v]_x for each row of v (shape (n, 3) -> (n, 3, 3)): [v]_x w = v x w."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -v[:, 2], v[:, 1]
    out[:, 1, 0], out[:, 1, 2] = v[:, 2], -v[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -v[:, 1], v[:, 0]
    return out


def _pair_blocks(n, lever_a, lever_b, k_normal, k_shear, k_bend, k_twist):
    """12x12 element stiffness of each pair (shape (m, 12, 12)) on (u_A, theta_A, u_B, theta_B).

    The relative displacement of B with respect to A at the contact point is
    d = u_B - [r_B]_x theta_B - u_A + [r_A]_x theta_A and the relative rotation theta_B - theta_A; the
    energy is 1/2 d^T (k_n nn^T + k_s (1 - nn^T)) d + 1/2 dtheta^T (k_t nn^T + k_b (1 - nn^T)) dtheta.
    """
    m = len(n)
    nn = np.einsum("ki,kj->kij", n, n)
    tangential = np.eye(3)[None] - nn
    trans = k_normal[:, None, None] * nn + k_shear[:, None, None] * tangential
    rot = k_twist[:, None, None] * nn + k_bend[:, None, None] * tangential
    link = np.zeros((m, 3, 12))
    link[:, :, 0:3] = -np.eye(3)
    link[:, :, 3:6] = _cross_matrices(lever_a)
    link[:, :, 6:9] = np.eye(3)
    link[:, :, 9:12] = -_cross_matrices(lever_b)
    blocks = np.einsum("kai,kab,kbj->kij", link, trans, link)
    blocks[:, 3:6, 3:6] += rot
    blocks[:, 9:12, 9:12] += rot
    blocks[:, 3:6, 9:12] -= rot
    blocks[:, 9:12, 3:6] -= rot
    return blocks


def _series(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a * b / (a + b)


def _touching_pairs(state: State, x: np.ndarray, radius: np.ndarray, body: np.ndarray) -> np.ndarray:
    """Particle pairs (i < j, of different bodies) that overlap (shape (m, 2)).

    From the state's candidate-pair list when a solver has built it for these positions (it holds every
    pair within the skin); otherwise by a direct search (scipy's cKDTree, or all pairs in numpy for
    small scenes where scipy is absent)."""
    if len(x) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    if state.neighbour_list_valid:
        count = int(state.pair_offsets.numpy()[-1])
        pairs = np.stack([state.pair_i.numpy()[:count], state.pair_j.numpy()[:count]], 1).astype(np.int64)
    else:
        try:
            from scipy.spatial import cKDTree

            pairs = cKDTree(x).query_pairs(2.0 * float(radius.max()), output_type="ndarray").astype(np.int64)
        except ImportError:
            if len(x) > 20_000:
                raise RuntimeError(
                    "omega_max: without scipy, a scene of more than 20,000 particles needs the state's "
                    "neighbour list (advance a Solver by one step first)"
                ) from None
            pairs = np.stack(np.triu_indices(len(x), 1), 1)
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    pairs = np.sort(pairs, axis=1)
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.linalg.norm(x[j] - x[i], axis=1) - radius[i] - radius[j]
    return pairs[(gap < 0.0) & (body[i] != body[j])]


def assemble_stiffness(model: Model, state: State) -> Stiffness:
    """The tangent stiffness K and M^-1/2 of the free bodies at ``state`` (see the module docstring)."""
    x = state.particle_x.numpy().astype(np.float64)
    radius = model.particle_radius.numpy()
    body = model.particle_body.numpy().astype(np.int64)
    com = state.body_q.numpy()
    flags = model.body_flags.numpy()
    free = (flags & _KINEMATIC) == 0
    dof_of_body = np.full(model.body_count, -1, dtype=np.int64)
    free_bodies = np.flatnonzero(free)
    dof_of_body[free_bodies] = np.arange(len(free_bodies))
    size = 6 * len(free_bodies)

    rows, cols, vals = [], [], []

    def add_pairs(pi, pj, n, kn, ks, kb, kt):
        overlap = radius[pi] + radius[pj] - np.linalg.norm(x[pj] - x[pi], axis=1)
        c = x[pi] + n * (radius[pi] - 0.5 * overlap)[:, None]  # the middle of the overlap, as the kernels
        ba, bb = body[pi], body[pj]
        blocks = _pair_blocks(n, c - com[ba], c - com[bb], kn, ks, kb, kt)
        dofs = np.concatenate(
            [6 * dof_of_body[ba][:, None] + np.arange(6), 6 * dof_of_body[bb][:, None] + np.arange(6)], axis=1
        )
        valid = np.concatenate([np.repeat(dof_of_body[ba][:, None] >= 0, 6, 1),
                                np.repeat(dof_of_body[bb][:, None] >= 0, 6, 1)], axis=1)  # fmt: skip
        r = np.broadcast_to(dofs[:, :, None], blocks.shape)
        q = np.broadcast_to(dofs[:, None, :], blocks.shape)
        keep = valid[:, :, None] & valid[:, None, :]
        rows.append(r[keep])
        cols.append(q[keep])
        vals.append(blocks[keep])

    def unit(d):
        length = np.linalg.norm(d, axis=1)
        return d / np.where(length > 0.0, length, 1.0)[:, None]

    bonded_pairs = set()
    n_bonds = 0
    bonds = model.bonds
    if bonds is not None and bonds.count:
        status = state.bond_status.numpy()
        live = np.flatnonzero(status != _BOND_BROKEN)  # intact and residual (see the module docstring)
        bi, bj = bonds.i.numpy()[live].astype(np.int64), bonds.j.numpy()[live].astype(np.int64)
        area, inertia, polar = (a[live] for a in bonds.section())
        kn, ks = bonds.kn.numpy()[live], bonds.ks.numpy()[live]
        add_pairs(bi, bj, unit(x[bj] - x[bi]), kn * area, ks * area, kn * inertia, ks * polar)
        bonded_pairs = set(zip(bi.tolist(), bj.tolist(), strict=True))
        n_bonds = len(live)

    pairs = _touching_pairs(state, x, radius, body)
    if bonded_pairs and len(pairs):
        mask = np.fromiter(((a, b) not in bonded_pairs for a, b in pairs.tolist()), bool, len(pairs))
        pairs = pairs[mask]
    if len(pairs):
        pi, pj = pairs[:, 0], pairs[:, 1]
        kn_p, ks_p = model.particle_kn.numpy(), model.particle_ks.numpy()
        zero = np.zeros(len(pairs))
        add_pairs(pi, pj, unit(x[pj] - x[pi]), _series(kn_p[pi], kn_p[pj]), _series(ks_p[pi], ks_p[pj]),
                  zero, zero)  # fmt: skip

    n_walls = 0
    if model.wall_count:
        kind = model.wall_kind.numpy()
        axis = model.wall_axis.numpy()
        wall_r = model.wall_radius.numpy()
        e_wall, nu_wall = model.wall_youngs_modulus.numpy(), model.wall_poisson_ratio.numpy()
        points = state.wall_point.numpy()
        kn_p, ks_p = model.particle_kn.numpy(), model.particle_ks.numpy()
        for w in range(model.wall_count):
            rel = x - points[w]
            if kind[w] == WallKind.CYLINDER:
                radial = rel - np.outer(rel @ axis[w], axis[w])
                s = np.linalg.norm(radial, axis=1)
                n = unit(radial)
                distance = wall_r[w] - s
            else:
                n = np.broadcast_to(-axis[w], x.shape)
                distance = rel @ axis[w]
            overlap = radius - distance
            touching = np.flatnonzero((overlap > 0.0) & (dof_of_body[body] >= 0))
            if not len(touching):
                continue
            p = touching
            c = x[p] + n[p] * (radius[p] - 0.5 * overlap[p])[:, None]
            kn = _series(kn_p[p], 4.0 * e_wall[w] * radius[p])
            ks = _series(ks_p[p], 2.0 * e_wall[w] * radius[p] / (1.0 + nu_wall[w]))
            # The wall is a fixed partner: only the particle's body block, via the B half of a pair block.
            blocks = _pair_blocks(n[p], np.zeros((len(p), 3)), c - com[body[p]], kn, ks, 0 * kn, 0 * kn)
            sub = blocks[:, 6:12, 6:12]
            dofs = 6 * dof_of_body[body[p]][:, None] + np.arange(6)
            rows.append(np.broadcast_to(dofs[:, :, None], sub.shape).ravel())
            cols.append(np.broadcast_to(dofs[:, None, :], sub.shape).ravel())
            vals.append(sub.ravel())
            n_walls += len(p)

    def joined(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)

    return Stiffness(
        rows=joined(rows, np.int64),
        cols=joined(cols, np.int64),
        values=joined(vals, np.float64),
        size=size,
        free_bodies=free_bodies,
        mass_inv_sqrt=_mass_inv_sqrt(model, state, free_bodies),
        bonds=n_bonds,
        contacts=len(pairs),
        wall_contacts=n_walls,
    )


def _mass_inv_sqrt(model: Model, state: State, free_bodies: np.ndarray) -> np.ndarray:
    """Blocks of M^-1/2 (shape (n, 6, 6)): m^-1/2 on translations, R diag(I^-1/2) R^T on rotations."""
    mass = model.body_mass.numpy()[free_bodies]
    principal = model.body_inertia.numpy()[free_bodies]
    quat = state.body_rot.numpy()[free_bodies]  # (x, y, z, w), principal frame -> world
    qx, qy, qz, qw = quat.T
    rot = np.empty((len(free_bodies), 3, 3))
    rot[:, 0] = np.stack([1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)], 1)
    rot[:, 1] = np.stack([2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)], 1)
    rot[:, 2] = np.stack([2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)], 1)
    blocks = np.zeros((len(free_bodies), 6, 6))
    blocks[:, 0:3, 0:3] = np.eye(3)[None] / np.sqrt(mass)[:, None, None]
    blocks[:, 3:6, 3:6] = np.einsum("kij,kj,klj->kil", rot, 1.0 / np.sqrt(principal), rot)
    return blocks


def critical_step(omega_max: float, damping: float) -> float:
    """The leap-frog's stability limit with local damping gamma: 2 / (sqrt(1 + gamma) omega_max) [s]
    (docs/stability.md)."""
    return 2.0 / (math.sqrt(1.0 + damping) * omega_max)


def _largest_eigenpair(matvec, size: int, tol: float, max_iterations: int = 300, seed: int = 0):
    """Largest eigenvalue and its unit eigenvector of a symmetric operator (Lanczos with full
    reorthogonalisation; stops when the Ritz residual |beta_m y_m| < tol * lambda)."""
    rng = np.random.default_rng(seed)
    q = rng.standard_normal(size)
    q /= np.linalg.norm(q)
    basis = [q]
    alphas, betas = [], []
    lam, ritz = 0.0, np.array([1.0])
    for m in range(min(max_iterations, size)):
        w = matvec(basis[-1])
        alpha = float(basis[-1] @ w)
        alphas.append(alpha)
        q_mat = np.array(basis)
        w -= q_mat.T @ (q_mat @ w)  # full reorthogonalisation: twice is enough (Kahan)
        w -= q_mat.T @ (q_mat @ w)
        beta = float(np.linalg.norm(w))
        t = np.diag(alphas) + np.diag(betas, 1) + np.diag(betas, -1)
        values, vectors = np.linalg.eigh(t)
        lam, ritz = values[-1], vectors[:, -1]
        if abs(beta * ritz[-1]) <= tol * abs(lam) or beta <= 1e-300 or m + 1 == size:
            break
        betas.append(beta)
        basis.append(w / beta)
    vector = np.array(basis[: len(ritz)]).T @ ritz
    return lam, vector / np.linalg.norm(vector)


def estimate_frequency(
    model: Model, state: State, damping: float = 0.08, tol: float = 1e-8
) -> FrequencyEstimate:
    """omega_max [rad/s] of the free bodies at ``state``, its critical step and the bodies of its mode.

    Args:
        model, state: the scene (any device; the arrays are read once to the host).
        damping: local damping gamma for ``critical_dt`` = 2 / (sqrt(1 + gamma) omega_max), in [0, 1).
        tol: relative residual at which the Lanczos iteration stops (scenes of more than 100 bodies).

    Raises:
        ValueError: if nothing is free or nothing is stiff (omega_max would be 0).
    """
    if not 0.0 <= damping < 1.0 or not math.isfinite(damping):
        raise ValueError(f"damping = {damping} is out of range; allowed: [0, 1)")
    stiffness = assemble_stiffness(model, state)
    if stiffness.size == 0 or not len(stiffness.values):
        raise ValueError("omega_max: no free body is connected to anything (no bond, contact or wall)")
    if stiffness.size <= 600:
        values, vectors = np.linalg.eigh(stiffness.dense(scaled=True))
        lam, vec = values[-1], vectors[:, -1]
    else:
        lam, vec = _largest_eigenpair(stiffness.scaled_matvec, stiffness.size, tol)
    if lam <= 0.0:
        raise ValueError("omega_max: the stiffness has no positive eigenvalue")
    omega = math.sqrt(lam)
    # vec is the mode in mass-weighted coordinates: |vec|^2 per DOF is its share of kinetic energy.
    energy = (vec * vec).reshape(-1, 6)
    share = energy.sum(axis=1) / energy.sum()
    return FrequencyEstimate(
        omega_max=omega,
        critical_dt=critical_step(omega, damping),
        damping=damping,
        body_share=share,
        rotation_share=float(energy[:, 3:].sum() / energy.sum()),
        free_bodies=stiffness.free_bodies,
        stiffness=stiffness,
    )


def describe_mode(model: Model, state: State, estimate: FrequencyEstimate, count: int = 5) -> list[dict]:
    """The bodies that carry most of the omega_max mode, largest share first: stored index, share of the
    mode's kinetic energy, phase, clump or not, mass [kg], pebbles, and ``platen``: whether one of its
    particles is bonded to or touches a particle of a kinematic body."""
    phase = model.particle_phase.numpy()
    start = model.body_particle_start.numpy()
    pebbles = model.body_particle_count.numpy()
    flags = model.body_flags.numpy()
    mass = model.body_mass.numpy()
    body = model.particle_body.numpy()
    kinematic = (flags & _KINEMATIC) != 0
    near_platen = np.zeros(model.body_count, dtype=bool)
    touching = _touching_pairs(state, state.particle_x.numpy(), model.particle_radius.numpy(), body)
    for a, b in ((touching[:, 0], touching[:, 1]), (touching[:, 1], touching[:, 0])):
        near_platen[body[a][kinematic[body[b]]]] = True
    if model.bonds is not None and model.bonds.count:
        bi, bj = body[model.bonds.i.numpy()], body[model.bonds.j.numpy()]
        glued = (flags[bi] & _KINEMATIC) != (flags[bj] & _KINEMATIC)
        near_platen[bi[glued]] = True
        near_platen[bj[glued]] = True
    rows = []
    for k in np.argsort(-estimate.body_share)[:count]:
        b = int(estimate.free_bodies[k])
        rows.append(
            {
                "body": b,
                "share": float(estimate.body_share[k]),
                "phase": Phase(int(phase[start[b]])).name,
                "clump": bool(flags[b] & _CLUMP),
                "mass_kg": float(mass[b]),
                "pebbles": int(pebbles[b]),
                "platen": bool(near_platen[b]),
            }
        )
    return rows
