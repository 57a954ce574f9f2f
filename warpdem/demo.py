"""The default demo scene: spheres and four-pebble clumps poured into a cylinder under gravity.

The demo shows the engine (neighbour search, contacts, clumps, walls, output) on a scene that moves
visibly in a few seconds: its materials are softened to E = 50 MPa (the concrete materials' 20-73 GPa
would take ~40x more steps for the same pour). The concrete tests live in ``warpdem run``.

``warpdem demo`` runs it and writes, in the output folder:

* ``demo.usdc`` — time-sampled particles by phase (open with usdview, Omniverse or Blender); a binary
  crate, 3.5x smaller than the same stage as text (measured 2026-12-17 on the default CPU scene, 2,849
  particles, 41 frames of made-up motion: 1.4 MB against 5.1 MB);
  ``usd="demo.usda"`` writes text;
* ``demo.h5`` — an HDF5 checkpoint of Model + State at the end (``warpdem.record.load_checkpoint``);
* ``demo.json`` — what ran: device, bodies, particles, steps, timestep, wall time, final contacts.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import warp as wp


def run_demo(
    device: str | None = None,
    out_dir: str = "out/demo",
    bodies: int | None = None,
    frames: int = 40,
    seed: int = 1,
    simulated_time: float = 0.1,
    usd: str = "demo.usdc",
) -> dict:
    """Pour a column of spheres and clumps and record it.

    Args:
        device: Warp device (default: CUDA if present, else CPU).
        out_dir: folder for the USD stage, ``demo.h5`` and ``demo.json`` (created).
        bodies: number of bodies (default: 2000 on the CPU, 40000 on CUDA).
        frames: USD frames written, evenly spaced in time, >= 1.
        seed: random seed of the scene.
        simulated_time: [s] of pouring to simulate.
        usd: the USD stage's file name in ``out_dir`` (or a path); its suffix picks the format:
            ``.usdc`` or ``.usd`` (binary crate, the default) or ``.usda`` (text).

    Returns:
        The summary written to ``demo.json``.
    """
    from tqdm import tqdm

    from .io.usd import UsdWriter
    from .record import save_checkpoint
    from .scenes import granular_column
    from .solver import Solver

    if frames < 1:
        raise ValueError(f"frames = {frames}; allowed: >= 1")
    if Path(usd).suffix.lower() not in (".usdc", ".usd", ".usda"):
        raise ValueError(f"usd = {usd!r}; allowed: a file name ending in .usdc, .usd or .usda")
    device = device or ("cuda" if wp.is_cuda_available() else "cpu")
    is_cuda = wp.get_device(device).is_cuda
    bodies = bodies or (40_000 if is_cuda else 2_000)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    model = granular_column(
        bodies, clump_fraction=0.15, seed=seed, spacing_factor=1.15, youngs_modulus=5.0e7
    ).finalize(device)
    state = model.state()
    solver = Solver(model)
    solver.prepare(state)
    block = solver.options.steps_per_block
    usd_path = out / usd  # an absolute ``usd`` replaces ``out`` (pathlib's join)
    frame_interval = simulated_time / frames
    bar = tqdm(total=frames, unit="frame", desc=f"demo on {device}")
    with UsdWriter(usd_path, model) as writer, bar:
        writer.write_frame(state)
        for frame in range(1, frames + 1):
            # Blocks until the frame's time; the step shrinks as contacts form, so count time, not steps.
            while state.time < frame * frame_interval:
                solver.advance(state, block)
            writer.write_frame(state)
            bar.update(1)
    total_steps = state.step
    h5_path = out / "demo.h5"
    save_checkpoint(h5_path, model, state, solver.options)
    summary = {
        "device": str(model.device),
        "bodies": model.body_count,
        "particles": model.particle_count,
        "steps": total_steps,
        "dt": float(state.dt.numpy()[0]),
        "simulated_time": state.time,
        "contacts": solver.contact_count(state),
        "wall_seconds": time.perf_counter() - start,
        "usd": str(usd_path),
        "checkpoint": str(h5_path),
    }
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(
        f"demo: {model.body_count} bodies ({model.particle_count} particles) on {model.device}, "
        f"{total_steps} steps of {summary['dt']:.3g} s in {summary['wall_seconds']:.1f} s"
    )
    print(f"  USD stage : {usd_path}  (usdview {usd_path})")
    print(f"  checkpoint: {h5_path}")
    print(f"  summary   : {out / 'demo.json'}")
    return summary
