"""Coarse-aggregate clump templates: polyhedron, pebble fill, shape measures, cache, user templates."""

import math

import numpy as np
import pytest

from warpdem.specimen.templates import (
    MAX_OVERLAP,
    MIN_DIAMETER,
    TABLE1,
    ConvexPolyhedron,
    ellipsoid_surface_area,
    fill_with_pebbles,
    load_or_make_template,
    make_template,
    random_convex_polyhedron,
    template_from_pebbles,
    texture_depth,
    union_surface_area,
)
from warpdem.validation import ValidationError


@pytest.fixture(scope="module")
def templates():
    return {k: make_template(k, seed=0) for k in "ABCD"}


def _box(a, b, c):
    n = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    h = np.array([a, a, b, b, c, c]) / 2
    return ConvexPolyhedron.from_planes(n, h)


def test_polyhedron_extents_and_convexity():
    spatial = pytest.importorskip("scipy.spatial")
    for seed in range(5):
        L, W, H = 15.27e-3, 14.0e-3, 12.73e-3
        p = random_convex_polyhedron(L, W, H, rng=seed)
        np.testing.assert_allclose(p.extents, [L, W, H], rtol=1e-9)
        # Every vertex satisfies every face inequality, and is a vertex of the independent convex hull.
        assert np.all(p.vertices @ p.normals.T <= p.offsets + 1e-12)
        hull = spatial.ConvexHull(p.vertices)
        assert len(hull.vertices) == len(p.vertices)
        assert math.isclose(hull.volume, p.volume(), rel_tol=1e-9)
        assert math.isclose(hull.area, p.surface_area(), rel_tol=1e-9)
        assert np.linalg.norm(p.centroid()) < 1e-12


def test_box_polyhedron_known_values():
    p = _box(2.0, 3.0, 4.0)
    assert len(p.vertices) == 8 and len(p.faces()) == 6
    assert math.isclose(p.volume(), 24.0, rel_tol=1e-12)
    assert math.isclose(p.surface_area(), 2 * (6 + 8 + 12), rel_tol=1e-12)


@pytest.mark.parametrize("kind", "ABCD")
def test_pebbles_of_table1_templates(templates, kind):
    t = templates[kind]
    row = TABLE1[kind]
    assert t.count == row["pebbles"]
    np.testing.assert_allclose(t.size, row["size"], rtol=1e-12)
    np.testing.assert_allclose(t.polyhedron.extents, row["size"], rtol=1e-9)
    # Spheres lie inside the polyhedron (allowance: 1e-12 m, i.e. none beyond round-off).
    assert np.all(t.polyhedron.face_distance(t.centers) >= t.radii - 1e-12)
    assert np.all(2 * t.radii >= MIN_DIAMETER - 1e-15)
    d = np.linalg.norm(t.centers[:, None] - t.centers[None], axis=-1)
    ov = t.radii[:, None] + t.radii[None] - d
    np.fill_diagonal(ov, -np.inf)
    assert ov.max() <= MAX_OVERLAP + 1e-12
    # Connected: graph of overlapping pairs spans all pebbles.
    adj = ov > 0
    seen = {0}
    stack = [0]
    while stack:
        i = stack.pop()
        for j in np.flatnonzero(adj[i]):
            if j not in seen:
                seen.add(int(j))
                stack.append(int(j))
    assert len(seen) == t.count
    # Builder accepts it (its own connectivity check).
    from warpdem.builder import ModelBuilder

    assert t.to_builder(ModelBuilder()) == 0
    assert t.volume_fraction() > 0.6


def test_reproducible_by_seed():
    a, b, c = make_template("D", 3), make_template("D", 3), make_template("D", 4)
    np.testing.assert_array_equal(a.centers, b.centers)
    np.testing.assert_array_equal(a.radii, b.radii)
    np.testing.assert_array_equal(a.polyhedron.vertices, b.polyhedron.vertices)
    assert a.centers.shape == c.centers.shape
    assert not np.array_equal(a.centers, c.centers)


def test_cache_round_trip(tmp_path):
    t = load_or_make_template("D", 1, cache_dir=tmp_path)
    files = list(tmp_path.glob("*.h5"))
    assert len(files) == 1
    u = load_or_make_template("D", 1, cache_dir=tmp_path)  # read from the file
    for x, y in (
        (t.centers, u.centers),
        (t.radii, u.radii),
        (t.polyhedron.vertices, u.polyhedron.vertices),
        (t.polyhedron.normals, u.polyhedron.normals),
        (t.polyhedron.offsets, u.polyhedron.offsets),
    ):
        np.testing.assert_array_equal(x, y)
    assert u.size == t.size and u.seed == 1 and u.name == "D"
    v = make_template("D", 1)
    np.testing.assert_array_equal(v.centers, u.centers)


def test_user_template_validation():
    ok = template_from_pebbles([[0, 0, 0], [1.5e-3, 0, 0]], [1e-3, 1e-3], name="pair")
    assert ok.count == 2 and np.allclose(ok.centers.mean(axis=0), 0, atol=1e-15)
    np.testing.assert_allclose(ok.size, [3.5e-3, 2e-3, 2e-3])
    with pytest.raises(ValidationError, match="centers"):
        template_from_pebbles([[0, 0]], [1e-3])
    with pytest.raises(ValidationError, match="radii"):
        template_from_pebbles([[0, 0, 0]], [1e-3, 2e-3])
    with pytest.raises(ValidationError, match=r"radii\[1\]"):
        template_from_pebbles([[0, 0, 0], [1e-3, 0, 0]], [1e-3, -1e-3])
    with pytest.raises(ValidationError, match="centers"):
        template_from_pebbles([[0, 0, np.nan]], [1e-3])
    with pytest.raises(ValidationError, match="connected"):
        template_from_pebbles([[0, 0, 0], [5e-3, 0, 0]], [1e-3, 1e-3])
    with pytest.raises(ValidationError, match="kind"):
        make_template("E")
    m = ok.shape_measures()
    assert m["irregularity"] > 1 and math.isnan(m["angularity"])


def test_fill_errors():
    p = _box(3e-3, 3e-3, 3e-3)
    with pytest.raises(RuntimeError, match="count = 500"):
        fill_with_pebbles(p, 500, rng=0)
    with pytest.raises(ValidationError, match="count"):
        fill_with_pebbles(p, 0, rng=0)


@pytest.mark.parametrize("kind", "ABCD")
def test_shape_measures_finite_positive(templates, kind):
    m = templates[kind].shape_measures()
    for key in ("irregularity", "angularity", "texture_depth", "volume_fraction"):
        assert np.isfinite(m[key]) and m[key] > 0, key
    assert m["irregularity"] > 1.0 and m["angularity"] > 1.0
    assert m["texture_depth"] < 2e-3
    assert m["pebbles"] == TABLE1[kind]["pebbles"]


def test_measure_sanity_known_values():
    # Irregularity of a single sphere is 1; of two tangent-ish equal spheres, area/equal-volume-sphere area.
    one = template_from_pebbles([[0, 0, 0]], [1e-3])
    assert abs(one.shape_measures()["irregularity"] - 1.0) < 1e-3
    r, dx = 1.0, 1.0
    area = 2 * (4 * math.pi * r * r - 2 * math.pi * r * (r - dx / 2))  # two caps of height r - d/2 removed
    h = r - dx / 2
    vol = 2 * (4 / 3 * math.pi * r**3 - math.pi * h * h * (3 * r - h) / 3)
    assert math.isclose(union_surface_area([[0, 0, 0], [dx, 0, 0]], [r, r]), area, rel_tol=2e-3)
    two = template_from_pebbles([[0, 0, 0], [dx, 0, 0]], [r, r])
    assert math.isclose(
        two.shape_measures()["irregularity"], area / (36 * math.pi * vol * vol) ** (1 / 3), rel_tol=2e-3
    )
    # Ellipsoid area: sphere and prolate spheroid closed forms.
    assert math.isclose(ellipsoid_surface_area(2, 2, 2), 16 * math.pi, rel_tol=1e-5)
    a, c = 1.0, 2.0
    e = math.sqrt(1 - a * a / (c * c))
    prolate = 2 * math.pi * a * a * (1 + c / (a * e) * math.asin(e))
    assert math.isclose(ellipsoid_surface_area(a, a, c), prolate, rel_tol=1e-5)
    # Angularity of a cube: cube area / area of the equal-volume sphere = 6 / (36 pi)^(1/3).
    from warpdem.specimen.templates import AggregateTemplate

    cube = _box(2.0, 2.0, 2.0)
    t = AggregateTemplate("cube", np.zeros((1, 3)), np.array([1.0]), cube, (2.0, 2.0, 2.0), 0)
    m = t.shape_measures()
    assert math.isclose(m["angularity"], 6 / (36 * math.pi) ** (1 / 3), rel_tol=1e-4)
    # Texture depth: unit sphere inscribed in the cube [-1, 1]^3: mean over a face of sqrt(1 + x^2 + y^2) - 1.
    g = (np.arange(2000) + 0.5) / 2000 * 2 - 1
    X, Y = np.meshgrid(g, g)
    ref = float(np.mean(np.sqrt(1 + X * X + Y * Y) - 1))
    got = texture_depth(cube, np.zeros((1, 3)), np.array([1.0]), samples=200000)
    assert math.isclose(got, ref, rel_tol=5e-3)
    assert math.isclose(m["texture_depth"], ref, rel_tol=2e-2)
