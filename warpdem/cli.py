"""The ``warpdem`` command line: ``warpdem verify``, ``warpdem demo``, ``specimen``, ``run``, ``report``,
``calibrate`` (the mortar tests and the calibrator live in :mod:`warpdem.cli_mortar`)."""

from __future__ import annotations

import argparse
import json
import sys
import time

from warpdem.cli_mortar import CALIBRATION_HELP, add_calibrate_parser


def _init_warp(quiet: bool = True):
    import warp as wp

    wp.config.quiet = quiet
    wp.init()
    return wp


def _check_device(wp, device: str) -> str:
    try:
        return str(wp.get_device(device))
    except Exception as exc:  # Warp raises RuntimeError/ValueError depending on the name
        available = ", ".join(str(d) for d in wp.get_devices())
        raise SystemExit(
            f"warpdem: device '{device}' is not available ({exc}); available: {available}"
        ) from None


def cmd_verify(args) -> int:
    """Run the verification cases; print a table (or JSON lines); exit 1 if any check fails."""
    wp = _init_warp()
    device = _check_device(wp, args.device)
    from warpdem.verification import CASES

    names = list(CASES) if not args.case else args.case
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise SystemExit(f"warpdem verify: unknown case(s) {unknown}; known: {', '.join(CASES)}")
    rows = []
    failed = 0
    header = (
        f"{'case':<20} {'quantity':<62} {'expected':>12} {'got':>12} {'rel. error':>10} {'tolerance':>9} pass"
    )
    if not args.json:
        print(f"warpdem verify on {device}")
        print(header)
        print("-" * len(header))
    for name in names:
        start = time.perf_counter()
        try:
            checks = CASES[name](device)
        except Exception as exc:  # a crashing case is a failed case, reported as such
            checks = []
            failed += 1
            msg = f"{type(exc).__name__}: {exc}"
            if args.json:
                print(
                    json.dumps(
                        {
                            "case": name,
                            "quantity": "case ran",
                            "expected": 1,
                            "got": 0,
                            "rel_error": 1.0,
                            "tolerance": 0.0,
                            "passed": False,
                            "error": msg,
                        }
                    )
                )
            else:
                print(f"{name:<20} {'case raised ' + msg:<62}")
        for c in checks:
            rows.append(c)
            failed += 0 if c.passed else 1
            if args.json:
                print(json.dumps(c.as_dict()), flush=True)
            else:
                print(
                    f"{c.case:<20} {c.quantity[:62]:<62} {c.expected:>12.5g} {c.got:>12.5g} "
                    f"{c.rel_error:>10.2e} {c.tolerance:>9.1e} {'yes' if c.passed else 'NO'}",
                    flush=True,
                )
        if not args.json:
            print(f"{'':<20} ({name}: {time.perf_counter() - start:.1f} s)", flush=True)
    if not args.json:
        print(
            f"\n{len(rows) - failed if failed <= len(rows) else 0} of {len(rows)} checks passed"
            + (f"; {failed} FAILED" if failed else "")
        )
    return 1 if failed else 0


def cmd_demo(args) -> int:
    """Drop spheres and clumps into a cylinder; write USD frames and an HDF5 checkpoint."""
    wp = _init_warp()
    device = _check_device(wp, args.device)
    from warpdem.demo import run_demo

    run_demo(device=device, out_dir=args.out, bodies=args.bodies, frames=args.frames, seed=args.seed)
    return 0


def _check_radius_multiplier(args) -> None:
    value = args.bond_radius_multiplier
    if value is not None and not value > 0.0:
        raise SystemExit(f"warpdem: --bond-radius-multiplier = {value} is out of range; allowed: > 0")


RADIUS_MULTIPLIER_HELP = (
    "bond radius multiplier λ̄ (R̄ = λ̄ sqrt(R_A R_B)); default the calibrated "
    "warpdem.bond_params.CALIBRATED_RADIUS_MULTIPLIER; 1 = the paper's Eq. 1 (docs/validation.md)"
)


def cmd_specimen(args) -> int:
    """Build a bonded specimen with platens; write FILE.h5 (checkpoint) and FILE.json (summary) beside it."""
    from pathlib import Path

    wp = _init_warp()
    device = _check_device(wp, args.device)
    out = Path(args.out)
    if out.suffix != ".h5":
        raise SystemExit(
            f"warpdem specimen: --out = {args.out!r} must end in .h5 (the JSON summary goes beside it)"
        )
    if not 0.0 < args.scale <= 1.0:
        raise SystemExit(f"warpdem specimen: --scale = {args.scale} is out of range; allowed: (0, 1]")
    if not args.mortar_surplus >= 1.0:
        raise SystemExit(
            f"warpdem specimen: --mortar-surplus = {args.mortar_surplus} is out of range; allowed: >= 1"
        )
    if not 0.0 <= args.press_margin <= 0.5:
        raise SystemExit(
            f"warpdem specimen: --press-margin = {args.press_margin} is out of range; allowed: [0, 0.5]"
        )
    from warpdem.record import save_checkpoint
    from warpdem.specimen.build import build_specimen

    out.parent.mkdir(parents=True, exist_ok=True)
    _check_radius_multiplier(args)
    from warpdem.cli_mortar import check_calibration

    calibration = check_calibration(args.calibration, "specimen")
    if calibration is not None and args.bond_radius_multiplier is not None:
        raise SystemExit("warpdem specimen: give --calibration or --bond-radius-multiplier, not both")
    result = build_specimen(args.preset, scale=args.scale, seed=args.seed, device=device, progress=True,
                            bond_radius_multiplier=args.bond_radius_multiplier, calibration=calibration,
                            deterministic=args.deterministic, press_margin=args.press_margin,
                            mortar_surplus=args.mortar_surplus)  # fmt: skip
    extra = {"preset": args.preset, "scale": args.scale, "seed": args.seed}
    if calibration is not None:
        extra["calibration"] = calibration.name
    save_checkpoint(out, result.model, result.state, extra_attrs=extra)
    summary_path = out.with_suffix(".json")
    summary_path.write_text(json.dumps(result.summary, indent=2, default=float))
    s = result.summary
    print(
        f"specimen {args.preset} (scale {args.scale}, seed {args.seed}) on {device}: "
        f"{s['particles']} particles, {s['bonds']} bonds, "
        f"{s['contacts_per_particle']:.2f} contacts/particle, height {s['height_mm']:.1f} mm, "
        f"{s['generation_seconds']:.1f} s"
    )
    print(f"  specimen: {out}\n  summary : {summary_path}")
    from warpdem.specimen.pictures import write_specimen_pictures

    title = f"{args.preset} (scale {args.scale:g}, seed {args.seed})"
    pictures = write_specimen_pictures(
        result.model, result.state, out.with_suffix(""), title, result.extra.get("axial_profile")
    )
    print(f"  slice   : {pictures['slice']}")
    if pictures["profile"] is not None:
        ends = s["axial_profile"]
        print(
            f"  profile : {pictures['profile']} (bond capacity, end {ends['end_depth_mm']:.1f} mm / interior:"
            f" bottom {ends['bottom_end_capacity_ratio']:.2f}, top {ends['top_end_capacity_ratio']:.2f})"
        )
    if pictures["usd"] is not None:
        print(f"  USD     : {pictures['usd']} (all phases)")
        print(f"            {pictures['usd_aggregates']} (aggregates + platens)")
    else:
        print(f"  USD     : skipped ({pictures['note']})")
    return 0


#: The reduced test a CPU-only machine runs by default (README's main job): minutes instead of days.
CPU_REDUCED_SCALE = 0.4
CPU_REDUCED_RATE = 20.0


def cmd_run(args) -> int:
    """A uniaxial tension or compression test (issue 5): results.h5, summary.json, figures, USD in --out."""
    from pathlib import Path

    wp = _init_warp()
    device = _check_device(wp, args.device)
    out = Path(args.out)
    from warpdem.loading import FAST_SETTING, LoadingOptions, LoadingRun
    from warpdem.loading.report import text_summary, write_report
    from warpdem.solver import SolverOptions

    if args.test.startswith("mortar-"):
        from warpdem.cli_mortar import cmd_run_mortar

        return cmd_run_mortar(args, wp, device)
    if args.mortar is not None:
        raise SystemExit(f"warpdem run: --mortar applies to the mortar tests, not {args.test}")
    if args.resume and args.fast:
        raise SystemExit(
            "warpdem run: --fast applies to a new run; --resume continues with the run's own settings"
        )
    if args.resume:
        try:
            run = LoadingRun.resume(out, device=device, checkpoint_seconds=60.0 * args.checkpoint_minutes)
        except (FileNotFoundError, RuntimeError) as exc:
            raise SystemExit(f"warpdem run: {exc}") from None
        if run.options.test != args.test:
            raise SystemExit(
                f"warpdem run: --resume found a {run.options.test} test in {out}, not {args.test}"
            )
        print(f"resuming the {args.test} test in {out} at step {run.state.step}")
    else:
        if (args.specimen is None) == (args.preset is None):
            raise SystemExit("warpdem run: give exactly one of --preset CA|CB and --specimen FILE.h5")
        if args.specimen is not None and args.calibration is not None:
            raise SystemExit(
                "warpdem run: --calibration applies to --preset only (a --specimen file keeps the bonds it "
                "was built with)"
            )
        if args.specimen is not None and args.bond_radius_multiplier is not None:
            raise SystemExit(
                "warpdem run: --bond-radius-multiplier applies to --preset only (a --specimen file keeps "
                "the bonds it was built with)"
            )
        if args.specimen is not None and not Path(args.specimen).exists():
            raise SystemExit(f"warpdem run: --specimen {args.specimen!r} does not exist")
        reduced = not device.startswith("cuda") and args.scale is None and args.rate_factor is None
        fast = FAST_SETTING[args.test] if args.fast else {}
        if args.fast:
            if (
                args.rate_factor is not None
                or args.mass_scale != 1.0
                or args.platen_layer_mass_scale is not None
            ):
                raise SystemExit(
                    f"warpdem run: --fast sets {', '.join(fast)} itself; give either --fast or "
                    "--rate-factor / --mass-scale / --platen-layer-mass-scale"
                )
            if reduced and args.preset is not None:
                raise SystemExit(
                    "warpdem run: --fast is the fast setting of the full test (hours on a CPU); without "
                    "CUDA give --scale too (e.g. --scale 0.4), or leave --fast out for the reduced test"
                )
            args.rate_factor = fast.get("rate_factor")
            args.platen_layer_mass_scale = fast.get("platen_layer_mass_scale")
        if reduced and args.preset is not None:
            args.scale, args.rate_factor = CPU_REDUCED_SCALE, CPU_REDUCED_RATE
            print(
                f"No CUDA device: running a reduced {args.test} test (specimen scale {args.scale}, "
                f"platen speed x {args.rate_factor:g}) that finishes in minutes on a CPU. The full test is\n"
                f"  warpdem run {args.test} --preset {args.preset} --scale 1 --rate-factor 1 --out {out}\n"
                "(2.6 million steps of a 45,000-particle specimen: 7.3 minutes on an H100)."
            )
        args.scale = 1.0 if args.scale is None else args.scale
        args.rate_factor = 1.0 if args.rate_factor is None else args.rate_factor
        if args.max_steps is not None and args.max_steps < 1:
            raise SystemExit(f"warpdem run: --max-steps = {args.max_steps} is out of range; allowed: >= 1")
        if args.rate_factor <= 0:
            raise SystemExit(f"warpdem run: --rate-factor = {args.rate_factor} is out of range; allowed: > 0")
        if not args.mass_scale >= 1.0:
            raise SystemExit(f"warpdem run: --mass-scale = {args.mass_scale} is out of range; allowed: >= 1")
        layer_scale = 1.0 if args.platen_layer_mass_scale is None else args.platen_layer_mass_scale
        if not layer_scale >= 1.0:
            raise SystemExit(
                f"warpdem run: --platen-layer-mass-scale = {layer_scale} is out of range; allowed: >= 1"
            )
        if args.test != "tension" and args.platen_layer_mass_scale is not None:
            raise SystemExit(
                "warpdem run: --platen-layer-mass-scale applies to tension (bonded platens) only"
            )
        if (out / "results.h5").exists() and not args.overwrite:
            raise SystemExit(
                f"warpdem run: {out / 'results.h5'} exists; use --resume to continue it or --overwrite"
            )
        meta = {"device_name": _device_name(wp, device), "scale": args.scale, "seed": args.seed,
                "fast": bool(args.fast)}  # fmt: skip
        if args.specimen is not None:
            from warpdem.record import checkpoint_info, load_checkpoint

            model, state, _ = load_checkpoint(args.specimen, device)
            info = checkpoint_info(args.specimen)
            meta.update(specimen=str(args.specimen), preset=info.get("preset"), scale=info.get("scale"),
                        seed=info.get("seed"))  # fmt: skip
        else:
            if not 0.0 < args.scale <= 1.0:
                raise SystemExit(f"warpdem run: --scale = {args.scale} is out of range; allowed: (0, 1]")
            from warpdem.specimen.build import build_specimen

            _check_radius_multiplier(args)
            from warpdem.cli_mortar import check_calibration

            calibration = check_calibration(args.calibration, "run")
            if calibration is not None and args.bond_radius_multiplier is not None:
                raise SystemExit("warpdem run: give --calibration or --bond-radius-multiplier, not both")
            result = build_specimen(
                args.preset,
                scale=args.scale,
                seed=args.seed,
                device=device,
                progress=True,
                bond_radius_multiplier=args.bond_radius_multiplier,
                calibration=calibration,
            )
            model, state = result.model, result.state
            meta.update(preset=args.preset, specimen_summary=result.summary)
        meta["group"] = meta.get("preset")
        options = LoadingOptions(test=args.test, rate_factor=args.rate_factor, max_steps=args.max_steps,
                                 mass_scale=args.mass_scale, platen_layer_mass_scale=layer_scale)  # fmt: skip
        meta["platen_speed"] = options.speed
        solver_options = SolverOptions(deterministic=args.deterministic)
        run = LoadingRun(
            model,
            state,
            options,
            out,
            solver_options,
            meta,
            checkpoint_seconds=60.0 * args.checkpoint_minutes,
        )
    status = run.run(progress=True)
    summary = write_report(out)
    print(text_summary(summary))
    print(f"  results: {out / 'results.h5'}\n  summary: {out / 'summary.json'}")
    print(
        f"  figures: {out}/stress_strain.png, cracks_vs_strain.png, crack_maps.png, displacement_slices.png"
    )
    if (out / "loading.usdc").exists():
        print(f"  USD    : {out / 'loading.usdc'} (usdview, Omniverse, Blender)")
    if status["status"] == "interrupted":
        print(f"  interrupted: continue with  warpdem run {args.test} --out {out} --resume")
        return 130
    if status["status"] == "unstable":
        print(f"  the run went unstable: {status['stop_reason']}")
        return 2
    return 0


def _device_name(wp, device: str) -> str:
    d = wp.get_device(device)
    return d.name if d.is_cuda else f"cpu ({d.name})"


def cmd_report(args) -> int:
    """Regenerate summary.json, figures and the USD stage from DIR/results.h5."""
    from pathlib import Path

    from warpdem.loading.report import text_summary, write_report

    out = Path(args.dir)
    if not (out / "results.h5").exists():
        raise SystemExit(f"warpdem report: no results.h5 in {out}")
    summary = write_report(out)
    print(text_summary(summary))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="warpdem",
        description="Discrete-element simulation of concrete fracture on NVIDIA Warp (CPU and CUDA).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "verify",
        help="run the verification cases (closed forms and invariants)",
        description="Run the named verification cases and print case | quantity | expected | got | "
        "rel. error | tolerance | pass. Exit status 1 if any check fails.",
    )
    p.add_argument("--device", default="cpu", help="Warp device: cpu, cuda or cuda:N (default: cpu)")
    p.add_argument("--json", action="store_true", help="one JSON object per check and line")
    p.add_argument(
        "--case", action="append", metavar="NAME", help="run only this case (repeatable); default: all"
    )
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser(
        "specimen",
        help="build a bonded concrete specimen with platens",
        description="Build a Group CA/CB specimen (Table 2 mix, cylinder of MODEL.md §7): clumps, fine "
        "aggregate and mortar, compacted, bonded, with platens. Writes FILE.h5 (Model + State + bonds) and "
        "FILE.json (summary) beside it.",
    )
    p.add_argument(
        "--preset", choices=["CA", "CB"], required=True, help="the paper's group (mix and cylinder)"
    )
    p.add_argument(
        "--scale", type=float, default=1.0, help="shrink the container only, in (0, 1] (default 1)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--bond-radius-multiplier", type=float, default=None, help=RADIUS_MULTIPLIER_HELP)
    p.add_argument("--calibration", default=None, metavar="FILE|NAME", help=CALIBRATION_HELP)
    p.add_argument("--device", default=None, help="Warp device (default: cuda if present, else cpu)")
    p.add_argument(
        "--deterministic", action="store_true",
        help="pack with fixed-order sums: a GPU build is then the same on every run of one seed (CPU builds "
        "are anyway)",
    )  # fmt: skip
    p.add_argument(
        "--press-margin", type=float, default=0.03, metavar="M",
        help="keep the mortar up to (1 + M) x the height when trimming, before the lid presses the packing "
        "down; in [0, 0.5], default 0.03. 0.15 gives ends as strong as the interior but a denser, stronger "
        "specimen than the calibration's (docs/specimen.md, 'Axial profile')",
    )  # fmt: skip
    p.add_argument(
        "--mortar-surplus", type=float, default=1.08, metavar="S",
        help="mortar spheres made before compaction, x the estimate that fills the container, >= 1 (default "
        "1.08); with --press-margin 0.15, 1.0 keeps the default's density closer (docs/specimen.md)",
    )  # fmt: skip
    p.add_argument(
        "--out", required=True, help="output specimen file, e.g. out/ca.h5 (ca.json goes beside it)"
    )
    p.set_defaults(func=cmd_specimen)

    p = sub.add_parser(
        "run",
        help="a uniaxial tension or compression test on a specimen",
        description="Run a uniaxial test (MODEL.md §7): build the preset specimen (or load one), load it "
        "at the paper's platen speed (x --rate-factor) to three times the peak strain, and write "
        "results.h5, summary.json, PNG figures and a USD stage into --out. Ctrl-C stops at the next "
        "measurement and keeps everything; --resume continues.",
    )
    p.add_argument(
        "test", choices=["tension", "compression", "mortar-compression", "mortar-tension", "mortar-shear"]
    )
    p.add_argument("--mortar", choices=["MA", "MB"], default=None,
                   help="mortar group of a mortar-* test (docs/calibration.md)")  # fmt: skip
    p.add_argument("--calibration", default=None, metavar="FILE|NAME", help=CALIBRATION_HELP)
    p.add_argument("--preset", choices=["CA", "CB"], default=None, help="build this group's specimen")
    p.add_argument(
        "--scale",
        type=float,
        default=None,
        help=f"container scale in (0, 1] (default 1; {CPU_REDUCED_SCALE} on a CPU with --preset)",
    )
    p.add_argument("--seed", type=int, default=0, help="specimen seed (default 0)")
    p.add_argument("--bond-radius-multiplier", type=float, default=None, help=RADIUS_MULTIPLIER_HELP)
    p.add_argument("--specimen", default=None, help="a specimen file from warpdem specimen instead")
    p.add_argument(
        "--rate-factor",
        type=float,
        default=None,
        help=f"platen speed factor (default 1; {CPU_REDUCED_RATE:g} on a CPU with --preset)",
    )
    p.add_argument(
        "--fast",
        action="store_true",
        help="the recommended fast setting (peak stress within about 2 %% of the paper rate's): "
        "compression at platen speed x 2, tension with --platen-layer-mass-scale 10 "
        "(docs/accuracy-vs-cost.md)",
    )
    p.add_argument(
        "--platen-layer-mass-scale",
        type=float,
        default=None,
        help="tension: mass x this for the bodies bonded to the platens, >= 1 (their stiff bonds set Δt; "
        "default 1)",
    )
    p.add_argument("--device", default=None, help="Warp device (default: cuda if present, else cpu)")
    p.add_argument("--deterministic", action="store_true", help="fixed-order sums (bit-reproducible)")
    p.add_argument(
        "--mass-scale",
        type=float,
        default=1.0,
        help="density scaling of all bodies, >= 1 (Δt grows with its square root; default 1)",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many loading steps")
    p.add_argument(
        "--checkpoint-minutes", type=float, default=3.0, help="minutes between rewrites of results.h5 (3)"
    )
    p.set_defaults(func=cmd_run)

    add_calibrate_parser(sub)

    p = sub.add_parser(
        "report",
        help="regenerate summary, figures and USD of a test from DIR/results.h5",
        description="Read DIR/results.h5 and write summary.json, the PNG figures and loading.usdc again.",
    )
    p.add_argument("dir", help="the test's output folder")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser(
        "demo",
        help="a default scene: spheres and clumps settling in a cylinder",
        description="Pour spheres and rigid clumps into a cylinder under gravity; writes a USD stage "
        "(frames) and an HDF5 checkpoint, and says where.",
    )
    p.add_argument("--device", default=None, help="Warp device (default: cuda if present, else cpu)")
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.add_argument(
        "--bodies", type=int, default=None, help="number of bodies (default: 2000 on CPU, 40000 on CUDA)"
    )
    p.add_argument("--frames", type=int, default=40, help="USD frames to write (default: 40)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default: 1)")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "device", "") is None:
        wp = _init_warp()
        args.device = "cuda" if wp.is_cuda_available() else "cpu"
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
