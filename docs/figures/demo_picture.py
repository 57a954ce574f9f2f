"""Picture of the demo's last frame (docs/figures/demo.png), from the HDF5 checkpoint `warpdem demo` writes.

warpdem demo --out out/demo && python docs/figures/demo_picture.py out/demo/demo.h5
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from warpdem.model import Phase  # noqa: E402
from warpdem.record import load_checkpoint  # noqa: E402


def main(path: str) -> None:
    model, state, _ = load_checkpoint(path, device="cpu")
    x = state.particle_x.numpy() * 1e3
    r = model.particle_radius.numpy() * 1e3
    phase = model.particle_phase.numpy()
    front = x[:, 1] < 0.0  # a cutaway: the half facing the viewer
    fig = plt.figure(figsize=(4.2, 5.6), dpi=110)
    ax = fig.add_subplot(projection="3d")
    colours = {Phase.MORTAR: "#b9ad96", Phase.AGGREGATE: "#3b3b40"}
    for p, colour in colours.items():
        sel = front & (phase == p)
        ax.scatter(
            x[sel, 0],
            x[sel, 1],
            x[sel, 2],
            s=(r[sel] * 5.5) ** 2,
            c=colour,
            depthshade=True,
            edgecolors="none",
            label=Phase(p).name.lower(),
        )
    ax.set_box_aspect(np.ptp(x, axis=0))
    ax.view_init(elev=12, azim=-90)
    ax.set_axis_off()
    ax.legend(loc="upper right", fontsize=8, frameon=False)
    ax.set_title(
        f"warpdem demo: {model.body_count} bodies, t = {state.time * 1e3:.0f} ms (cutaway)", fontsize=9
    )
    out = Path(__file__).with_name("demo.png")
    fig.savefig(out, bbox_inches="tight")
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "out/demo/demo.h5")
