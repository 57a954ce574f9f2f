"""Union mass properties of sphere clumps: the verification case, input validation and frame invariance."""

from __future__ import annotations

import numpy as np
import pytest

from warpdem.massprops import MassProperties, union_mass_properties
from warpdem.verification.clump_inertia import case_clump_inertia, random_clump


def test_case_clump_inertia_passes():
    checks = case_clump_inertia("cpu")
    assert checks, "the case produced no checks"
    assert all(c.case == "clump-inertia" for c in checks)
    failed = [c for c in checks if not c.passed]
    assert not failed, "failing checks:\n" + "\n".join(
        f"  {c.quantity}: expected {c.expected:.6g}, got {c.got:.6g}, "
        f"rel error {c.rel_error:.3g} > tolerance {c.tolerance:.3g}"
        for c in failed
    )


GOOD_C = np.zeros((1, 3))
GOOD_R = np.array([1e-3])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(centers=np.zeros((2,)), radii=GOOD_R, density=1000.0), "centers"),
        (dict(centers=np.zeros((1, 2)), radii=GOOD_R, density=1000.0), "centers"),
        (dict(centers=np.zeros((0, 3)), radii=np.zeros(0), density=1000.0), "centers"),
        (dict(centers=np.array([[0.0, np.nan, 0.0]]), radii=GOOD_R, density=1000.0), "centers"),
        (dict(centers=[["a", "b", "c"]], radii=GOOD_R, density=1000.0), "centers"),
        (dict(centers=GOOD_C, radii=np.array([1e-3, 2e-3]), density=1000.0), "radii"),
        (dict(centers=GOOD_C, radii=np.array([0.0]), density=1000.0), "radii"),
        (dict(centers=GOOD_C, radii=np.array([-1e-3]), density=1000.0), "radii"),
        (dict(centers=GOOD_C, radii=np.array([np.inf]), density=1000.0), "radii"),
        (dict(centers=GOOD_C, radii=GOOD_R, density=0.0), "density"),
        (dict(centers=GOOD_C, radii=GOOD_R, density=-5.0), "density"),
        (dict(centers=GOOD_C, radii=GOOD_R, density=np.nan), "density"),
        (dict(centers=GOOD_C, radii=GOOD_R, density="heavy"), "density"),
        (dict(centers=GOOD_C, radii=GOOD_R, density=1000.0, resolution=0.5), "resolution"),
        (dict(centers=GOOD_C, radii=GOOD_R, density=1000.0, resolution=np.inf), "resolution"),
    ],
)
def test_bad_input_raises_value_error_naming_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        union_mass_properties(**kwargs)


def _rotation(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))  # a proper rotation (det +1)


def test_rigid_motion_moves_com_and_keeps_principal_moments():
    centers, radii = random_clump(30, seed=7)
    rot = _rotation(3)
    shift = np.array([0.25, -1.5, 3.0])  # m: far from the origin, so cancellation would show
    base = union_mass_properties(centers, radii, 2500.0)
    moved = union_mass_properties(centers @ rot.T + shift, radii, 2500.0)

    # The slab grid does not rotate with the body, so the two agree to the method's accuracy (~1e-4).
    assert moved.mass == pytest.approx(base.mass, rel=1e-3)
    np.testing.assert_allclose(moved.principal_moments, base.principal_moments, rtol=1e-3)
    np.testing.assert_allclose(
        moved.center_of_mass, rot @ base.center_of_mass + shift, rtol=0.0, atol=1e-3 * radii.min()
    )
    # The inertia tensor rotates as a tensor: I' = R I R^T.
    np.testing.assert_allclose(
        moved.inertia, rot @ base.inertia @ rot.T, rtol=0.0, atol=2e-3 * base.principal_moments.max()
    )


def test_result_shapes_and_principal_frame():
    centers, radii = random_clump(12, seed=11)
    props = union_mass_properties(centers, radii, 1000.0)
    assert isinstance(props, MassProperties)
    assert props.center_of_mass.shape == (3,)
    assert props.inertia.shape == (3, 3) and props.principal_axes.shape == (3, 3)
    assert np.all(np.diff(props.principal_moments) >= 0.0)
    assert np.linalg.det(props.principal_axes) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(props.principal_axes.T @ props.principal_axes, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(
        props.principal_axes @ np.diag(props.principal_moments) @ props.principal_axes.T,
        props.inertia,
        rtol=0.0,
        atol=1e-12 * props.principal_moments.max(),
    )
    assert props.mass == pytest.approx(1000.0 * props.volume, rel=1e-15)
    # Overlaps are counted once: the union is lighter than the sum of its pebbles.
    assert props.volume < np.sum(4.0 / 3.0 * np.pi * radii**3)


def test_duplicate_and_contained_pebbles_add_nothing():
    one = union_mass_properties([[1e-3, 2e-3, 3e-3]], [1e-3], 1000.0, resolution=48)
    same = union_mass_properties(
        [[1e-3, 2e-3, 3e-3]] * 3 + [[1.2e-3, 2.1e-3, 3e-3]], [1e-3] * 3 + [0.5e-3], 1000.0, resolution=24
    )  # h = 0.5 mm / 24 = 1 mm / 48, the same slabs
    assert same.volume == pytest.approx(one.volume, rel=1e-12)
    np.testing.assert_allclose(same.inertia, one.inertia, rtol=0.0, atol=1e-12 * one.principal_moments.max())
