"""Checks of the command line's options, in one place, before anything is built or allocated.

Every check raises :class:`~warpdem.validation.ValidationError` with one line that names the option,
the value and the allowed range (NaN and infinities are out of every range); ``warpdem.cli.main``
prints it as ``error: ...`` without a traceback. A subcommand calls its ``check_<command>(args)``
first; new subcommands add their own function here.
"""

from __future__ import annotations

import math
import os

from .specimen.options import RADIUS_MULTIPLIER_RANGE, renamed, specimen_options
from .validation import ValidationError, require_range

#: The reduced test a machine without CUDA runs by default (`warpdem run --preset`, `warpdem ensemble`).
CPU_REDUCED_SCALE = 0.4
CPU_REDUCED_RATE = 20.0
RADIUS_MULTIPLIER_HELP = (
    f"bond radius multiplier λ̄ (R̄ = λ̄ sqrt(R_A R_B)), in ({RADIUS_MULTIPLIER_RANGE[0]:g}, "
    f"{RADIUS_MULTIPLIER_RANGE[1]:g}]; default the calibrated "
    "warpdem.bond_params.CALIBRATED_RADIUS_MULTIPLIER; 1 = the paper's Eq. 1 (docs/validation.md)"
)

#: --timestep and --timestep-safety, as `warpdem run` (concrete and mortar tests), `warpdem ensemble` and
#: `warpdem calibrate` take them.
TIMESTEP_HELP = (
    "frequency (default: a fraction of the critical step from omega_max, docs/stability.md; 2.5x "
    "fewer steps than conservative in compression, the peak 0.9 %% lower on average on four "
    "full-scale CA specimens: docs/accuracy-vs-cost.md) or conservative (the per-body bound of "
    "docs/spec.md §6)"
)
TIMESTEP_SAFETY_HELP = "safety factor of the timestep rule, in (0, 1] (default 0.5)"


def add_timestep_arguments(parser) -> None:
    """--timestep and --timestep-safety (None when not given: SolverOptions' defaults)."""
    from .solver.options import TIMESTEP_RULES

    parser.add_argument("--timestep", choices=TIMESTEP_RULES, default=None, help=TIMESTEP_HELP)
    parser.add_argument("--timestep-safety", type=float, default=None, help=TIMESTEP_SAFETY_HELP)


def timestep_options(args) -> dict:
    """The SolverOptions fields that --timestep / --timestep-safety gave (``timestep``, ``safety``);
    a flag not given is left out, so that SolverOptions' own default holds. A safety outside (0, 1]
    raises ValidationError naming the flag."""
    if getattr(args, "timestep_safety", None) is not None:
        require_range("--timestep-safety", args.timestep_safety, 0.0, 1.0, low_inclusive=False)
    given = {"timestep": getattr(args, "timestep", None), "safety": getattr(args, "timestep_safety", None)}
    return {k: v for k, v in given.items() if v is not None}


#: Seeds are stored as 64-bit HDF5 attributes and the bond variation uses seed + 1: [0, 2^31 - 2] keeps
#: every use exact on every platform.
MAX_SEED = 2**31 - 2
#: --checkpoint-minutes: more than a week between rewrites would turn crash protection off.
MAX_CHECKPOINT_MINUTES = 7 * 24 * 60.0
#: --max-steps: far beyond any test (the full CA tension test took 4.4 million steps, conservative step).
MAX_STEPS = 10**12
#: --stop-strain-factor: the strain cap (max_strain) ends every test well before 100 x its peak strain.
MAX_STOP_STRAIN_FACTOR = 100.0
#: Particles of a full-scale (scale 1) CA/CB specimen: 45,092-45,210 in the builds of docs/results
#: (specimen_ca_*.json, specimen_cb_*.json), rounded up; a scaled container holds about scale^3 x this.
FULL_SCALE_PARTICLES = 46_000
#: A specimen file with fewer particles is refused: it is no concrete specimen (the Φ30 mm test specimen
#: of the test suite, the smallest one used, has 2,158).
MIN_SPECIMEN_PARTICLES = 500


def check_seed(value, name: str = "--seed") -> None:
    require_range(name, value, 0, MAX_SEED)


def check_positive(name: str, value, low: float = 0.0, inclusive: bool = False, high=None) -> None:
    """``value`` (if given) finite and above ``low`` (>= with ``inclusive``), at most ``high``."""
    if value is not None:
        require_range(name, value, low, high, low_inclusive=inclusive)


def minimum_scale(preset: str) -> float:
    """The smallest ``--scale`` of a preset specimen: the container's diameter and height at least the
    largest aggregate diameter of its mix (d_max = 16 mm for CA and CB: scale 16/72 = 0.222).

    Why this floor: a narrower cylinder cannot hold the mix's largest stone at all (the build then
    failed deep inside the locator placement), and below it the specimen is a handful of mortar
    spheres (scale 0.05 gave 3 particles and a "peak stress" with exit 0; 1e-9 tried to allocate 17.9
    PiB). Above it, a specimen is a reduced model: a standard test cylinder is at least 3 d_max across
    (ASTM C192), the paper's 4.5 d_max."""
    from .specimen.gradation import PRESET_CONTAINERS, PRESET_MIXES

    container, mix = PRESET_CONTAINERS[preset], PRESET_MIXES[preset]
    d_max = max(c.d_max for c in mix.components)
    return d_max / min(float(container.diameter), float(container.height))


def check_scale(preset: str, scale, name: str = "--scale") -> None:
    require_range(name, scale, 0.0, 1.0, low_inclusive=False)
    floor = minimum_scale(preset)
    if scale < floor:
        shown = math.ceil(floor * 1e4) / 1e4  # rounded up: the printed floor itself is accepted
        raise ValidationError(
            f"{name} = {scale!r} is out of range for --preset {preset}; allowed: [{shown:g}, 1] (the "
            f"cylinder must be at least as wide as the largest aggregate, {_d_max_mm(preset):g} mm; "
            f"smaller specimens are not concrete)"
        )


def _d_max_mm(preset: str) -> float:
    from .specimen.gradation import PRESET_MIXES

    return 1e3 * max(c.d_max for c in PRESET_MIXES[preset].components)


def estimated_particles(scale: float) -> int:
    """Particles of a preset specimen at ``scale`` (FULL_SCALE_PARTICLES x scale^3), for space checks."""
    return int(math.ceil(FULL_SCALE_PARTICLES * float(scale) ** 3))


#: ``warpdem specimen``'s options that are SpecimenOptions fields: flag -> build_specimen keyword. Their
#: defaults and ranges are the option dataclasses' (warpdem.specimen.options); an error names the flag.
SPECIMEN_FLAGS = {
    "--mortar-surplus": "mortar_surplus",
    "--press-margin": "press_margin",
    "--trim": "press_trim",
    "--bond-radius-multiplier": "bond_radius_multiplier",
    "--bond-gap": "bond_gap_tolerance",
}


def specimen_keywords(args) -> dict:
    """The build_specimen keywords of ``warpdem specimen``'s SPECIMEN_FLAGS, as given."""
    return {key: getattr(args, key) for key in SPECIMEN_FLAGS.values()}


def check_specimen(args) -> None:
    """``warpdem specimen`` options. The SpecimenOptions fields are checked by the options themselves
    (warpdem.specimen.options.specimen_options), their errors naming the flag."""
    if not str(args.out).endswith(".h5"):
        raise ValidationError(
            f"--out = {args.out!r} must end in .h5 (the JSON summary and pictures go beside it)"
        )
    check_scale(args.preset, args.scale)
    check_seed(args.seed)
    try:
        specimen_options(args.preset, args.scale, args.seed, **specimen_keywords(args))
    except ValidationError as exc:
        raise renamed(exc, {key: flag for flag, key in SPECIMEN_FLAGS.items()}) from None


def check_run(args) -> None:
    """``warpdem run`` options as given (before the CPU defaults and --fast fill the rest)."""
    if args.scale is not None and args.preset is not None:
        check_scale(args.preset, args.scale)
    elif args.scale is not None:
        require_range("--scale", args.scale, 0.0, 1.0, low_inclusive=False)
    if args.seed is not None:
        check_seed(args.seed)
    check_positive("--rate-factor", args.rate_factor)
    check_positive("--mass-scale", args.mass_scale, 1.0, inclusive=True)
    check_positive("--platen-layer-mass-scale", args.platen_layer_mass_scale, 1.0, inclusive=True)
    check_positive("--bond-radius-multiplier", args.bond_radius_multiplier, RADIUS_MULTIPLIER_RANGE[0],
                   high=RADIUS_MULTIPLIER_RANGE[1])  # fmt: skip
    timestep_options(args)
    if args.max_steps is not None:
        require_range("--max-steps", args.max_steps, 1, MAX_STEPS)
    if args.stop_strain_factor is not None:
        require_range("--stop-strain-factor", args.stop_strain_factor, 1.0, MAX_STOP_STRAIN_FACTOR,
                      low_inclusive=False)  # fmt: skip
    require_range("--checkpoint-minutes", args.checkpoint_minutes, 0.0, MAX_CHECKPOINT_MINUTES,
                  low_inclusive=False)  # fmt: skip
    if args.resume and args.overwrite:
        raise ValidationError("--resume and --overwrite exclude each other: continue the run or replace it")


def check_demo(args) -> None:
    if args.bodies is not None:
        require_range("--bodies", args.bodies, 1, 10**8)
    require_range("--frames", args.frames, 1, 10**6)
    check_seed(args.seed)


#: Options of a new run that a --resume cannot change, with the key of the saved value: (where, key).
RESUME_FIXED = {
    "rate_factor": ("--rate-factor", "options", "rate_factor"),
    "mass_scale": ("--mass-scale", "options", "mass_scale"),
    "platen_layer_mass_scale": ("--platen-layer-mass-scale", "options", "platen_layer_mass_scale"),
    "platen_glue": ("--platen-glue", "options", "platen_glue"),
    "stop_strain_factor": ("--stop-strain-factor", "options", "stop_strain_factor"),
    "deterministic": ("--deterministic", "solver", "deterministic"),
    "timestep": ("--timestep", "solver", "timestep"),
    "timestep_safety": ("--timestep-safety", "solver", "safety"),
    "preset": ("--preset", "meta", "preset"),
    "specimen": ("--specimen", "meta", "specimen"),
    "scale": ("--scale", "meta", "scale"),
    "seed": ("--seed", "meta", "seed"),
    "bond_radius_multiplier": ("--bond-radius-multiplier", None, None),
}


def resume_conflicts(args, saved: dict) -> list[str]:
    """The options given with ``--resume`` that differ from the run's own, one phrase each ("--rate-factor
    20 (the run's: 40)"). ``saved``: {"options": LoadingOptions fields, "solver": SolverOptions fields,
    "meta": the run's meta}. Options not given (None) are the run's own; equal values are fine."""
    out = []
    for attr, (flag, where, key) in RESUME_FIXED.items():
        given = getattr(args, attr, None)
        if given is None:
            continue
        if where is None:
            out.append(f"{flag} {given} (a resumed run keeps its specimen's bonds)")
            continue
        own = saved[where].get(key)
        same = own == given
        if isinstance(given, float) and isinstance(own, (int, float)) and own is not None:
            same = math.isclose(float(own), given, rel_tol=1e-12)
        if attr == "specimen" and own is not None:
            same = os.path.realpath(str(own)) == os.path.realpath(str(given))
        if not same:
            out.append(f"{flag} {given} (the run's: {own})")
    return out
