"""Command-line handlers of the mortar tests and the calibrator (``warpdem run mortar-...``,
``warpdem calibrate``); :mod:`warpdem.cli` declares the arguments and calls these."""

from __future__ import annotations

import json
from pathlib import Path

CALIBRATION_HELP = (
    "calibration of the bonds: a JSON file (docs/calibration.md) or a preset name: concrete-CA, MA, MB "
    "(default: λ̄ = CALIBRATED_RADIUS_MULTIPLIER, strengths as Table 4)"
)


def check_calibration(value, command: str):
    """The loaded calibration of ``--calibration`` (or None); a bad one exits with its one-line error."""
    if value is None:
        return None
    from .calibration import load_calibration
    from .validation import ValidationError

    try:
        return load_calibration(value)
    except ValidationError as exc:
        raise SystemExit(f"warpdem {command}: --calibration: {exc}") from None


def cmd_run_mortar(args, wp, device: str) -> int:
    """``warpdem run mortar-compression|mortar-tension|mortar-shear``: build, load, report."""
    from .cli_checks import timestep_options
    from .loading.mortar import CPU_MORTAR_RATE, MORTAR_TEST_NAMES, mortar_loading_options, run_mortar_test
    from .loading.protocol import loading_solver_options
    from .loading.report import print_verdict, text_summary, write_report
    from .loading.run import LoadingRun
    from .validation import ValidationError

    test = MORTAR_TEST_NAMES[args.test]
    out = Path(args.out)
    if args.resume:  # warpdem.cli.check_resume has refused another test or other settings
        try:
            run = LoadingRun.resume(out, device=device, checkpoint_seconds=60.0 * args.checkpoint_minutes,
                                    max_steps=args.max_steps)  # fmt: skip
        except (FileNotFoundError, RuntimeError) as exc:
            raise SystemExit(f"warpdem run: {exc}") from None
        print(f"resuming the {args.test} test in {out} at step {run.state.step}")
        status = run.run(progress=True)["status"]
        summary = write_report(out)
    else:
        for flag, given in (("--preset", args.preset), ("--specimen", args.specimen), ("--fast", args.fast),
                            ("--bond-radius-multiplier", args.bond_radius_multiplier),
                            ("--deterministic", args.deterministic)):  # fmt: skip
            if given:
                raise SystemExit(
                    f"warpdem run: {flag} applies to the concrete tests; {args.test} takes --mortar MA|MB "
                    "(and --calibration)"
                )
        if args.mortar is None:
            raise SystemExit(f"warpdem run: {args.test} needs --mortar MA|MB")
        scale = 1.0 if args.scale is None else args.scale
        if not 0.0 < scale <= 1.0:
            raise SystemExit(f"warpdem run: --scale = {scale} is out of range; allowed: (0, 1]")
        rate = args.rate_factor
        if rate is None:
            rate = 1.0 if device.startswith("cuda") else CPU_MORTAR_RATE[test]
            if not device.startswith("cuda"):
                print(
                    f"No CUDA device: platen speed x {rate:g} (docs/calibration.md gives its measured error)"
                )
        if not rate > 0:
            raise SystemExit(f"warpdem run: --rate-factor = {rate} is out of range; allowed: > 0")
        if args.max_steps is not None and args.max_steps < 1:
            raise SystemExit(f"warpdem run: --max-steps = {args.max_steps} is out of range; allowed: >= 1")
        if (out / "results.h5").exists() and not args.overwrite:
            raise SystemExit(
                f"warpdem run: {out / 'results.h5'} exists; use --resume to continue it or --overwrite"
            )
        calibration = check_calibration(args.calibration, "run")
        # The tension options, as the concrete tests take them (LoadingOptions refuses them elsewhere),
        # and the end of the test.
        loading_kw = {name: getattr(args, name) for name in ("platen_glue", "platen_layer_mass_scale",
                                                             "stop_strain_factor")
                      if getattr(args, name) is not None}  # fmt: skip
        try:  # before the build: a tension option given to another test is refused at once
            mortar_loading_options(test, rate, **loading_kw)
        except ValidationError as exc:
            raise SystemExit(f"warpdem run: {exc}") from None
        solver_options = loading_solver_options(**timestep_options(args))  # checked with the other flags
        d = wp.get_device(device)
        summary = run_mortar_test(
            test, args.mortar, out, scale=scale, seed=0 if args.seed is None else args.seed,
            calibration=calibration, rate_factor=rate,
            device=device, max_steps=args.max_steps, progress=True, solver_options=solver_options,
            checkpoint_seconds=60.0 * args.checkpoint_minutes,
            mass_scale=1.0 if args.mass_scale is None else args.mass_scale,
            meta={"device_name": d.name if d.is_cuda else f"cpu ({d.name})"}, **loading_kw,
        )  # fmt: skip
        status = summary["status"]
    print(text_summary(summary))
    m = summary.get("mortar")
    if m and m["model_mpa"] is not None:
        print(f"  mortar {m['group']} {m['quantity']}: {m['model_mpa']:.3f} MPa, "
              f"measured {m['target_mpa']:g} MPa "
              f"(error {100 * m['rel_error']:+.1f} %)")  # fmt: skip
    print(f"  results: {out / 'results.h5'}\n  summary: {out / 'summary.json'}")
    return print_verdict(args.test, out, status, summary["stop_reason"])


def cmd_calibrate(args) -> int:
    """``warpdem calibrate --mortar MA|MB``: fit the bond parameters to the mortar strengths."""
    from .calibrate import CalibrationSetup, RunFailed, RunInterrupted, calibrate, print_fit
    from .cli_checks import timestep_options
    from .ensemble import MemberError
    from .validation import ValidationError

    try:
        setup = CalibrationSetup(
            mortar=args.mortar, scale=args.scale, rate_factor=args.rate_factor,
            seeds=tuple(args.seeds), params=tuple(args.params.split(",")), device=args.device,
            workers=args.workers, scheduler=args.scheduler, max_steps=args.max_steps,
            solver=timestep_options(args),
        )  # fmt: skip
        start = check_calibration(args.start, "calibrate")
        fit = calibrate(setup, out_dir=Path(args.out), iterations=args.iterations, start=start,
                        method=args.method, progress=True)  # fmt: skip
    except (ValidationError, RunFailed, MemberError) as exc:
        raise SystemExit(f"warpdem calibrate: {exc}") from None
    except (RunInterrupted, KeyboardInterrupt) as exc:
        which = f" ({exc})" if str(exc) else ""
        print(f"warpdem calibrate: interrupted{which}; the same command again goes on: finished runs are "
              "kept and unfinished ones continue from their results.h5")  # fmt: skip
        return 130
    print(print_fit(fit))
    print(f"  calibration: {fit['calibration_file']}\n  history    : {fit['history_file']}")
    print(f"  convergence: {fit['plot_file']}")
    print(
        json.dumps(
            {"best_objective": fit["best"]["objective"], "initial_objective": fit["history"][0]["objective"]}
        )
    )
    return 0


def add_calibrate_parser(sub):
    """The ``calibrate`` subcommand's arguments; returns its parser (warpdem.cli sets its handler, which
    checks the device before :func:`cmd_calibrate`)."""
    from .calibrate import DEFAULT_PARAMS
    from .cli_checks import add_timestep_arguments

    p = sub.add_parser(
        "calibrate",
        help="fit the bond parameters to the measured mortar strengths (MA, MB)",
        description="Run the three mortar tests (tension, compression, short-beam shear) over a fixed "
        "seed set, and fit the bond parameters so that their mean peaks match the measured sigma_t, "
        "sigma_c and c of the mortar (docs/calibration.md). Writes calibration.json, history.jsonl and "
        "convergence.png into --out.",
    )
    p.add_argument("--mortar", choices=["MA", "MB"], required=True, help="the mortar group to fit")
    p.add_argument("--scale", type=float, default=0.5, help="specimen scale in (0, 1] (default 0.5)")
    p.add_argument("--rate-factor", type=float, default=20.0, help="platen speed factor (default 20)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="specimen seeds (default 0 1)")
    p.add_argument(
        "--params", default=",".join(DEFAULT_PARAMS),
        help="fitted parameters, comma-separated, of bond_radius_multiplier, tensile, compressive, cohesion "
        f"(default {','.join(DEFAULT_PARAMS)})",
    )  # fmt: skip
    p.add_argument("--iterations", type=int, default=6, help="optimiser iterations (default 6)")
    p.add_argument("--method", choices=["broyden", "nelder-mead"], default="broyden",
                   help="optimiser (docs/calibration.md; default broyden)")  # fmt: skip
    p.add_argument("--start", default=None, help="calibration to start from (default concrete-CA)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local run processes at a time (default: one per core on the CPU, 4 on CUDA)",
    )
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on this Dask scheduler (e.g. tcp://host:8786; pip install 'warpdem[cluster]'); "
                   "--out must be on a filesystem every worker sees")  # fmt: skip
    p.add_argument("--max-steps", type=int, default=None,
                   help="cap on the loading steps of each run (a run that has not peaked by then reports its "
                   "largest stress; default: no cap)")  # fmt: skip
    add_timestep_arguments(p)
    p.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    p.add_argument("--out", required=True, help="output folder")
    return p
