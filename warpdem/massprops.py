"""Mass properties of a rigid clump: the *union* of overlapping spheres ("pebbles").

A clump's pebbles overlap, so summing the pebbles' own masses and inertias counts the overlaps twice
and overestimates mass and inertia, often by tens of percent. :func:`union_mass_properties` integrates
over the union instead, so every point of the body is counted once.

Units are SI throughout: lengths in m, density in kg/m^3, volume in m^3, mass in kg, inertia in
kg m^2. Nothing in the method depends on the unit system, so any consistent set works as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_RESOLUTION", "MassProperties", "union_mass_properties"]

#: Default number of integration slabs per smallest pebble radius [-]. The error falls as
#: ``resolution**-2``; at 48 the mass and principal moments are within ~1.5e-4 of the exact values
#: (well under the 0.5 % target) and a 100-pebble clump takes well under 0.1 s.
DEFAULT_RESOLUTION = 48.0

_TWO_PI = 2.0 * math.pi
#: Upper bound on the (pair, slab) entries handled at once: it bounds the temporary memory (a few
#: hundred bytes per entry) to a few hundred MB whatever the clump.
_BLOCK_ENTRIES = 1 << 21


@dataclass(frozen=True)
class MassProperties:
    """Mass properties of a rigid body (read-only arrays).

    Attributes:
        volume: union volume [m^3] (overlaps counted once).
        mass: ``density * volume`` [kg].
        center_of_mass: (3,) centre of mass [m], in the frame of the input centres.
        inertia: (3, 3) inertia tensor [kg m^2] about the centre of mass, along the input axes.
        principal_moments: (3,) principal moments of inertia [kg m^2], ascending.
        principal_axes: (3, 3) principal axes [-] as unit *columns* in the input frame, in the order of
            ``principal_moments``; right-handed (determinant +1), so it is the rotation taking body
            (principal) coordinates to input coordinates: ``inertia == axes @ diag(moments) @ axes.T``.
    """

    volume: float
    mass: float
    center_of_mass: np.ndarray
    inertia: np.ndarray
    principal_moments: np.ndarray
    principal_axes: np.ndarray


def _validate(centers, radii, density, resolution) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Turn the inputs into float arrays, raising ``ValueError`` that names the offending parameter."""
    try:
        c = np.asarray(centers, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"centers must be a numeric array of shape (n, 3) [m]; got {centers!r}") from exc
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"centers must have shape (n, 3) [m]; got shape {c.shape}")
    n = c.shape[0]
    if n < 1:
        raise ValueError(f"centers must hold at least one pebble (n >= 1); got n = {n}")
    finite_rows = np.all(np.isfinite(c), axis=1)
    if not np.all(finite_rows):
        k = int(np.argmin(finite_rows))
        raise ValueError(f"centers must be finite [m]; got centers[{k}] = {c[k].tolist()}")

    try:
        r = np.asarray(radii, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"radii must be a numeric array of shape ({n},) [m]; got {radii!r}") from exc
    if r.shape != (n,):
        raise ValueError(f"radii must have shape ({n},) to match centers [m]; got shape {r.shape}")
    ok = np.isfinite(r) & (r > 0.0)
    if not np.all(ok):
        k = int(np.argmin(ok))
        raise ValueError(f"radii must be finite and > 0 [m]; got radii[{k}] = {r[k]!r}")

    try:
        rho = float(density)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"density must be a finite number > 0 [kg/m^3]; got {density!r}") from exc
    if not (math.isfinite(rho) and rho > 0.0):
        raise ValueError(f"density must be finite and > 0 [kg/m^3]; got {density!r}")

    if resolution is None:
        res = DEFAULT_RESOLUTION
    else:
        try:
            res = float(resolution)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"resolution must be a finite number >= 1, or None; got {resolution!r}") from exc
        if not (math.isfinite(res) and res >= 1.0):
            raise ValueError(f"resolution must be finite and >= 1, or None; got {resolution!r}")
    return c, r, rho, res


def grid_neighbour_pairs(centers: np.ndarray, cell_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs ``(i, j)`` (both orders, and i == j) of points (n, 3) [m] that lie in the same or
    adjacent cells of a uniform grid of cells of side ``cell_size`` [m]: every pair closer than
    ``cell_size`` is among them. O(n) for roughly uniform points, where an all-pairs test is O(n^2)
    (41k pebbles on the platen of a 252 mm cube)."""
    n = len(centers)
    cell = np.floor((centers - centers.min(axis=0)) / cell_size).astype(np.int64) + 1  # >= 1: room for -1
    dims = cell.max(axis=0) + 2
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    by_key = np.argsort(key, kind="stable")
    sorted_key = key[by_key]
    ii, jj = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                neighbour_key = key + (dx * dims[1] + dy) * dims[2] + dz
                first = np.searchsorted(sorted_key, neighbour_key, side="left")
                count = np.searchsorted(sorted_key, neighbour_key, side="right") - first
                # Point i pairs with the count[i] points of the neighbour cell, sorted_key[first[i]:...].
                i = np.repeat(np.arange(n), count)
                rank_in_cell = np.arange(len(i)) - np.repeat(np.cumsum(count) - count, count)
                ii.append(i)
                jj.append(by_key[np.repeat(first, count) + rank_in_cell])
    return np.concatenate(ii), np.concatenate(jj)


def _overlapping_pairs(c: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs ``(i, j)``, ``i != j``, of spheres that overlap (centre distance < r_i + r_j), sorted
    by i, then j. Only such pairs can hide part of each other's surface. Candidates from
    :func:`grid_neighbour_pairs` with cells 1 % above 2 max(r), so that an overlapping pair's cells
    differ by at most one whatever the rounding."""
    i, j = grid_neighbour_pairs(c, 2.02 * float(r.max()))
    d2 = np.sum((c[i] - c[j]) ** 2, axis=-1)
    hit = (i != j) & (d2 < (r[i] + r[j]) ** 2)
    i, j = i[hit], j[hit]
    order = np.lexsort((j, i))
    return i[order], j[order]


def _arc_antiderivatives(t: np.ndarray, a: np.ndarray, b: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Antiderivatives in ``t`` of the Green's-theorem line integrands along the circle
    ``(u, v) = (a + R cos t, b + R sin t)``.

    Green's theorem gives ``∬ g du dv = ∮ Q dv`` with ``∂Q/∂u = g``. For the plane moments
    ``g = 1, u, v, u^2, v^2, u v`` take ``Q = u, u^2/2, u v, u^3/3, u v^2, u^2 v/2``; with
    ``dv = R cos t dt`` each integrand is a trigonometric polynomial, integrated here in closed form.
    Returns shape ``(6,) + t.shape``: the antiderivatives of [area, ∬u, ∬v, ∬u², ∬v², ∬uv].
    """
    c, s = np.cos(t), np.sin(t)
    s2t = 2.0 * s * c  # sin 2t
    s4t = 2.0 * s2t * (c * c - s * s)  # sin 4t
    # J_pq = ∫ cos^p t sin^q t dt
    j10 = s
    j20 = 0.5 * (t + s * c)
    j30 = s - s**3 / 3.0
    j40 = 0.375 * t + 0.25 * s2t + s4t / 32.0
    j11 = 0.5 * s * s
    j21 = -(c**3) / 3.0
    j31 = -0.25 * c**4
    j12 = s**3 / 3.0
    j22 = 0.125 * t - s4t / 32.0
    R2 = R * R
    # The pieces below are (a + R c)^k expanded; the shared factor R comes from dv = R cos t dt.
    p1 = a * j10 + R * j20  # ∫ (a + R c) c
    p2 = a * a * j10 + 2.0 * a * R * j20 + R2 * j30  # ∫ (a + R c)^2 c
    p2s = a * a * j11 + 2.0 * a * R * j21 + R2 * j31  # ∫ (a + R c)^2 c s
    p1s = a * j11 + R * j21  # ∫ (a + R c) c s
    p1ss = a * j12 + R * j22  # ∫ (a + R c) c s^2
    out = np.empty((6,) + np.shape(t))
    out[0] = R * p1
    out[1] = 0.5 * R * p2
    out[2] = R * (b * p1 + R * p1s)
    out[3] = R * (a**3 * j10 + 3.0 * a * a * R * j20 + 3.0 * a * R2 * j30 + R2 * R * j40) / 3.0
    out[4] = R * (b * b * p1 + 2.0 * b * R * p1s + R2 * p1ss)
    out[5] = 0.5 * R * (b * p2 + R * p2s)
    return out


def _subtract_hidden_arcs(
    mom: np.ndarray, pi_: np.ndarray, pj_: np.ndarray, lo_s: np.ndarray, m: np.ndarray, geom: tuple
) -> None:
    """Subtract from each disc's full-circle moments ``mom`` (6, n_discs) the arcs of its circle that
    the discs of other spheres hide, for the sphere pairs ``(pi_, pj_)`` (all of them for each first
    sphere present) in their ``m`` shared slabs starting at ``lo_s``. See :func:`union_mass_properties`.
    """
    c, off, s_lo, disc_a, disc_b, disc_R = geom
    pair = np.repeat(np.arange(pi_.size), m)
    local = np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)
    i, j = pi_[pair], pj_[pair]
    slab = lo_s[pair] + local
    di = off[i] + slab - s_lo[i]
    dj = off[j] + slab - s_lo[j]
    Ri, Rj = disc_R[di], disc_R[dj]
    du, dv = c[j, 1] - c[i, 1], c[j, 2] - c[i, 2]
    d = np.hypot(du, dv)
    # Disc j hides all of circle i when it contains disc i (d <= Rj - Ri, tangency included). Two
    # identical discs (d == 0, Rj == Ri) would each hide the other's whole boundary, so for them
    # only the one with the larger index is hidden.
    full = (d <= Rj - Ri) & ((Rj > Ri) | (j < i))
    # A wholly hidden circle has no exposed boundary at all: zero its moments and drop its other
    # intervals, which in a dense clump spares most of the sorting below.
    covered = np.zeros(mom.shape[1], dtype=bool)
    covered[di[full]] = True
    mom[:, covered] = 0.0
    # Otherwise disc j hides an arc when the circles cross (d strictly between |Ri - Rj| and Ri + Rj).
    part = ~covered[di] & (d < Ri + Rj) & (d > np.abs(Ri - Rj))
    dp, Rip, Rjp = d[part], Ri[part], Rj[part]
    half = np.arccos(np.clip((dp * dp + Rip * Rip - Rjp * Rjp) / (2.0 * dp * Rip), -1.0, 1.0))
    start = np.mod(np.arctan2(dv[part], du[part]) - half, _TWO_PI)
    end = start + 2.0 * half
    wrap = end > _TWO_PI  # an arc across angle 0 is split into [start, 2 pi] and [0, end - 2 pi]
    iv_disc = np.concatenate((di[part], di[part][wrap]))
    iv_t0 = np.concatenate((start, np.zeros(int(wrap.sum()))))
    iv_t1 = np.concatenate((np.minimum(end, _TWO_PI), end[wrap] - _TWO_PI))

    if iv_disc.size:
        # Union of each circle's hidden intervals: group by disc and order by start. Interval k then
        # starts a new hidden run when it begins after the largest end so far in its disc
        # (max_{l<k} t1_l), and a run ends at the largest end reached before the next run starts.
        # That running maximum is taken per disc, exactly and in O(entries) memory, by one
        # np.maximum.accumulate over the integer keys disc * N + rank(t1): keys of a disc exceed
        # every key of the discs before it, and within a disc they order as t1 does.
        order = np.lexsort((iv_t0, iv_disc))
        iv_disc, iv_t0, iv_t1 = iv_disc[order], iv_t0[order], iv_t1[order]
        n_iv = iv_disc.size
        by_end = np.argsort(iv_t1, kind="stable")
        rank = np.empty(n_iv, dtype=np.int64)
        rank[by_end] = np.arange(n_iv)
        base = iv_disc.astype(np.int64) * n_iv
        reach = iv_t1[by_end[np.maximum.accumulate(base + rank) - base]]  # max t1 over 0..k in the disc
        prev_reach = np.r_[-np.inf, reach[:-1]]
        # A disc's first interval always starts a run.
        prev_reach[np.r_[True, iv_disc[1:] != iv_disc[:-1]]] = -np.inf
        run_first = np.flatnonzero(iv_t0 > prev_reach)
        run_last = np.r_[run_first[1:] - 1, n_iv - 1]
        disc_of_run = iv_disc[run_first]
        a_, b_, R_ = disc_a[disc_of_run], disc_b[disc_of_run], disc_R[disc_of_run]
        hidden = _arc_antiderivatives(reach[run_last], a_, b_, R_) - _arc_antiderivatives(
            iv_t0[run_first], a_, b_, R_
        )
        for q in range(6):  # exposed boundary = full circle minus its hidden runs
            mom[q] -= np.bincount(disc_of_run, weights=hidden[q], minlength=mom.shape[1])


def union_mass_properties(centers, radii, density, resolution=None) -> MassProperties:
    """Mass, centre of mass and inertia of the union of spheres, overlaps counted once.

    Args:
        centers: (n, 3) pebble centres [m], n >= 1, finite.
        radii: (n,) pebble radii [m], finite, > 0.
        density: uniform density [kg/m^3], finite, > 0.
        resolution: integration slabs per smallest radius [-], finite, >= 1; ``None`` means
            :data:`DEFAULT_RESOLUTION` (48). Cost grows linearly with it, the error falls as its
            inverse square.

    Returns:
        :class:`MassProperties`, in the frame and along the axes of ``centers``.

    Raises:
        ValueError: an input has the wrong shape or a value outside its allowed range; the message
            names the parameter, the value and the allowed range.

    Method (slabs in x, exact union-of-discs integrals in each slab):
        The clump is cut into slabs of thickness ``h = min(radii) / resolution`` along x. At a slab's
        mid-plane each sphere is a disc of radius ``sqrt(r^2 - (x - cx)^2)`` in the (y, z) plane, and
        the clump's cross-section is the union of those discs. Its area and its first and second
        moments (``∬ 1, y, z, y², z², yz``) are computed *exactly* by Green's theorem: the union's
        boundary is made of the arcs of each circle not inside any other disc, traversed
        counter-clockwise, and along a circular arc every Green integrand is a trigonometric
        polynomial with a closed-form antiderivative. The covered arcs of circle i are, for each disc
        j overlapping it, the angular interval ``phi_ij ± arccos((d² + R_i² - R_j²) / (2 d R_i))``
        (all of it when j contains i); their union is found by sorting the intervals by start and
        keeping a running maximum of the ends, and the exposed part is the full circle minus it.

        Only the integration along x is approximate: every x-integrand (a cross-section moment times
        1, x or x^2) is summed with the plain midpoint rule. The cross-section moments are continuous
        in x (they only have kinks where a sphere begins or ends, and milder ``(x - x0)^{3/2}`` points
        where discs start to overlap), so the error is O(h^2): at most ~1.5e-4 at the default
        resolution (a lone sphere, which is not special-cased; clumps do better, ~1e-5). The work is
        vectorised over (slab, overlapping sphere pair) entries, about ``2 r / h`` per pair, so a
        100-pebble clump costs well under 0.1 s; the only Python loop is over blocks of spheres that
        bound the temporary memory (a single block for ordinary clumps).

        The inertia about the centre of mass follows from the second moments by the parallel-axis
        theorem; the moments are taken about the mean of the centres to avoid cancellation. The
        principal moments and axes come from ``numpy.linalg.eigh`` (ascending); the last axis is
        flipped if needed so that the axes form a right-handed frame.
    """
    c, r, rho, res = _validate(centers, radii, density, resolution)
    n = c.shape[0]
    h = float(np.min(r)) / res

    # Work about a reference point inside the clump: second moments about a far-away origin would
    # lose digits to cancellation in the parallel-axis shift.
    ref = c.mean(axis=0)
    c = c - ref

    # --- Slabs: mid-planes x_s = x0 + (s + 1/2) h, s = 0 .. ns-1, centred on the clump's x extent.
    x_lo, x_hi = float(np.min(c[:, 0] - r)), float(np.max(c[:, 0] + r))
    ns = max(int(math.ceil((x_hi - x_lo) / h)), 1)
    x0 = 0.5 * (x_lo + x_hi) - 0.5 * ns * h
    # Slab range of each sphere: every mid-plane within [cx - r, cx + r] (at least one, since h <= r).
    s_lo = np.clip(np.ceil((c[:, 0] - r - x0) / h - 0.5), 0, ns - 1).astype(np.int64)
    s_hi = np.clip(np.floor((c[:, 0] + r - x0) / h - 0.5), 0, ns - 1).astype(np.int64)
    s_hi = np.maximum(s_hi, s_lo)

    # --- Disc table: one disc per (sphere, slab), stored sphere after sphere, so that the disc of
    # sphere k in slab s has index off[k] + s - s_lo[k].
    cnt = s_hi - s_lo + 1
    off = np.concatenate(([0], np.cumsum(cnt)[:-1]))
    disc_sphere = np.repeat(np.arange(n), cnt)
    disc_slab = s_lo[disc_sphere] + np.arange(int(cnt.sum())) - off[disc_sphere]
    disc_x = x0 + (disc_slab + 0.5) * h
    # A round-off-negative R^2 at a sphere's tip is an empty disc, which contributes nothing.
    disc_R = np.sqrt(np.maximum(r[disc_sphere] ** 2 - (disc_x - c[disc_sphere, 0]) ** 2, 0.0))
    disc_a = c[disc_sphere, 1]  # disc centre (u, v) = (y, z)
    disc_b = c[disc_sphere, 2]

    # Full-circle integrals of each disc: [A, ∬u, ∬v, ∬u², ∬v², ∬uv] for a disc of radius R at (a, b).
    R2 = disc_R**2
    area = math.pi * R2
    mom = np.stack(
        [
            area,
            area * disc_a,
            area * disc_b,
            area * (0.25 * R2 + disc_a**2),
            area * (0.25 * R2 + disc_b**2),
            area * disc_a * disc_b,
        ]
    )

    # --- Arcs hidden by other discs, for every overlapping sphere pair and every slab they share. The
    # pairs come ordered by their first sphere, and every interval hidden on a disc of sphere i comes
    # from a pair (i, j); so blocks of whole first spheres are independent and bound the memory.
    pi_, pj_ = _overlapping_pairs(c, r)
    if pi_.size:
        lo_s = np.maximum(s_lo[pi_], s_lo[pj_])
        m = np.maximum(np.minimum(s_hi[pi_], s_hi[pj_]) - lo_s + 1, 0)
        per_sphere = np.bincount(pi_, weights=m, minlength=n)
        # Cut between spheres where the cumulative entry count crosses a multiple of _BLOCK_ENTRIES.
        marks = np.arange(_BLOCK_ENTRIES, per_sphere.sum(), _BLOCK_ENTRIES)
        cuts = np.searchsorted(np.cumsum(per_sphere), marks)
        bounds = np.unique(np.concatenate(([0], cuts + 1, [n])))
        first_pair = np.searchsorted(pi_, bounds)  # pairs of spheres bounds[b] .. bounds[b+1]-1
        geom = (c, off, s_lo, disc_a, disc_b, disc_R)
        for p0, p1 in zip(first_pair[:-1], first_pair[1:], strict=True):
            if p1 > p0:
                _subtract_hidden_arcs(mom, pi_[p0:p1], pj_[p0:p1], lo_s[p0:p1], m[p0:p1], geom)

    # --- Sum the slabs: the midpoint rule for every x-integrand. (Adding a slab's own h^2/12 * A to
    # ∫x², as for a prism, makes the O(h^2) error larger, not smaller: the midpoint rule's own error
    # there, from the kinks of A where spheres begin and end, already has that sign.)
    A, Mu, Mv, Muu, Mvv, Muv = mom
    vol = h * float(np.sum(A))
    if not vol > 0.0:  # cannot happen for valid input; guards the divisions below
        raise ValueError(f"resolution = {res} gave a zero volume; use a larger resolution")
    sx = h * np.sum(disc_x * A)
    sy, sz = h * np.sum(Mu), h * np.sum(Mv)
    sxx = h * np.sum(disc_x * disc_x * A)
    syy, szz, syz = h * np.sum(Muu), h * np.sum(Mvv), h * np.sum(Muv)
    sxy, sxz = h * np.sum(disc_x * Mu), h * np.sum(disc_x * Mv)

    com_local = np.array([sx, sy, sz]) / vol
    # Second-moment (covariance) tensor about the centre of mass [m^5]: S_ij = ∫ x_i x_j dV - V c_i c_j.
    S = np.array([[sxx, sxy, sxz], [sxy, syy, syz], [sxz, syz, szz]]) - vol * np.outer(com_local, com_local)
    inertia = rho * (np.trace(S) * np.eye(3) - S)
    inertia = 0.5 * (inertia + inertia.T)  # exactly symmetric for eigh

    moments, axes = np.linalg.eigh(inertia)  # ascending eigenvalues, orthonormal eigenvector columns
    if np.linalg.det(axes) < 0.0:
        axes[:, 2] = -axes[:, 2]  # an eigenvector's sign is free; choose the one that makes a rotation

    com = com_local + ref
    for arr in (com, inertia, moments, axes):
        arr.setflags(write=False)  # the dataclass is frozen; keep its arrays from being edited in place
    return MassProperties(
        volume=vol,
        mass=rho * vol,
        center_of_mass=com,
        inertia=inertia,
        principal_moments=moments,
        principal_axes=axes,
    )
