"""HDF5 checkpoints: exact round trip, bit-identical resume on CPU, clear errors.

The scene (three spheres and a two-pebble clump resting on a plane, sliding into each other under
gravity) uses one feature set (clumps + walls + damping), so Warp compiles one set of kernels.
"""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest
import warp as wp

from warpdem.builder import ModelBuilder
from warpdem.materials import Material
from warpdem.model import Model, Phase, State
from warpdem.record import checkpoint_info, load_checkpoint, save_checkpoint
from warpdem.solver import Solver, SolverOptions

wp.config.quiet = True

# The scene runs on the CPU (bit-identical resume needs a fixed summation order; the GPU's is tested in
# deterministic mode by test_loading.py). The trimmed Warp of the GPU machine has no CPU compiler.
pytestmark = pytest.mark.skipif(not wp.is_cpu_available(), reason="this Warp cannot compile CPU kernels")

# steps_per_block = 10 puts a timestep re-estimation every 10 steps; the small skin (2 um) makes the
# neighbour list rebuild every ~20 steps, so the resumed stretch crosses both.
OPTIONS = SolverOptions(steps_per_block=10, skin=2.0e-6)
RESUME_STEP = 30  # a multiple of steps_per_block; a sphere-sphere contact is in progress here
MORE_STEPS = 70


def make_model() -> Model:
    b = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    m = b.add_material(Material("m", 2200.0, 20.4e9, 0.2, 0.5))
    r = 1.0e-3
    z = r - 1.0e-12  # resting on the plane: ~ the gravity overlap m g / k_n, so contact persists
    b.add_sphere((0.0, 0.0, z), r, m, velocity=(0.4, 0.0, 0.0), phase=Phase.MORTAR)
    b.add_sphere((2 * r + 2e-6, 0.0, z), r, m, velocity=(-0.4, 0.1, 0.0))
    b.add_sphere((r, 1.8 * r, z), r, m, velocity=(0.0, -0.3, 0.0))
    t = b.add_clump_template([[0.0, 0.0, 0.0], [1.5e-3, 0.0, 0.0]], [1.0e-3, 1.0e-3])
    b.add_clump(t, (4.75 * r + 4e-6, 0.0, z), m, velocity=(-0.4, 0.0, 0.0), angular_velocity=(0.0, 0.0, 5.0))
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), m)
    return b.finalize("cpu")


def snapshot(state: State) -> dict:
    """Host copies of the state arrays (on CPU ``wp.array.numpy()`` is a view that later steps overwrite)."""
    return {name: a.copy() for name, a in state.arrays().items()}


def resume_solver(model: Model, options: dict) -> Solver:
    """A fresh Solver for a loaded state, from the saved options (as a user would resume)."""
    return Solver(model, SolverOptions(**options))


@pytest.fixture(scope="module")
def resumed(tmp_path_factory):
    """Run RESUME_STEP steps, checkpoint, run MORE_STEPS more; return what the checks need."""
    path = tmp_path_factory.mktemp("ckpt") / "run.h5"
    model = make_model()
    state = model.state()
    solver = Solver(model, OPTIONS)
    solver.advance(state, RESUME_STEP)
    saved = snapshot(state)
    save_checkpoint(path, model, state, OPTIONS, extra_attrs={"experiment": "resume-test", "load_step": 3})
    rebuilds_before = solver.rebuild_count
    solver.advance(state, MORE_STEPS)
    return dict(
        path=path,
        model=model,
        saved=saved,
        final=snapshot(state),
        rebuilds_after=solver.rebuild_count - rebuilds_before,
    )


def test_resume_is_bit_identical(resumed):
    saved = resumed["saved"]
    # The scene must exercise what a resume could get wrong: contacts with shear history at the
    # checkpoint, a neighbour rebuild and timestep re-estimations after it.
    count = int(saved["pair_offsets"][-1])
    assert np.any(saved["pair_shear"][:count] != 0.0), "no sphere-sphere contact at the checkpoint"
    assert np.any(saved["wall_shear"] != 0.0), "no wall contact at the checkpoint"
    # (A fresh Solver must then rebuild from a list it did not build: its history buffers must exist.)
    assert resumed["rebuilds_after"] >= 1, "no neighbour rebuild after the checkpoint"

    model, state, options = load_checkpoint(resumed["path"])
    assert state.neighbour_list_valid
    resume_solver(model, options).advance(state, MORE_STEPS)
    a, b = resumed["final"], state.arrays()
    assert state.step == RESUME_STEP + MORE_STEPS
    for name in ("body_q", "body_v", "body_w", "body_rot", "pair_shear"):
        assert np.array_equal(a[name], b[name]), f"{name} differs after resume"
    for name in a:
        assert a[name].shape == b[name].shape and np.array_equal(a[name], b[name]), f"{name} differs"


def test_round_trip_every_array(resumed):
    model = make_model()
    state = model.state()
    Solver(model, OPTIONS).advance(state, RESUME_STEP)
    path = resumed["path"].with_name("roundtrip.h5")
    save_checkpoint(path, model, state)
    model2, state2, options = load_checkpoint(path, device="cpu")
    assert options == {}
    for f in dataclasses.fields(Model):
        a, b = getattr(model, f.name), getattr(model2, f.name)
        if isinstance(a, wp.array):
            assert b.dtype is a.dtype and b.device == model2.device, f.name
            assert np.array_equal(a.numpy(), b.numpy()), f.name
        elif isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), f.name
        elif isinstance(a, dict):
            assert a.keys() == b.keys(), f.name
            for key in a:
                assert np.array_equal(a[key], b[key]), f"{f.name}[{key}]"
        elif f.name == "device":
            assert str(a) == str(b)
        else:
            assert a == b and type(a) is type(b), f.name  # features, materials, counts, radius_max
    a, b = state.arrays(), state2.arrays()
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].dtype == b[name].dtype and np.array_equal(a[name], b[name]), name
    for name in State.STATE_ARRAYS:
        assert getattr(state2, name).dtype is getattr(state, name).dtype, name
    assert state2.neighbour_list_valid == state.neighbour_list_valid


def test_metadata_and_options(resumed):
    info = checkpoint_info(resumed["path"])
    assert info["experiment"] == "resume-test" and info["load_step"] == 3
    assert info["step"] == RESUME_STEP and info["device"] == "cpu"
    assert info["warp_version"] == wp.config.version
    assert {"warpdem_version", "created", "time", "format_version"} <= info.keys()
    _, _, options = load_checkpoint(resumed["path"])
    assert SolverOptions(**options) == OPTIONS  # None (dt, use_graph) survives as "none"
    with h5py.File(resumed["path"], "r") as f:
        assert f["checkpoint/solver_options"].attrs["dt"] == "none"
        materials = f["checkpoint/model/materials"][()]
        assert materials["name"][0] == b"m" and materials["youngs_modulus"][0] == 20.4e9


def test_unavailable_device_falls_back_to_cpu(resumed, tmp_path):
    path = tmp_path / "elsewhere.h5"
    path.write_bytes(resumed["path"].read_bytes())
    with h5py.File(path, "r+") as f:
        f["checkpoint"].attrs["device"] = "cuda:97"
    with pytest.warns(UserWarning, match="cuda:97"):
        model, state, _ = load_checkpoint(path)
    assert model.device.is_cpu and state.body_q.device.is_cpu


def test_atomic_write_keeps_old_file_on_failure(resumed, tmp_path):
    path = tmp_path / "atomic.h5"
    model = resumed["model"]
    state = model.state()
    save_checkpoint(path, model, state)
    before = path.read_bytes()
    with pytest.raises(TypeError):
        save_checkpoint(path, model, state, extra_attrs={"bad": object()})  # h5py cannot store it
    assert path.read_bytes() == before
    assert not (tmp_path / "atomic.h5.tmp").exists()
    save_checkpoint(path, model, state)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["atomic.h5"]


def test_errors_name_the_path(tmp_path):
    missing = tmp_path / "nope.h5"
    with pytest.raises(FileNotFoundError, match="nope.h5"):
        load_checkpoint(missing)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=np.zeros(3))
    with pytest.raises(ValueError, match="other.h5.*no /checkpoint"):
        load_checkpoint(other)
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    with pytest.raises(ValueError, match="notes.h5.*not an HDF5"):
        load_checkpoint(text)
    with pytest.raises(ValueError, match="clash"):
        save_checkpoint(tmp_path / "x.h5", make_model(), make_model().state(), extra_attrs={"step": 1})
