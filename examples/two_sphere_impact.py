"""Two mortar spheres collide head-on: contact time and restitution against the closed form.

    python examples/two_sphere_impact.py [--device cuda]

Prints the measured contact time next to pi sqrt(m*/k) and writes the approach as USD frames.
"""

import argparse
import math
from pathlib import Path

import warp as wp

from warpdem.builder import ModelBuilder
from warpdem.io.usd import UsdWriter
from warpdem.materials import MORTAR_CA
from warpdem.solver import Solver


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default="out/impact")
    args = parser.parse_args()
    wp.init()
    r, v = 1.33e-3, 0.5
    builder = ModelBuilder()
    mortar = builder.add_material(MORTAR_CA)
    a = builder.add_sphere((0, 0, 0), r, mortar, velocity=(v, 0, 0))
    b = builder.add_sphere((2 * r + 2e-6, 0, 0), r, mortar, velocity=(-v, 0, 0))
    model = builder.finalize(args.device)
    m = MORTAR_CA.density * 4 / 3 * math.pi * r**3
    k = MORTAR_CA.normal_stiffness(r) / 2  # two equal entity stiffnesses in series
    expected = math.pi * math.sqrt(0.5 * m / k)
    state = model.state()
    solver = Solver(model, dt=expected / 200, damping=0.0)
    ia, ib = model.body_index(a), model.body_index(b)
    touching_steps = 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with UsdWriter(out / "impact.usda", model) as usd:
        for _ in range(800):
            solver.advance(state, 1)
            x = state.body_q.numpy()
            touching_steps += int(x[ib, 0] - x[ia, 0] < 2 * r)
            usd.write_frame(state)
    vel = state.body_v.numpy()
    print(
        f"contact time: {touching_steps * expected / 200:.4e} s (whole steps), closed form {expected:.4e} s"
    )
    print(f"restitution : {(vel[ib, 0] - vel[ia, 0]) / (2 * v):.6f} (closed form 1)")
    print(f"wrote {out / 'impact.usda'}")


if __name__ == "__main__":
    main()
