"""Coarse-aggregate clump templates: random convex polyhedra filled with overlapping pebbles.

A template is a rigid clump of overlapping spheres ("pebbles") whose union approximates a random
convex polyhedron of given size L x W x H (docs/spec.md §1 and Table 1). This module

* generates the polyhedron (:func:`random_convex_polyhedron`),
* fills it with pebbles (:func:`fill_with_pebbles`: diameter >= 1.8 mm, pairwise overlap
  ``r_i + r_j - d <= 0.675 mm``, every pebble inside the polyhedron, one connected clump),
* builds the paper's four types A-D (:func:`make_template`, :data:`TABLE1`), caches them in HDF5
  (:func:`load_or_make_template`), accepts user pebble lists (:func:`template_from_pebbles`), and
* computes shape measures (:meth:`AggregateTemplate.shape_measures`; definitions in docs/specimen.md).

Only numpy (and h5py for the cache) is used. Units are SI: lengths in m.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass, field

import numpy as np

from ..massprops import union_mass_properties
from ..validation import ValidationError, require_range

__all__ = [
    "TABLE1",
    "AggregateTemplate",
    "ConvexPolyhedron",
    "ellipsoid_surface_area",
    "fill_with_pebbles",
    "load_or_make_template",
    "make_template",
    "random_convex_polyhedron",
    "template_from_pebbles",
    "union_surface_area",
]

#: Bumped whenever the generator changes in a way that changes its output; stored in the cache file,
#: and a cached file with another version is regenerated.
GENERATOR_VERSION = 1

#: Paper's Table 1 (docs/spec.md §7): size L x W x H [m], pebble count, coefficient of irregularity
#: [-], angularity [-], surface texture depth [m].
TABLE1: dict[str, dict] = {
    "A": dict(
        size=(15.27e-3, 14.00e-3, 12.73e-3),
        pebbles=106,
        irregularity=1.832,
        angularity=1.527,
        texture_depth=0.379e-3,
    ),
    "B": dict(
        size=(13.09e-3, 12.00e-3, 10.91e-3),
        pebbles=72,
        irregularity=1.910,
        angularity=1.548,
        texture_depth=0.403e-3,
    ),
    "C": dict(
        size=(10.91e-3, 10.00e-3, 9.09e-3),
        pebbles=39,
        irregularity=1.698,
        angularity=1.550,
        texture_depth=0.461e-3,
    ),
    "D": dict(
        size=(8.73e-3, 8.00e-3, 7.27e-3),
        pebbles=20,
        irregularity=1.613,
        angularity=1.530,
        texture_depth=0.396e-3,
    ),
}

#: Default pebble limits of the paper (docs/spec.md §7) [m].
MIN_DIAMETER = 1.8e-3
MAX_OVERLAP = 0.675e-3
#: Default number of faces of a generated polyhedron (one random tangent plane of the ellipsoid each).
DEFAULT_FACES = 20


# -- convex polyhedron ---------------------------------------------------------------------------------
@dataclass
class ConvexPolyhedron:
    """A bounded convex polyhedron ``{x : normals @ x <= offsets}``.

    Attributes:
        vertices: (k, 3) vertices [m].
        normals: (f, 3) outward unit face normals [-].
        offsets: (f,) plane offsets [m]: face f is ``normals[f] @ x == offsets[f]``.
    """

    vertices: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    @property
    def scale(self) -> float:
        return float(np.max(np.ptp(self.vertices, axis=0)))

    @property
    def extents(self) -> np.ndarray:
        """(3,) extents along x, y, z [m]."""
        return np.ptp(self.vertices, axis=0)

    def face_distance(self, points) -> np.ndarray:
        """Distance from each point to the nearest face plane, positive inside [m] (shape (m,))."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        return np.min(self.offsets[None, :] - p @ self.normals.T, axis=1)

    def contains(self, points, tol: float = 0.0) -> np.ndarray:
        return self.face_distance(points) >= -tol

    def faces(self) -> list[np.ndarray]:
        """Vertex indices of each face, ordered counter-clockwise seen from outside."""
        tol = 1e-9 * self.scale
        loops = []
        for n, h in zip(self.normals, self.offsets, strict=True):
            idx = np.flatnonzero(np.abs(self.vertices @ n - h) <= tol)
            if len(idx) < 3:
                continue
            v = self.vertices[idx]
            c = v.mean(axis=0)
            e1 = v[0] - c
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(n, e1)
            ang = np.arctan2((v - c) @ e2, (v - c) @ e1)
            loops.append(idx[np.argsort(ang)])
        return loops

    def triangles(self) -> np.ndarray:
        """(t, 3, 3) triangles of a fan triangulation of every face [m]."""
        tris = []
        for loop in self.faces():
            v = self.vertices[loop]
            for i in range(1, len(loop) - 1):
                tris.append((v[0], v[i], v[i + 1]))
        return np.asarray(tris, dtype=np.float64)

    def surface_area(self) -> float:
        t = self.triangles()
        return float(0.5 * np.sum(np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)))

    def _tets(self) -> tuple[np.ndarray, np.ndarray]:
        """Signed volumes and centroids of the tetrahedra (vertex mean, triangle)."""
        t = self.triangles()
        o = self.vertices.mean(axis=0)
        a, b, c = t[:, 0] - o, t[:, 1] - o, t[:, 2] - o
        vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        cen = o + (a + b + c) / 4.0
        return vol, cen

    def volume(self) -> float:
        return float(np.sum(self._tets()[0]))

    def centroid(self) -> np.ndarray:
        vol, cen = self._tets()
        return (vol[:, None] * cen).sum(axis=0) / vol.sum()

    def translated(self, shift) -> ConvexPolyhedron:
        s = np.asarray(shift, dtype=np.float64)
        return ConvexPolyhedron(self.vertices + s, self.normals.copy(), self.offsets + self.normals @ s)

    def sample_interior(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniformly distributed inside (rejection sampling in the bounding box)."""
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        out, have = [], 0
        while have < n:
            p = lo + (hi - lo) * rng.random((2 * (n - have) + 64, 3))
            p = p[self.contains(p)]
            out.append(p)
            have += len(p)
        return np.concatenate(out)[:n]

    def sample_surface(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniformly distributed (by area) on the surface."""
        t = self.triangles()
        area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
        k = rng.choice(len(t), size=n, p=area / area.sum())
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1.0
        u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
        a = t[k, 0]
        return a + u[:, None] * (t[k, 1] - a) + v[:, None] * (t[k, 2] - a)

    @classmethod
    def from_planes(cls, normals, offsets) -> ConvexPolyhedron:
        """The polyhedron ``{x : normals @ x <= offsets}``; raises ``ValueError`` if it is unbounded."""
        nrm = np.asarray(normals, dtype=np.float64)
        nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
        off = np.asarray(offsets, dtype=np.float64) / np.linalg.norm(normals, axis=1)
        if not _planes_bounded(nrm):
            raise ValueError("the half-spaces do not bound a finite polyhedron")
        scale = float(np.max(np.abs(off)))
        tri = np.array(list(itertools.combinations(range(len(nrm)), 3)))
        A = nrm[tri]  # (t, 3, 3)
        b = off[tri]
        det = np.linalg.det(A)
        ok = np.abs(det) > 1e-12
        x = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
        x = x[np.all(x @ nrm.T <= off + 1e-9 * scale, axis=1)]
        # Merge vertices where more than three planes meet (coincident solutions).
        verts: list[np.ndarray] = []
        for p in x:
            if not any(np.linalg.norm(p - q) <= 1e-9 * scale for q in verts):
                verts.append(p)
        vert = np.asarray(verts)
        # Keep only planes that carry a face (>= 3 vertices on them).
        on = np.abs(vert @ nrm.T - off) <= 1e-9 * scale
        keep = on.sum(axis=0) >= 3
        return cls(vert, nrm[keep], off[keep])


def _planes_bounded(normals: np.ndarray) -> bool:
    """Whether ``{x : normals @ x <= h}`` is bounded: no direction ``d != 0`` with ``normals @ d <= 0``.

    The recession cone ``{d : N d <= 0}`` is {0} iff none of its candidate extreme rays (each along the
    intersection line of two planes, ``±n_i x n_j``) lies in it.
    """
    n = normals
    i, j = np.triu_indices(len(n), 1)
    d = np.cross(n[i], n[j])
    nd = np.linalg.norm(d, axis=1)
    d = d[nd > 1e-12] / nd[nd > 1e-12, None]
    d = np.concatenate([d, -d])
    return not np.any(np.all(d @ n.T <= 1e-12, axis=1))


def random_convex_polyhedron(
    L: float, W: float, H: float, rng: np.random.Generator | int | None = None, faces: int = DEFAULT_FACES
) -> ConvexPolyhedron:
    """A random convex polyhedron whose extents along x, y, z are exactly L, W, H [m].

    ``faces`` planes tangent to the ellipsoid with semi-axes L/2, W/2, H/2 (outward normals uniform on the
    unit sphere) are intersected; the polytope is then scaled along x, y, z so that its extents are exactly
    L x W x H, and centred on its own centroid. The axes x, y, z are the ellipsoid's principal axes.
    """
    for name, v in (("L", L), ("W", W), ("H", H)):
        require_range(name, v, 0.0, None, low_inclusive=False)
    require_range("faces", faces, 4, None)
    faces = int(faces)
    rng = np.random.default_rng(rng)
    semi = 0.5 * np.array([L, W, H], dtype=np.float64)
    for _ in range(1000):
        n = rng.normal(size=(faces, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        if not _planes_bounded(n):
            continue
        h = np.sqrt(((semi * n) ** 2).sum(axis=1))  # support function of the ellipsoid
        poly = ConvexPolyhedron.from_planes(n, h)
        s = np.array([L, W, H]) / poly.extents
        nn = poly.normals / s  # plane n.x <= h becomes (n / s).x' <= h under x' = s x
        norm = np.linalg.norm(nn, axis=1)
        poly = ConvexPolyhedron(poly.vertices * s, nn / norm[:, None], poly.offsets / norm)
        return poly.translated(-poly.centroid())
    raise RuntimeError("could not draw a bounded polyhedron")  # pragma: no cover


# -- pebble filling ------------------------------------------------------------------------------------
def _greedy(pts, face, count, rmin, rmax, max_overlap):
    """Greedy maximal-ball fill with radii in [rmin, rmax]; returns (centers, radii) of <= count pebbles."""
    allow = np.minimum(face, rmax)  # largest admissible radius of each candidate
    gap = np.full(len(pts), np.inf)  # distance from each candidate to the nearest kept pebble surface
    tie = 1e-3 * face  # among equal radii prefer candidates nearer the surface
    centers, radii = [], []
    for k in range(count):
        valid = allow >= rmin
        if k:
            valid &= allow > gap
        if not np.any(valid):
            break
        i = int(np.argmax(np.where(valid, allow - tie, -np.inf)))
        c, r = pts[i].copy(), float(allow[i])
        centers.append(c)
        radii.append(r)
        d = np.linalg.norm(pts - c, axis=1)
        allow = np.minimum(allow, d - r + max_overlap)
        gap = np.minimum(gap, d - r)
    return np.asarray(centers).reshape(-1, 3), np.asarray(radii)


def fill_with_pebbles(
    polyhedron: ConvexPolyhedron,
    count: int,
    min_diameter: float = MIN_DIAMETER,
    max_overlap: float = MAX_OVERLAP,
    rng: np.random.Generator | int | None = None,
    max_diameter: float | None = None,
    candidates: int = 20000,
) -> tuple[np.ndarray, np.ndarray]:
    """Place exactly ``count`` pebbles inside ``polyhedron`` so their union approximates it.

    Greedy maximal-ball filling over ``candidates`` random interior points: each step keeps the candidate
    with the largest admissible radius (ties: the one nearest the surface), where a radius is admissible if
    the sphere lies inside the polyhedron (radius <= distance to the nearest face), overlaps every kept
    pebble by at most ``max_overlap`` (``r_i + r_j - d <= max_overlap``), lies in
    [``min_diameter / 2``, ``max_diameter / 2``], and (after the first) overlaps at least one kept pebble,
    so the clump is connected. With ``max_diameter=None`` the largest cap for which ``count`` pebbles
    still fit is found by bisection (uncapped, the first balls take the space and far fewer than Table 1's
    counts fit). Returns ``(centers (count, 3), radii (count,))`` in the polyhedron's frame [m]; raises
    ``RuntimeError`` if ``count`` pebbles do not fit.
    """
    require_range("count", count, 1, None)
    require_range("min_diameter", min_diameter, 0.0, None, low_inclusive=False)
    require_range("max_overlap", max_overlap, 0.0, None, low_inclusive=False)
    require_range("candidates", candidates, 1, None)
    rng = np.random.default_rng(rng)
    count = int(count)
    pts = polyhedron.sample_interior(int(candidates), rng)
    face = polyhedron.face_distance(pts)
    rmin = 0.5 * float(min_diameter)

    def fits(rmax):
        c, r = _greedy(pts, face, count, rmin, rmax, max_overlap)
        return (c, r) if len(r) == count else None

    if max_diameter is not None:
        require_range("max_diameter", max_diameter, min_diameter, None)
        best = fits(0.5 * float(max_diameter))
    else:
        lo, hi = rmin, float(face.max())
        best = fits(hi)
        if best is None:
            best = fits(lo)
            if best is not None:
                for _ in range(14):
                    mid = 0.5 * (lo + hi)
                    got = fits(mid)
                    if got is None:
                        hi = mid
                    else:
                        lo, best = mid, got
    if best is None:
        raise RuntimeError(
            f"count = {count} pebbles (diameter >= {min_diameter!r} m, overlap <= {max_overlap!r} m) do not "
            "fit in the polyhedron"
        )
    return best


def _connected(centers: np.ndarray, radii: np.ndarray) -> bool:
    """Whether the pebbles form one connected body (graph of touching pairs, d <= r_i + r_j)."""
    n = len(radii)
    d = np.linalg.norm(centers[:, None] - centers[None], axis=-1)
    adj = d <= radii[:, None] + radii[None]
    seen = np.zeros(n, dtype=bool)
    seen[0] = True
    frontier = seen.copy()
    while frontier.any():
        new = adj[frontier].any(axis=0) & ~seen
        seen |= new
        frontier = new
    return bool(seen.all())


# -- shape measures ------------------------------------------------------------------------------------
def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


def union_surface_area(centers, radii, points_per_sphere: int = 4000) -> float:
    """Area of the boundary of a union of spheres [m^2] (exposed fraction of each sphere, quasi-MC)."""
    c = np.asarray(centers, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    u = _fibonacci_sphere(int(points_per_sphere))
    area = 0.0
    for i in range(len(r)):
        d = np.linalg.norm(c - c[i], axis=1)
        nb = np.flatnonzero((d < r + r[i]) & (np.arange(len(r)) != i))
        p = c[i] + r[i] * u
        if len(nb):
            hidden = np.any(np.linalg.norm(p[:, None] - c[nb][None], axis=-1) < r[nb][None], axis=1)
            frac = 1.0 - hidden.mean()
        else:
            frac = 1.0
        area += frac * 4.0 * math.pi * r[i] ** 2
    return float(area)


def ellipsoid_surface_area(a: float, b: float, c: float, n: int = 400) -> float:
    """Surface area of the ellipsoid with semi-axes a, b, c [m^2] (midpoint quadrature, error ~1e-6)."""
    th = (np.arange(n) + 0.5) * math.pi / n
    ph = (np.arange(2 * n) + 0.5) * math.pi / n
    T, P = np.meshgrid(th, ph, indexing="ij")
    st, ct, sp, cp = np.sin(T), np.cos(T), np.sin(P), np.cos(P)
    # |dr/dtheta x dr/dphi| for r = (a st cp, b st sp, c ct)
    g = st * np.sqrt((b * c * st * cp) ** 2 + (a * c * st * sp) ** 2 + (a * b * ct) ** 2)
    return float(g.sum() * (math.pi / n) ** 2)


def _equal_volume_ellipsoid_area(volume: float, size) -> float:
    """Area of the ellipsoid of the given volume whose semi-axes are in the ratio L : W : H."""
    L, W, H = (float(x) for x in size)
    k = (volume / (4.0 / 3.0 * math.pi * L * W * H)) ** (1.0 / 3.0)
    return ellipsoid_surface_area(k * L, k * W, k * H)


def texture_depth(polyhedron: ConvexPolyhedron, centers, radii, samples: int = 20000, seed: int = 0) -> float:
    """Mean distance from the polyhedron surface to the pebble union [m] (area-uniform sampling)."""
    rng = np.random.default_rng(seed)
    p = polyhedron.sample_surface(int(samples), rng)
    c = np.asarray(centers, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    dist = np.full(len(p), np.inf)
    for i in range(len(r)):
        dist = np.minimum(dist, np.linalg.norm(p - c[i], axis=1) - r[i])
    return float(np.mean(np.maximum(dist, 0.0)))


# -- templates -----------------------------------------------------------------------------------------
@dataclass
class AggregateTemplate:
    """A coarse-aggregate clump template.

    Attributes:
        name: label (e.g. ``"A"``).
        centers: (n, 3) pebble centres [m] in the template frame (pebble-union centroid at the origin for
            generated templates).
        radii: (n,) pebble radii [m].
        polyhedron: the convex polyhedron the pebbles approximate (same frame), or ``None`` for a user
            template.
        size: (L, W, H) [m]: the polyhedron's extents along x, y, z (user templates: the pebble union's).
        seed: generator seed, or ``None`` for a user template.
    """

    name: str
    centers: np.ndarray
    radii: np.ndarray
    polyhedron: ConvexPolyhedron | None
    size: tuple[float, float, float]
    seed: int | None = None
    _measures: dict | None = field(default=None, repr=False, compare=False)
    _volume: float | None = field(default=None, repr=False, compare=False)

    @property
    def count(self) -> int:
        return int(len(self.radii))

    def union_volume(self) -> float:
        """Volume of the pebble union [m^3] (computed once: a specimen asks for it per clump)."""
        if self._volume is None:
            self._volume = float(union_mass_properties(self.centers, self.radii, 1.0).volume)
        return self._volume

    def volume_fraction(self) -> float:
        """Pebble-union volume / polyhedron volume [-] (``nan`` without a polyhedron)."""
        if self.polyhedron is None:
            return float("nan")
        return self.union_volume() / self.polyhedron.volume()

    def shape_measures(self) -> dict:
        """Shape measures (definitions in docs/specimen.md), SI units.

        Keys: ``size`` (L, W, H) [m], ``pebbles``, ``irregularity`` (pebble-union surface area / area of the
        sphere of equal volume) [-], ``angularity`` (polyhedron surface area / area of the ellipsoid of equal
        volume with axes in the ratio L : W : H) [-], ``texture_depth`` (mean distance from the polyhedron
        surface to the pebble union) [m], ``volume_fraction``, ``union_volume`` [m^3], ``union_area`` [m^2],
        ``polyhedron_volume`` [m^3], ``polyhedron_area`` [m^2]. Polyhedron-based entries are ``nan`` for a
        user template.
        """
        if self._measures is not None:
            return dict(self._measures)
        vol = self.union_volume()
        area = union_surface_area(self.centers, self.radii)
        sphere_area = (36.0 * math.pi * vol * vol) ** (1.0 / 3.0)
        L, W, H = self.size
        out = dict(
            size=tuple(float(s) for s in self.size),
            pebbles=self.count,
            irregularity=area / sphere_area,
            union_volume=vol,
            union_area=area,
        )
        if self.polyhedron is not None:
            pa = self.polyhedron.surface_area()
            pv = self.polyhedron.volume()
            out.update(
                angularity=pa / _equal_volume_ellipsoid_area(pv, self.size),
                texture_depth=texture_depth(self.polyhedron, self.centers, self.radii),
                volume_fraction=vol / pv,
                polyhedron_volume=pv,
                polyhedron_area=pa,
            )
        else:
            nan = float("nan")
            out.update(
                angularity=nan,
                texture_depth=nan,
                volume_fraction=nan,
                polyhedron_volume=nan,
                polyhedron_area=nan,
            )
        self._measures = out
        return dict(out)

    def to_builder(self, builder) -> int:
        """Register the template with a :class:`~warpdem.builder.ModelBuilder`; returns its index."""
        return builder.add_clump_template(self.centers, self.radii, name=self.name)


def _recentre(centers, radii, poly):
    com = union_mass_properties(centers, radii, 1.0).center_of_mass
    return centers - com, (poly.translated(-com) if poly is not None else None)


def make_template(
    kind: str,
    seed: int = 0,
    faces: int = DEFAULT_FACES,
    min_diameter: float = MIN_DIAMETER,
    max_overlap: float = MAX_OVERLAP,
) -> AggregateTemplate:
    """Template of Table 1 type ``kind`` ("A".."D"): its size and pebble count, reproducible by ``seed``."""
    if kind not in TABLE1:
        raise ValidationError(f"kind = {kind!r} is not a Table 1 type; allowed: {sorted(TABLE1)}")
    seed = int(seed)
    row = TABLE1[kind]
    # Separate, reproducible streams for each (kind, seed); the polyhedron is retried if it cannot hold
    # the pebbles (never happened for A-D with the defaults, but the loop keeps the function total).
    for attempt in range(20):
        rng = np.random.default_rng([seed, "ABCD".index(kind), attempt])
        poly = random_convex_polyhedron(*row["size"], rng=rng, faces=faces)
        try:
            c, r = fill_with_pebbles(poly, row["pebbles"], min_diameter, max_overlap, rng=rng)
        except RuntimeError:
            continue
        c, poly = _recentre(c, r, poly)
        return AggregateTemplate(kind, c, r, poly, tuple(float(s) for s in row["size"]), seed)
    raise RuntimeError(f"could not build template {kind!r} with seed {seed}")  # pragma: no cover


def template_from_pebbles(centers, radii, name: str = "user", recentre: bool = True) -> AggregateTemplate:
    """A user template from pebble centres (n, 3) [m] and radii (n,) [m].

    Validated: shapes, finite values, radii > 0, and the pebbles must form one connected clump. With
    ``recentre`` the pebble-union centroid is moved to the origin. ``size`` is the union's extents along x,
    y, z; there is no polyhedron, so polyhedron-based shape measures are ``nan``.
    """
    try:
        c = np.array(centers, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValidationError(f"centers = {centers!r} is not numeric; it must be (n, 3) [m]") from None
    if c.ndim != 2 or c.shape[1] != 3 or len(c) == 0:
        raise ValidationError(f"centers has shape {c.shape}; it must be (n, 3) with n >= 1 [m]")
    if not np.all(np.isfinite(c)):
        raise ValidationError("centers contain non-finite values; all must be finite [m]")
    try:
        r = np.array(radii, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValidationError(f"radii = {radii!r} is not numeric; it must be ({len(c)},) [m]") from None
    if r.shape != (len(c),):
        raise ValidationError(f"radii has shape {r.shape}; it must be ({len(c)},) to match centers [m]")
    bad = np.flatnonzero(~(np.isfinite(r) & (r > 0)))
    if len(bad):
        raise ValidationError(f"radii[{bad[0]}] = {r[bad[0]]!r} m; allowed: (0, inf)")
    if len(r) > 1 and not _connected(c, r):
        raise ValidationError(
            "centers/radii: the pebbles do not form one connected clump (each pebble must "
            "touch the rest, d <= r_i + r_j)"
        )
    if recentre:
        c, _ = _recentre(c, r, None)
    size = tuple(float(s) for s in (np.max(c + r[:, None], axis=0) - np.min(c - r[:, None], axis=0)))
    return AggregateTemplate(str(name), c, r, None, size, None)


# -- HDF5 cache ----------------------------------------------------------------------------------------
def _cache_path(cache_dir, kind, seed, faces) -> str:
    return os.path.join(os.fspath(cache_dir), f"template_{kind}_seed{int(seed)}_f{int(faces)}.h5")


def save_template(template: AggregateTemplate, path, faces: int = DEFAULT_FACES) -> None:
    import h5py

    with h5py.File(path, "w") as f:
        f.attrs["name"] = template.name
        f.attrs["seed"] = -1 if template.seed is None else int(template.seed)
        f.attrs["faces"] = int(faces)
        f.attrs["generator_version"] = GENERATOR_VERSION
        f["centers"] = template.centers
        f["radii"] = template.radii
        f["size"] = np.asarray(template.size, dtype=np.float64)
        if template.polyhedron is not None:
            f["vertices"] = template.polyhedron.vertices
            f["normals"] = template.polyhedron.normals
            f["offsets"] = template.polyhedron.offsets


def load_template(path) -> AggregateTemplate:
    import h5py

    with h5py.File(path, "r") as f:
        poly = None
        if "vertices" in f:
            poly = ConvexPolyhedron(f["vertices"][()], f["normals"][()], f["offsets"][()])
        seed = int(f.attrs["seed"])
        return AggregateTemplate(
            str(f.attrs["name"]),
            f["centers"][()],
            f["radii"][()],
            poly,
            tuple(float(s) for s in f["size"][()]),
            None if seed < 0 else seed,
        )


def load_or_make_template(
    kind: str, seed: int = 0, cache_dir=None, faces: int = DEFAULT_FACES
) -> AggregateTemplate:
    """:func:`make_template` through an HDF5 cache, one file per (kind, seed, faces) in ``cache_dir``.

    ``cache_dir`` defaults to ``$WARPDEM_CACHE`` or ``~/.cache/warpdem/templates``. A file written by a
    different generator version is regenerated.
    """
    import h5py

    if cache_dir is None:
        cache_dir = os.environ.get(
            "WARPDEM_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "warpdem", "templates")
        )
    os.makedirs(cache_dir, exist_ok=True)
    path = _cache_path(cache_dir, kind, seed, faces)
    if os.path.exists(path):
        try:
            with h5py.File(path, "r") as f:
                ok = int(f.attrs.get("generator_version", -1)) == GENERATOR_VERSION
            if ok:
                return load_template(path)
        except OSError:
            pass  # unreadable file: regenerate
    t = make_template(kind, seed, faces=faces)
    tmp = f"{path}.{os.getpid()}.tmp"
    save_template(t, tmp, faces=faces)
    os.replace(tmp, path)
    return t
