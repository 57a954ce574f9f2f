"""``warpdem ensemble TEST --seeds 0-4 --preset CA ... --out DIR`` (registered by :mod:`warpdem.cli`)."""

from __future__ import annotations

import re
import sys

#: Grid parameters whose values are integers (the others are read as floats, or none/true/false).
_INT_PARAMETERS = (
    "max_steps",
    "measure_every",
    "template_seed",
    "max_compaction_steps",
    "max_rounds",
    "locator_attempts",
    "max_press_rounds",
    "frequency_every",
    "steps_per_block",
    "recover",
)
#: Grid parameters whose values are names, taken as written (a calibration: a preset name or a file).
_TEXT_PARAMETERS = ("timestep", "platen_glue", "calibration", "initial_velocity_field", "press_trim")


def parse_grid(items: list[str]) -> dict:
    """``["rate_factor=10,20", "scale=0.4,0.5"]`` -> {"rate_factor": (10.0, 20.0), "scale": (0.4, 0.5)};
    ``timestep=conservative,frequency`` and the other :data:`_TEXT_PARAMETERS` keep their values as text."""
    from ..validation import ValidationError

    grid = {}
    for item in items or []:
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)=(.+)", item.strip())
        if not m:
            raise ValidationError(f"--grid {item!r}: allowed: NAME=V1,V2,... (e.g. rate_factor=10,20)")
        name, values = m.group(1), []
        for text in m.group(2).split(","):
            text = text.strip()
            low = text.lower()
            if name in _TEXT_PARAMETERS and low != "none":
                values.append(text)
                continue
            if low in ("none", "true", "false"):
                values.append({"none": None, "true": True, "false": False}[low])
                continue
            try:
                values.append(int(text) if name in _INT_PARAMETERS else float(text))
            except ValueError:
                raise ValidationError(f"--grid {item!r}: {text!r} is not a number") from None
        if name in grid:
            raise ValidationError(f"--grid {name} is given twice; give its values once: {name}=V1,V2")
        grid[name] = tuple(values)
    return grid


def add_parser(sub) -> None:
    from ..cli_checks import (
        CPU_REDUCED_RATE,
        CPU_REDUCED_SCALE,
        RADIUS_MULTIPLIER_HELP,
        add_timestep_arguments,
    )
    from ..cli_mortar import CALIBRATION_HELP
    from ..loading.protocol import PLATEN_GLUES
    from .spec import MORTAR_PRESETS, TESTS

    p = sub.add_parser(
        "ensemble",
        help="N specimen seeds (or a parameter grid) of a test: mean, sd, per-seed table, curves",
        description="Run one uniaxial test on several specimen seeds (and optionally every point of a "
        "parameter grid), each member in DIR/seed_<n> as `warpdem run` would (results.h5, summary.json, "
        "figures; resumable), then print and write the per-member table and mean ± sd (ensemble.json, "
        "ensemble.csv) and all stress-strain curves with their mean (ensemble_curves.png). Running the "
        "same command again resumes: finished members are kept, interrupted ones continue. See "
        "docs/ensemble.md.",
    )
    p.add_argument("test", choices=list(TESTS), help="a concrete test, or a mortar test (preset MA or MB)")
    p.add_argument("--seeds", default="0-2", help="specimen seeds: 0-4, 0,2,5 or 0-2,7 (default 0-2)")
    p.add_argument(
        "--preset",
        choices=["CA", "CB", *MORTAR_PRESETS],
        required=True,
        help="the paper's group: CA, CB (mix and cylinder) for the concrete tests, MA, MB for the mortar "
        "tests",
    )
    p.add_argument(
        "--grid",
        action="append",
        metavar="NAME=V1,V2",
        help="also vary a build_specimen keyword, LoadingOptions or SolverOptions field over these values "
        "(repeatable: every combination runs for every seed), e.g. --grid rate_factor=10,20, --grid "
        "safety=0.3,0.5 or --grid timestep=conservative,frequency",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=None,
        help=f"container scale in (0, 1] (default 1; for a concrete test {CPU_REDUCED_SCALE} on this "
        "machine's CPU)",
    )
    p.add_argument(
        "--rate-factor",
        type=float,
        default=None,
        help=f"platen speed factor (default 1; on this machine's CPU {CPU_REDUCED_RATE:g} for a concrete "
        "test, and the rate of `warpdem run` for a mortar test)",
    )
    p.add_argument("--fast", action="store_true", help="the fast setting of `warpdem run --fast`")
    p.add_argument("--mass-scale", type=float, default=None, help="density scaling of all bodies, >= 1")
    p.add_argument(
        "--platen-layer-mass-scale",
        type=float,
        default=None,
        help="tension: mass x this for the bodies bonded to the platens by the spring glue, >= 1 "
        "(default 1, mortar-tension 10)",
    )
    p.add_argument(
        "--platen-glue", choices=PLATEN_GLUES, default=None,
        help="tension: rigid (default) or spring (stiff platen bonds; the default with "
        "--platen-layer-mass-scale and for mortar-tension), as `warpdem run --platen-glue`",
    )  # fmt: skip
    add_timestep_arguments(p)
    p.add_argument("--bond-radius-multiplier", type=float, default=None, help=RADIUS_MULTIPLIER_HELP)
    p.add_argument("--calibration", default=None, metavar="FILE|NAME", help=CALIBRATION_HELP)
    p.add_argument("--press-margin", type=float, default=None, help="as `warpdem specimen --press-margin`")
    p.add_argument(
        "--trim", dest="press_trim", default=None, metavar="MODE", help="as `warpdem specimen --trim`"
    )
    p.add_argument(
        "--mortar-surplus", type=float, default=None, help="as `warpdem specimen --mortar-surplus`"
    )
    p.add_argument(
        "--max-steps", type=int, default=None, help="stop each member after this many loading steps"
    )
    p.add_argument("--deterministic", action="store_true", help="fixed-order sums (bit-reproducible)")
    p.add_argument(
        "--device",
        default="auto",
        help="Warp device of the members: auto (CUDA where a member runs has it, else CPU), cpu, "
        "cuda, cuda:N (default auto)",
    )
    p.add_argument(
        "--checkpoint-minutes",
        type=float,
        default=3.0,
        help="minutes between rewrites of each member's results.h5 (3)",
    )
    p.add_argument("--no-usd", action="store_true", help="skip the members' USD stages")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local member processes at a time (default: one per core on the CPU, 4 on CUDA)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="submit the members to this Dask scheduler (e.g. tcp://host:8786; "
        "pip install 'warpdem[cluster]'); DIR must be on a filesystem every worker sees",
    )
    p.add_argument("--retries", type=int, default=2, help="Dask: resubmissions of a failed member (2)")
    p.add_argument("--out", required=True, help="the ensemble's folder")
    p.set_defaults(func=cmd_ensemble)


def _local_device(device: str) -> str:
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # Warp 1.x logs its start-up banner at INFO
    wp.init()
    if device == "auto":
        return "cuda" if wp.is_cuda_available() else "cpu"
    try:
        return str(wp.get_device(device))
    except Exception as exc:  # Warp raises RuntimeError/ValueError depending on the name
        available = ", ".join(str(d) for d in wp.get_devices())
        raise SystemExit(
            f"warpdem ensemble: device '{device}' is not available ({exc}); available: {available}"
        ) from None


def spec_from_args(args):
    """(spec, device): the :class:`~.spec.EnsembleSpec` of parsed ``warpdem ensemble`` arguments
    (SystemExit with a one-line message on bad input). On this machine's CPU without --scale and
    --rate-factor the members run the reduced test of ``warpdem run`` (CPU_REDUCED_SCALE,
    CPU_REDUCED_RATE). ``device``: the members' device as resolved here (the spec's own, unresolved,
    with --scheduler)."""
    from ..cli_checks import CPU_REDUCED_RATE, CPU_REDUCED_SCALE, timestep_options
    from ..cli_mortar import check_calibration
    from ..validation import ValidationError
    from .spec import EnsembleSpec, parse_seeds

    try:
        seeds = parse_seeds(args.seeds)
        grid = parse_grid(args.grid)
        # Only the rules given: the others are SolverOptions' defaults, as `warpdem run`'s.
        solver = timestep_options(args)
    except ValidationError as exc:
        raise SystemExit(f"warpdem ensemble: {exc}") from None
    # As `warpdem run`: a bad calibration is one line, and it sets λ̄ itself.
    check_calibration(args.calibration, "ensemble")
    if args.calibration is not None and (
        args.bond_radius_multiplier is not None or "bond_radius_multiplier" in grid
    ):
        raise SystemExit("warpdem ensemble: give --calibration or --bond-radius-multiplier, not both")
    if args.test not in ("tension", "mortar-tension") and args.platen_glue is not None:
        raise SystemExit("warpdem ensemble: --platen-glue applies to tension (glued platens) only")
    local = args.scheduler is None
    device = _local_device(args.device) if local else args.device
    on_cpu = local and device == "cpu"
    if args.test.startswith("mortar-") and on_cpu and args.rate_factor is None and "rate_factor" not in grid:
        from ..loading.mortar import CPU_MORTAR_RATE, MORTAR_TEST_NAMES

        args.rate_factor = CPU_MORTAR_RATE[MORTAR_TEST_NAMES[args.test]]
        print(
            f"No CUDA device: platen speed x {args.rate_factor:g}, as `warpdem run {args.test}` on a CPU "
            "(docs/calibration.md gives its measured error)"
        )
    elif on_cpu and args.scale is None and args.rate_factor is None and "scale" not in grid:
        if args.fast:
            raise SystemExit(
                "warpdem ensemble: --fast is the fast setting of the full test (hours on a CPU); "
                "without CUDA give --scale too (e.g. --scale 0.4)"
            )
        args.scale, args.rate_factor = CPU_REDUCED_SCALE, CPU_REDUCED_RATE
        print(
            f"No CUDA device: the members run the reduced {args.test} test (specimen scale {args.scale}, "
            f"platen speed x {args.rate_factor:g}), as `warpdem run` does on a CPU."
        )
    specimen = {"scale": 1.0 if args.scale is None else args.scale}
    for name in ("bond_radius_multiplier", "calibration", "press_margin", "press_trim", "mortar_surplus"):
        if getattr(args, name) is not None:
            specimen[name] = getattr(args, name)
    loading = {}
    for name in ("rate_factor", "mass_scale", "platen_layer_mass_scale", "platen_glue", "max_steps"):
        if getattr(args, name) is not None:
            loading[name] = getattr(args, name)
    for name in grid:  # a grid parameter's values replace the flag's
        for given in (specimen, loading, solver):
            given.pop(name, None)
    try:
        spec = EnsembleSpec(
            test=args.test,
            preset=args.preset,
            seeds=seeds,
            grid=grid,
            specimen=specimen,
            loading=loading,
            solver=solver,
            fast=args.fast,
            device=args.device,
            deterministic=args.deterministic,
            checkpoint_minutes=args.checkpoint_minutes,
            usd=not args.no_usd,
            retries=args.retries,
        )
    except ValidationError as exc:
        raise SystemExit(f"warpdem ensemble: {exc}") from None
    return spec, device


def cmd_ensemble(args) -> int:
    from pathlib import Path

    from ..validation import ValidationError
    from .member import MemberError
    from .runner import run_ensemble

    spec, device = spec_from_args(args)
    local = args.scheduler is None
    try:
        n_members = len(spec.members())
        where = f"the Dask scheduler at {args.scheduler}" if not local else f"{device} on this machine"
        print(
            f"warpdem ensemble: {n_members} members ({len(spec.seeds)} seeds x {len(spec.points())} grid "
            "points) "
            f"of the {args.test} test on {where}, in {args.out}",
            flush=True,
        )
        result = run_ensemble(spec, Path(args.out), workers=args.workers, scheduler=args.scheduler)
    except (ValidationError, MemberError) as exc:
        raise SystemExit(f"warpdem ensemble: {exc}") from None
    except KeyboardInterrupt:
        print(
            f"warpdem ensemble: interrupted; run the same command again to resume the members in {args.out}",
            file=sys.stderr,
        )
        return 130
    print()
    print(result.table())
    out = Path(args.out)
    print(
        f"\n  table  : {out / 'ensemble.csv'}\n  stats  : {out / 'ensemble.json'}\n"
        f"  curves : {out / 'ensemble_curves.png'}"
    )
    from .member import FINAL

    statuses = {m.status for m in result.members}
    if statuses <= {"finished"}:
        return 0
    ended = [f"{m.name} ({m.status})" for m in result.members if m.status in FINAL and m.status != "finished"]
    if ended:
        print(f"  left out of the statistics: {', '.join(ended)} (their result: not run again)")
    left = [f"{m.name} ({m.status})" for m in result.members if m.status not in FINAL]
    if left:
        print(f"  not finished: {', '.join(left)}; running the same command again resumes them")
    if "interrupted" in statuses:
        return 130  # as `warpdem run` after Ctrl-C
    if left:
        return 1
    # as `warpdem run`: 2 if a member went unstable, else 3 (a member failed the quasi-static guard)
    return 2 if "unstable" in statuses else 3
