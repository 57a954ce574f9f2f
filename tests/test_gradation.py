"""Locators and gradation (warpdem.specimen.gradation): containers, mixes, random sequential addition."""

import math

import numpy as np
import pytest

from warpdem.rotations import quat_to_matrix
from warpdem.specimen.gradation import (
    MIX_CA,
    MIX_CB,
    PRESET_CONTAINERS,
    PRESET_MIXES,
    Cylinder,
    Mix,
    MixComponent,
    PlacementError,
    Prism,
    locator_count,
    mean_locator_volume,
    place_locators,
    template_scale,
)
from warpdem.validation import ValidationError

RATIOS = {"A": 1.0, "B": 1.0, "C": 1.0, "D": 1.0}
SMALL = Cylinder(0.072, 0.040)  # the CA mix in a Φ72 × 40 mm slice


def _no_overlap(s, gap=0.0):
    c, r = s.centres, s.radii
    d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)
    reach = r[:, None] + r[None, :] + gap
    np.fill_diagonal(d, np.inf)
    return float(np.min(d - reach))


@pytest.fixture(scope="module")
def small_ca():
    return place_locators(SMALL, MIX_CA, RATIOS, rng=3)


def test_presets_match_table2():
    assert PRESET_CONTAINERS["CA"] == Cylinder(0.072, 0.1556)
    assert PRESET_CONTAINERS["CB"] == Cylinder(0.072, 0.1554)
    assert [c.volume_percent for c in MIX_CA.components] == [7.058, 7.058, 7.058, 7.057, 11.469]
    assert [c.volume_percent for c in MIX_CB.components] == [7.353] * 4 + [11.948]
    assert (MIX_CA.mortar_percent, MIX_CB.mortar_percent) == (60.300, 58.640)
    for mix in PRESET_MIXES.values():
        assert mix.aggregate_percent + mix.mortar_percent == pytest.approx(100.0, abs=1e-9)
        assert [c.template for c in mix.components] == ["A", "B", "C", "D", "sphere"]
        assert [c.kind for c in mix.components] == ["clump"] * 4 + ["sphere"]
        # pytest 9's approx takes flat sequences only: compare the sizes as one array (mm).
        sizes_mm = np.array([(c.d_min, c.d_max) for c in mix.components]) * 1e3
        np.testing.assert_allclose(sizes_mm, [(14, 16), (12, 14), (10, 12), (8, 10), (4.75, 8)], rtol=1e-12)


def test_no_overlap_and_inside(small_ca):
    s = small_ca
    assert s.complete and len(s) == s.target_counts.sum() > 50
    assert _no_overlap(s) >= -1e-15
    assert np.all(SMALL.contains(s.centres, s.radii))


def test_gap_and_wall_clearance_respected():
    s = place_locators(SMALL, MIX_CA, RATIOS, rng=5, gap=2e-4, wall_clearance=5e-4)
    assert _no_overlap(s, gap=2e-4) >= -1e-15
    assert np.all(SMALL.contains(s.centres, s.radii, clearance=5e-4))


def test_counts_follow_the_formula(small_ca):
    s = small_ca
    vol = SMALL.volume
    for i, c in enumerate(MIX_CA.components):
        x = c.volume_percent / 100 * vol / (s.ratios[i] * mean_locator_volume(c.d_min, c.d_max))
        assert s.target_counts[i] == math.floor(x + 0.5) == locator_count(c, vol, s.ratios[i])
        assert s.placed_counts[i] == np.count_nonzero(s.component == i) == s.target_counts[i]
    # mean volume: (pi/6) E[d^3] for d uniform
    d = np.linspace(0.014, 0.016, 200001)
    assert mean_locator_volume(0.014, 0.016) == pytest.approx(np.mean(math.pi / 6 * d**3), rel=1e-8)
    # a ratio of 2 halves the count (before rounding)
    c = MIX_CA.components[0]
    assert locator_count(c, 1.0, 2.0) == math.floor(
        c.volume_percent / 100 / (2 * mean_locator_volume(c.d_min, c.d_max)) + 0.5
    )


def test_diameters_in_range_and_roughly_uniform(small_ca):
    s = small_ca
    for i, c in enumerate(MIX_CA.components):
        d = s.diameters[s.component == i]
        assert np.all((d >= c.d_min) & (d <= c.d_max))
    # stratified draw: the fine component's diameters fill every tenth of its range about equally
    c = MIX_CA.components[4]
    u = (s.diameters[s.component == 4] - c.d_min) / (c.d_max - c.d_min)
    hist = np.histogram(u, bins=10, range=(0, 1))[0]
    assert hist.max() - hist.min() <= 2
    # independent draws are available too, and also stay in range
    t = place_locators(SMALL, MIX_CA, RATIOS, rng=3, stratified=False)
    for i, c in enumerate(MIX_CA.components):
        d = t.diameters[t.component == i]
        assert np.all((d >= c.d_min) & (d <= c.d_max))


def test_largest_first_ordering(small_ca):
    s = small_ca
    dmax = np.array([MIX_CA.components[i].d_max for i in s.component])
    assert np.all(np.diff(dmax) <= 0)
    assert s.order == [0, 1, 2, 3, 4]
    for i in range(5):  # within a component, largest diameters first
        assert np.all(np.diff(s.diameters[s.component == i]) <= 0)
    # ordering is by size, not by position in the mix
    rev = Mix(tuple(reversed(MIX_CA.components)), MIX_CA.mortar_percent)
    t = place_locators(SMALL, rev, RATIOS, rng=3)
    assert t.order == [4, 3, 2, 1, 0]
    dmax = np.array([rev.components[i].d_max for i in t.component])
    assert np.all(np.diff(dmax) <= 0)


def test_reproducible_by_seed(small_ca):
    a = place_locators(SMALL, MIX_CA, RATIOS, rng=3)
    b = place_locators(SMALL, MIX_CA, RATIOS, rng=np.random.default_rng(3))
    for s in (a, b):
        np.testing.assert_array_equal(s.centres, small_ca.centres)
        np.testing.assert_array_equal(s.diameters, small_ca.diameters)
        np.testing.assert_array_equal(s.quaternions, small_ca.quaternions)
        np.testing.assert_array_equal(s.component, small_ca.component)
    c = place_locators(SMALL, MIX_CA, RATIOS, rng=4)
    assert not np.array_equal(c.centres[:5], small_ca.centres[:5])


def test_random_rotations_uniform():
    s = place_locators(Cylinder(0.072, 0.3), MIX_CA, RATIOS, rng=11)
    q = s.quaternions
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    m = quat_to_matrix(q)
    # E[R] = 0 for the Haar measure; each entry has variance 1/3, so the mean of n has sd 1/sqrt(3n)
    tol = 5.0 / math.sqrt(3 * len(q))
    assert np.abs(m.mean(axis=0)).max() < tol
    # the rotation angle has density (1 - cos θ)/π on [0, π]: E[cos θ] = -1/2 ⇔ E[trace R] = 0
    assert abs(np.trace(m, axis1=1, axis2=2).mean()) < 3 * tol


def test_ratio_changes_counts_and_achieved_fraction_uses_it():
    ratios = {"A": 1.3, "B": 1.2, "C": 1.1, "D": 1.05, "sphere": 1.0}
    s = place_locators(SMALL, MIX_CA, ratios, rng=2)
    base = place_locators(SMALL, MIX_CA, RATIOS, rng=2)
    assert s.target_counts[0] < base.target_counts[0]
    np.testing.assert_allclose(s.ratios, [1.3, 1.2, 1.1, 1.05, 1.0])
    vol = np.array([np.sum(math.pi / 6 * s.diameters[s.component == i] ** 3) for i in range(5)])
    np.testing.assert_allclose(s.achieved_percent, 100 * vol * s.ratios / SMALL.volume)
    # a "clump" key covers every clump template
    t = place_locators(SMALL, MIX_CA, {"clump": 1.3}, rng=2)
    np.testing.assert_allclose(t.ratios, [1.3] * 4 + [1.0])


def test_full_ca_cylinder_within_half_a_point():
    s = place_locators(PRESET_CONTAINERS["CA"], MIX_CA, RATIOS, rng=1)
    assert s.complete
    assert np.all(np.abs(s.achieved_percent - s.target_percent) <= 0.5), s.summary()
    assert _no_overlap(s) >= -1e-15
    assert np.all(PRESET_CONTAINERS["CA"].contains(s.centres, s.radii))


def test_prism_cube_quick():
    cube = Prism(0.15, 0.15, 0.15)
    assert cube.volume == pytest.approx(0.15**3)
    mix = Mix(
        (
            MixComponent("coarse", 0.014, 0.016, 10.0, "clump", "A"),
            MixComponent("fine", 0.00475, 0.008, 5.0, "sphere"),
        ),
        85.0,
    )
    s = place_locators(cube, mix, {"A": 1.0}, rng=0)
    assert s.complete and len(s) == s.target_counts.sum()
    assert np.all(cube.contains(s.centres, s.radii))
    assert _no_overlap(s) >= -1e-15
    assert np.all(np.abs(s.achieved_percent - s.target_percent) <= 0.5)
    lo, hi = cube.bounds()
    np.testing.assert_allclose(lo, [-0.075, -0.075, 0.0])
    np.testing.assert_allclose(hi, [0.075, 0.075, 0.15])


def test_containers_contains_and_random_points():
    rng = np.random.default_rng(0)
    cyl = Cylinder(0.072, 0.1)
    p = cyl.random_points(5000, rng, margin=0.01)
    assert np.all(cyl.contains(p, 0.01))
    assert np.hypot(p[:, 0], p[:, 1]).max() > 0.025  # fills the shrunk disc
    # uniform in area: half the points inside radius r_in / sqrt(2)
    frac = np.mean(np.hypot(p[:, 0], p[:, 1]) < 0.026 / math.sqrt(2))
    assert abs(frac - 0.5) < 0.03
    assert cyl.contains([[0.0, 0.0, 0.05]], 0.036).all()
    assert not cyl.contains([[0.0, 0.0, 0.05]], 0.0361).any()
    assert not cyl.contains([[0.0, 0.0, 0.05]], 0.03, clearance=0.007).any()
    assert cyl.volume == pytest.approx(math.pi * 0.036**2 * 0.1)
    box = Prism(0.4, 0.1, 0.1)
    q = box.random_points(2000, rng, margin=0.02)
    assert np.all(box.contains(q, 0.02))
    assert not box.contains([[0.19, 0.0, 0.05]], 0.011).any()
    with pytest.raises(ValidationError, match="margin"):
        cyl.random_points(3, rng, margin=0.04)


def test_bad_inputs_name_the_parameter():
    cases = [
        (lambda: Cylinder(-0.07, 0.1), "Cylinder.diameter"),
        (lambda: Cylinder(0.07, 0.0), "Cylinder.height"),
        (lambda: Prism(0.1, float("nan"), 0.1), "Prism.width"),
        (lambda: MixComponent("x", 0.01, 0.008, 5.0, "clump", "A"), "d_max"),
        (lambda: MixComponent("x", 0.0, 0.008, 5.0, "clump", "A"), "d_min"),
        (lambda: MixComponent("x", 0.008, 0.01, 120.0, "clump", "A"), "volume_percent"),
        (lambda: MixComponent("x", 0.008, 0.01, 5.0, "cube", "A"), "kind"),
        (lambda: MixComponent("x", 0.008, 0.01, 5.0, "clump"), "template"),
        (lambda: Mix((), 50.0), "Mix.components"),
        (lambda: Mix(MIX_CA.components, -1.0), "mortar_percent"),
        (lambda: Mix(MIX_CA.components, 61.0), "sum of volume_percent"),
        (lambda: place_locators(SMALL, MIX_CA, {"A": 1.0}), "template_volume_ratio"),
        (lambda: place_locators(SMALL, MIX_CA, {"clump": 0.0}), "template_volume_ratio"),
        (lambda: place_locators(SMALL, MIX_CA, RATIOS, max_attempts=0), "max_attempts"),
        (lambda: place_locators(SMALL, MIX_CA, RATIOS, gap=-1.0), "gap"),
        (lambda: place_locators(SMALL, MIX_CA, RATIOS, wall_clearance=-1.0), "wall_clearance"),
        (lambda: place_locators(Cylinder(0.01, 0.1), MIX_CA, RATIOS), "d_max"),
        (lambda: place_locators("cyl", MIX_CA, RATIOS), "container"),
        (lambda: template_scale(0.0, 0.015), "template_W"),
    ]
    for make, name in cases:
        with pytest.raises(ValidationError, match=name):
            make()
    with pytest.raises(ValidationError, match=r"allowed: \[0.0, 100.0\]"):
        MixComponent("x", 0.008, 0.01, 120.0, "clump", "A")


def test_overfull_mix_raises_or_returns_partial():
    dense = Mix((MixComponent("dense", 0.008, 0.010, 60.0, "sphere"),), 0.0)
    with pytest.raises(PlacementError, match=r"'dense'.*reached"):
        place_locators(SMALL, dense, None, rng=0, max_attempts=2000)
    s = place_locators(SMALL, dense, None, rng=0, max_attempts=2000, allow_incomplete=True)
    assert not s.complete and s.failed_component == 0
    assert 0 < s.placed_counts[0] < s.target_counts[0]
    assert s.achieved_percent[0] < 60.0
    assert _no_overlap(s) >= -1e-15


def test_template_scale():
    assert template_scale(14.0e-3, 15.0e-3) == pytest.approx(15 / 14)
    np.testing.assert_allclose(template_scale(8e-3, np.array([8e-3, 10e-3])), [1.0, 1.25])
