"""Deterministic mode's pebble -> clump reduction in fixed chunks (kernels/contacts.py)."""

import numpy as np

from warpdem.builder import ModelBuilder
from warpdem.kernels.contacts import BODY_GATHER_CHUNK, body_gather_chunks
from warpdem.materials import Material
from warpdem.solver import Solver

MAT = Material("test", density=2200.0, youngs_modulus=20.4e9, poisson_ratio=0.2, friction=0.5)
R = 1.33e-3


def test_chunks_cover_every_body_in_pebble_order():
    counts = np.array([1, 2 * BODY_GATHER_CHUNK + 5, BODY_GATHER_CHUNK, 3])
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    chunks = body_gather_chunks(starts, counts)
    assert chunks.split_body.tolist() == [1]  # only the body above one chunk takes the second pass
    assert chunks.split_chunk_count.tolist() == [3]
    first = chunks.split_chunk_start[0]
    assert chunks.chunk_body.tolist() == [0, -1, -1, -1, 2, 3]
    np.testing.assert_array_equal(chunks.chunk_particle_count[first : first + 3], [32, 32, 5])
    # Chunks tile the pebbles of every body once, in order.
    ranges = zip(chunks.chunk_particle_start, chunks.chunk_particle_count, strict=True)
    covered = np.concatenate([np.arange(s, s + n) for s, n in ranges])
    np.testing.assert_array_equal(covered, np.arange(counts.sum()))


def _slab_on_spheres(device):
    """A free 10 x 10-pebble slab clump (100 pebbles: four chunks) pressed into a layer of spheres on a
    floor: the slab's force sums over more than one chunk, the spheres' and the floor's contacts too."""
    builder = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    m = builder.add_material(MAT)
    grid = np.stack(np.meshgrid(np.arange(10), np.arange(10), [0], indexing="ij"), -1).reshape(-1, 3)
    pebbles = grid * 1.9 * R
    slab = builder.add_clump_template(pebbles - pebbles.mean(axis=0), np.full(len(pebbles), R))
    # Spheres under every second pebble, shifted by up to R/10 so that the lever arms differ.
    under = pebbles.reshape(10, 10, 3)[::2, ::2].reshape(-1, 3)
    shift = np.random.default_rng(1).uniform(-0.1 * R, 0.1 * R, (len(under), 3)) * (1, 1, 0)
    builder.add_spheres(under + shift + (0, 0, 0.99 * R), R, m)  # 1 % of R into the floor
    # Over the spheres by 1 % of R, spinning: forces and lever arms differ pebble by pebble.
    builder.add_clump(slab, pebbles.mean(axis=0) + (0, 0, 2.97 * R), m, angular_velocity=(3.0, -2.0, 1.0))
    builder.add_plane((0, 0, 0), (0, 0, 1), m)
    return builder.finalize(device)


def test_chunked_gather_matches_the_atomic_sums_and_repeats_bit_for_bit(device):
    model = _slab_on_spheres(device)
    assert int(model.body_particle_count.numpy().max()) > 3 * BODY_GATHER_CHUNK
    forces = {}
    for deterministic in (False, True):
        state = model.state()
        solver = Solver(model, dt=2e-7, deterministic=deterministic)
        solver.advance(state, 1)
        forces[deterministic] = (state.body_force.numpy(), state.body_torque.numpy())
    assert solver.split_body_count == 1  # the slab went through the chunk pass
    for fast, fixed in zip(forces[False], forces[True], strict=True):
        assert np.abs(fast).max() > 0  # contacts act
        # The same contact forces summed in another order: rounding alone (~1e-16 per addition).
        np.testing.assert_allclose(fixed, fast, rtol=0.0, atol=1e-12 * np.abs(fast).max())
    # Repeats bit for bit. On CUDA this is the chunked gather's purpose (atomic sums in thread order
    # differ from run to run); on the CPU Warp's atomics are sequential, so the atomic path would repeat
    # too and this part shows only that a run is repeatable. The third run starts with the slab 1e-15 m
    # away (rounding-sized): the comparison must see such a difference after 200 steps.
    runs = []
    for nudge in (False, False, True):
        state = model.state()
        if nudge:
            # The slab up by 1e-15 m (test_engine._nudge says why that size; one body: no translation).
            q = state.body_q.numpy()
            q[int(np.argmax(model.body_particle_count.numpy())), 2] += 1.0e-15
            state.body_q.assign(q)
        Solver(model, dt=2e-7, deterministic=True).advance(state, 200)
        runs.append((state.body_q.numpy(), state.body_v.numpy(), state.body_force.numpy()))
    for a, b in zip(runs[0], runs[1], strict=True):
        np.testing.assert_array_equal(a, b)
    # Control arm on the motion (the forces at step 200 are the weights alone: the slab has bounced off).
    for a, b in zip(runs[0][:2], runs[2][:2], strict=True):
        assert not np.array_equal(a, b)


def _imploding_cube(device):
    """216 spheres on a lattice 2.4 R apart (no candidate pair at the start: the gap exceeds the 0.2 R
    skin), each moving to the centre at 1,000/s x its offset (relative speed of neighbours 3.2 m/s),
    with seeded noise of 0.3 m/s, above a floor: the candidate pairs grow from 0 to 540 within 800
    steps, so a pair buffer started at 8 slots overflows in mid-run and blocks are redone."""
    builder = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    m = builder.add_material(MAT)
    side = 6
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (grid - (side - 1) / 2) * 2.4 * R
    noise = np.random.default_rng(0).normal(0.0, 0.3, x.shape)
    for p, dv in zip(x, noise, strict=True):
        builder.add_sphere(p + (0, 0, 20 * R), R, m, velocity=tuple(-1000.0 * p + dv))
    builder.add_plane((0, 0, 0), (0, 0, 1), m)
    return builder.finalize(device)


def test_deterministic_runs_repeat_through_pair_buffer_overflows(device):
    """A block whose rebuild overflowed the pair buffers runs to its end before it is redone with grown
    buffers; its per-particle gather must not read past the buffers meanwhile (the offsets count pairs
    that have no slot). Measured before that read was bounded (2026-12-17, the 2-core CPU): two runs of
    this scene in one process grew the buffers to 540 and 1,040 slots, after 103 and 76 rebuilds (other
    pairs of runs: 55 and 118, 57 and 55 rebuilds), and the Φ30 mm specimen's deterministic build gave
    941 to 947 mortar spheres. Now both runs (1,040 slots, 26 rebuilds), and a third whose
    buffers were large enough from the start, agree to the bit (the third in everything but the pair
    buffers' size), and all three count the same rebuilds: those of overflowed or redone attempts do not
    count."""
    model = _imploding_cube(device)
    runs = []
    for capacity in (8, 8, 100_000):
        state = model.state(capacity)
        solver = Solver(model, steps_per_block=50, deterministic=True)
        solver.prepare(state)
        prepared = state.pair_capacity
        solver.advance(state, 800)
        runs.append((state.arrays(), solver.rebuild_count, dict(solver.stats), prepared))
    (
        (first, rebuilds, stats, prepared),
        (second, rebuilds2, stats2, _),
        (large, large_rebuilds, _, large_prepared),
    ) = runs
    # The path under test ran: the buffers (8 slots after preparing) grew in mid-run, blocks were redone
    # (a graph capture per new buffer layout); the large buffers (1,024 slots) never overflowed.
    assert prepared == 8 and first["pair_j"].shape[0] > 540 and stats["graph_captures"] > 2
    assert large["pair_j"].shape[0] == large_prepared >= 540 and int(first["pair_offsets"][-1]) == 540
    assert rebuilds == rebuilds2 == large_rebuilds and stats == stats2
    for name, value in first.items():
        np.testing.assert_array_equal(value, second[name], err_msg=name)
        if not name.startswith("pair_") or name == "pair_offsets":
            np.testing.assert_array_equal(value, large[name], err_msg=name)
    count = 540
    for name in ("pair_i", "pair_j", "pair_shear"):
        np.testing.assert_array_equal(first[name][:count], large[name][:count], err_msg=name)
    assert np.abs(first["pair_shear"]).max() > 0  # contacts with shear history formed


def test_a_restored_block_start_gathers_over_its_own_pair_list(device):
    """Deterministic mode gathers a particle's pair results through the pair list transposed by second
    particle (the columns). A block put back to its start (after a pair-buffer overflow, a replay in
    host-decided mode, or an unstable block redone at half the step) gets back the pair list of that
    start, so its columns must be those of that list too, not of the last rebuild of the attempt that
    is being redone. Control: the last block rebuilt its list, so the two column sets differ."""
    model = _imploding_cube(device)
    state = model.state()
    solver = Solver(model, steps_per_block=50, deterministic=True)
    solver.advance(state, 300)
    at_block_start = solver.rebuild_count
    solver.advance(state, 50)  # the 7th block; the pairs form in it
    nl = solver.neighbours
    end_columns = (nl.column_offsets.numpy().copy(), nl.column_pairs.numpy().copy())
    end_count, end_q = solver.rebuild_count, state.body_q.numpy().copy()
    assert end_count > at_block_start
    solver.blocks.restore_block(state)  # back to the start of the last block (step 300)
    assert state.step == 300
    restored = (nl.column_offsets.numpy().copy(), nl.column_pairs.numpy().copy())
    nl.build_columns(state)  # the columns of the restored list, built afresh
    np.testing.assert_array_equal(restored[0], nl.column_offsets.numpy())
    np.testing.assert_array_equal(restored[1], nl.column_pairs.numpy())
    assert not np.array_equal(end_columns[0], restored[0])  # control: the last block changed the list
    # The block's own rebuilds no longer count, since it will be redone. A rebuild that the previous
    # block requested may already be part of the restored start: with graphs but host-decided rebuilds
    # (CUDA devices that refuse the rebuild inside a graph) it runs before the block's snapshot, and
    # the redo does not repeat it. Either way the redone block ends where the first try did, and its
    # rebuilds are counted once.
    assert at_block_start <= solver.rebuild_count < end_count
    solver.advance(state, 50)
    assert solver.rebuild_count == end_count
    np.testing.assert_array_equal(state.body_q.numpy(), end_q)


def test_a_pair_list_copied_into_the_same_state_gets_its_own_columns(device):
    """The columns are rebuilt when another pair list is copied into the State the solver last saw
    (State.assign, as a user restoring a saved state does), not only when a new State object comes:
    the prepared columns equal those built afresh for the copied list. Control: the list had changed."""
    model = _imploding_cube(device)
    state = model.state()
    solver = Solver(model, steps_per_block=50, deterministic=True)
    solver.advance(state, 300)
    saved = state.clone()
    solver.advance(state, 50)  # the pairs form: the list changes
    nl = solver.neighbours
    late = (nl.column_offsets.numpy().copy(), nl.column_pairs.numpy().copy())
    state.assign(saved)
    solver.prepare(state)
    prepared = (nl.column_offsets.numpy().copy(), nl.column_pairs.numpy().copy())
    nl.build_columns(state)
    np.testing.assert_array_equal(prepared[0], nl.column_offsets.numpy())
    np.testing.assert_array_equal(prepared[1], nl.column_pairs.numpy())
    assert not np.array_equal(late[0], prepared[0])  # control: the columns had to change
