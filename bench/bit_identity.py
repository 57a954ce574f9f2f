"""Bit-identity check for refactors: run a few CPU scenes and save every State array, the crack events,
rebuild counts, block statistics and loading series to an .npz; a later run compares with
np.array_equal (NaN equal to NaN), so a change that alters one bit of a trajectory shows.

    python bench/bit_identity.py save  [--out /tmp/warpdem_bits]   # before the change
    python bench/bit_identity.py check [--out /tmp/warpdem_bits]   # after it: exit 1 if any differ

Scenes: a granular column with clumps and a cylinder wall (atomic and deterministic sums; graph,
direct and host-decided rebuilds; energy tracking), a box of clumps at a fixed dt without damping, a
bonded lattice whose bonds fail (atomic and deterministic), the small specimen build (packing,
compaction, bonding), and short tension (deterministic) and compression (atomic) loading runs on it.
About 2 minutes on one idle CPU core with a warm kernel cache.
"""

import argparse
import os
import shutil
import sys
import time

import numpy as np
import warp as wp

wp.config.quiet = True

from warpdem import Solver  # noqa: E402
from warpdem.scenes import bonded_lattice_block, granular_column  # noqa: E402

R = 1.33e-3
MM = 1e-3
parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
parser.add_argument("mode", choices=("save", "check"))
parser.add_argument("--out", default="/tmp/warpdem_bits", help="folder of the reference and the run files")
args = parser.parse_args()
os.makedirs(args.out, exist_ok=True)
out = {}


def save(tag, state, solver=None):
    for name, arr in state.arrays().items():
        out[f"{tag}/{name}"] = np.asarray(arr)
    if solver is not None:
        ev = solver.crack_events()
        for k, v in ev.items():
            out[f"{tag}/ev_{k}"] = np.asarray(v)
        out[f"{tag}/rebuilds"] = np.array(solver.rebuild_count)
        out[f"{tag}/stats"] = np.array([solver.stats[k] for k in sorted(solver.stats)])
        out[f"{tag}/history"] = np.array(solver.bond_history).reshape(-1, 4)


def bonded_block(side=5, speed=0.3, seed=0):
    return bonded_lattice_block("cpu", side=side, speed=speed, seed=seed, radius=R)


t0 = time.time()
# 1. engine: clumps + cylinder walls, atomic / deterministic, graph / direct / host-decided rebuilds
for det in (False, True):
    for mode in ("graph", "direct", "host"):
        if det is False and mode == "host":
            continue
        model = granular_column(200, clump_fraction=0.3, seed=5, spacing_factor=1.1).finalize("cpu")
        state = model.state()
        solver = Solver(model, skin=2e-6, deterministic=det, steps_per_block=25, track_energy=True,
                        use_graph=mode != "direct")
        if mode == "host":
            solver.rebuild_in_graph = False
        solver.advance(state, 300)
        save(f"engine_{det}_{mode}", state, solver)
        out[f"engine_{det}_{mode}/energy"] = np.array(list(solver.energy_terms().values()))
        out[f"engine_{det}_{mode}/ke"] = np.array(solver.kinetic_energy(state))
        out[f"engine_{det}_{mode}/contacts"] = np.array(solver.contact_count(state))
# box container, fixed dt, damping off
model = granular_column(120, clump_fraction=0.5, seed=2, container="box").finalize("cpu")
state = model.state()
solver = Solver(model, dt=2e-7, damping=0.0, steps_per_block=50)
solver.advance(state, 200)
save("box", state, solver)
print("engine", time.time() - t0, flush=True)

# 2. bonded block with failures, atomic / deterministic, with a tiny event buffer (regrow)
for det in (False, True):
    model, state = bonded_block()
    solver = Solver(model, damping=0.0, deterministic=det)
    solver.advance(state, 300)
    save(f"bonds_{det}", state, solver)
    out[f"bonds_{det}/counts"] = np.array(list(solver.bond_counts(state).values()))
print("bonds", time.time() - t0, flush=True)

# 3. small specimen (build uses the solver) and short loading runs
from warpdem.loading import LoadingOptions, LoadingRun  # noqa: E402
from warpdem.record import load_checkpoint, save_checkpoint  # noqa: E402
from warpdem.solver import SolverOptions  # noqa: E402
from warpdem.specimen.build import build_specimen  # noqa: E402
from warpdem.specimen.gradation import Cylinder, Mix, MixComponent  # noqa: E402

# The small specimen of tests/test_specimen_build.py (SMALL): a cylinder of 30 x 30 mm.
SMALL_MIX = Mix(
    (
        MixComponent("aggregate 4", 8 * MM, 10 * MM, 8.0, "clump", "D"),
        MixComponent("fine aggregate", 4.75 * MM, 8 * MM, 8.0, "sphere", "sphere"),
    ),
    mortar_percent=84.0,
)
SMALL = (Cylinder(0.03, 0.03), SMALL_MIX)
specimen_file = os.path.join(args.out, "small.h5")
result = build_specimen(SMALL, seed=3, template_cache=os.path.join(args.out, "templates"), progress=False,
                        device="cpu")  # fmt: skip
save("specimen", result.state)
save_checkpoint(specimen_file, result.model, result.state, extra_attrs={"preset": "small", "seed": 3})
print("specimen", time.time() - t0, flush=True)

for test, det in (("tension", True), ("compression", False)):
    model, state, _ = load_checkpoint(specimen_file, "cpu")
    folder = os.path.join(args.out, f"run_{test}")
    shutil.rmtree(folder, ignore_errors=True)
    run = LoadingRun(model, state, LoadingOptions(test=test, rate_factor=40.0, max_steps=1500), folder,
                     SolverOptions(deterministic=det))
    run.run(progress=False)
    save(f"load_{test}", run.state, run.solver)
    series, cracks = run.arrays()
    for k, v in series.items():
        out[f"load_{test}/series_{k}"] = np.asarray(v)
print("loading", time.time() - t0, flush=True)

reference = os.path.join(args.out, "reference.npz")
if args.mode == "save":
    np.savez(reference, **out)
    print("saved", len(out), "arrays to", reference)
else:
    ref = np.load(reference)

    def same(name):
        return name in out and np.array_equal(ref[name], out[name], equal_nan=ref[name].dtype.kind in "fc")

    bad = [name for name in ref.files if not same(name)]
    extra = [name for name in out if name not in ref.files]
    print("compared", len(ref.files), "arrays; differ:", bad, "new:", extra)
    sys.exit(1 if bad or extra else 0)
