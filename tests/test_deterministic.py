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
