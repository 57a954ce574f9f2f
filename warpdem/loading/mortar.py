"""The mortar tests (docs/spec.md §7, "Mortar tests"; docs/calibration.md): build a mortar-only specimen
(:mod:`warpdem.specimen.mortar`), load it with :class:`~warpdem.loading.run.LoadingRun` and write the
report, like the concrete tests (results.h5, summary.json, figures, USD, resume).

* ``mortar-compression``: 40 mm cube between frictional platens (μ_w = 0.15), the compression protocol;
* ``mortar-tension``: 40 x 40 x 160 mm prism, glued platens, the tension protocol;
* ``mortar-shear``: 120 x 40 x 40 mm short beam on two supports, loaded at mid-span (the ``shear``
  protocol); the summary's peak stress is the cohesion c = P_max / (2 b h).

:func:`run_mortar_test` is the library entry (the CLI uses it); :func:`prepare_mortar_run` builds the run
without running it (an ensemble member, and so the calibrator, runs it itself).
"""

from __future__ import annotations

from pathlib import Path

from ..specimen.mortar import build_mortar_specimen, mortar_result
from .protocol import SPRING_GLUE_LAYER_MASS_SCALE, LoadingOptions
from .run import RESULTS_FILE, LoadingRun

__all__ = [
    "MORTAR_TEST_NAMES",
    "CPU_MORTAR_RATE",
    "mortar_loading_options",
    "prepare_mortar_run",
    "run_mortar_test",
    "mortar_result",
]

#: CLI test name -> protocol test.
MORTAR_TEST_NAMES = {
    "mortar-compression": "compression",
    "mortar-tension": "tension",
    "mortar-shear": "shear",
}
#: Platen speed factor a CPU run uses by default, per test (docs/calibration.md, "Rate factor": its
#: measured effect on the peak).
CPU_MORTAR_RATE = {"compression": 20.0, "tension": 20.0, "shear": 20.0}


#: The quasi-static guard's strain bound per mortar test [-] (see run_mortar_test).
MORTAR_MAX_MEASURE_STRAIN = {"compression": 1.5e-4, "tension": 4.3e-6, "shear": 1.5e-4}


def run_mortar_test(
    test: str,
    mortar: str = "MA",
    out_dir=None,
    *,
    progress: bool = False,
    report: bool = True,
    **kwargs,
) -> dict:
    """Build and run one mortar test; returns its summary (``report``: also the figures and USD).

    Args:
        test, mortar, out_dir and ``kwargs``: :func:`prepare_mortar_run`.
        progress: the build's and the run's progress bars.
    """
    run = prepare_mortar_run(test, mortar, out_dir, progress=progress, **kwargs)
    run.run(progress=progress)
    return finish_report(out_dir, report)


def mortar_loading_options(test: str, rate_factor: float, **options) -> LoadingOptions:
    """The :class:`LoadingOptions` of a mortar test: ``options`` with the mortar tests' own defaults
    (tension with spring glue: ``platen_layer_mass_scale`` 10, as
    :data:`~warpdem.loading.protocol.SPRING_GLUE_LAYER_MASS_SCALE`; the quasi-static guard's bound
    :data:`MORTAR_MAX_MEASURE_STRAIN`)."""
    test = MORTAR_TEST_NAMES.get(test, test)
    if test == "tension":
        # The mortar calibrations were fitted with the spring glue: it stays the mortar test's default.
        options.setdefault("platen_glue", "spring")
        if options["platen_glue"] != "rigid":
            # The glued platens' 10x stiffer bonds set Δt; heavier glued bodies restore it (a 0.7-1 %
            # effect on the concrete's tension peak, SPRING_GLUE_LAYER_MASS_SCALE). Rigid glue has none.
            options.setdefault("platen_layer_mass_scale", SPRING_GLUE_LAYER_MASS_SCALE)
    # The guard's bound is 1/20 of the peak strain, and the mortar specimens' peaks are not the CA
    # concrete's (cube 3.0e-3 to 6.2e-3, prism 8.6e-5 to 9.8e-5, beam 3.5e-3 to 4.2e-3 measured,
    # docs/results/mortar_rate_cpu.jsonl): 1/20 of the smallest of each.
    options.setdefault("max_measure_strain", MORTAR_MAX_MEASURE_STRAIN[test])
    return LoadingOptions(test=test, rate_factor=rate_factor, **options)


def prepare_mortar_run(
    test: str,
    mortar: str = "MA",
    out_dir=None,
    *,
    scale: float = 1.0,
    seed: int = 0,
    calibration=None,
    rate_factor: float | None = None,
    device="cpu",
    max_steps: int | None = None,
    progress: bool = False,
    checkpoint_seconds: float = 180.0,
    plates=None,
    meta: dict | None = None,
    solver_options=None,
    specimen: dict | None = None,
    **options,
) -> LoadingRun:
    """Build a mortar test's specimen and its :class:`~warpdem.loading.run.LoadingRun` (not yet run).

    Args:
        test: ``"compression"``, ``"tension"`` or ``"shear"`` (or the CLI names ``mortar-...``).
        mortar: ``"MA"`` / ``"MB"``. scale: factor on the specimen's dimensions. seed: specimen seed.
        calibration: calibration object, preset name or file (``None``: build_specimen's defaults).
        rate_factor: platen speed factor; ``None``: :data:`CPU_MORTAR_RATE` on a CPU, 1 on CUDA.
        out_dir: folder of results.h5 etc. (required).
        plates: :class:`~warpdem.specimen.mortar.ShearPlates` of the shear test.
        meta: more keys of the run's meta (kept in results.h5).
        solver_options: :class:`~warpdem.solver.SolverOptions` of the run (timestep rule, safety;
            ``None``: the solver's defaults).
        specimen: more keywords of :func:`~warpdem.specimen.mortar.build_mortar_specimen`
            (``mortar_surplus``, ``capping_depth``, ...).
        options: more :class:`LoadingOptions` fields (:func:`mortar_loading_options`).
    """
    test = MORTAR_TEST_NAMES.get(test, test)
    if out_dir is None:
        raise ValueError("run_mortar_test: out_dir is required")
    if rate_factor is None:
        rate_factor = 1.0 if str(device).startswith("cuda") else CPU_MORTAR_RATE[test]
    result = build_mortar_specimen(test, mortar, scale=scale, seed=seed, device=device,
                                   calibration=calibration, progress=progress, plates=plates,
                                   **(specimen or {}))  # fmt: skip
    opts = mortar_loading_options(test, rate_factor, max_steps=max_steps, **options)
    info = dict(meta or {})
    info.update(
        preset=f"mortar {mortar}",
        group=mortar,
        scale=scale,
        seed=seed,
        platen_speed=opts.speed,
        calibration=result.summary.get("calibration"),
        specimen_summary=result.summary,
        mortar={"group": mortar, "test": test},
    )
    return LoadingRun(
        result.model, result.state, opts, out_dir, solver_options, meta=info,
        checkpoint_seconds=checkpoint_seconds,
    )  # fmt: skip


def finish_report(out_dir, report: bool = True) -> dict:
    """The summary of the run in ``out_dir``, written to its summary.json; ``report``: the figures and
    USD too (:func:`~warpdem.loading.report.write_report`)."""
    import json

    from .report import summarise, write_report
    from .run import read_results

    if report:
        return write_report(Path(out_dir))
    summary = summarise(read_results(out_dir))
    (Path(out_dir) / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    return summary


def results_path(out_dir) -> Path:
    return Path(out_dir) / RESULTS_FILE
