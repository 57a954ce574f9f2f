"""Figures, summary and USD stage of a loading test, all from ``DIR/results.h5`` (so ``warpdem report DIR``
regenerates them without re-running anything).

Files written into DIR:

* ``summary.json`` — keys of :data:`SUMMARY_KEYS` (issue 5), plus ``status``, ``stop_reason``,
  ``reached_peak`` (without a peak, the peak, crack propagation, residual and experiment keys are null
  and ``max_stress_mpa`` is the largest stress so far), ``quasi_static`` (the guard's numbers,
  :func:`warpdem.analysis.quasi_static_check`), ``strain_at_states``, ``crack_band`` (where along the axis
  the cracks gather, :func:`warpdem.analysis.crack_band`), ``platen_glue`` and the rest of the analysis;
* ``stress_strain.png`` (the paper's Fig. 13: with the experiment and Eq. 37 for compression of CA),
  ``cracks_vs_strain.png`` (Fig. 11), ``crack_maps.png`` (projections at crack propagation, peak and
  3 x peak strain, Fig. 10/12), ``displacement_slices.png`` (axial displacement in tension, radial in
  compression, on the mid-plane slice y ≈ 0, at the same three states);
* ``loading.usdc`` — see :mod:`warpdem.io.usd_loading` (needs usd-core; skipped with a message without it).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..analysis import analyse, crack_band, displacement_component, quasi_static_check
from ..bond_params import EXPERIMENT_CA
from ..model import Phase
from .run import max_measure_strain, read_frame, read_results

SUMMARY_KEYS = (
    "test", "preset", "device", "particles", "bonds", "steps", "dt", "wall_seconds", "peak_stress_mpa",
    "peak_strain", "crack_propagation_stress_mpa", "crack_propagation_ratio", "residual_stress_2x_peak_mpa",
    "cracks_total", "cracks_tensile", "cracks_shear", "cracks_compressive", "experiment",
)  # fmt: skip
MODE_COLORS = {0: "#d62728", 1: "#2ca02c", 2: "#1f77b4"}  # tensile red, compressive green, shear blue
MODE_NAMES = {0: "tensile", 1: "compressive", 2: "shear"}


def experiment_for(results: dict):
    """The experiment to compare with: Group CA compression (the only one docs/spec.md gives)."""
    group = results["meta"].get("group") or results["meta"].get("preset")
    if results["options"]["test"] == "compression" and group == "CA":
        return EXPERIMENT_CA
    return None


def summarise(results: dict) -> dict:
    """The summary dict of a run (module docstring)."""
    series = results["series"]
    progress = results["progress"]
    test = results["options"]["test"]
    floor, drop = progress.get("peak_floor", 0.0), results["options"].get("peak_drop", 0.9)
    analysis = analyse(series, test, experiment_for(results), peak_floor=floor, peak_drop=drop)
    volume = results["specimen"]["area_m2"] * results.get("h0", math.nan)
    quasi_static = quasi_static_check(series, volume, max_measure_strain(results["options"]), floor, drop)
    last = {k: (float(v[-1]) if len(v) else 0.0) for k, v in series.items()}
    states = key_states(results, analysis)
    summary = {
        "test": results["options"]["test"],
        "preset": results["meta"].get("preset"),
        "device": results["meta"].get("device_name", results["device"]),
        "particles": results["particle_count"],
        "bonds": results["bonds"],
        "steps": int(last.get("step", 0) - progress.get("start_step", 0)),
        "dt": results["dt"],
        "wall_seconds": progress["wall_seconds"],
        **{k: analysis[k] for k in ("peak_stress_mpa", "peak_strain", "crack_propagation_stress_mpa")},
        "crack_propagation_ratio": analysis["crack_propagation_ratio"],
        "residual_stress_2x_peak_mpa": analysis["residual_stress_2x_peak_mpa"],
        "cracks_total": int(last.get("cracks_total", 0)),
        "cracks_tensile": int(last.get("cracks_tensile", 0)),
        "cracks_shear": int(last.get("cracks_shear", 0)),
        "cracks_compressive": int(last.get("cracks_compressive", 0)),
        "experiment": analysis["experiment"],
        # beyond the fixed keys
        "reached_peak": analysis["reached_peak"],
        "max_stress_mpa": analysis["max_stress_mpa"],
        "max_stress_strain": analysis["max_stress_strain"],
        "quasi_static": quasi_static,
        "status": progress["status"],
        "stop_reason": progress["stop_reason"],
        "crack_propagation_strain": analysis["crack_propagation_strain"],
        "cracks_by_class": {
            "mortar": int(last.get("cracks_mortar", 0)),
            "itz": int(last.get("cracks_itz", 0)),
            "wall": int(last.get("cracks_wall", 0)),
        },
        "rate_factor": results["options"]["rate_factor"],
        "fast": bool(results["meta"].get("fast", False)),
        "mass_scale": results["specimen"].get("mass_scale", 1.0),
        "platen_layer_mass_scale": results["specimen"].get("platen_layer_mass_scale", 1.0),
        "platen_speed_m_per_s": results["meta"].get("platen_speed"),
        "area_m2": results["specimen"]["area_m2"],
        "strain_at_states": {name: s for name, (s, _) in states.items()},
        "scale": results["meta"].get("scale"),
        "seed": results["meta"].get("seed"),
        "warpdem_version": results["warpdem_version"],
        # where the wall time went (LoadingRun._add_time): seconds by phase, solver counters
        "timing": progress.get("timing", {}),
        # unstable blocks redone at half the step (warpdem.solver.recovery): step, dt before and after
        "timestep_recoveries": len(progress.get("recoveries", [])),
        "recoveries": progress.get("recoveries", []),
        "platen_glue": results["specimen"].get("platen_glue", "spring" if test == "tension" else "none"),
        "crack_band": _crack_band(results),
    }
    mortar = results["meta"].get("mortar")
    if mortar:  # a mortar test (warpdem.loading.mortar): its measured target and the error of the peak
        from ..specimen.mortar import mortar_result

        summary["mortar"] = mortar_result(summary, mortar["group"], mortar["test"])
    summary["calibration"] = calibration_of(results["meta"])
    return summary


def calibration_of(meta: dict) -> str | None:
    """The name of the calibration the specimen was built with (``None``: build_specimen's defaults, or a
    specimen file written without one): the run's own record, else its specimen summary's."""
    return meta.get("calibration") or (meta.get("specimen_summary") or {}).get("calibration")


def _crack_band(results: dict) -> dict:
    """analysis.crack_band over the specimen's height (its particle centres at the start, platens left
    out)."""
    specimen = results["particle_phase"] != int(Phase.PLATEN)
    z = results["x_start"][specimen, 2]
    position = results["cracks"].get("position", np.zeros((0, 3)))
    return crack_band(np.asarray(position).reshape(-1, 3)[:, 2], float(z.min()), float(z.max()))


def key_states(results: dict, analysis: dict) -> dict:
    """{name: (strain, frame index)} for crack propagation, peak and 3 x peak strain (``analysis``: any
    mapping with ``crack_propagation_strain`` and ``peak_strain``, e.g. the summary; the frames
    nearest those strains; a state the run did not reach is left out)."""
    frames = results["frames"]["strain"]
    out = {}
    if len(frames) == 0:
        return out
    wanted = {
        "crack_propagation": analysis["crack_propagation_strain"],
        "peak": analysis["peak_strain"],
        "triple_peak": 3.0 * analysis["peak_strain"],
    }
    for name, strain in wanted.items():
        if strain is None or not math.isfinite(strain) or strain > frames.max() * 1.05 + 1e-12:
            continue
        out[name] = (float(strain), int(np.argmin(np.abs(frames - strain))))
    return out


def text_summary(summary: dict) -> str:
    """The one-screen text the CLI prints at the end."""

    def f(value, fmt):
        return (
            "n/a" if value is None or (isinstance(value, float) and not math.isfinite(value)) else fmt % value
        )

    reason = summary["stop_reason"]
    # "interrupted (SIGTERM)" and "not quasi-static: ..." already start with the status
    status = reason if reason.startswith(summary["status"]) else f"{summary['status']} ({reason})"
    lines = [
        f"warpdem {summary['test']} test — {summary['preset'] or 'specimen file'} on {summary['device']}",
        f"  status            {status}",
        f"  particles / bonds {summary['particles']} / {summary['bonds']}",
        f"  steps             {summary['steps']} (dt {f(summary['dt'], '%.3e')} s), wall "
        f"{summary['wall_seconds']:.1f} s, rate factor {summary['rate_factor']:g}",
        f"  peak stress       {f(summary['peak_stress_mpa'], '%.3f')} MPa at strain "
        f"{f(summary['peak_strain'], '%.3e')}"
        if summary.get("reached_peak", True)
        else f"  peak stress       not reached: the stress was still rising (highest so far "
        f"{f(summary.get('max_stress_mpa'), '%.3f')} MPa at strain "
        f"{f(summary.get('max_stress_strain'), '%.3e')})",
        f"  crack propagation {f(summary['crack_propagation_stress_mpa'], '%.3f')} MPa "
        f"(ratio to peak {f(summary['crack_propagation_ratio'], '%.2f')})",
        f"  residual at 2 x peak strain {f(summary['residual_stress_2x_peak_mpa'], '%.3f')} MPa",
        f"  cracks            {summary['cracks_total']} (tensile {summary['cracks_tensile']}, shear "
        f"{summary['cracks_shear']}, compressive {summary['cracks_compressive']})",
    ]
    q = summary.get("quasi_static")
    if q:
        facts = (f"kinetic energy / work {f(q['ke_work_ratio'], '%.1e')}, platen imbalance "
                 f"{f(q['platen_imbalance'], '%.3f')}, {q['samples_to_peak']} samples to the "
                 f"{'peak' if summary.get('reached_peak', True) else 'end'}")  # fmt: skip
        verdict = "yes" if q["ok"] else "NO: " + "; ".join(q["failures"])
        lines.append(f"  quasi-static      {verdict} ({facts})")
    recoveries = summary.get("recoveries") or []
    if recoveries:
        steps = ", ".join(str(r["step"]) for r in recoveries)
        lines.append(f"  recoveries        {len(recoveries)} unstable blocks redone at half the step "
                     f"(at steps {steps}; dt now {recoveries[-1]['new_dt']:.4g} s)")  # fmt: skip
    t = summary.get("timing") or {}
    if "advance_seconds" in t:
        lines.append(
            f"  wall time         steps {t['advance_seconds']:.1f} s, "
            f"measurements {t['measure_seconds']:.1f} s, "
            f"checkpoints {t.get('checkpoint_seconds', 0.0):.1f} s; {t.get('rebuilds', 0)} rebuilds, "
            f"{t.get('replayed_blocks', 0)} of {t.get('blocks', 0)} blocks run twice"
            + (f"; {t['escaped_particles']} particles escaped" if t.get("escaped_particles") else "")
        )
    e = summary.get("experiment")
    if e:
        lines.append(
            f"  experiment {e['group']}: f_p {e['peak_stress_mpa']:.2f} MPa (error "
            f"{100 * e['peak_stress_rel_error']:+.1f} %), ε_p {e['peak_strain']:.2e} (error "
            f"{100 * e['peak_strain_rel_error']:+.1f} %), Eq. 37 RMS "
            f"{100 * e['curve_rms_rel_error']:.1f} % of f_p"
        )
    return "\n".join(lines)


#: ``warpdem run``'s exit status for the status a run ends with (warpdem.cli's docstring).
RUN_EXIT_CODES = {"finished": 0, "unstable": 2, "not quasi-static": 3, "interrupted": 130}


def print_verdict(test: str, out, status: str, stop_reason: str) -> int:
    """Print what a run's end status asks of its user (how to resume it, why its result cannot be
    trusted) and return ``warpdem run``'s exit status for it."""
    if status == "interrupted":
        print(f"  interrupted: continue with  warpdem run {test} --out {out} --resume")
    elif status == "unstable":
        print(f"  the run went unstable: {stop_reason}")
    elif status == "not quasi-static":
        # The bound on one solver block's strain already says what to lower; the end-of-run check does not.
        hint = "" if "lower the rate factor" in stop_reason else "; lower --rate-factor or --mass-scale"
        print(f"  the result cannot be trusted: {stop_reason}{hint}")
    return RUN_EXIT_CODES.get(status, 0)


# -- figures --------------------------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_stress_strain(results: dict, summary: dict, path: Path) -> None:
    from ..bond_params import empirical_compression_curve

    plt = _pyplot()
    s = results["series"]
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    ax.plot(1e3 * s["strain"], s["stress"] / 1e6, color="k", lw=1.4, label="warpdem")
    experiment = experiment_for(results)
    if experiment is not None:
        eps = np.linspace(0.0, max(3.0 * experiment.peak_strain, float(s["strain"].max())), 300)
        curve = empirical_compression_curve(
            eps, experiment.peak_stress, experiment.peak_strain, experiment.chi, experiment.beta
        )
        ax.plot(
            1e3 * eps,
            curve / 1e6,
            "--",
            color="#1f77b4",
            label=f"Eq. 37 (χ={experiment.chi}, β={experiment.beta})",
        )
        ax.plot(1e3 * experiment.peak_strain, experiment.peak_stress / 1e6, "o", color="#1f77b4",
                label=f"experiment {experiment.name}: {experiment.peak_stress / 1e6:.2f} MPa")  # fmt: skip
    cp = summary["crack_propagation_stress_mpa"]
    if cp is not None and math.isfinite(cp):
        ax.plot(1e3 * summary["crack_propagation_strain"], cp, "s", color="#ff7f0e",
                label=f"crack propagation ({summary['crack_propagation_ratio']:.2f} of peak)")  # fmt: skip
    if math.isfinite(summary["peak_stress_mpa"]):
        ax.plot(1e3 * summary["peak_strain"], summary["peak_stress_mpa"], "^", color="#d62728",
                label=f"peak {summary['peak_stress_mpa']:.2f} MPa")  # fmt: skip
    ax.set_xlabel("axial strain (‰)")
    kind = {"tension": "axial tensile", "shear": "shear (P / 2bh)"}.get(summary["test"], "axial compressive")
    ax.set_ylabel(f"{kind} stress (MPa)")
    ax.set_title(f"{summary['test']} — {summary['preset'] or 'specimen'} (rate × {summary['rate_factor']:g})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_cracks(results: dict, summary: dict, path: Path) -> None:
    plt = _pyplot()
    s = results["series"]
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    x = 1e3 * s["strain"]
    ax.plot(x, s["cracks_total"], color="k", lw=1.4, label="total")
    ax.plot(x, s["cracks_tensile"], color=MODE_COLORS[0], label="tensile (normal)")
    ax.plot(x, s["cracks_shear"], color=MODE_COLORS[2], label="shear")
    ax.plot(x, s["cracks_compressive"], color=MODE_COLORS[1], label="compressive")
    e = summary["crack_propagation_strain"]
    if e is not None and math.isfinite(e):
        ax.axvline(1e3 * e, color="#ff7f0e", ls="--", label="crack propagation point")
    if math.isfinite(summary["peak_strain"]):
        ax.axvline(1e3 * summary["peak_strain"], color="#d62728", ls=":", label="peak stress")
    ax.set_xlabel("axial strain (‰)")
    ax.set_ylabel("cumulative cracks (broken bonds)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


#: Half-width of the mid-plane slab of the crack maps' second row, as a fraction of the specimen width.
CRACK_SLAB_HALF_WIDTH = 0.1


def plot_crack_maps(results: dict, states: dict, path: Path) -> None:
    """Crack events up to each state, coloured by mode: top row projected on the x–z plane (all cracks),
    bottom row only those within ±CRACK_SLAB_HALF_WIDTH × width of the mid-plane y = centre.

    Why the slab: tens of thousands of cracks cover the whole projection by the peak of a compression
    test, which hides the fault zones; a thin slab shows them as a section does."""
    plt = _pyplot()
    cracks = results["cracks"]
    steps = results["frames"]["step"]
    names = list(states)
    fig, axes = plt.subplots(2, max(len(names), 1), figsize=(3.2 * max(len(names), 1), 7.0), squeeze=False)
    x0 = results["x_start"]
    spec = results["particle_phase"] != Phase.PLATEN
    lo, hi = x0[spec].min(axis=0), x0[spec].max(axis=0)
    half_width = CRACK_SLAB_HALF_WIDTH * (hi[1] - lo[1])
    in_slab = np.abs(cracks["position"][:, 1] - 0.5 * (lo[1] + hi[1])) <= half_width
    rows = ((np.ones_like(in_slab), "all, projected"), (in_slab, f"|y − y_c| ≤ {1e3 * half_width:.0f} mm"))
    for col, name in enumerate(names):
        strain, frame = states[name]
        upto = cracks["step"] <= steps[frame]
        for row, (where, what) in enumerate(rows):
            ax = axes[row][col]
            shown = upto & where
            for mode, color in MODE_COLORS.items():
                sel = shown & (cracks["mode"] == mode)
                ax.scatter(1e3 * cracks["position"][sel, 0], 1e3 * cracks["position"][sel, 2],
                           s=2 if row else 1, color=color, label=MODE_NAMES[mode], linewidths=0)  # fmt: skip
            ax.set_xlim(1e3 * lo[0], 1e3 * hi[0])
            ax.set_ylim(1e3 * lo[2], 1e3 * hi[2])
            ax.set_aspect("equal")
            ax.set_xlabel("x (mm)")
            ax.set_ylabel("z (mm)")
            heading = f"{name.replace('_', ' ')}, ε = {strain:.2e}\n" if row == 0 else ""
            ax.set_title(f"{heading}{what}: {int(shown.sum())} cracks", fontsize=8)
    if len(cracks["mode"]) and names:
        axes[0][0].legend(fontsize=7, markerscale=4, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_displacement_slices(out_dir: Path, results: dict, states: dict, path: Path) -> None:
    plt = _pyplot()
    names = list(states)
    x0 = results["x_start"]
    r = results["particle_radius"]
    spec = results["particle_phase"] != Phase.PLATEN
    centre_y = 0.5 * (x0[spec, 1].min() + x0[spec, 1].max())
    slab = np.abs(x0[:, 1] - centre_y) < r  # particles cut by the mid-plane y = centre
    fig, axes = plt.subplots(1, max(len(names), 1), figsize=(3.4 * max(len(names), 1), 5.2), squeeze=False)
    for col, name in enumerate(names):
        strain, frame = states[name]
        u = read_frame(out_dir, frame)
        value, label = displacement_component(results, u)
        ax = axes[0][col]
        sel = slab & spec
        # Colour scale: the 99th percentile of |u|, so that a few ejected pebbles do not wash out the
        # pattern (larger values show in the end colours).
        limit = float(np.percentile(np.abs(value[sel]), 99.0)) if sel.any() else 1.0
        limit = limit if limit > 0.0 else 1.0
        sc = ax.scatter(1e3 * x0[sel, 0], 1e3 * x0[sel, 2], c=1e6 * value[sel], s=6, cmap="coolwarm",
                        vmin=-1e6 * limit, vmax=1e6 * limit)  # fmt: skip
        ax.set_aspect("equal")
        ax.set_title(f"{name.replace('_', ' ')}, ε = {strain:.2e}", fontsize=9)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("z (mm)")
        fig.colorbar(sc, ax=ax, label=f"{label}, clipped at 99 %", shrink=0.8, extend="both")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _json_safe(value):
    """The summary with NaN and infinities as null (strict JSON) and numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_report(out_dir, usd: bool = True, quiet: bool = False) -> dict:
    """Regenerate summary.json, the PNG figures and (``usd``) the USD stage from ``DIR/results.h5``."""
    out_dir = Path(out_dir)
    results = read_results(out_dir)
    summary = summarise(results)
    (out_dir / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2, allow_nan=False))
    if len(results["series"]["step"]) >= 2:
        states = key_states(results, summary)
        plot_stress_strain(results, summary, out_dir / "stress_strain.png")
        plot_cracks(results, summary, out_dir / "cracks_vs_strain.png")
        plot_crack_maps(results, states, out_dir / "crack_maps.png")
        plot_displacement_slices(out_dir, results, states, out_dir / "displacement_slices.png")
        if usd:
            try:
                from ..io.usd_loading import write_loading_stage

                write_loading_stage(out_dir, results, states)
            except ImportError as exc:
                if not quiet:
                    print(f"warpdem report: no USD stage ({exc}; pip install usd-core)")
    return summary
