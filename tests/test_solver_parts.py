"""The solver's parts on their own: the per-stage kernel factory, the neighbour list without a Solver,
and the public Bindings."""

import numpy as np
import pytest

from warpdem.builder import ModelBuilder
from warpdem.kernels.bodies import make_body_kernels
from warpdem.kernels.features import Features, specialised
from warpdem.kernels.grid import make_grid_kernels
from warpdem.materials import Material
from warpdem.solver import Solver
from warpdem.solver.neighbours import candidate_pairs

MAT = Material("test", density=2200.0, youngs_modulus=20.4e9, poisson_ratio=0.2, friction=0.5)


def test_a_stage_is_built_once_per_combination_of_the_flags_it_reads():
    # The body kernels read neither bonds nor walls: one namespace (one Warp module) serves all four.
    flags = [(bonds, walls) for bonds in (False, True) for walls in (False, True)]
    variants = {id(make_body_kernels(Features(bonds=b, walls=w))) for b, w in flags}
    assert len(variants) == 1
    assert make_body_kernels(Features(clumps=True)) is not make_body_kernels(Features(clumps=False))
    assert make_grid_kernels(Features(damping=False)) is make_grid_kernels(Features(damping=True))
    with pytest.raises(ValueError, match="unknown feature flags.*'clump'"):
        specialised("bodies", "clump")


def _loose_spheres(device, n=40, seed=1):
    rng = np.random.default_rng(seed)
    builder = ModelBuilder()
    m = builder.add_material(MAT)
    radii = rng.uniform(0.8e-3, 1.2e-3, n)
    for x, r in zip(rng.uniform(0.0, 0.012, (n, 3)), radii, strict=True):
        builder.add_sphere(x, r, m)
    model = builder.finalize(device)
    return model, model.state()


def test_candidate_pairs_are_the_pairs_within_the_skin_of_touching(device):
    """Against all pairs by brute force: exactly the pairs with gap (distance - R_i - R_j) within the
    skin are listed (the grid only narrows the search; the test per pair is exact)."""
    model, state = _loose_spheres(device)
    skin = 0.3e-3
    before = state.pair_offsets.numpy().copy()
    pairs = candidate_pairs(model, state, skin)
    np.testing.assert_array_equal(state.pair_offsets.numpy(), before)  # the state was not touched
    x = state.particle_x.numpy()
    r = model.particle_radius.numpy()
    gap = np.linalg.norm(x[:, None] - x[None], axis=2) - r[:, None] - r[None]
    i, j = np.nonzero(np.triu(gap <= skin, k=1))
    expected = {(int(a), int(b)) for a, b in zip(i, j, strict=True)}
    listed = {tuple(sorted(p)) for p in pairs.tolist()}
    assert len(expected) > 10 and listed == expected


def test_bindings_follow_the_state_arrays(device):
    model, state = _loose_spheres(device)
    solver = Solver(model, damping=0.0)
    solver.prepare(state)
    first = solver.bindings(state)
    assert solver.bindings(state) is first  # unchanged arrays: the same structs
    assert first.pairs.j.ptr == state.pair_j.ptr and first.motion.v.ptr == state.body_v.ptr
    state.grow_pairs(2 * state.pair_capacity)
    grown = solver.bindings(state)
    assert grown is not first and grown.pairs.j.ptr == state.pair_j.ptr
    assert grown.bonds is None  # no bonds in this scene


def test_a_solver_follows_a_bond_list_changed_after_it_was_made(device):
    """The solver sizes per-bond buffers, the event buffer and its kernels for the bond list it was made
    with; after add_bonds it makes its parts again, and then steps exactly as a new solver would."""
    from warpdem.bond_params import BOND_CA
    from warpdem.bonds import add_bonds, install_bonds

    model, state = _loose_spheres(device)
    pairs = candidate_pairs(model, state, 0.3e-3)
    install_bonds(model, state, BOND_CA, pairs=pairs[:5])
    solver = Solver(model, damping=0.0, dt=1e-8)
    solver.advance(state, 1)
    rebuilds = solver.rebuild_count
    add_bonds(model, state, pairs[5:7])
    twin = state.clone()
    solver.advance(state, 20)
    Solver(model, damping=0.0, dt=1e-8).advance(twin, 20)  # a new solver takes the new list
    assert model.bonds.count == 7
    for name in state.array_names:
        np.testing.assert_array_equal(getattr(state, name).numpy(), getattr(twin, name).numpy(), err_msg=name)
    assert solver.rebuild_count >= rebuilds + 1  # carried over, plus the rebuild for the bonded pairs
