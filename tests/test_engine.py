"""Unit tests of the engine core: builder validation, ordering, neighbour list, walls, kinematics."""

import math

import numpy as np
import pytest
import warp as wp

from warpdem.builder import ModelBuilder, morton_order
from warpdem.materials import Material
from warpdem.solver import SimulationError, Solver, SolverOptions
from warpdem.validation import ValidationError

MAT = Material("test", density=2200.0, youngs_modulus=20.4e9, poisson_ratio=0.2, friction=0.5)
R = 1.33e-3


def _series(a, b):
    return a * b / (a + b)


# ------------------------------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    "make, words",
    [
        (lambda b, m: b.add_sphere((0, 0, 0), -1e-3, m), ["sphere 0", "radius", "-0.001"]),
        (lambda b, m: b.add_sphere((0, 0, math.nan), 1e-3, m), ["sphere 0", "position", "finite"]),
        (lambda b, m: b.add_sphere((0, 0, 0), 1e-3, 7), ["sphere 0", "material = 7", "[0, 0]"]),
        (lambda b, m: b.add_plane((0, 0, 0), (0, 0, 0), m), ["wall 0", "normal", "zero length"]),
        (lambda b, m: b.add_cylinder((0, 0, 0), (0, 0, 1), 0.0, m), ["wall 0", "radius", "(0.0, inf)"]),
        (lambda b, m: b.add_clump(0, (0, 0, 0), m), ["clump 0", "template = 0"]),
        (
            lambda b, m: b.add_clump_template([[0, 0, 0], [1, 0, 0]], [0.1, 0.1]),
            ["pebble", "touches no other"],
        ),
        (
            lambda b, m: b.add_spheres([[0, 0, 0], [1, 1, 1]], [1e-3, 0.0], m),
            ["sphere 1", "radius", "(0, inf)"],
        ),
    ],
)
def test_builder_rejects_bad_input_with_a_named_message(make, words):
    builder = ModelBuilder()
    material = builder.add_material(MAT)
    with pytest.raises(ValidationError) as info:
        make(builder, material)
    for word in words:
        assert word in str(info.value), f"{word!r} not in: {info.value}"


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(density=-1.0), ["density", "-1.0", "(0.0, inf)"]),
        (dict(poisson_ratio=0.5), ["poisson_ratio", "0.5", "[0.0, 0.5)"]),
        (dict(youngs_modulus=math.inf), ["youngs_modulus", "inf"]),
        (dict(friction=-0.1), ["friction", "-0.1"]),
    ],
)
def test_material_rejects_bad_values(kwargs, words):
    values = dict(name="bad", density=2000.0, youngs_modulus=1e9, poisson_ratio=0.2, friction=0.5)
    values.update(kwargs)
    with pytest.raises(ValidationError) as info:
        Material(**values)
    for word in words:
        assert word in str(info.value)


def test_solver_options_are_validated():
    with pytest.raises(ValidationError, match="safety"):
        SolverOptions(safety=1.5)
    with pytest.raises(ValidationError, match="dt"):
        SolverOptions(dt=-1.0)
    with pytest.raises(ValidationError, match="damping"):
        SolverOptions(damping=1.0)


def test_empty_scene_is_rejected(device):
    with pytest.raises(ValidationError, match="no bodies"):
        ModelBuilder().finalize(device)


# --------------------------------------------------------------------------------------------- order
def test_morton_order_is_a_permutation_that_groups_neighbours():
    rng = np.random.default_rng(0)
    points = rng.random((4096, 3))
    order = morton_order(points)
    assert sorted(order.tolist()) == list(range(len(points)))
    steps = np.linalg.norm(np.diff(points[order], axis=0), axis=1).mean()
    random_steps = np.linalg.norm(np.diff(points, axis=0), axis=1).mean()
    assert steps < 0.25 * random_steps  # consecutive bodies are close in space


def test_stored_order_maps_back_to_builder_indices(device):
    rng = np.random.default_rng(1)
    builder = ModelBuilder()
    m = builder.add_material(MAT)
    positions = rng.random((50, 3)) * 0.1
    ids = builder.add_spheres(positions, R, m)
    model = builder.finalize(device)
    stored = model.initial["body_q"]
    for i in ids:
        np.testing.assert_array_equal(stored[model.body_index(i)], positions[i])
    assert not np.array_equal(model.body_input_index, np.arange(50))  # it really was reordered


# ---------------------------------------------------------------------------------- neighbour list
def _pressed_pair(device, capacity=None):
    """Sphere B rests on a kinematic sphere A that slides sideways: a persistent contact with shear."""
    builder = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    m = builder.add_material(MAT)
    static_overlap = (
        MAT.density
        * 4
        / 3
        * math.pi
        * R**3
        * 9.81
        / _series(MAT.normal_stiffness(R), MAT.normal_stiffness(R))
    )
    a = builder.add_sphere((0, 0, 0), R, m, velocity=(1e-3, 0, 0), kinematic=True)
    b = builder.add_sphere((0, 0, 2 * R - static_overlap), R, m)
    model = builder.finalize(device)
    return model, model.state(capacity), model.body_index(a), model.body_index(b)


def test_shear_history_survives_a_rebuild(device):
    model, state, a, b = _pressed_pair(device)
    solver = Solver(model, damping=0.0)
    solver.advance(state, 300)
    before = state.pair_shear.numpy()[: state.pair_count].copy()
    assert np.linalg.norm(before) > 0, "the test needs a contact with shear"
    solver.neighbours.rebuild(state)  # a rebuild at an arbitrary moment must not lose the history
    after = state.pair_shear.numpy()[: state.pair_count]
    np.testing.assert_array_equal(after, before)


def test_pair_buffer_grows_and_the_block_is_redone_identically(device):
    rng = np.random.default_rng(2)

    def scene(capacity):
        builder = ModelBuilder(gravity=(0.0, 0.0, -9.81))
        m = builder.add_material(MAT)
        side = 6
        grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
        builder.add_spheres(grid * 2.0 * R * 1.0 + R, R, m)
        builder.add_plane((0, 0, 0), (0, 0, 1), m)
        model = builder.finalize(device)
        return model, model.state(capacity)

    rng.random()
    model, small = scene(8)
    _, large = scene(100_000)
    for state in (small, large):
        # Deterministic sums: on CUDA atomics alone would make the two runs differ in the last bits.
        Solver(model, steps_per_block=50, deterministic=True).advance(state, 200)
    assert small.pair_capacity > 8
    np.testing.assert_array_equal(small.body_q.numpy(), large.body_q.numpy())
    np.testing.assert_array_equal(small.body_v.numpy(), large.body_v.numpy())


# ----------------------------------------------------------------------------------- walls, kinematics
def test_kinematic_body_follows_its_velocity_and_records_the_reaction(device):
    model, state, a, b = _pressed_pair(device)
    solver = Solver(model, dt=1e-7, damping=0.0)
    solver.advance(state, 1000)
    x = state.body_q.numpy()
    np.testing.assert_allclose(x[a], [1e-3 * 1e-4, 0, 0], rtol=1e-9, atol=1e-15)
    assert state.body_force.numpy()[a][2] < 0  # B pushes A down


def test_sphere_settles_against_a_cylinder_wall_at_the_static_overlap(device):
    g = 9.81
    builder = ModelBuilder(gravity=(g, 0.0, 0.0))  # "gravity" pulls the sphere radially outwards
    m = builder.add_material(MAT)
    cylinder_radius = 0.02
    s = builder.add_sphere((cylinder_radius - R, 0.0, 0.0), R, m)
    builder.add_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), cylinder_radius, m)
    model = builder.finalize(device)
    state = model.state()
    Solver(model, damping=0.7).advance(state, 3000)
    mass = MAT.density * 4 / 3 * math.pi * R**3
    k = _series(MAT.normal_stiffness(R), MAT.normal_stiffness(R))
    overlap = state.body_q.numpy()[model.body_index(s)][0] + R - cylinder_radius
    assert overlap == pytest.approx(mass * g / k, rel=1e-3)


def test_non_finite_state_stops_with_the_body_named(device):
    builder = ModelBuilder()
    m = builder.add_material(MAT)
    builder.add_sphere((0, 0, 0), R, m)
    bad = builder.add_sphere((0.1, 0, 0), R, m, velocity=(0, 0, 0))
    model = builder.finalize(device)
    state = model.state()
    v = state.body_v.numpy()
    v[model.body_index(bad)] = [math.nan, 0, 0]
    state.body_v.assign(v)
    with pytest.raises(SimulationError) as info:
        Solver(model).advance(state, 10)
    assert f"body {bad}" in str(info.value) and "step 0" in str(info.value)
    assert info.value.body == bad


# -------------------------------------------------------------------------------- specialisation
def test_a_block_reads_the_device_once(device, monkeypatch):
    """Everything the host checks between blocks comes from the block report (kernels/report.py): one
    device read per block, on top of what each advance() reads once (on a GPU every read waits for the
    device). Counted as the difference between an advance of 5 blocks and one of 2."""
    model, state, _, _ = _pressed_pair(device)
    solver = Solver(model, steps_per_block=20)
    solver.advance(state, 40)  # graph capture, first rebuild
    rebuilds = solver.rebuild_count
    reads = []
    original = wp.array.numpy

    def counted(self):
        reads.append(1)
        return original(self)

    monkeypatch.setattr(wp.array, "numpy", counted)
    per_advance = []
    for blocks in (2, 5):
        reads.clear()
        solver.advance(state, 20 * blocks)
        per_advance.append(len(reads))
    monkeypatch.undo()
    assert solver.rebuild_count == rebuilds  # no rebuild in between: its reads would count too
    assert per_advance[1] - per_advance[0] == 3


def test_an_unchanged_state_advances_on_its_block_reports_alone(device, monkeypatch):
    """advance(unchanged=True), the loading run's call between measurements: the step, dt and rebuild
    flag come from the last block report, so an advance of 2 blocks reads the device twice (the two
    reports; a plain advance also reads dt, the step and the kinematic body's pose), the trajectory is
    the plain advances' bit for bit, and a state the report is not of is read as usual."""
    runs, reads = [], []
    original = wp.array.numpy

    def counted(self):
        reads.append(1)
        return original(self)

    for unchanged in (False, True):
        model, state, _, _ = _pressed_pair(device)
        solver = Solver(model, steps_per_block=20)
        solver.advance(state, 40)  # graph capture, first rebuild
        rebuilds = solver.rebuild_count
        monkeypatch.setattr(wp.array, "numpy", counted)
        counts = []
        for _ in range(3):
            reads.clear()
            solver.advance(state, 40, unchanged=unchanged)
            counts.append(len(reads))
        monkeypatch.undo()
        assert solver.rebuild_count == rebuilds  # no rebuild in between: its reads would count too
        runs.append((counts, state.arrays()))
    (plain, first), (vouched, second) = runs
    assert vouched == [2, 2, 2] and min(plain) > 2
    for name in first:
        np.testing.assert_array_equal(first[name], second[name], err_msg=name)
    # A fresh state (step 0, no timestep yet): the last report is another state's, so dt is estimated.
    other = model.state()
    solver.advance(other, 20, unchanged=True)
    assert other.step == 20 and float(other.dt.numpy()[0]) > 0.0


def test_sphere_only_scene_builds_no_clump_kernels(device):
    model, _, _, _ = _pressed_pair(device)
    solver = Solver(model, damping=0.0)
    assert not solver.features.clumps and not solver.features.damping
    assert not hasattr(solver.body_kernels, "update_particle_positions")
    assert "c0" in solver.features.key and "d0" in solver.features.key


# ------------------------------------------------------------------------------------- deterministic
def _small_pile(device):
    from warpdem.scenes import granular_column

    return granular_column(300, clump_fraction=0.2, seed=4, spacing_factor=1.0).finalize(device)


def test_deterministic_sums_agree_with_the_atomic_path(device):
    model = _small_pile(device)
    results = {}
    for deterministic in (False, True):
        state = model.state()
        # 250 steps: the same simulated time (3.5e-5 s) as the 400 steps this test took before the
        # tighter rotational timestep bound made the automatic step 1.65x longer.
        Solver(model, deterministic=deterministic).advance(state, 250)
        results[deterministic] = (state.body_q.numpy(), state.body_v.numpy(), state.body_w.numpy())
    for fast, fixed in zip(results[False], results[True], strict=True):
        # Same forces summed in another order: rounding differences (1e-16 relative per sum), grown by
        # the steps of a pile whose lateral forces nearly cancel (measured: up to 7e-10 of the largest
        # value, in the near-zero angular velocities); 1e-6 of the largest value is far below any real
        # error (a missing or doubled contact changes values at order 1).
        np.testing.assert_allclose(fixed, fast, rtol=1e-6, atol=1e-6 * np.abs(fast).max())
    assert np.abs(results[True][1]).max() > 0  # something moved


def _nudge(array, body: int = 0) -> None:
    """Move one body up by 1e-15 m (a float64 warp array of vec3d, in place): 600-4,500 ulp of a 1-10 mm
    coordinate, so no step can round it away, and 1e-8 of a 1e-7 m contact overlap, the scale of the
    rounding differences of sums taken in another order (they grow to 7e-10 of the largest value in
    test_engine's pile). One body only: the same shift of every body is a translation, which the
    physics ignores; along z: the contacts under gravity are near vertical."""
    values = array.numpy()
    values[body, 2] += 1.0e-15
    array.assign(values)


def test_deterministic_runs_are_bit_identical(device):
    """Two deterministic runs of one pile end bit-identical. On CUDA this is what the fixed summation
    order buys (atomic sums in thread order differ by rounding from run to run). On the CPU Warp's
    atomics run in a fixed sequential order, so deterministic=False would pass the repeat too: there the
    test shows only that a run is repeatable. The control arm, valid on both, shows the comparison can
    fail: a start 1e-15 m away (a reordered sum's rounding, see _nudge) ends with other bits."""
    model = _small_pile(device)
    runs = []
    for nudge in (False, False, True):
        state = model.state()
        if nudge:
            _nudge(state.body_q)
        Solver(model, deterministic=True).advance(state, 300)
        runs.append((state.body_q.numpy(), state.body_v.numpy(), state.pair_shear.numpy()))
    for a, b in zip(runs[0], runs[1], strict=True):
        np.testing.assert_array_equal(a, b)
    # control: a rounding-sized difference at the start is not lost in 300 steps
    assert not np.array_equal(runs[0][0], runs[2][0]) and not np.array_equal(runs[0][1], runs[2][1])


def test_host_decided_rebuilds_match_the_conditional_graph(device):
    """Where a device refuses the rebuild inside a conditional graph node (seen on an H100), blocks are
    captured without it and redone directly when a particle leaves its skin: same trajectory."""
    from warpdem.scenes import granular_column

    results = []
    for in_graph in (True, False):
        model = granular_column(200, clump_fraction=0.2, seed=5, spacing_factor=1.1).finalize(device)
        state = model.state()
        solver = Solver(model, skin=2e-6, deterministic=True, steps_per_block=25)
        solver.rebuild_in_graph = in_graph
        solver.advance(state, 400)
        assert solver.use_graph and solver.rebuild_count > 3  # the scene does rebuild inside blocks
        results.append((state.body_q.numpy(), state.body_v.numpy(), state.pair_shear.numpy()))
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)


def test_host_decided_rebuilds_happen_at_block_boundaries_instead_of_replaying_blocks(device):
    """In host-decided mode a particle passing half the skin inside a graph block makes the block run
    again with direct launches. Rebuilding at a block boundary once a particle has moved a quarter of
    the skin avoids that whenever a block moves particles by less than a quarter skin. Here spheres
    drift at up to 0.81 m/s: 2e-5 m per 25-step block against a 1e-4 m skin, so with the boundary rule
    no block is replayed; with the exact rule alone (half the skin) one block in two or three is."""
    replays = {}
    for rule in ("boundary", "exact only"):
        builder = ModelBuilder()
        m = builder.add_material(MAT)
        for k in range(8):
            builder.add_sphere((4 * R * k, 0, 0), R, m, velocity=(0.4, 0.1 * k, 0))
        model = builder.finalize(device)
        state = model.state()
        solver = Solver(model, skin=1e-4, dt=1e-6, steps_per_block=25)
        solver.rebuild_in_graph = False
        if rule == "exact only":
            solver.neighbours.boundary_fraction = 0.5
        solver.advance(state, 500)
        assert solver.stats["blocks"] == 20 and solver.rebuild_count >= 8  # 2e-4 m of travel
        replays[rule] = solver.stats["replayed_blocks"]
        np.testing.assert_allclose(
            np.sort(state.body_q.numpy()[:, 0]), 4 * R * np.arange(8) + 0.4 * 5e-4, atol=1e-12
        )
    assert replays["boundary"] == 0 and replays["exact only"] >= 5


def test_a_graph_refused_at_launch_falls_back_to_host_decided_rebuilds(device, monkeypatch):
    """On an H100 the conditional-rebuild graph captured but failed to instantiate ("invalid argument").
    The block must be redone with host-decided rebuilds, nothing lost, and later solvers on the device
    must start that way. The failure is simulated here by making the first conditional launch raise."""
    import warp as wp

    from warpdem.scenes import granular_column
    from warpdem.solver import GraphSupport

    support = GraphSupport()  # this test's own record of refusing devices
    real_launch = wp.capture_launch
    refused = []

    def launch_refusing_conditionals(graph, *args, **kwargs):
        if active.rebuild_in_graph:
            refused.append(True)
            raise RuntimeError("Graph creation error: invalid argument (simulated)")
        return real_launch(graph, *args, **kwargs)

    results = []
    for simulate in (False, True):
        model = granular_column(200, clump_fraction=0.2, seed=5, spacing_factor=1.1).finalize(device)
        state = model.state()
        active = Solver(model, skin=2e-6, deterministic=True, steps_per_block=25, graph_support=support)
        active.rebuild_in_graph = False if not simulate else True
        if simulate:
            monkeypatch.setattr(wp, "capture_launch", launch_refusing_conditionals)
        active.advance(state, 400)
        results.append((state.body_q.numpy(), state.body_v.numpy()))
    monkeypatch.setattr(wp, "capture_launch", real_launch)
    assert refused == [True] and not active.rebuild_in_graph and "simulated" in active.graph_error
    assert not Solver(model, graph_support=support).rebuild_in_graph  # remembered for the device
    assert Solver(model, graph_support=GraphSupport()).rebuild_in_graph  # by that registry only
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_moving_wall_far_away_still_meets_the_sphere(device):
    """Particles far from every wall skip the wall kernel until a rebuild; a moving wall must trigger
    rebuilds itself (it may not sneak up on a particle that was far at the last one)."""
    builder = ModelBuilder()
    m = builder.add_material(MAT)
    s = builder.add_sphere((0.0, 0.0, 0.0), R, m)
    builder.add_plane((-0.01, 0.0, 0.0), (1.0, 0.0, 0.0), m, velocity=(20.0, 0.0, 0.0))  # 10 mm away
    model = builder.finalize(device)
    state = model.state()
    solver = Solver(model, damping=0.0, dt=2e-7)
    solver.advance(state, 3_000)  # the wall travels 12 mm: it reaches and pushes the sphere
    assert state.body_v.numpy()[model.body_index(s)][0] > 10.0
    assert solver.rebuild_count > 10


def test_an_escaped_particle_meets_nothing_and_forces_no_rebuilds(device):
    """SolverOptions.escape_radius: a sphere fired along x at a resting one 12 mm away. Without an escape
    radius it hits it and stops (equal masses, no damping: the other takes its momentum), and the skin
    check rebuilds the list all the way. With a 5 mm escape radius it has escaped before it gets there
    (wholly outside 5 mm): it passes through the other, keeps its velocity, and forces no rebuild after.
    """
    outcome = {}
    for escape in (None, 5e-3):
        builder = ModelBuilder()
        m = builder.add_material(MAT)
        shot = builder.add_sphere((0.0, 0.0, 0.0), R, m, velocity=(5.0, 0.0, 0.0))
        target = builder.add_sphere((12e-3, 0.0, 0.0), R, m)
        model = builder.finalize(device)
        state = model.state()
        solver = Solver(model, damping=0.0, dt=2e-7, escape_radius=escape)
        solver.advance(state, 20_000)  # 20 mm of flight
        v = state.body_v.numpy()
        outcome[escape] = (v[model.body_index(shot)][0], v[model.body_index(target)][0], solver.rebuild_count)
    shot_v, target_v, rebuilds = outcome[None]
    assert shot_v == pytest.approx(0.0, abs=0.05) and target_v == pytest.approx(5.0, rel=0.01)
    shot_v, target_v, escaped_rebuilds = outcome[5e-3]
    assert shot_v == 5.0 and target_v == 0.0  # no contact at all: both exactly as they started
    # rebuilds only until the shot is wholly outside the radius: a quarter of the skin (0.2 R) per rebuild
    assert escaped_rebuilds <= (5e-3 + R) / (0.25 * 0.2 * R) + 2 < rebuilds


def test_an_escape_radius_needs_gravity_along_the_axis():
    builder = ModelBuilder(gravity=(1.0, 0.0, -9.81))
    builder.add_sphere((0.0, 0.0, 0.0), R, builder.add_material(MAT))
    with pytest.raises(ValidationError, match=r"escape_radius = 0.01 m needs gravity along z only"):
        Solver(builder.finalize("cpu"), escape_radius=0.01)
    with pytest.raises(ValidationError, match=r"escape_radius \[m\]"):
        SolverOptions(escape_radius=-1.0)
