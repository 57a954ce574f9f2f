"""Pictures of a specimen (issue 4): a PNG of the mid-plane slice coloured by phase, a PNG of the axial
profile (bond capacity of cross-sections, solid fraction of slabs), and USD stages of all phases and of
the aggregates + platens only (the paper's Fig. 3).

``write_specimen_pictures(model, state, stem)`` writes ``<stem>_slice.png``, ``<stem>_profile.png``,
``<stem>.usdc`` and ``<stem>_aggregates.usdc`` (the USD files need usd-core; without it they are skipped
and the function says so in its return value). The USD stages are in metres (metersPerUnit 1), as every
other stage warpdem writes (demo, loading tests), so that stages opened together line up; the PNGs are
labelled in millimetres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.usd import PHASE_COLORS
from ..model import Model, Phase, State
from .profile import axial_profile, plot_axial_profile


def plot_mid_plane_slice(model: Model, state: State, path, title: str = "") -> Path:
    """Particles cut by the plane y = centre, drawn as their cut circles (radius sqrt(r² − dy²)) in the
    x–z plane, coloured by phase."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Patch

    x = state.particle_x.numpy()
    r = model.particle_radius.numpy()
    phase = model.particle_phase.numpy()
    spec = phase != Phase.PLATEN
    y0 = 0.5 * (x[spec, 1].min() + x[spec, 1].max())
    dy = x[:, 1] - y0
    cut = np.abs(dy) < r
    cut_r = np.sqrt(np.maximum(r[cut] ** 2 - dy[cut] ** 2, 0.0))
    known = {int(p) for p in Phase}
    colours = [PHASE_COLORS[Phase(int(p)) if int(p) in known else Phase.OTHER] for p in phase[cut]]
    circles = [
        Circle((1e3 * cx, 1e3 * cz), 1e3 * cr) for cx, cz, cr in zip(x[cut, 0], x[cut, 2], cut_r, strict=True)
    ]
    height = 1e3 * (x[:, 2].max() - x[:, 2].min())
    width = 1e3 * (x[:, 0].max() - x[:, 0].min())
    fig, ax = plt.subplots(figsize=(2.0 + 6.0 * width / max(height, 1e-9), 8.0))
    ax.add_collection(PatchCollection(circles, facecolors=colours, edgecolors="none"))
    # The cut particles' bounds; a scene that the plane misses (a few loose spheres) gets all particles'.
    shown = cut if np.any(cut) else np.ones_like(cut)
    ax.set_xlim(1e3 * (x[shown, 0] - r[shown]).min(), 1e3 * (x[shown, 0] + r[shown]).max())
    ax.set_ylim(1e3 * (x[shown, 2] - r[shown]).min(), 1e3 * (x[shown, 2] + r[shown]).max())
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title(title or "mid-plane slice (y = centre)", fontsize=10)
    present = [p for p in Phase if np.any(phase[cut] == int(p))]
    ax.legend(handles=[Patch(color=PHASE_COLORS[p], label=p.name.lower().replace("_", " ")) for p in present],
              loc="upper right", fontsize=7, framealpha=0.9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return Path(path)


def write_specimen_pictures(model: Model, state: State, stem, title: str = "", profile=None) -> dict:
    """Write the slice PNG, the axial-profile PNG (bonded specimens) and the two USD stages beside ``stem``
    (a path without suffix); ``title`` names the specimen in the PNG titles; ``profile``: its
    :class:`~warpdem.specimen.profile.AxialProfile` if already computed (else computed here). Returns
    {"slice": path, "profile": path or None, "usd": path or None, "usd_aggregates": path or None,
    "note": str}."""
    stem = Path(stem)
    named = f"{title}: " if title else ""
    out = {
        "slice": plot_mid_plane_slice(
            model, state, stem.with_name(stem.name + "_slice.png"), f"{named}mid-plane slice (y = centre)"
        ),
        "profile": None,
    }
    if model.bonds is not None:
        out["profile"] = plot_axial_profile(
            profile or axial_profile(model, state),
            stem.with_name(stem.name + "_profile.png"),
            f"{named}axial profile",
        )
    try:
        from ..io.usd import UsdWriter
    except ImportError as exc:  # pragma: no cover - usd.py imports pxr lazily
        out.update(usd=None, usd_aggregates=None, note=str(exc))
        return out
    try:
        for key, suffix, phases in (
            ("usd", ".usdc", None),
            ("usd_aggregates", "_aggregates.usdc", (Phase.AGGREGATE, Phase.PLATEN)),
        ):
            path = stem.with_name(stem.name + suffix)
            # Metres like the loading test's stage of the same specimen: a viewer composing the two (or
            # a script reading points) would otherwise meet a factor 1000 between them.
            with UsdWriter(path, model, meters_per_unit=1.0, phases=phases) as usd:
                usd.write_frame(state)
            out[key] = path
        out["note"] = ""
    except ImportError as exc:
        out.update(usd=None, usd_aggregates=None, note=f"no USD ({exc}; pip install usd-core)")
    return out
