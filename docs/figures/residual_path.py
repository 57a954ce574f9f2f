"""Draw the residual path of a mortar bond (docs/figures/residual_path.png).

    python docs/figures/residual_path.py

Two Group-CA mortar spheres: opened past tensile failure to ~5 delta_p, partly closed, reopened past
the old maximum, then closed into compression: the same path as the ``residual-unload-reload`` case.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from warpdem.verification.bond import DT, MORTAR, NORMAL, _open_past_failure, _Rig  # noqa: E402


def main() -> None:
    rig = _Rig("cpu", 1)
    inc = _open_past_failure(rig)
    v = inc / DT * NORMAL
    openings, forces = [], []
    for velocity, steps in ((v, 100), (v, 500), (-v, 300), (v, 600), (-3.0 * v, 330)):
        rig.drive(0, velocity=velocity)
        rec = rig.run(steps)
        g = rig.geometry(rec, 0)
        f, _ = rig.reaction(rec, 0)
        openings.append(g["opening"])
        forces.append(np.einsum("ij,ij->i", f, g["n"]))  # the bond pulls A towards B in tension: F_n > 0
    delta = np.concatenate(openings)
    force = np.concatenate(forces)
    delta_p = MORTAR["tensile_opening"]
    peak = MORTAR["area"] * MORTAR["tensile_strength"]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.plot(delta / delta_p, force / peak, lw=1.5, color="#b03a2e", label="warpdem, two-ball bond")
    x = np.linspace(1.0, delta.max() / delta_p, 200)
    ax.plot(x, x**-0.7, "k--", lw=1, label=r"$\bar A\bar\sigma_t(\delta/\delta_p)^{-0.7}$ (Eq. 8)")
    ax.axhline(0, color="0.6", lw=0.5)
    ax.set_xlabel(r"opening $\delta/\delta_p$")
    ax.set_ylabel(r"normal force $F_n/(\bar A\bar\sigma_t)$ (tension +)")
    ax.set_ylim(-1.2, 1.15)
    ax.set_title("Residual state of a mortar bond: open, close, reopen, compress")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    out = Path(__file__).with_suffix(".png")
    fig.savefig(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
