"""The ``warpdem`` command line: ``verify``, ``specimen``, ``run``, ``report``, ``ensemble``, ``calibrate``,
``demo`` (the mortar tests and the calibrator live in :mod:`warpdem.cli_mortar`).

Errors: every bad option (:mod:`warpdem.cli_checks`), unreadable input file, unwritable output and
Ctrl-C outside a run's measurement loop ends the command with one line ``error: ...`` on stderr and a
non-zero exit status; ``--debug`` shows the traceback instead. Exit status of ``warpdem run``: 0 a
trusted result, 1 an error, 2 unstable, 3 not quasi-static, 130 interrupted (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

from . import cli_checks
from .cli_checks import (
    CPU_REDUCED_RATE,
    CPU_REDUCED_SCALE,
    RADIUS_MULTIPLIER_HELP,
    add_timestep_arguments,
)
from .cli_mortar import CALIBRATION_HELP, add_calibrate_parser
from .loading.protocol import PLATEN_GLUES
from .specimen.options import (
    MORTAR_SURPLUS_RANGE,
    PRESS_MARGIN_RANGE,
    TRIM_MODES,
    UPPER_TRIM_FRACTION,
    BondingOptions,
    PackingOptions,
    PressOptions,
)

#: Set by main(): Warp's own lines ("Module ... load on device 'cpu' took ... ms") only with --verbose.
_VERBOSE = False
#: Exit status of a run whose result failed the quasi-static guard, and of an interrupted command
#: (warpdem.loading.report.RUN_EXIT_CODES).
EXIT_NOT_QUASI_STATIC = 3
EXIT_INTERRUPTED = 130


def _init_warp():
    import warp as wp

    wp.config.quiet = not _VERBOSE
    # Warp 1.x prints its module-load lines at log level INFO; WARNING keeps warnings and errors.
    wp.config.log_level = wp.LOG_INFO if _VERBOSE else wp.LOG_WARNING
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
        # A crashed case counts as one failure without a row, so the passed rows are counted on their own.
        passed = sum(1 for c in rows if c.passed)
        print(f"\n{passed} of {len(rows)} checks passed" + (f"; {failed} FAILED" if failed else ""))
    return 1 if failed else 0


def cmd_demo(args) -> int:
    """Drop spheres and clumps into a cylinder; write USD frames and an HDF5 checkpoint."""
    cli_checks.check_demo(args)
    from warpdem.io.outdir import check_writable

    check_writable(args.out)
    wp = _init_warp()
    device = _check_device(wp, args.device)
    from warpdem.demo import run_demo

    run_demo(device=device, out_dir=args.out, bodies=args.bodies, frames=args.frames, seed=args.seed)
    return 0


def cmd_specimen(args) -> int:
    """Build a bonded specimen with platens; write FILE.h5 (checkpoint) and FILE.json (summary) beside it."""
    from pathlib import Path

    from warpdem.io.outdir import OutputLock, check_writable, required_bytes

    cli_checks.check_specimen(args)
    out = Path(args.out)
    # Before the build: a read-only or full folder used to be found only when the file was written.
    check_writable(out.parent, required_bytes(cli_checks.estimated_particles(args.scale)), "--out folder")
    lock = OutputLock(out.parent, name=f".{out.name}.lock", target=out).acquire()
    try:
        return _build_specimen_file(args, out)
    finally:
        lock.release()


def _build_specimen_file(args, out) -> int:
    wp = _init_warp()
    device = _check_device(wp, args.device)
    from warpdem.cli_mortar import check_calibration
    from warpdem.record import save_checkpoint
    from warpdem.specimen.build import build_specimen

    calibration = check_calibration(args.calibration, "specimen")
    if calibration is not None and args.bond_radius_multiplier is not None:
        raise SystemExit("warpdem specimen: give --calibration or --bond-radius-multiplier, not both")
    result = build_specimen(args.preset, scale=args.scale, seed=args.seed, device=device, progress=True,
                            calibration=calibration, deterministic=args.deterministic,
                            **cli_checks.specimen_keywords(args))  # fmt: skip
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


def cmd_run(args) -> int:
    """A uniaxial tension or compression test (issue 5): results.h5, summary.json, figures, USD in --out."""
    from pathlib import Path

    from warpdem.io.outdir import OutputLock, check_writable, required_bytes

    cli_checks.check_run(args)
    out = Path(args.out)
    if args.test.startswith("mortar-"):
        return _run_mortar(args, out)
    if args.mortar is not None:
        raise SystemExit(f"warpdem run: --mortar applies to the mortar tests, not {args.test}")
    if args.resume and args.fast:
        raise SystemExit(
            "warpdem run: --fast applies to a new run; --resume continues with the run's own settings"
        )
    if args.resume:
        return _resume_run(args, out)
    if (args.specimen is None) == (args.preset is None):
        raise SystemExit("warpdem run: give exactly one of --preset CA|CB and --specimen FILE.h5")
    if args.specimen is not None and args.bond_radius_multiplier is not None:
        raise SystemExit(
            "warpdem run: --bond-radius-multiplier applies to --preset only (a --specimen file keeps "
            "the bonds it was built with)"
        )
    if args.specimen is not None and args.calibration is not None:
        raise SystemExit(
            "warpdem run: --calibration applies to --preset only (a --specimen file keeps the bonds it "
            "was built with)"
        )
    particles = _check_specimen_file(args.specimen) if args.specimen is not None else None
    wp = _init_warp()
    device = _check_device(wp, args.device)
    from warpdem.loading import FAST_SETTING, LoadingOptions

    reduced = not device.startswith("cuda") and args.scale is None and args.rate_factor is None
    fast = FAST_SETTING[args.test] if args.fast else {}
    if args.fast:
        given = (args.rate_factor, args.mass_scale, args.platen_layer_mass_scale)
        if any(value is not None for value in given):
            sets = f"sets {', '.join(fast)} itself" if fast else "is the defaults in tension"
            raise SystemExit(
                f"warpdem run: --fast {sets}; give either --fast or "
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
            "(for CA about 1.1 million steps in compression and 0.7 million in tension, 45,000 particles: "
            "73 s and 46 s on an H100 after the build)."
        )
    args.scale = 1.0 if args.scale is None else args.scale
    args.rate_factor = 1.0 if args.rate_factor is None else args.rate_factor
    args.seed = 0 if args.seed is None else args.seed
    mass_scale = 1.0 if args.mass_scale is None else args.mass_scale
    layer_scale = 1.0 if args.platen_layer_mass_scale is None else args.platen_layer_mass_scale
    if args.test != "tension" and args.platen_layer_mass_scale is not None:
        raise SystemExit("warpdem run: --platen-layer-mass-scale applies to tension (bonded platens) only")
    if args.test != "tension" and args.platen_glue is not None:
        raise SystemExit("warpdem run: --platen-glue applies to tension (glued platens) only")
    # A glue or stop factor not given keeps LoadingOptions' default (rigid glue in tension, 3 x ε_p).
    given = {"stop_strain_factor": args.stop_strain_factor} if args.stop_strain_factor is not None else {}
    options = LoadingOptions(test=args.test, rate_factor=args.rate_factor, max_steps=args.max_steps,
                             mass_scale=mass_scale, platen_layer_mass_scale=layer_scale,
                             platen_glue=args.platen_glue, **given)  # fmt: skip
    if particles is None:
        particles = cli_checks.estimated_particles(args.scale)
    # Before anything is built: the folder must take the results, and no other run may be using it.
    check_writable(out, required_bytes(particles))
    lock = OutputLock(out).acquire()  # the kernel drops it on any exit of the process, kill -9 included
    try:
        return _new_run(args, out, wp, device, options, lock)
    finally:
        lock.release()


def _new_run(args, out, wp, device, options, lock) -> int:
    from warpdem.io.outdir import move_aside
    from warpdem.loading import LoadingRun, loading_solver_options

    if (out / "results.h5").exists() and not args.overwrite:
        raise SystemExit(
            f"warpdem run: {out / 'results.h5'} exists; use --resume to continue it or --overwrite"
        )
    if args.overwrite:
        aside = move_aside(out)
        if aside is not None:
            print(f"--overwrite: the previous run in {out} is moved to {aside}")
    meta = {"device_name": _device_name(wp, device), "scale": args.scale, "seed": args.seed,
            "fast": bool(args.fast)}  # fmt: skip
    if args.specimen is not None:
        from warpdem.record import checkpoint_info, load_checkpoint

        model, state, _ = load_checkpoint(args.specimen, device)
        info = checkpoint_info(args.specimen)
        meta.update(specimen=str(args.specimen), preset=info.get("preset"), scale=info.get("scale"),
                    seed=info.get("seed"), calibration=info.get("calibration"))  # fmt: skip
    else:
        from warpdem.cli_mortar import check_calibration
        from warpdem.specimen.build import build_specimen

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
            # as an ensemble member builds it, so that `run --deterministic --seed N` and member seed_N
            # start from one specimen on a GPU too
            deterministic=bool(args.deterministic),
        )
        model, state = result.model, result.state
        meta.update(preset=args.preset, specimen_summary=result.summary)
    meta["group"] = meta.get("preset")
    meta["platen_speed"] = options.speed
    # Options not given keep the loading tests' defaults (as ensemble members do).
    solver_options = loading_solver_options(
        deterministic=bool(args.deterministic), **cli_checks.timestep_options(args)
    )
    try:
        run = LoadingRun(model, state, options, out, solver_options, meta,
                         checkpoint_seconds=60.0 * args.checkpoint_minutes)  # fmt: skip
    except cli_checks.ValidationError as exc:
        if args.specimen is None:
            raise
        raise cli_checks.ValidationError(f"--specimen {args.specimen!r}: {exc}") from None
    return _finish_run(args, run, out, lock)


def _check_specimen_file(path) -> int:
    """A --specimen file must be a warpdem specimen (not a results.h5, a demo or anything else); its
    particle count, checked against the floor. Only the file's metadata are read (no arrays)."""
    from pathlib import Path

    import h5py

    if not Path(path).exists():
        raise SystemExit(f"warpdem run: --specimen {path!r} does not exist")
    try:
        with h5py.File(path, "r") as f:
            if "checkpoint" not in f:
                raise cli_checks.ValidationError(
                    f"--specimen {path!r} is an HDF5 file but not a warpdem specimen (no /checkpoint)"
                )
            if "run" in f:
                raise cli_checks.ValidationError(
                    f"--specimen {path!r} is the results.h5 of a loading test, not a specimen; give the "
                    "file of warpdem specimen (or --resume to continue that test)"
                )
            model = f["checkpoint/model"]
            particles = int(model["particle_phase"].shape[0])
            bonded = "bonds" in model
    except OSError as exc:  # h5py: truncated, random bytes, not HDF5
        raise cli_checks.ValidationError(
            f"--specimen {path!r} cannot be read as a warpdem specimen ({exc})"
        ) from None
    except KeyError as exc:
        raise cli_checks.ValidationError(
            f"--specimen {path!r} is not a warpdem specimen (no {exc.args[0] if exc.args else 'item'})"
        ) from None
    if not bonded:
        raise cli_checks.ValidationError(
            f"--specimen {path!r} has no bonds: it is not a specimen of warpdem specimen (a demo checkpoint?)"
        )
    if particles < cli_checks.MIN_SPECIMEN_PARTICLES:
        raise cli_checks.ValidationError(
            f"--specimen {path!r} has {particles} particles; allowed: at least "
            f"{cli_checks.MIN_SPECIMEN_PARTICLES} (a smaller specimen is not concrete)"
        )
    return particles


#: Particles of the largest mortar specimen (the 40 x 40 x 160 mm prism: about 15,600), for the space check.
MORTAR_MAX_PARTICLES = 20_000


def _cmd_calibrate(args) -> int:
    from warpdem.cli_mortar import cmd_calibrate

    _check_device(_init_warp(), args.device)
    return cmd_calibrate(args)


def _run_mortar(args, out) -> int:
    """``run mortar-*`` with the same output safety as the concrete tests: --out checked writable and roomy
    before anything is built, locked while the run holds it, --overwrite moving the old run aside at once."""
    from warpdem.cli_mortar import cmd_run_mortar
    from warpdem.io.outdir import OutputLock, check_writable, move_aside, required_bytes
    from warpdem.loading.mortar import MORTAR_TEST_NAMES

    if args.resume:  # another test, or an option other than the run's own: refused by name
        check_resume(args, out, MORTAR_TEST_NAMES[args.test])
    check_writable(out, required_bytes(MORTAR_MAX_PARTICLES))
    lock = OutputLock(out).acquire()
    try:
        if args.overwrite and not args.resume:
            aside = move_aside(out)
            if aside is not None:
                print(f"--overwrite: the previous run in {out} is moved to {aside}")
        wp = _init_warp()
        return cmd_run_mortar(args, wp, _check_device(wp, args.device))
    finally:
        lock.release()


def check_resume(args, out, test: str) -> dict:
    """What --resume may do in ``out``: the saved run (:func:`_saved_run`), after refusing by name another
    test than ``test``, an option that differs from the run's own, and a --max-steps it has passed."""
    from warpdem.loading.run import RESULTS_FILE

    path = out / RESULTS_FILE
    if not path.exists():
        raise SystemExit(f"warpdem run: --resume: no {RESULTS_FILE} in {str(out)!r} to resume from")
    saved = _saved_run(path)
    if saved["options"]["test"] != test:
        found = saved["options"]["test"]
        raise SystemExit(f"warpdem run: --resume found a {found} test in {out}, not {test}")
    conflicts = cli_checks.resume_conflicts(args, saved)
    if conflicts:
        raise SystemExit(
            f"warpdem run: --resume continues the run with its own settings; these differ: "
            f"{', '.join(conflicts)} (leave them out, or start a new run with --overwrite)"
        )
    done = int(saved["steps_done"])
    if args.max_steps is not None and args.max_steps <= done:
        raise SystemExit(
            f"warpdem run: --max-steps = {args.max_steps} is out of range for this run; allowed: more than "
            f"the {done} loading steps it has done"
        )
    return saved


def _resume_run(args, out) -> int:
    """--resume: the run's own options; a changed one is refused by name, --max-steps extends the run."""
    from warpdem.io.outdir import OutputLock, check_writable, required_bytes

    saved = check_resume(args, out, args.test)
    check_writable(out, required_bytes(saved["particles"]))
    lock = OutputLock(out).acquire()
    try:
        return _continue_run(args, out, lock)
    finally:
        lock.release()


def _continue_run(args, out, lock) -> int:
    from warpdem.loading import LoadingRun

    wp = _init_warp()
    device = _check_device(wp, args.device)
    try:
        run = LoadingRun.resume(out, device=device, checkpoint_seconds=60.0 * args.checkpoint_minutes,
                                max_steps=args.max_steps)  # fmt: skip
    except (FileNotFoundError, RuntimeError) as exc:
        raise SystemExit(f"warpdem run: {exc}") from None
    extended = ""
    if args.max_steps is not None:
        extended = f", to {args.max_steps} loading steps"
    print(f"resuming the {args.test} test in {out} at step {run.state.step}{extended}")
    return _finish_run(args, run, out, lock)


def _saved_run(path) -> dict:
    """What --resume compares: the saved options, solver options, meta, steps done and particles."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            run = f["run"]
            progress = json.loads(run.attrs["progress"])
            steps = f["series/step"][...]
            return {
                "options": json.loads(run.attrs["options"]),
                "meta": json.loads(run.attrs["meta"]),
                "solver": {
                    k: v.item() if hasattr(v, "item") else v
                    for k, v in f["checkpoint/solver_options"].attrs.items()
                },  # fmt: skip
                "steps_done": int(steps[-1]) - int(progress.get("start_step", 0)) if len(steps) else 0,
                "particles": int(f["checkpoint/model/particle_phase"].shape[0]),
            }
    except (OSError, KeyError) as exc:
        raise cli_checks.ValidationError(
            f"--resume: {str(path)!r} cannot be read as a loading run ({exc})"
        ) from None


def _finish_run(args, run, out, lock) -> int:
    from warpdem.loading.report import print_verdict, text_summary, write_report

    status = run.run(progress=True)
    summary = write_report(out)
    lock.release()
    print(text_summary(summary))
    print(f"  results: {out / 'results.h5'}\n  summary: {out / 'summary.json'}")
    print(
        f"  figures: {out}/stress_strain.png, cracks_vs_strain.png, crack_maps.png, displacement_slices.png"
    )
    if (out / "loading.usdc").exists():
        print(f"  USD    : {out / 'loading.usdc'} (usdview, Omniverse, Blender)")
    return print_verdict(args.test, out, status["status"], status["stop_reason"])


def _device_name(wp, device: str) -> str:
    d = wp.get_device(device)
    return d.name if d.is_cuda else f"cpu ({d.name})"


def cmd_report(args) -> int:
    """Regenerate summary.json, figures and the USD stage from DIR/results.h5."""
    from pathlib import Path

    from warpdem.loading.report import text_summary, write_report
    from warpdem.record import OutputError

    out = Path(args.dir)
    if not (out / "results.h5").exists():
        raise SystemExit(f"warpdem report: no results.h5 in {out}")
    try:
        summary = write_report(out)
    except KeyError as exc:  # an HDF5 file named results.h5 that is not a loading run's
        raise cli_checks.ValidationError(
            f"{str(out / 'results.h5')!r} is not the results.h5 of a loading run ({exc.args[0]})"
        ) from None
    except OSError as exc:  # truncated or not HDF5 (h5py names no file)
        if isinstance(exc, OutputError) or exc.filename:  # a figure or the summary could not be written
            raise
        raise cli_checks.ValidationError(f"{str(out / 'results.h5')!r} cannot be read ({exc})") from None
    print(text_summary(summary))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="warpdem",
        description="Discrete-element simulation of concrete fracture on NVIDIA Warp (CPU and CUDA).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    # --debug and --verbose on every subcommand (after its name, where users type them).
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show the Python traceback of an error")
    common.add_argument(
        "--verbose", action="store_true", help="show Warp's own messages (module loads and compile times)"
    )
    add_parser = sub.add_parser

    def add_command(name, **kwargs):
        return add_parser(name, parents=[common], **kwargs)

    sub.add_parser = add_command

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
        description="Build a Group CA/CB specimen (Table 2 mix, cylinder of docs/spec.md §7): clumps, fine "
        "aggregate and mortar, compacted, bonded, with platens. Writes FILE.h5 (Model + State + bonds) and "
        "FILE.json (summary) beside it.",
    )
    p.add_argument(
        "--preset", choices=["CA", "CB"], required=True, help="the paper's group (mix and cylinder)"
    )
    p.add_argument(
        "--scale", type=float, default=1.0, help="shrink the container only, in (0, 1] (default 1)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help=f"random seed in [0, {cli_checks.MAX_SEED}] (default 0)"
    )
    p.add_argument("--bond-radius-multiplier", type=float, default=None, help=RADIUS_MULTIPLIER_HELP)
    p.add_argument("--calibration", default=None, metavar="FILE|NAME", help=CALIBRATION_HELP)
    p.add_argument("--device", default=None, help="Warp device (default: cuda if present, else cpu)")
    p.add_argument(
        "--deterministic", action="store_true",
        help="pack with fixed-order sums: a GPU build is then the same on every run of one seed (CPU builds "
        "are anyway)",
    )  # fmt: skip
    press, packing, bonding = PressOptions(), PackingOptions(), BondingOptions()
    p.add_argument(
        "--bond-gap", dest="bond_gap_tolerance", type=float, default=bonding.gap, metavar="G",
        help="bond gap [m]: bond the specimen pairs whose gap (centre distance minus radii) is at most G; "
        f">= 0, default {bonding.gap:.4g} (0.05 x the mortar radius). The calibration's λ̄ was fitted at "
        "the default; another gap changes the bonds per particle and the strength (docs/specimen.md)",
    )  # fmt: skip
    p.add_argument(
        "--press-margin", type=float, default=press.margin, metavar="M",
        help="keep the mortar up to (1 + M) x the height when trimming, before the lid presses the packing "
        f"down; in [{PRESS_MARGIN_RANGE[0]:g}, {PRESS_MARGIN_RANGE[1]:g}], default {press.margin:g}. 0.15 "
        "gives ends as strong as the interior but a denser, stronger specimen than the calibration's "
        "(docs/specimen.md, 'Axial profile')",
    )  # fmt: skip
    p.add_argument(
        "--trim", dest="press_trim", default=press.trim, metavar="MODE",
        help=f"which mortar spheres the trim removes, always as many as 'top' would: one of "
        f"{', '.join(TRIM_MODES)} (default {press.trim}): those above (1 + M) x the height; drawn at random "
        f"among all mortar; drawn among the mortar of the upper {UPPER_TRIM_FRACTION:g} of the height "
        "(docs/specimen.md, 'Axial profile')",
    )  # fmt: skip
    p.add_argument(
        "--mortar-surplus", type=float, default=packing.mortar_surplus, metavar="S",
        help="mortar spheres made before compaction, x the estimate that fills the container, >= "
        f"{MORTAR_SURPLUS_RANGE[0]:g} (default {packing.mortar_surplus:g}); with --press-margin 0.15, 1.0 "
        "keeps the default's density closer (docs/specimen.md)",
    )  # fmt: skip
    p.add_argument(
        "--out", required=True, help="output specimen file, e.g. out/ca.h5 (ca.json goes beside it)"
    )
    p.set_defaults(func=cmd_specimen)

    p = sub.add_parser(
        "run",
        help="a uniaxial tension or compression test on a specimen",
        description="Run a uniaxial test (docs/spec.md §7): build the preset specimen (or load one), load it "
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
    p.add_argument(
        "--seed", type=int, default=None, help=f"specimen seed in [0, {cli_checks.MAX_SEED}] (default 0)"
    )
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
        "compression at platen speed x 2; tension: the defaults (rigid glue and the frequency step "
        "are already its fast setting; docs/accuracy-vs-cost.md)",
    )
    p.add_argument(
        "--platen-layer-mass-scale",
        type=float,
        default=None,
        help="tension: mass x this for the bodies bonded to the platens by the spring glue, >= 1 (their "
        "stiff bonds set Δt; default 1, mortar-tension 10; a value other than 1 implies --platen-glue "
        "spring)",
    )
    p.add_argument(
        "--platen-glue", choices=PLATEN_GLUES, default=None,
        help="tension: rigid (default: the glued bodies move with the platens) or spring (stiff platen "
        "bonds; the default with --platen-layer-mass-scale and for mortar-tension; docs/accuracy-vs-cost.md)",
    )  # fmt: skip
    p.add_argument("--device", default=None, help="Warp device (default: cuda if present, else cpu)")
    p.add_argument(
        "--deterministic", action="store_true", default=None, help="fixed-order sums (bit-reproducible)"
    )
    add_timestep_arguments(p)
    p.add_argument(
        "--mass-scale",
        type=float,
        default=None,
        help="density scaling of all bodies, >= 1 (Δt grows with its square root; default 1)",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument(
        "--overwrite", action="store_true",
        help="replace an existing run in --out (its files are moved at once into --out/replaced-<time>/)",
    )  # fmt: skip
    p.add_argument(
        "--max-steps", type=int, default=None,
        help="stop after this many loading steps; with --resume, extends a run stopped by it",
    )  # fmt: skip
    p.add_argument(
        "--stop-strain-factor", type=float, default=None,
        help="end the test at this multiple of the peak strain, in "
        f"(1, {cli_checks.MAX_STOP_STRAIN_FACTOR:g}] (default 3; below 2 the residual stress at 2 x peak "
        "strain is not reached and is null)",
    )  # fmt: skip
    p.add_argument(
        "--checkpoint-minutes", type=float, default=3.0,
        help=f"minutes between rewrites of results.h5, in (0, {cli_checks.MAX_CHECKPOINT_MINUTES:g}] (3)",
    )  # fmt: skip
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "report",
        help="regenerate summary, figures and USD of a test from DIR/results.h5",
        description="Read DIR/results.h5 and write summary.json, the PNG figures and loading.usdc again.",
    )
    p.add_argument("dir", help="the test's output folder")
    p.set_defaults(func=cmd_report)

    from warpdem.ensemble.cli import add_parser as add_ensemble_parser

    add_ensemble_parser(sub)  # `warpdem ensemble` (docs/ensemble.md)
    # `warpdem calibrate` (docs/calibration.md); its device is checked here, once, with the one-line error
    # of the other commands, not in each worker process
    add_calibrate_parser(sub).set_defaults(func=_cmd_calibrate)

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


def _term_as_interrupt(signum, frame):
    """SIGTERM outside a run's measurement loop (the run defers it itself): stop like Ctrl-C."""
    raise KeyboardInterrupt


def main(argv=None) -> int:
    """Parse, run the subcommand; turn expected failures into one line ``error: ...`` (module docstring)."""
    global _VERBOSE
    from .record import OutputError
    from .validation import ValidationError

    args = build_parser().parse_args(argv)
    _VERBOSE = bool(getattr(args, "verbose", False))
    debug = bool(getattr(args, "debug", False))
    try:
        previous = signal.signal(signal.SIGTERM, _term_as_interrupt)
        # Ctrl-C's KeyboardInterrupt even in a process that started with SIGINT ignored, as a shell starts
        # its background jobs (`nohup warpdem ensemble ... &`): Python then keeps ignoring it, and `kill
        # -INT PID` stopped nothing while an ensemble's members ran to their end.
        previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # main() called outside the main thread: signals stay as they are
        previous = previous_int = None
    try:
        if getattr(args, "device", "") is None:
            wp = _init_warp()
            args.device = "cuda" if wp.is_cuda_available() else "cpu"
        return args.func(args)
    except KeyboardInterrupt:
        if debug:
            raise
        out = getattr(args, "out", None)
        kept = f"; {out}/results.h5 is the last complete record" if args.command == "run" and out else ""
        print(f"error: interrupted{kept}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ValidationError, OutputError) as exc:
        if debug:
            raise
        raise SystemExit(f"error: warpdem {args.command}: {exc}") from None
    except OSError as exc:  # an input or output file the command could not use
        if debug:
            raise
        where = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        raise SystemExit(f"error: warpdem {args.command}:{where} {exc.strerror or exc}") from None
    except SystemExit as exc:
        if isinstance(exc.code, str) and not exc.code.startswith("error: "):
            raise SystemExit(f"error: {exc.code}") from None
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)


if __name__ == "__main__":
    sys.exit(main())
