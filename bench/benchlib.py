"""What every benchmark measures the same way: timed steps after a warm-up, and the common JSON fields."""

from __future__ import annotations

import time

import warp as wp


def time_steps(solver, state, device, warmup: int, steps: int) -> float:
    """Seconds for ``steps`` steps after ``warmup`` untimed ones (the device synchronised around them)."""
    solver.advance(state, warmup)
    wp.synchronize_device(device)
    start = time.perf_counter()
    solver.advance(state, steps)
    wp.synchronize_device(device)
    return time.perf_counter() - start


def loaded_kernel_modules() -> list[str]:
    """Names of the Warp modules that were compiled and loaded so far (on any device).

    warpdem's kernel modules are named by the features they were specialised on
    (``warpdem_contacts_c{clumps}b{bonds}...``, ``warpdem_bonds_...``), so the list shows which code a
    scene actually compiled: a granular scene loads no ``warpdem_bonds_*`` module, and a sphere-only
    scene only ``..._c0...`` variants (no clump code).
    """
    from warp._src.context import user_modules  # no public registry in warp-lang 1.19

    return sorted(name for name, module in user_modules.items() if getattr(module, "execs", None))


def specialisation_fields() -> dict:
    """What the loaded modules say about the scene's compiled code (bench JSON fields)."""
    names = [n for n in loaded_kernel_modules() if n.startswith("warpdem")]
    return {
        "kernel_modules": names,
        "bond_code_loaded": any(n.startswith("warpdem_bonds") or "b1" in n.split("_")[-1] for n in names),
        "clump_code_loaded": any(n.split("_")[-1].startswith("c1") for n in names),
    }


def common_fields(model, solver, state, device, steps: int, seconds: float) -> dict:
    """Device, sizes, µs/step, particle-steps/s, graph mode and peak memory of one timed run."""
    dev = wp.get_device(device)
    return {
        "device": dev.name if dev.is_cuda else "cpu",
        "particles": model.particle_count,
        "contacts": solver.contact_count(state),
        "precision": "float64",
        "deterministic": solver.features.deterministic,
        "steps": steps,
        "dt": float(state.dt.numpy()[0]),
        "us_per_step": seconds / steps * 1e6,
        "particle_steps_per_s": model.particle_count * steps / seconds,
        "graph": solver.use_graph,
        "rebuild_in_graph": solver.rebuild_in_graph,
        "graph_error": solver.graph_error,
        "peak_memory_mb": wp.get_mempool_used_mem_high(dev) / 2**20 if dev.is_cuda else None,
        **specialisation_fields(),
    }


def kernel_profile(solver, state, steps: int) -> dict:
    """Time per kernel [us/step] over ``steps`` steps: GPU time from CUDA activity timing on CUDA; on the
    CPU, the wall time of each launch (CPU launches run to completion before they return).

    The steps are launched directly, not as graphs: measured on an H100 (warp 1.19), the activity
    timing records no kernel inside a replayed graph, so a graph-launched profile lists only the
    between-block kernels. A kernel's own time does not depend on how it was launched.
    """
    graphs = solver.use_graph
    solver.use_graph = False
    totals: dict = {}
    try:
        if solver.device.is_cuda:
            wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
            solver.advance(state, steps)
            for r in wp.timing_end():
                name = r.name.split("_cuda_kernel")[0].replace("make_", "")
                totals[name] = totals.get(name, 0.0) + r.elapsed * 1e3 / steps
        else:
            launch = wp.launch

            def timed_launch(kernel, *args, **kwargs):
                start = time.perf_counter()
                result = launch(kernel, *args, **kwargs)
                name = kernel.key.replace("make_", "")
                totals[name] = totals.get(name, 0.0) + (time.perf_counter() - start) * 1e6 / steps
                return result

            wp.launch = timed_launch
            try:
                solver.advance(state, steps)
            finally:
                wp.launch = launch
    finally:
        solver.use_graph = graphs
    return dict(sorted(((k, round(v, 2)) for k, v in totals.items()), key=lambda kv: -kv[1]))


def specimen_for(path, device, preset: str = "CA", scale: float = 1.0, seed: int = 0):
    """(model, state, label) of a specimen file ``path``, or of the preset built at ``scale`` and ``seed``
    when ``path`` is None: each benchmark case starts from a fresh copy."""
    from warpdem.record import load_checkpoint
    from warpdem.specimen.build import build_specimen

    if path:
        model, state, _ = load_checkpoint(path, device)
        return model, state, str(path)
    result = build_specimen(preset, scale=scale, seed=seed, device=device, progress=False)
    return result.model, result.state, f"{preset} scale {scale} seed {seed}"
