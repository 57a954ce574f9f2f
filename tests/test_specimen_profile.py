"""Axial profile of a specimen (warpdem.specimen.profile): bond capacity of horizontal planes and solid
fraction per slab, against closed forms on small hand-built scenes."""

import math

import numpy as np
import pytest

from warpdem import MORTAR_CA, ModelBuilder, Phase
from warpdem.bond_params import BOND_CA
from warpdem.bonds import install_bonds
from warpdem.specimen.profile import axial_profile

R = 1.0e-3


def _bonded(positions, pairs, phase=Phase.MORTAR):
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    ids = [builder.add_sphere(p, R, mortar, phase=int(phase)) for p in positions]
    model = builder.finalize("cpu")
    state = model.state()
    particle = model.body_particle_start.numpy()  # one particle per sphere body
    stored = [(particle[model.body_index(ids[a])], particle[model.body_index(ids[b])]) for a, b in pairs]
    install_bonds(model, state, BOND_CA, pairs=stored)
    return model, state


def test_plane_capacity_is_the_axial_share_of_the_crossing_bonds():
    theta = math.radians(30.0)
    positions = [
        (0.0, 0.0, R), (0.0, 0.0, 3 * R), (0.0, 0.0, 5 * R),  # a vertical chain: bonds 0-1, 1-2
        (10 * R, 0.0, R), (10 * R + 2 * R * math.cos(theta), 0.0, R + 2 * R * math.sin(theta)),  # tilted 30°
        (20 * R, 0.0, 3 * R), (22 * R, 0.0, 3 * R),  # horizontal: crosses no horizontal plane
    ]  # fmt: skip
    model, state = _bonded(positions, [(0, 1), (1, 2), (3, 4), (5, 6)])
    # 12 planes in the extent [0, 6R]: z = 6 R k / 13, k = 1..12, none at a particle centre
    profile = axial_profile(model, state, planes=12, slabs=3, margin=0.0)
    assert np.allclose(profile.plane_z, 6 * R * np.arange(1, 13) / 13)
    bonds = model.bonds
    x = state.particle_x.numpy()
    i, j = bonds.i.numpy(), bonds.j.numpy()
    weight = bonds.tensile.numpy() * np.pi * bonds.radius.numpy() ** 2  # sigma_t A of each bond
    z_mid = 0.5 * (x[i, 2] + x[j, 2])
    chain_low = weight[np.isclose(z_mid, 2 * R)][0]
    chain_high = weight[np.isclose(z_mid, 4 * R)][0]
    tilted = weight[np.isclose(z_mid, 1.5 * R)][0]
    expected, counts = [], []
    for z in profile.plane_z:
        crossed = [
            (R < z < 3 * R, chain_low),
            (3 * R < z < 5 * R, chain_high),
            (R < z < 2 * R, math.sin(theta) * tilted),
        ]
        expected.append(sum(w for hit, w in crossed if hit))
        counts.append(sum(hit for hit, _ in crossed))
    assert np.allclose(profile.capacity, expected, rtol=1e-12, atol=0.0)
    assert list(profile.bonds_crossing) == counts
    assert counts == [0, 0, 2, 2, 1, 1, 1, 1, 1, 1, 0, 0]
    assert np.all(profile.itz_fraction == 0.0)  # mortar-mortar bonds only


def test_solid_fraction_of_a_cubic_lattice_is_pi_over_six_in_every_slab():
    n = 4
    positions = [
        (R + 2 * R * a, R + 2 * R * b, R + 2 * R * c) for a in range(n) for b in range(n) for c in range(n)
    ]
    index = {p: k for k, p in enumerate(positions)}
    pairs = [
        (index[p], index[(p[0], p[1], p[2] + 2 * R)])
        for p in positions
        if (p[0], p[1], p[2] + 2 * R) in index
    ]
    model, state = _bonded(positions, pairs)
    # 2n slabs: each holds half a layer of spheres (the caps add up to half of each sphere)
    profile = axial_profile(model, state, planes=5, slabs=2 * n, margin=0.0)
    assert profile.cross_section_area == pytest.approx((2 * n * R) ** 2)  # square block: a rectangle
    assert np.allclose(profile.solid_fraction["mortar"], math.pi / 6, rtol=1e-9)
    assert np.all(profile.solid_fraction["aggregate"] == 0.0)
    # every plane crosses one layer of n^2 vertical bonds, alike but for the bonds' random strength
    # variation, which is truncated at b: each ratio of plane sums lies in [(1 - b)/(1 + b), (1 + b)/(1 - b)]
    assert list(profile.bonds_crossing) == [n * n] * 5
    b = BOND_CA.strength_cv * BOND_CA.variation_truncation
    low, high = (1 - b) / (1 + b), (1 + b) / (1 - b)
    assert low <= profile.weakest()[1] <= 1.0
    assert all(low <= ratio <= high for ratio in profile.end_ratios(1.5 * R))


def test_a_clump_is_counted_once_by_its_union_volume():
    builder = ModelBuilder()
    rock = builder.add_material(MORTAR_CA)
    # two overlapping pebbles: the union is less than the pebbles' summed volume
    template = builder.add_clump_template([(0.0, 0.0, -0.6 * R), (0.0, 0.0, 0.6 * R)], [R, R])
    clump = builder.add_clump(template, (0.0, 0.0, 2.0 * R), rock)
    sphere = builder.add_sphere((0.0, 0.0, 4.6 * R), R, rock, phase=int(Phase.MORTAR))
    model = builder.finalize("cpu")
    state = model.state()
    top_pebble = int(
        np.argmax(
            np.where(model.particle_phase.numpy() == Phase.AGGREGATE, state.particle_x.numpy()[:, 2], -1)
        )
    )
    sphere_particle = int(model.body_particle_start.numpy()[model.body_index(sphere)])
    install_bonds(model, state, BOND_CA, pairs=[(top_pebble, sphere_particle)])
    profile = axial_profile(model, state, planes=3, slabs=7, margin=0.0)
    slab_volume = profile.cross_section_area * np.diff(profile.slab_edges)
    clump_volume = model.body_mass.numpy()[model.body_index(clump)] / MORTAR_CA.density
    assert clump_volume < 2 * 4 / 3 * math.pi * R**3
    assert np.sum(profile.solid_fraction["aggregate"] * slab_volume) == pytest.approx(clump_volume, rel=1e-9)
    assert np.sum(profile.solid_fraction["mortar"] * slab_volume) == pytest.approx(
        4 / 3 * math.pi * R**3, rel=1e-9
    )


def test_axial_profile_rejects_bad_input():
    model, state = _bonded([(0.0, 0.0, R), (0.0, 0.0, 3 * R)], [(0, 1)])
    with pytest.raises(ValueError, match="planes = 1"):
        axial_profile(model, state, planes=1)
    with pytest.raises(ValueError, match="slabs = 2"):
        axial_profile(model, state, slabs=2)
    with pytest.raises(ValueError, match="margin = -0.001"):
        axial_profile(model, state, margin=-1e-3)
    builder = ModelBuilder()
    builder.add_sphere((0.0, 0.0, R), R, builder.add_material(MORTAR_CA))
    bare = builder.finalize("cpu")
    with pytest.raises(ValueError, match="no bonds"):
        axial_profile(bare, bare.state())
