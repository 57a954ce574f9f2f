"""What an ensemble is: :class:`EnsembleSpec` (one test, a preset, seeds and an optional parameter grid)
and the :class:`Member` runs it expands into, each with its own folder and configuration.

The test is a concrete test (``tension``, ``compression``: a CA/CB specimen of
:func:`~warpdem.specimen.build.build_specimen`) or a mortar test (``mortar-tension``,
``mortar-compression``, ``mortar-shear``: a mortar-only specimen of group MA/MB, built by
:func:`~warpdem.specimen.mortar.build_mortar_specimen`); the calibrator runs its evaluations as ensembles
of the mortar tests."""

from __future__ import annotations

import dataclasses
import inspect
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..validation import ValidationError, require_range

#: The concrete tests (preset CA, CB or a (container, mix) pair).
CONCRETE_TESTS = ("tension", "compression")
#: The mortar tests (preset MA or MB), as ``warpdem run`` names them (warpdem.loading.mortar).
MORTAR_TESTS = ("mortar-tension", "mortar-compression", "mortar-shear")
TESTS = CONCRETE_TESTS + MORTAR_TESTS
#: The mortar groups a mortar test's preset names.
MORTAR_PRESETS = ("MA", "MB")
#: build_specimen keywords an ensemble sets itself (per member) and so may not be given in ``specimen``.
_BUILD_RESERVED = ("preset", "seed", "device", "progress", "deterministic")
#: build_mortar_specimen parameters an ensemble sets itself, or that are not plain values (``plates``:
#: a ShearPlates; a member's configuration is JSON).
_MORTAR_RESERVED = ("test", "mortar", "seed", "device", "progress", "plates", "build_options")
#: Specimen keywords of the concrete tests only: a mortar test takes λ̄ from its calibration, as
#: `warpdem run mortar-*` does, and has no aggregate templates to cache.
_CONCRETE_ONLY = ("bond_radius_multiplier", "template_cache")
#: SolverOptions fields an ensemble sets itself and so may not be given in ``solver``.
_SOLVER_RESERVED = ("deterministic",)
#: Settings that do not change a member's result, so a member may be resumed with other values of them.
_NOT_IDENTITY = ("device", "checkpoint_minutes", "usd", "retries")


def _build_keywords(test: str = "tension") -> tuple[str, ...]:
    """The specimen keywords of ``test``: build_specimen's, or for a mortar test build_mortar_specimen's
    own and the flat specimen options it passes on."""
    if test in MORTAR_TESTS:
        from ..specimen.mortar import build_mortar_specimen
        from ..specimen.options import FLAT_KEYWORDS

        skip = _MORTAR_RESERVED + _CONCRETE_ONLY
        own = [n for n in inspect.signature(build_mortar_specimen).parameters if n not in skip]
        skip += _BUILD_RESERVED + tuple(own)
        return tuple(own) + tuple(n for n in FLAT_KEYWORDS if n not in skip)
    from ..specimen.build import build_specimen

    names = inspect.signature(build_specimen).parameters
    return tuple(n for n in names if n not in _BUILD_RESERVED)


def _check_trim(mode) -> None:
    """The press stage's own check of a trim mode (specimen/options.py), once for the whole ensemble."""
    from ..specimen.options import PressOptions

    PressOptions(trim=mode)


def _loading_fields() -> tuple[str, ...]:
    from ..loading.protocol import LoadingOptions

    return tuple(f.name for f in dataclasses.fields(LoadingOptions) if f.name != "test")


def _solver_fields() -> tuple[str, ...]:
    from ..solver.options import SolverOptions

    return tuple(f.name for f in dataclasses.fields(SolverOptions) if f.name not in _SOLVER_RESERVED)


def _calibration_source(value, where: str) -> str | None:
    """A ``calibration`` value as the members get it: a preset name as given, a file as its absolute path
    (a member's process, or a Dask worker, may have another working directory). Only names and paths: a
    member's configuration is JSON, and a loaded Calibration would be its repr there."""
    if value is None:  # no calibration (e.g. a grid point beside calibrated ones)
        return None
    if isinstance(value, Path):
        value = str(value)
    if not isinstance(value, str):
        raise ValidationError(
            f"{where}calibration = {value!r}; allowed: a preset name or the path of a calibration file "
            "(save a Calibration with warpdem.calibration.save_calibration)"
        )
    from ..calibration import load_calibration, preset_names

    load_calibration(value)  # a bad name or file fails here, once, with its one-line error
    # load_calibration's order: concrete-CA, a preset for a bare name, else a path
    if value == "concrete-CA" or (not Path(value).suffix and value in preset_names()):
        return value
    return str(Path(value).resolve())


def _calibration_values(source) -> dict | None:
    """What a calibration *file* sets (group, λ̄, strength factors), for a member's identity: a file
    edited between two attempts is then a different member, not resumed as the old one. None for no
    calibration or a preset (a preset's values belong to the warpdem version)."""
    if not (isinstance(source, str) and Path(source).is_absolute()):
        return None
    from ..calibration import load_calibration

    cal = load_calibration(source)
    return {"group": cal.group, "bond_radius_multiplier": cal.bond_radius_multiplier,
            "strength_factors": dict(sorted(cal.strength_factors.items()))}  # fmt: skip


def preset_name(preset) -> str:
    """``"CA"``/``"CB"``, or the repr of a (container, mix) pair: a stable text that names the preset in
    member records (frozen dataclasses have a field-by-field repr)."""
    return preset if isinstance(preset, str) else repr(tuple(preset))


def _format_value(value) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _folder_part(name: str, value) -> str:
    """``rate_factor_20``: a grid coordinate as a folder-name part (letters, digits, ``._+-`` only); a
    calibration file by its file name (its absolute path is in the member's configuration)."""
    if name == "calibration" and isinstance(value, str) and Path(value).is_absolute():
        value = Path(value).name
    return re.sub(r"[^A-Za-z0-9._+-]", "-", f"{name}_{_format_value(value)}")


def _point_folder(point: dict) -> str:
    """The folder of a grid point's members (``""`` without a grid)."""
    return "__".join(_folder_part(n, v) for n, v in point.items())


@dataclass(frozen=True)
class Member:
    """One run of an ensemble: a seed at one grid point.

    Attributes:
        seed: specimen seed.
        params: the grid coordinates of this member ({} without a grid).
        folder: its folder, relative to the ensemble's folder: ``seed_<n>``, or
            ``<name>_<value>[__<name>_<value>...]/seed_<n>`` with a grid.
        config: everything that makes its result (test, preset, seed, specimen, loading and solver
            keywords, deterministic), as JSON-able values: kept in the member's ``member.json`` so that
            a folder is resumed only by the run it was started for.
    """

    seed: int
    params: dict
    folder: str
    config: dict


@dataclass
class EnsembleSpec:
    """N specimen seeds (optionally × a parameter grid) of one loading test.

    Attributes:
        test: ``"tension"`` or ``"compression"`` (concrete), or ``"mortar-tension"``,
            ``"mortar-compression"``, ``"mortar-shear"`` (:data:`MORTAR_TESTS`).
        preset: concrete: ``"CA"``/``"CB"``, or a ``(container, mix)`` pair as
            :func:`~warpdem.specimen.build.build_specimen` takes (small test specimens); mortar: the group,
            ``"MA"``/``"MB"``.
        seeds: specimen seeds, distinct integers >= 0.
        grid: {parameter: values}: every combination of the values is run for every seed. A parameter is
            a key of ``specimen`` (a build_specimen keyword, e.g. ``scale``, ``bond_radius_multiplier``,
            ``calibration``), of ``loading`` (a LoadingOptions field, e.g. ``rate_factor``,
            ``platen_glue``) or of ``solver`` (a SolverOptions field, e.g. ``timestep``, ``safety``); its
            grid values replace the base value.
        specimen: build_specimen keywords of every member (``scale`` in (0, 1], ``bond_radius_multiplier``
            > 0, ``press_margin``, ``mortar_surplus``, ``template_cache``, ``calibration``, ...); for a
            mortar test build_mortar_specimen's (``scale``, ``calibration``, ``capping_depth``,
            ``mortar_surplus``, ...).
            ``calibration`` is a preset name or a calibration file's path (kept as its absolute path),
            not together with ``bond_radius_multiplier``.
        loading: LoadingOptions fields of every member (``rate_factor``, ``mass_scale``,
            ``platen_layer_mass_scale``, ``platen_glue``, ``max_steps``, ...), checked by LoadingOptions
            itself; a mortar test adds its own defaults (:func:`~warpdem.loading.mortar.
            mortar_loading_options`). ``rate_factor`` defaults to 1 (the paper's rate) for every test.
        solver: SolverOptions fields of every member (``timestep``: ``"conservative"`` or ``"frequency"``,
            ``safety`` in (0, 1], ...; not ``deterministic``, which is the spec's own), checked by
            SolverOptions itself; a field not given takes the loading tests' default
            (:func:`~warpdem.loading.protocol.loading_solver_options`), as in ``warpdem run``.
        fast: add the test's ``FAST_SETTING`` (as ``warpdem run --fast``) to every member's LoadingOptions;
            the fields it sets must not be given in ``loading`` or ``grid``. Concrete tests only.
        device: Warp device of each member: ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"`` (CUDA where
            the member runs has it, else the CPU; resolved by the member, so a Dask worker picks its own).
        deterministic: fixed-order sums in the specimen build and the run (bit-reproducible on a GPU).
        checkpoint_minutes: wall minutes between rewrites of each member's results.h5 (> 0): what a
            killed member loses at most.
        usd: write each member's loading.usdc (needs usd-core; the slowest part of a small run's report).
        retries: Dask only: times a member whose process failed is submitted again (>= 0). A member whose
            worker died is re-run by the scheduler anyway (``distributed.scheduler.allowed-failures``).
    """

    test: str
    preset: object = "CA"
    seeds: tuple = (0,)
    grid: dict = field(default_factory=dict)
    specimen: dict = field(default_factory=dict)
    loading: dict = field(default_factory=dict)
    solver: dict = field(default_factory=dict)
    fast: bool = False
    device: str = "auto"
    deterministic: bool = False
    checkpoint_minutes: float = 3.0
    usd: bool = True
    retries: int = 2

    def __post_init__(self):
        if self.test not in TESTS:
            raise ValidationError(f"test = {self.test!r}; allowed: {', '.join(TESTS)}")
        if self.mortar:
            if self.preset not in MORTAR_PRESETS:
                raise ValidationError(
                    f"preset = {self.preset!r}; allowed for {self.test}: {', '.join(MORTAR_PRESETS)}"
                )
            if self.fast:
                raise ValidationError(f"fast = True applies to the concrete tests, not to {self.test}")
            for name in _CONCRETE_ONLY:
                if name in self.specimen or name in self.grid:
                    raise ValidationError(
                        f"{name} applies to the concrete tests; a mortar test takes λ̄ from its calibration"
                        if name == "bond_radius_multiplier"
                        else f"{name} applies to the concrete tests, not to {self.test}"
                    )
            if self.deterministic:  # as `warpdem run mortar-*`, which refuses --deterministic
                raise ValidationError(
                    f"deterministic = True applies to the concrete tests, not to {self.test}"
                )
        elif isinstance(self.preset, str):
            if self.preset not in ("CA", "CB"):
                raise ValidationError(
                    f"preset = {self.preset!r}; allowed: 'CA', 'CB' or a (container, mix) pair"
                )
        else:
            try:
                _, _ = self.preset
            except (TypeError, ValueError):
                raise ValidationError(
                    f"preset = {self.preset!r}; allowed: 'CA', 'CB' or a (container, mix) pair"
                ) from None
            self.preset = tuple(self.preset)
        seeds = tuple(self.seeds)
        if not seeds:
            raise ValidationError("seeds = () is empty; allowed: one or more integers >= 0")
        for s in seeds:
            if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                raise ValidationError(f"seeds: {s!r} is not an integer >= 0")
        if len(set(seeds)) != len(seeds):
            raise ValidationError(f"seeds = {seeds} repeats a seed; allowed: distinct integers >= 0")
        self.seeds = seeds
        self.specimen, self.loading, self.solver = dict(self.specimen), dict(self.loading), dict(self.solver)
        build, loading, solver = _build_keywords(self.test), _loading_fields(), _solver_fields()
        builder = "build_mortar_specimen" if self.mortar else "build_specimen"
        for name in self.specimen:
            if name not in build:
                raise ValidationError(f"specimen: {name!r} is not a {builder} keyword; allowed: {build}")
        for name in self.loading:
            if name not in loading:
                raise ValidationError(f"loading: {name!r} is not a LoadingOptions field; allowed: {loading}")
        for name in self.solver:
            if name in _SOLVER_RESERVED:
                raise ValidationError(
                    f"solver: {name!r} is the spec's own {name}; give {name}=... to EnsembleSpec instead"
                )
            if name not in solver:
                raise ValidationError(f"solver: {name!r} is not a SolverOptions field; allowed: {solver}")
        if self.specimen.get("calibration") is not None:
            self.specimen["calibration"] = _calibration_source(self.specimen["calibration"], "specimen: ")
        if self.fast:
            from ..loading.protocol import FAST_SETTING

            for name, value in FAST_SETTING[self.test].items():
                if name in self.loading or name in self.grid:
                    raise ValidationError(
                        f"fast = True sets {name} = {value:g} itself; give either fast or loading[{name!r}]"
                    )
        grid = {}
        for name, values in dict(self.grid).items():
            if name not in build and name not in loading and name not in solver:
                raise ValidationError(
                    f"grid: {name!r} is neither a {builder} keyword nor a LoadingOptions or "
                    "SolverOptions field"
                )
            values = tuple(values) if isinstance(values, (list, tuple)) else (values,)
            if name == "calibration":
                values = tuple(_calibration_source(v, f"grid[{name!r}]: ") for v in values)
            if not values or len(set(values)) != len(values):
                raise ValidationError(f"grid[{name!r}] = {values}; allowed: one or more distinct values")
            grid[name] = values
        self.grid = grid
        # Two grid points in one folder would be one member: values that print alike (0.3 and 0.3000001
        # with six digits, two calibration files of one name) are refused.
        folders = [_point_folder(point) for point in self.points()]
        if len(set(folders)) != len(folders):
            twice = sorted({f for f in folders if folders.count(f) > 1})
            raise ValidationError(
                f"grid: two grid points share the folder name {twice[0]!r}; allowed: values that differ "
                "in their first six significant digits (and calibration files of different names)"
            )
        if self.device != "auto" and not (self.device == "cpu" or re.fullmatch(r"cuda(:\d+)?", self.device)):
            raise ValidationError(f"device = {self.device!r}; allowed: 'auto', 'cpu', 'cuda' or 'cuda:N'")
        require_range("checkpoint_minutes", self.checkpoint_minutes, 0.0, low_inclusive=False)
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or self.retries < 0:
            raise ValidationError(f"retries = {self.retries!r}; allowed: an integer >= 0")
        # Every grid point must make valid options: fail here, once, not in every member.
        for point in self.points():
            self._check_point(point)

    @property
    def mortar(self) -> bool:
        """A mortar test (:data:`MORTAR_TESTS`)."""
        return self.test in MORTAR_TESTS

    # -- expansion ------------------------------------------------------------------------------------
    def points(self) -> list[dict]:
        """The grid points, as {parameter: value} ([{}] without a grid), in the grid's order."""
        names = list(self.grid)
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*self.grid.values())]

    def split(self, point: dict) -> tuple[dict, dict, dict]:
        """(build_specimen keywords, LoadingOptions fields, SolverOptions fields but ``deterministic``) at
        a grid point."""
        build, solver_fields = _build_keywords(self.test), _solver_fields()
        specimen, loading, solver = dict(self.specimen), dict(self.loading), dict(self.solver)
        if self.fast:
            from ..loading.protocol import FAST_SETTING

            loading.update(FAST_SETTING[self.test])
        for name, value in point.items():
            (specimen if name in build else solver if name in solver_fields else loading)[name] = value
        return specimen, loading, solver

    def solver_options(self, point: dict):
        """The members' :class:`~warpdem.solver.SolverOptions` at a grid point."""
        from ..loading.protocol import loading_solver_options

        return loading_solver_options(deterministic=bool(self.deterministic), **self.split(point)[2])

    def _check_point(self, point: dict) -> None:
        from ..loading.protocol import LoadingOptions

        specimen, loading, _ = self.split(point)
        where = f" (grid point {point})" if point else ""
        checks = {
            "scale": lambda v: require_range("scale", v, 0.0, 1.0, low_inclusive=False),
            "bond_radius_multiplier": lambda v: (
                v is None or require_range("bond_radius_multiplier", v, 0.0, low_inclusive=False)
            ),
            "press_margin": lambda v: require_range("press_margin", v, 0.0, 0.5),
            "mortar_surplus": lambda v: require_range("mortar_surplus", v, 1.0),
            "press_trim": _check_trim,
        }
        try:
            for name, check in checks.items():
                if name in specimen:
                    check(specimen[name])
            if specimen.get("calibration") is not None and specimen.get("bond_radius_multiplier") is not None:
                raise ValidationError(
                    f"bond_radius_multiplier = {specimen['bond_radius_multiplier']!r} with calibration "
                    f"{specimen['calibration']!r}; allowed: one of the two (the calibration sets it)"
                )
            if self.mortar:
                from ..loading.mortar import mortar_loading_options

                options = mortar_loading_options(self.test, **{"rate_factor": 1.0, **loading})
            else:
                options = LoadingOptions(test=self.test, **loading)
            solver = self.solver_options(point)
            # LoadingRun measures between graph blocks: the same check, here once rather than per member
            if options.measure_every is not None and options.measure_every % solver.steps_per_block:
                raise ValidationError(
                    f"measure_every = {options.measure_every}; allowed: a multiple of steps_per_block = "
                    f"{solver.steps_per_block}"
                )
        except (ValidationError, TypeError) as exc:
            raise ValidationError(f"{exc}{where}") from None

    def members(self) -> list[Member]:
        """Every member: for each grid point, each seed."""
        out = []
        for point in self.points():
            specimen, loading, solver = self.split(point)
            prefix = _point_folder(point)
            values = _calibration_values(specimen.get("calibration"))  # the file read once per point
            for seed in self.seeds:
                config = {
                    "test": self.test,
                    "preset": preset_name(self.preset),
                    "seed": int(seed),
                    "specimen": _jsonable(specimen),
                    "loading": _jsonable(loading),
                    "fast": bool(self.fast),
                    "deterministic": bool(self.deterministic),
                }
                if solver:
                    # Only when given: a member without solver options, started before the spec had
                    # them, keeps its configuration (SolverOptions' defaults) and is resumed.
                    config["solver"] = _jsonable(solver)
                if values is not None:
                    config["calibration_values"] = dict(values)
                folder = f"{prefix}/seed_{seed}" if prefix else f"seed_{seed}"
                out.append(Member(int(seed), dict(point), folder, config))
        return out

    def as_dict(self) -> dict:
        """The spec as JSON-able values (for ensemble.json)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["preset"] = preset_name(self.preset)
        d["seeds"] = list(self.seeds)
        d["grid"] = {k: list(v) for k, v in self.grid.items()}
        return _jsonable(d)


def _jsonable(value):
    """Plain JSON values (floats that are whole stay floats: a config compares equal after a round trip)."""
    return json.loads(json.dumps(value, default=_default, allow_nan=True))


def _default(value):
    import numpy as np

    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        v = float(value)
        return v if math.isfinite(v) else str(v)
    return repr(value)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-4"``, ``"0,2,5"``, ``"0-2,7"`` -> the seeds, in that order (the CLI's ``--seeds``)."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise ValidationError(
                f"--seeds = {text!r}: {part!r} is not a seed or range; allowed: e.g. 0-4, 0,2,5 or 0-2,7"
            )
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise ValidationError(f"--seeds = {text!r}: range {part!r} runs backwards; allowed: LOW-HIGH")
        seeds.extend(range(lo, hi + 1))
    return tuple(seeds)


__all__ = ["EnsembleSpec", "Member", "parse_seeds", "preset_name"]
