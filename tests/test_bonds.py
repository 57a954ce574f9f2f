"""Bonds inside the engine: installation, exclusion from linear contacts, deterministic sums, resume."""

import dataclasses

import numpy as np
import pytest

from warpdem import MORTAR_CA, ModelBuilder, Solver
from warpdem.bond_params import BOND_CA, ContactClass
from warpdem.bonds import install_bonds
from warpdem.record import load_checkpoint, save_checkpoint
from warpdem.scenes import bonded_lattice_block

R = 1.33e-3


def _bonded_block(device, side=5, speed=0.05, seed=0):
    """A touching bonded lattice of mortar spheres with two aggregate ones (warpdem.scenes)."""
    return bonded_lattice_block(device, side=side, speed=speed, seed=seed, radius=R)


def test_install_bonds_all_touching_pairs_with_classes(device):
    model, state = _bonded_block(device, side=4)
    bonds = model.bonds
    assert bonds.count == 3 * 4 * 4 * 3  # lattice neighbours along three axes
    i, j = bonds.i.numpy(), bonds.j.numpy()
    assert np.all(i < j) and np.all(np.diff(i) >= 0)  # sorted rows
    counts = bonds.class_counts()
    assert counts["ITZ"] > 0 and counts["MORTAR"] > 0 and counts["WALL"] == 0
    # Random variation: seeded, CV about 3 %, mean about the mortar/ITZ value.
    tensile = bonds.tensile.numpy()[bonds.contact_class.numpy() == ContactClass.MORTAR]
    assert abs(tensile.mean() / BOND_CA.tensile_strength - 1) < 0.02
    with pytest.raises(ValueError, match="already has bonds"):
        install_bonds(model, state, BOND_CA)


def test_bonded_pairs_are_not_linear_contacts_until_broken(device):
    model, state = _bonded_block(device, speed=0.2)
    solver = Solver(model, damping=0.0)
    solver.advance(state, 400)
    counts = solver.bond_counts(state)
    events = solver.crack_events()
    assert counts["broken"] + counts["residual"] == len(events["bond"]) > 0  # one event per failure
    assert len(np.unique(events["bond"])) == len(events["bond"])
    # Pairs whose bond holds carry no linear-contact shear history (the contact kernel skips them).
    pair_bond = state.pair_bond.numpy()[: state.pair_count]
    status = state.bond_status.numpy()
    held = (pair_bond >= 0) & (status[np.maximum(pair_bond, 0)] != 2)
    assert np.all(state.pair_shear.numpy()[: state.pair_count][held] == 0.0)


def _nudge(array, body: int = 0) -> None:
    """Move one body up by 1e-15 m (a float64 warp array of vec3d, in place): ~4,000 ulp of its
    millimetre coordinate, so no step can round it away, and the scale of the rounding differences of
    force sums taken in another order. One body only: the same shift of every body is a translation,
    which the physics ignores. (A velocity nudged as much changes the velocities, not the positions.)"""
    values = array.numpy()
    values[body, 2] += 1.0e-15
    array.assign(values)


def test_deterministic_bond_sums_agree_and_repeat(device):
    """Deterministic runs repeat bit for bit and agree with the atomic path to rounding. The repeat is
    what deterministic mode buys on CUDA; on the CPU Warp's atomics are sequential, so the atomic path
    would repeat too and the repeat shows only that a run is repeatable. The control arm (one body 1e-15 m
    away, the size of reordered sums' rounding) shows that the bit comparison sees such a change."""
    runs = {}
    for deterministic, nudge in ((False, False), (True, False), (True, False), (True, True)):
        model, state = _bonded_block(device, speed=0.2)
        if nudge:
            _nudge(state.body_q)
        Solver(model, damping=0.0, deterministic=deterministic).advance(state, 300)
        runs.setdefault((deterministic, nudge), []).append((state.body_q.numpy(), state.bond_status.numpy()))
    ((fast_q, fast_status),) = runs[False, False]
    (q1, s1), (q2, s2) = runs[True, False]
    ((nudged_q, _),) = runs[True, True]
    np.testing.assert_array_equal(q1, q2)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(s1, fast_status)
    np.testing.assert_allclose(q1, fast_q, rtol=0, atol=1e-12)
    assert not np.array_equal(q1, nudged_q)  # control arm


def test_checkpoint_with_bonds_resumes_bit_identically(device, tmp_path):
    """A run resumed from a checkpoint ends with the bits of the uninterrupted run: every field the step
    reads is saved exactly (float64, bond and shear history). This is about the checkpoint, not about
    deterministic mode (on the CPU both modes repeat). Control arm: the same checkpoint with one bonded
    body 1e-15 m away (far less than a float32 round trip of any field would change) ends elsewhere."""
    model, state = _bonded_block(device, speed=0.2)
    solver = Solver(model, damping=0.0)
    solver.advance(state, 200)
    path = tmp_path / "bonded.h5"
    save_checkpoint(path, model, state, solver.options)
    solver.advance(state, 200)
    model2, state2, options = load_checkpoint(path, device=device)
    assert model2.bonds.count == model.bonds.count
    assert dataclasses.asdict(model2.bonds.bond_model) == dataclasses.asdict(model.bonds.bond_model)
    Solver(model2, **options).advance(state2, 200)
    for name in ("body_q", "body_v", "bond_status", "bond_shear", "bond_force_at_max", "pair_shear"):
        np.testing.assert_array_equal(
            getattr(state2, name).numpy(), getattr(state, name).numpy(), err_msg=name
        )
    model3, state3, options = load_checkpoint(path, device=device)
    held = state3.bond_status.numpy() == 0  # a body still bonded: a free one would move alone
    _nudge(state3.body_q, int(model3.bonds.i.numpy()[held][0]))
    Solver(model3, **options).advance(state3, 200)
    for name in ("body_q", "body_v"):
        assert not np.array_equal(getattr(state3, name).numpy(), getattr(state, name).numpy()), name


def test_crack_event_buffer_grows_and_the_block_is_redone(device):
    from warpdem.events import CrackEventBuffer

    results = []
    for capacity in (4, 100_000):
        model, state = _bonded_block(device, speed=0.3)
        solver = Solver(model, damping=0.0, deterministic=True)
        solver.forces.events = CrackEventBuffer(model.device, capacity)  # far too small: must grow
        solver.advance(state, 300)
        events = solver.crack_events()
        counts = solver.bond_counts(state)
        assert len(events["bond"]) == counts["broken"] + counts["residual"] > 4
        assert len(np.unique(events["bond"])) == len(events["bond"])
        # drained in (step, bond) order, whatever order the threads appended them in (GPU)
        assert np.all(np.diff(events["step"]) >= 0)
        same_step = np.diff(events["step"]) == 0
        assert np.all(np.diff(events["bond"])[same_step] > 0)
        results.append((state.body_q.numpy(), events["bond"]))
    np.testing.assert_array_equal(results[0][0], results[1][0])  # the redone block changed nothing
    np.testing.assert_array_equal(results[0][1], results[1][1])


@pytest.mark.parametrize("reference", ["installed", "touching"])
def test_a_failed_bond_pushes_only_beyond_the_overlap_it_was_bonded_at(device, reference):
    """Two mortar spheres bonded at an overlap U0 = 0.05 R (a soft-compacted packing) are pulled until
    the bond fails (shear failure: straight to the linear contact, no residual state), then held at
    overlap U0/2. "installed": the contact is U0/2 short of touching, no force; "touching": the literal
    F_n = k U_n = k U0/2 of docs/spec.md §4.1."""
    u0 = 0.05 * R
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    a = builder.add_sphere((0.0, 0.0, 0.0), R, mortar, kinematic=True)
    b = builder.add_sphere((2 * R - u0, 0.0, 0.0), R, mortar, kinematic=True, velocity=(0.0, 0.5, 0.0))
    model = builder.finalize(device)
    state = model.state()
    bond_model = dataclasses.replace(BOND_CA, broken_contact_reference=reference, bond_gap_tolerance=0.0)
    install_bonds(model, state, bond_model, pairs=[(model.body_index(a), model.body_index(b))])
    solver = Solver(model, damping=0.0, dt=1e-8, steps_per_block=10)
    while not solver.crack_events()["mode"].size:
        solver.advance(state, 10)
    assert solver.crack_events()["mode"][0] == 2  # shear
    # Stop the sideways motion and set the pair at overlap U0 / 2 along x (sideways offset kept).
    v = state.body_v.numpy()
    v[:] = 0.0
    state.body_v.assign(v)
    q = state.body_q.numpy()
    jb = model.body_index(b)
    q[jb][0] = np.sqrt((2 * R - u0 / 2) ** 2 - q[jb][1] ** 2)
    state.body_q.assign(q)
    state.neighbour_list_valid = False
    solver.advance(state, 10)
    force = np.linalg.norm(state.body_force.numpy()[jb])
    k = 0.5 * model.particle_kn.numpy()[0]  # two equal entities in series
    expected = 0.0 if reference == "installed" else k * u0 / 2
    assert force == pytest.approx(expected, rel=1e-6, abs=1e-9 * k * u0)


def test_add_bonds_keeps_the_existing_ones_and_skips_duplicates(device):
    from warpdem.bonds import add_bonds

    model, state = _bonded_block(device, side=3)
    before = {name: getattr(model.bonds, name).numpy().copy() for name in ("i", "j", "tensile", "kn")}
    n = model.bonds.count
    extra = np.array([[0, 26], [int(before["i"][0]), int(before["j"][0])]])  # a new pair and a bonded one
    add_bonds(model, state, extra, seed=9)
    assert model.bonds.count == n + 1
    i, j = model.bonds.i.numpy(), model.bonds.j.numpy()
    key = dict(zip(zip(i.tolist(), j.tolist(), strict=True), range(len(i)), strict=True))
    for k in range(n):  # every old bond is there with its old values
        new = key[(int(before["i"][k]), int(before["j"][k]))]
        assert model.bonds.tensile.numpy()[new] == before["tensile"][k]
        assert model.bonds.kn.numpy()[new] == before["kn"][k]
    assert (0, 26) in key and np.all(np.diff(i) >= 0)
    assert state.bond_status.shape[0] == n + 1


def test_the_automatic_step_counts_an_overlapping_bonded_pair_once(device):
    """A free mortar sphere bonded to a fixed one at the overlap of a packed specimen (U0 = 0.05 R):
    its step is that of the bond alone (docs/spec.md §6 with K_t = (k_n + k_s) A, K_r = k_n I + k_s J +
    (k_n + k_s) A |c - x|^2), not the bond plus a linear contact that the intact bond precludes."""
    u0 = 0.05 * R
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    a = builder.add_sphere((0.0, 0.0, 0.0), R, mortar, kinematic=True)
    b = builder.add_sphere((2 * R - u0, 0.0, 0.0), R, mortar)
    model = builder.finalize(device)
    state = model.state()
    bond_model = dataclasses.replace(BOND_CA, bond_gap_tolerance=0.0)
    bonds = install_bonds(model, state, bond_model, pairs=[(model.body_index(a), model.body_index(b))])
    solver = Solver(model, damping=0.0, safety=0.5)
    solver.prepare(state)
    kn, ks = bonds.kn.numpy()[0], bonds.ks.numpy()[0]
    area, inertia, polar = (q[0] for q in bonds.section())
    mass = model.body_mass.numpy()[model.body_index(b)]
    moment = model.body_inertia.numpy()[model.body_index(b)][0]
    arm = R - u0 / 2  # the contact point is at the middle of the overlap
    k_t = (kn + ks) * area
    # the arm lies along the normal: the normal spring adds no rotational stiffness, the shear one k_s A a²
    k_r = kn * inertia + ks * polar + ks * area * arm**2
    expected = 0.5 * min(np.sqrt(mass / k_t), np.sqrt(moment / k_r))
    # the solver rounds dt down to 20 significant bits (reproducible whatever the summation order)
    assert float(state.dt.numpy()[0]) == pytest.approx(expected, rel=2e-6)
