"""MPB parameters and macro -> micro relations: the worked numbers of docs/spec.md §10, options, checks."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from warpdem.bond_params import (
    BOND_CA,
    BOND_CB,
    EXPERIMENT_CA,
    GROUP_PRESETS,
    BondModel,
    ContactClass,
    empirical_compression_curve,
    mohr_coulomb_strength,
    two_ball_closed_forms,
)
from warpdem.materials import AGGREGATE_BASALT, MORTAR_CA, MORTAR_CB
from warpdem.validation import ValidationError

R = 1.33e-3  # m: the 2.66 mm mortar sphere of docs/spec.md §10

# docs/spec.md §10, Group CA mortar-mortar bond between two 2.66 mm spheres: (key, printed value).
TABLE_10 = [
    ("kn", 7.6692e12),
    ("ks", 3.1955e12),
    ("area", 5.5572e-6),
    ("inertia", 2.4575e-12),
    ("polar", 4.9150e-12),
    ("kn_area", 4.2619e7),
    ("ks_area", 1.7758e7),
    ("kn_inertia", 18.847),
    ("ks_polar", 15.706),
    ("tensile_opening", 3.9378e-7),
    ("tensile_force", 16.783),
    ("compressive_closing", 4.0813e-6),
    ("compressive_force", 173.94),
    ("bending_rotation", 2.9608e-4),
    ("bending_moment", 5.5802e-3),
    ("twist_rotation", 2.2894e-3),
    ("twist_moment", 3.5957e-2),
    ("shear_sliding", 3.0449e-6),
    ("shear_force", 54.071),
    ("residual_force_2", 10.331),
    ("residual_force_10", 3.3486),
    ("mass_a", 2.1680e-5),
    ("moment_of_inertia_a", 1.5340e-11),
    ("contact_kn", 5.4264e7),
    ("contact_ks", 2.2610e7),
    ("chain_wave_speed", 3729.5),
]


@pytest.fixture(scope="module")
def ca_forms() -> dict:
    return two_ball_closed_forms(BOND_CA, R, R, material_a=MORTAR_CA, material_b=MORTAR_CA)


@pytest.mark.parametrize(("key", "printed"), TABLE_10, ids=[k for k, _ in TABLE_10])
def test_model_section_10_table(ca_forms, key, printed):
    # The table prints 5 significant digits: rounding is at most 5e-5 relative.
    assert ca_forms[key] == pytest.approx(printed, rel=1e-4)


def test_model_section_10_geometry_and_strengths(ca_forms):
    assert ca_forms["radius"] == pytest.approx(R, rel=1e-12)
    assert ca_forms["length"] == pytest.approx(2.66e-3, rel=1e-12)
    assert ca_forms["has_residual_state"] is True
    # The bond methods give the same numbers as the closed forms.
    g = BOND_CA.geometry(R, R)
    assert g.area == pytest.approx(5.5572e-6, rel=1e-4)
    assert g.polar == pytest.approx(2.0 * g.inertia, rel=1e-15)


def test_model_section_10_shear_strength_at_10_mpa():
    assert BOND_CA.shear_strength(10e6) == pytest.approx(16.732e6, rel=1e-4)
    tau = mohr_coulomb_strength(9.73e6, 10e6, math.tan(math.radians(35.0)))
    assert tau == pytest.approx(16.732e6, rel=1e-4)


def test_model_section_10_itz_row():
    kn, _ = BOND_CA.stiffness(R, R, ContactClass.ITZ)
    st, _, _ = BOND_CA.strengths(ContactClass.ITZ)
    assert kn == pytest.approx(3.4511e12, rel=1e-4)
    assert st == pytest.approx(1.359e6, rel=1e-4)
    assert two_ball_closed_forms(BOND_CA, R, R, ContactClass.ITZ)["has_residual_state"] is False


def test_mohr_coulomb_clipped_and_vectorised():
    tan_phi = BOND_CA.tan_friction
    sig = np.array([-1e9, -9.73e6 / tan_phi, 0.0, 10e6])
    tau = BOND_CA.shear_strength(sig)
    assert tau[0] == 0.0 and tau[1] == pytest.approx(0.0, abs=1e-6)
    assert tau[2] == pytest.approx(9.73e6, rel=1e-15)
    assert np.all(tau >= 0.0)
    per_bond = mohr_coulomb_strength(np.array([1e6, 2e6]), np.array([0.0, 0.0]), tan_phi)
    np.testing.assert_allclose(per_bond, [1e6, 2e6], rtol=1e-15)


# ---------------------------------------------------------------------- ITZ and wall factors
@pytest.mark.parametrize("bond", [BOND_CA, BOND_CB], ids=["CA", "CB"])
def test_itz_is_exactly_xi_and_lambda_times_mortar(bond):
    ra, rb = np.array([1.33e-3, 2.0e-3, 4.0e-3]), np.array([1.33e-3, 1.33e-3, 3.0e-3])
    km = bond.stiffness(ra, rb, ContactClass.MORTAR)
    ki = bond.stiffness(ra, rb, ContactClass.ITZ)
    np.testing.assert_allclose(ki.normal, bond.itz_stiffness_factor * km.normal, rtol=1e-12)
    np.testing.assert_allclose(ki.shear, bond.itz_stiffness_factor * km.shear, rtol=1e-12)
    sm, si = bond.strengths(ContactClass.MORTAR), bond.strengths(ContactClass.ITZ)
    for a, b in zip(si, sm, strict=True):
        assert a == pytest.approx(bond.itz_strength_factor * b, rel=1e-12)
    assert si.tensile == pytest.approx(0.45 * bond.tensile_strength, rel=1e-12)


def test_wall_factors_and_vectorised_classes():
    bond = dataclasses.replace(BOND_CA, wall_strength_factor=50.0, wall_stiffness_factor=7.0)
    classes = np.array([ContactClass.MORTAR, ContactClass.ITZ, ContactClass.WALL])
    kn, ks = bond.stiffness(R, R, classes)
    base_kn = bond.youngs_modulus / (2 * R)
    np.testing.assert_allclose(kn, base_kn * np.array([1.0, 0.45, 7.0]), rtol=1e-12)
    np.testing.assert_allclose(ks, kn / (2 * (1 + 0.2)), rtol=1e-12)
    st, sc, c = bond.strengths(classes)
    np.testing.assert_allclose(st, 3.02e6 * np.array([1.0, 0.45, 50.0]), rtol=1e-12)
    np.testing.assert_allclose(sc, 31.3e6 * np.array([1.0, 0.45, 50.0]), rtol=1e-12)
    np.testing.assert_allclose(c, 9.73e6 * np.array([1.0, 0.45, 50.0]), rtol=1e-12)
    # Defaults of docs/spec.md §7: 100x strength, 10x stiffness.
    assert BOND_CA.strengths(ContactClass.WALL).tensile == pytest.approx(302e6, rel=1e-12)
    assert BOND_CA.stiffness(R, R, ContactClass.WALL).normal == pytest.approx(10 * base_kn, rel=1e-12)


# ---------------------------------------------------------------------- radius options
def test_radius_rules_and_multiplier():
    ra, rb = np.array([1.0e-3, 2.0e-3]), np.array([4.0e-3, 2.0e-3])
    np.testing.assert_allclose(BOND_CA.radius(ra, rb), [2.0e-3, 2.0e-3], rtol=1e-15)
    arith = dataclasses.replace(BOND_CA, bond_radius="arithmetic")
    np.testing.assert_allclose(arith.radius(ra, rb), [2.5e-3, 2.0e-3], rtol=1e-15)
    smallest = dataclasses.replace(BOND_CA, bond_radius="min")
    np.testing.assert_allclose(smallest.radius(ra, rb), [1.0e-3, 2.0e-3], rtol=1e-15)
    scaled = dataclasses.replace(BOND_CA, bond_radius="arithmetic", radius_multiplier=0.5)
    g = scaled.geometry(ra, rb)
    np.testing.assert_allclose(g.radius, [1.25e-3, 1.0e-3], rtol=1e-15)
    np.testing.assert_allclose(g.area, math.pi * g.radius**2, rtol=1e-15)
    np.testing.assert_allclose(g.inertia, 0.25 * math.pi * g.radius**4, rtol=1e-15)
    np.testing.assert_allclose(g.polar, 2 * g.inertia, rtol=1e-15)
    np.testing.assert_allclose(g.length, ra + rb, rtol=1e-15)  # L is not scaled by the multiplier
    # The stiffness per area depends on L only, not on the radius rule.
    kn = scaled.stiffness(ra, rb).normal
    np.testing.assert_allclose(kn, BOND_CA.youngs_modulus / (ra + rb), rtol=1e-15)


def test_gap_tolerance():
    # Default tolerance 1e-8 m: rounding-level gaps bond, a 2e-8 m gap does not.
    d = np.array([2.0e-3, 2.0e-3 + 1e-9, 2.0e-3 + 2e-8, 2.0e-3 + 2e-6, 1.9e-3])
    np.testing.assert_array_equal(BOND_CA.gap_is_bonded(d, 1e-3, 1e-3), [True, True, False, False, True])
    loose = dataclasses.replace(BOND_CA, bond_gap_tolerance=1e-6)
    np.testing.assert_array_equal(loose.gap_is_bonded(d, 1e-3, 1e-3), [True, True, True, False, True])


def test_closed_forms_with_an_aggregate_ball():
    forms = two_ball_closed_forms(BOND_CA, 3e-3, R, ContactClass.ITZ, AGGREGATE_BASALT, MORTAR_CA)
    kna, knb = 4 * 73.0e9 * 3e-3, 4 * 20.4e9 * R
    ksa, ksb = 2 * 73.0e9 * 3e-3 / 1.25, 2 * 20.4e9 * R / 1.2
    assert forms["contact_kn"] == pytest.approx(kna * knb / (kna + knb), rel=1e-12)
    assert forms["contact_ks"] == pytest.approx(ksa * ksb / (ksa + ksb), rel=1e-12)
    assert forms["tensile_force"] == pytest.approx(0.45 * 3.02e6 * math.pi * 3e-3 * R, rel=1e-12)


# ---------------------------------------------------------------------- presets
def test_presets():
    assert (BOND_CB.youngs_modulus, BOND_CB.poisson_ratio) == (25.9e9, 0.2)

    def strengths(b):
        return (b.tensile_strength, b.compressive_strength, b.cohesion)

    assert strengths(BOND_CB) == (4.17e6, 52.2e6, 16.7e6)
    assert strengths(BOND_CA) == (3.02e6, 31.3e6, 9.73e6)
    assert GROUP_PRESETS["CA"] == (MORTAR_CA, AGGREGATE_BASALT, BOND_CA)
    assert GROUP_PRESETS["CB"] == (MORTAR_CB, AGGREGATE_BASALT, BOND_CB)
    for mortar, _, bond in GROUP_PRESETS.values():
        assert bond.youngs_modulus == mortar.youngs_modulus and bond.poisson_ratio == mortar.poisson_ratio
    assert BOND_CA.friction_angle_deg == 35.0 and BOND_CA.residual_shear_cap == "cohesion"
    assert BOND_CA.residual_removal_ratio == pytest.approx(720, rel=1e-3)  # docs/spec.md §4.2: ~720 delta_p
    assert (EXPERIMENT_CA.peak_stress, EXPERIMENT_CA.peak_strain) == (24.54e6, 1.54e-3)
    assert (EXPERIMENT_CA.chi, EXPERIMENT_CA.beta) == (2.0, 0.8)


# ---------------------------------------------------------------------- random variation
def _truncated_sd(a: float) -> float:
    """Standard deviation of a standard normal truncated at +-a."""
    pdf = math.exp(-0.5 * a * a) / math.sqrt(2 * math.pi)
    return math.sqrt(1.0 - 2.0 * a * pdf / math.erf(a / math.sqrt(2)))


def test_random_factors_statistics():
    n = 200_000
    s, e = BOND_CA.random_factors(n, np.random.default_rng(12345))
    assert s.shape == e.shape == (n,)
    cv_expected = 0.03 * _truncated_sd(3.0)  # 0.02960: truncation at +-3 sigma lowers the CV by 1.3 %
    se_mean = cv_expected / math.sqrt(n)  # 6.6e-5
    se_sd = cv_expected / math.sqrt(2 * n)  # 4.7e-5 (normal theory; the truncated tails make it smaller)
    for f in (s, e):
        assert abs(f.mean() - 1.0) < 4 * se_mean
        assert abs(f.std(ddof=1) - cv_expected) < 4 * se_sd
        assert np.all(np.abs(f - 1.0) <= 3.0 * 0.03 * (1 + 1e-12))
        # Resampled, not clipped: no mass piles up at the bounds.
        assert np.count_nonzero(np.abs(f - 1.0) >= 3.0 * 0.03 * (1 - 1e-9)) == 0
    # Independent: sample correlation within 4 standard errors (1/sqrt(n)) of 0.
    assert abs(np.corrcoef(s, e)[0, 1]) < 4 / math.sqrt(n)


def test_random_factors_reproducible_and_seeded():
    a = BOND_CA.random_factors(1000, np.random.default_rng(7))
    b = BOND_CA.random_factors(1000, np.random.default_rng(7))
    c = BOND_CA.random_factors(1000, np.random.default_rng(8))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])
    assert not np.array_equal(a[0], a[1])


def test_random_factors_options():
    bond = dataclasses.replace(BOND_CA, strength_cv=0.0, modulus_cv=0.1, variation_truncation=1.0)
    s, e = bond.random_factors(10_000, np.random.default_rng(1))
    np.testing.assert_array_equal(s, np.ones(10_000))
    assert np.all(np.abs(e - 1.0) <= 0.1 * (1 + 1e-12))
    assert e.std() == pytest.approx(0.1 * _truncated_sd(1.0), rel=0.05)
    s0, e0 = BOND_CA.random_factors(0, np.random.default_rng(1))
    assert s0.shape == e0.shape == (0,)


# ---------------------------------------------------------------------- validation
BAD_FIELDS = [
    ("youngs_modulus", 0.0),
    ("youngs_modulus", -1.0),
    ("youngs_modulus", float("nan")),
    ("poisson_ratio", 0.5),
    ("poisson_ratio", -0.1),
    ("tensile_strength", 0.0),
    ("compressive_strength", -3.0),
    ("cohesion", 0.0),
    ("cohesion", "strong"),
    ("friction_angle_deg", 90.0),
    ("friction_angle_deg", -1.0),
    ("itz_stiffness_factor", 0.0),
    ("itz_stiffness_factor", 1.5),
    ("itz_strength_factor", 0.0),
    ("itz_strength_factor", 1.01),
    ("bond_radius", "harmonic"),
    ("radius_multiplier", 0.0),
    ("strength_cv", -0.01),
    ("strength_cv", 0.31),
    ("modulus_cv", 0.5),
    ("variation_truncation", 0.0),
    ("variation_truncation", 40.0),  # 40 x 0.03 > 1: negative factors
    ("residual_exponent", 0.0),
    ("residual_removal_fraction", 1.0),
    ("residual_removal_fraction", -0.1),
    ("residual_shear_cap", "zero"),
    ("wall_strength_factor", 0.0),
    ("wall_stiffness_factor", -10.0),
    ("bond_gap_tolerance", -1e-9),
    ("bond_gap_tolerance", float("inf")),
]


@pytest.mark.parametrize(("field", "value"), BAD_FIELDS, ids=[f"{f}={v}" for f, v in BAD_FIELDS])
def test_bad_field_raises_naming_it(field, value):
    with pytest.raises(ValidationError, match=re.escape(field)):
        dataclasses.replace(BOND_CA, **{field: value})


def test_bad_method_arguments():
    with pytest.raises(ValidationError, match="ra"):
        BOND_CA.radius(-1e-3, 1e-3)
    with pytest.raises(ValidationError, match="rb"):
        BOND_CA.stiffness(1e-3, np.array([1e-3, 0.0]))
    with pytest.raises(ValidationError, match="contact_class"):
        BOND_CA.strengths(3)
    with pytest.raises(ValidationError, match="rng"):
        BOND_CA.random_factors(10, 42)
    with pytest.raises(ValidationError, match="count"):
        BOND_CA.random_factors(-1, np.random.default_rng(0))
    with pytest.raises(ValidationError, match="material"):
        BondModel.from_material("mortar", 1e6, 1e7, 1e6)
    with pytest.raises(ValidationError, match="tensile_strength"):
        BondModel.from_material(MORTAR_CA, 0.0, 1e7, 1e6)
    with pytest.raises(ValidationError, match="strain"):
        empirical_compression_curve(-1e-4, 24.54e6, 1.54e-3)
    with pytest.raises(ValidationError, match="eps_p"):
        empirical_compression_curve(1e-4, 24.54e6, 0.0)


def test_from_material_takes_options():
    bond = BondModel.from_material(MORTAR_CB, 4.17e6, 52.2e6, 16.7e6, bond_radius="min", strength_cv=0.0)
    assert bond.youngs_modulus == 25.9e9 and bond.bond_radius == "min" and bond.strength_cv == 0.0
    assert bond == dataclasses.replace(BOND_CB, bond_radius="min", strength_cv=0.0)


# ---------------------------------------------------------------------- Eq. 37
def test_empirical_curve_peak_continuity_and_slope():
    f_p, eps_p = EXPERIMENT_CA.peak_stress, EXPERIMENT_CA.peak_strain
    assert empirical_compression_curve(eps_p, f_p, eps_p) == pytest.approx(f_p, rel=1e-14)
    assert EXPERIMENT_CA.curve(eps_p) == pytest.approx(f_p, rel=1e-14)
    h = 1e-9 * eps_p
    below, above = EXPERIMENT_CA.curve(np.array([eps_p - h, eps_p + h]))
    assert below == pytest.approx(f_p, rel=1e-8) and above == pytest.approx(f_p, rel=1e-8)
    # The peak is a maximum: both branches fall away from it.
    assert EXPERIMENT_CA.curve(0.9 * eps_p) < f_p and EXPERIMENT_CA.curve(1.1 * eps_p) < f_p
    # Pre-peak slope at 0 is chi f_p / eps_p (secant from 0; its error is O(x) = 1e-7).
    d = 1e-7 * eps_p
    slope = EXPERIMENT_CA.curve(d) / d
    assert slope == pytest.approx(2.0 * f_p / eps_p, rel=1e-6)
    chi3 = empirical_compression_curve(d, f_p, eps_p, chi=3.0) / d
    assert chi3 == pytest.approx(3.0 * f_p / eps_p, rel=1e-6)
    assert EXPERIMENT_CA.curve(0.0) == 0.0


def test_empirical_curve_branches_vectorised():
    f_p, eps_p, chi, beta = 24.54e6, 1.54e-3, 2.0, 0.8
    x = np.array([0.0, 0.25, 0.5, 1.0, 2.0, 3.0])
    got = empirical_compression_curve(x * eps_p, f_p, eps_p, chi, beta)
    want = np.where(x < 1, f_p * (chi * x - x**2) / (1 + (chi - 2) * x), f_p * x / (beta * (x - 1) ** 2 + x))
    np.testing.assert_allclose(got, want, rtol=1e-14)
    assert got[4] == pytest.approx(f_p * 2 / 2.8, rel=1e-14)  # residual at twice the peak strain
