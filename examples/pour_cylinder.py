"""Pour spheres and four-pebble clumps into a cylinder; writes USD frames and an HDF5 checkpoint.

    python examples/pour_cylinder.py [--device cuda] [--bodies 20000] [--out out/pour]

The same scene as ``warpdem demo``, written out step by step with the Python API.
"""

import argparse
from pathlib import Path

import warp as wp

from warpdem.io.usd import UsdWriter
from warpdem.record import save_checkpoint
from warpdem.scenes import granular_column
from warpdem.solver import Solver


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default=None)
    parser.add_argument("--bodies", type=int, default=2000)
    parser.add_argument("--out", default="out/pour")
    parser.add_argument("--time", type=float, default=0.05, help="simulated time [s]")
    args = parser.parse_args()
    wp.init()
    device = args.device or ("cuda" if wp.is_cuda_available() else "cpu")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    builder = granular_column(
        args.bodies, clump_fraction=0.15, seed=1, spacing_factor=1.15, youngs_modulus=5e7
    )
    model = builder.finalize(device)
    state = model.state()
    solver = Solver(model)  # automatic timestep, local damping 0.08
    with UsdWriter(out / "pour.usda", model) as usd:
        usd.write_frame(state)
        while state.time < args.time:
            solver.advance(state, 500)
            usd.write_frame(state)
            n = solver.contact_count(state)
            print(f"t = {state.time * 1e3:7.2f} ms  step {state.step:7d}  contacts {n}")
    save_checkpoint(out / "pour.h5", model, state, solver.options)
    print(f"wrote {out / 'pour.usda'} and {out / 'pour.h5'}")


if __name__ == "__main__":
    main()
