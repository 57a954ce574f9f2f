"""Options of a specimen build: what :func:`~warpdem.specimen.build.build` makes, frozen and validated.

:class:`SpecimenOptions` names the specimen (container, mix, material group, scale, seed, platens) and
groups the controls of each stage (docs/specimen.md, "Specimen assembly"):

* :class:`PackingOptions`: templates, locators and the mortar lattice (stages 1-4);
* :class:`CompactionOptions`: the soft gravity compaction (stage 5);
* :class:`PressOptions`: trim, lid press and relaxation (stage 6);
* :class:`BondingOptions`: the bond network of the final model (stage 7), including the **bond gap**.

Every field is checked in ``__post_init__``; a bad value raises
:class:`~warpdem.validation.ValidationError` with one line naming the field (``press.margin``), the value
and the allowed range. The ``*_RANGE`` constants are those ranges, so that the command line states them
without restating them. :func:`specimen_options` makes a SpecimenOptions from a preset (``"CA"``,
``"CB"`` or a ``(container, mix)`` pair) and the flat keywords of
:func:`~warpdem.specimen.build.build_specimen`; :func:`warpdem.specimen.mortar.mortar_options` does the
same for the mortar specimens.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..bond_params import CALIBRATED_RADIUS_MULTIPLIER, GROUP_PRESETS
from ..validation import ValidationError, require_range
from .gradation import PRESET_CONTAINERS, PRESET_MIXES, Cylinder, Mix, Prism

__all__ = [
    "BondingOptions",
    "CompactionOptions",
    "DEFAULT_BOND_GAP",
    "MORTAR_DIAMETER",
    "PackingOptions",
    "PressOptions",
    "SpecimenOptions",
    "FLAT_KEYWORDS",
    "MORTAR_SURPLUS_RANGE",
    "PRESS_MARGIN_RANGE",
    "TRIM_MODES",
    "UPPER_TRIM_FRACTION",
    "RADIUS_MULTIPLIER_RANGE",
    "renamed",
    "specimen_options",
]

#: Mortar sphere diameter [m] (docs/spec.md §1).
MORTAR_DIAMETER = 2.66e-3
#: Default bond gap [m]: 0.05 x the mortar radius = 0.0665 mm. PFC-style bonding of the pairs that touch
#: after compaction; the BondModel's own 1e-8 m would bond only the pairs still overlapping after the soft
#: packing relaxed (docs/specimen.md, stage 7).
DEFAULT_BOND_GAP = 0.05 * (0.5 * MORTAR_DIAMETER)

#: Allowed ranges (low, high; None: unbounded) of the fields the command line exposes.
MORTAR_SURPLUS_RANGE = (1, None)
PRESS_MARGIN_RANGE = (0, 0.5)
#: PressOptions.trim: which mortar spheres the trim removes. Every mode removes as many as "top" would.
TRIM_MODES = ("top", "random", "upper")
#: ``trim = "upper"`` draws among the mortar spheres whose centre lies in this upper fraction of the
#: target height (or above it).
UPPER_TRIM_FRACTION = 0.5
#: λ̄ above 100 makes a bond 100 times wider than its spheres: no packing of spheres is bonded like that,
#: so such a value is a typo (the command line has refused it since it had the option).
RADIUS_MULTIPLIER_RANGE = (0.0, 100.0)


@dataclass(frozen=True)
class PackingOptions:
    """Templates, locators and the mortar lattice (docs/specimen.md, stages 1-4).

    Attributes:
        template_seed: seed of the clump templates, >= 0.
        locator_attempts: random-sequential-addition tries per locator, >= 1.
        max_expansion: the tallest locator column, x the container height, >= 1 (the locators go into a
            column 1.25 x taller each time placement fails).
        mortar_packing: solid fraction of the mortar in the space the aggregates leave, in (0, 1).
        mortar_surplus: mortar spheres made x the estimate that fills the container, >= 1.
        lattice_spacing: mortar lattice spacing x the mortar diameter, > 1 (the rest is jitter).
    """

    template_seed: int = 0
    locator_attempts: int = 20_000
    max_expansion: float = 4.0
    mortar_packing: float = 0.50
    mortar_surplus: float = 1.08
    lattice_spacing: float = 1.1

    def __post_init__(self):
        require_range("packing.template_seed", self.template_seed, 0)
        require_range("packing.locator_attempts", self.locator_attempts, 1)
        require_range("packing.max_expansion", self.max_expansion, 1)
        require_range("packing.mortar_packing", self.mortar_packing, 0, 1, low_inclusive=False,
                      high_inclusive=False)  # fmt: skip
        require_range("packing.mortar_surplus", self.mortar_surplus, *MORTAR_SURPLUS_RANGE)
        require_range("packing.lattice_spacing", self.lattice_spacing, 1, low_inclusive=False)


@dataclass(frozen=True)
class CompactionOptions:
    """The soft, frictionless gravity compaction (docs/specimen.md, stage 5).

    Attributes:
        gravity: gravity of the compaction [g = 9.81 m/s²], > 0.
        stiffness: factor on both Young's moduli while packing, in (0, 1] (a softer contact allows a
            longer step; the packing is quasi-static).
        damping: local damping of the packing, in [0, 1).
        settle_tolerance: settled when the mean speed sqrt(2 KE / M) < this x sqrt(g H) for two blocks
            of 500 steps, > 0.
        max_steps: most steps of one settling, >= 1.
        max_rounds: most compaction rounds (a lattice of mortar added on top when the packing does not
            reach the height), >= 1.
    """

    gravity: float = 100.0
    stiffness: float = 0.001
    damping: float = 0.5
    settle_tolerance: float = 5e-3
    max_steps: int = 60_000
    max_rounds: int = 3

    def __post_init__(self):
        require_range("compaction.gravity [g]", self.gravity, 0, low_inclusive=False)
        require_range("compaction.stiffness", self.stiffness, 0, 1, low_inclusive=False)
        require_range("compaction.damping", self.damping, 0, 1, high_inclusive=False)
        require_range("compaction.settle_tolerance", self.settle_tolerance, 0, low_inclusive=False)
        require_range("compaction.max_steps", self.max_steps, 1)
        require_range("compaction.max_rounds", self.max_rounds, 1)


@dataclass(frozen=True)
class PressOptions:
    """Trim, lid press and relaxation (docs/specimen.md, stage 6).

    Attributes:
        margin: mortar spheres whose top is above (1 + margin) x the height are trimmed, in [0, 0.5].
        speed: lid speed / sqrt(g H), >= 0; 0: no lid (the packing is only trimmed).
        height_tolerance: [m] the pressed packing may stand this far above the height, >= 0; otherwise the
            lid presses again lower by the excess.
        max_rounds: most presses, >= 1.
        trim: which mortar spheres are trimmed, one of :data:`TRIM_MODES`. Each mode removes the same
            number, N = the mortar spheres whose top is above (1 + margin) x the height. ``"random"``
            (the default): N drawn uniformly without replacement among all mortar spheres (from the
            build's generator: one seed, one choice). ``"top"``: those N, which leaves the top end short
            of mortar around the aggregates that stand proud of the trim line (docs/specimen.md, "Axial
            profile"); the mortar-only specimens keep it (:data:`~warpdem.specimen.mortar.MORTAR_ONLY_TRIM`).
            ``"upper"``: N drawn among the mortar spheres whose centre is above (1 -
            :data:`UPPER_TRIM_FRACTION`) x the height (all of them if fewer).
    """

    margin: float = 0.03
    speed: float = 0.1
    height_tolerance: float = 0.15e-3
    max_rounds: int = 3
    trim: str = "random"

    def __post_init__(self):
        require_range("press.margin", self.margin, *PRESS_MARGIN_RANGE)
        require_range("press.speed", self.speed, 0)
        require_range("press.height_tolerance [m]", self.height_tolerance, 0)
        require_range("press.max_rounds", self.max_rounds, 1)
        if self.trim not in TRIM_MODES:
            raise ValidationError(f"press.trim = {self.trim!r} is not allowed; allowed: one of {TRIM_MODES}")


@dataclass(frozen=True)
class BondingOptions:
    """The bond network of the final model (docs/specimen.md, stage 7).

    Attributes:
        install: install bonds (False: the final model has none).
        gap: the **bond gap** [m], >= 0: specimen pairs whose gap (centre distance minus radii) is at most
            this are bonded, and counted in ``contacts_per_particle``. Default :data:`DEFAULT_BOND_GAP`
            (0.05 x the mortar radius, 0.0665 mm). Never below the BondModel's own tolerance (1e-8 m).
        radius_multiplier: λ̄ of the bonds (R̄ = λ̄ sqrt(R_A R_B)), in (0, 100]; ``None``: the
            calibration's, else the group's :data:`~warpdem.bond_params.CALIBRATED_RADIUS_MULTIPLIER`.
        calibration: a loaded :class:`~warpdem.calibration.Calibration` (its λ̄ and strength factors
            replace the group's), or ``None``. Not together with ``radius_multiplier``.
        platen_bonds: bond platen–specimen pairs too.
    """

    install: bool = True
    gap: float = DEFAULT_BOND_GAP
    radius_multiplier: float | None = None
    calibration: Any = None
    platen_bonds: bool = False

    def __post_init__(self):
        require_range("bonding.gap [m]", self.gap, 0)
        if self.radius_multiplier is not None:
            low, high = RADIUS_MULTIPLIER_RANGE
            require_range("bonding.radius_multiplier", self.radius_multiplier, low, high, low_inclusive=False)
            if self.calibration is not None:
                raise ValidationError(
                    f"bonding.radius_multiplier = {self.radius_multiplier!r} with calibration "
                    f"{self.calibration.name!r}; allowed: one of the two (the calibration sets λ̄)"
                )

    def multiplier(self, group: str) -> float:
        """λ̄ of the bonds of ``group``."""
        if self.radius_multiplier is not None:
            return float(self.radius_multiplier)
        if self.calibration is not None:
            return float(self.calibration.bond_radius_multiplier)
        return float(CALIBRATED_RADIUS_MULTIPLIER[group])


@dataclass(frozen=True)
class SpecimenOptions:
    """One specimen: what it is (container, mix, group, scale, seed, platens) and how it is packed.

    Attributes:
        container: :class:`~warpdem.specimen.gradation.Cylinder` or :class:`Prism` at scale 1 [m].
        mix: the :class:`~warpdem.specimen.gradation.Mix`.
        group: material group, a key of :data:`~warpdem.bond_params.GROUP_PRESETS` (mortar, aggregate
            and bond model).
        scale: factor on the container's dimensions only (particle sizes unchanged), > 0.
        seed: seed of locators, lattice jitter and bond variation, >= 0 (same seed, same specimen: on a
            GPU only with ``deterministic``).
        deterministic: pack with the solver's fixed-order sums (a GPU build then repeats bit for bit).
        platens: add the two platens (True: :func:`~warpdem.specimen.platens.add_platens`; or a function
            with its signature, e.g. :class:`warpdem.specimen.mortar.ShearPlates`); False: none.
        packing, compaction, press, bonding: the stage options.
    """

    container: Cylinder | Prism
    mix: Mix
    group: str = "CA"
    scale: float = 1.0
    seed: int = 0
    deterministic: bool = False
    platens: Any = True
    packing: PackingOptions = field(default_factory=PackingOptions)
    compaction: CompactionOptions = field(default_factory=CompactionOptions)
    press: PressOptions = field(default_factory=PressOptions)
    bonding: BondingOptions = field(default_factory=BondingOptions)

    def __post_init__(self):
        if not isinstance(self.container, (Cylinder, Prism)):
            raise ValidationError(f"container = {self.container!r}; allowed: a Cylinder or a Prism")
        if not isinstance(self.mix, Mix):
            raise ValidationError(f"mix = {self.mix!r}; allowed: a Mix")
        if self.group not in GROUP_PRESETS:
            raise ValidationError(f"group = {self.group!r}; allowed: {sorted(GROUP_PRESETS)}")
        require_range("scale", self.scale, 0.0, low_inclusive=False)
        require_range("seed", self.seed, 0)
        for name, kind in (("packing", PackingOptions), ("compaction", CompactionOptions),
                           ("press", PressOptions), ("bonding", BondingOptions)):  # fmt: skip
            if not isinstance(getattr(self, name), kind):
                raise ValidationError(f"{name} = {getattr(self, name)!r}; allowed: a {kind.__name__}")

    @property
    def scaled_container(self) -> Cylinder | Prism:
        """The container at ``scale`` [m]."""
        c, s = self.container, float(self.scale)
        if isinstance(c, Cylinder):
            return Cylinder(c.diameter * s, c.height * s)
        return Prism(c.length * s, c.width * s, c.height * s)


#: build_specimen's flat keywords -> (sub-options, field). The keywords are older than the grouped
#: options, and ensembles and scripts name them.
FLAT_KEYWORDS = {
    "template_seed": ("packing", "template_seed"),
    "locator_attempts": ("packing", "locator_attempts"),
    "max_expansion": ("packing", "max_expansion"),
    "mortar_packing": ("packing", "mortar_packing"),
    "mortar_surplus": ("packing", "mortar_surplus"),
    "lattice_spacing": ("packing", "lattice_spacing"),
    "compaction_gravity": ("compaction", "gravity"),
    "compaction_stiffness": ("compaction", "stiffness"),
    "compaction_damping": ("compaction", "damping"),
    "settle_tolerance": ("compaction", "settle_tolerance"),
    "max_compaction_steps": ("compaction", "max_steps"),
    "max_rounds": ("compaction", "max_rounds"),
    "press_margin": ("press", "margin"),
    "press_speed": ("press", "speed"),
    "height_tolerance": ("press", "height_tolerance"),
    "max_press_rounds": ("press", "max_rounds"),
    "press_trim": ("press", "trim"),
    "install": ("bonding", "install"),
    "bond_gap_tolerance": ("bonding", "gap"),
    "bond_radius_multiplier": ("bonding", "radius_multiplier"),
    "platen_bonds": ("bonding", "platen_bonds"),
}
_GROUPS = {"packing": PackingOptions, "compaction": CompactionOptions, "press": PressOptions,
           "bonding": BondingOptions}  # fmt: skip


def renamed(exc: ValidationError, names: dict) -> ValidationError:
    """``exc`` with its leading field name (``press.margin = ...``) replaced by ``names[field]`` (a
    keyword or a command-line flag), so that the caller's own name for it shows; unchanged otherwise."""
    msg = str(exc)
    for dotted, alias in names.items():
        if msg.startswith(dotted + " "):
            return ValidationError(alias + msg[len(dotted) :].replace(" [m] =", " =", 1))
    return exc


def specimen_options(
    preset="CA",
    scale: float = 1.0,
    seed: int = 0,
    *,
    group: str | None = None,
    calibration=None,
    platens=True,
    deterministic: bool = False,
    **flat,
) -> SpecimenOptions:
    """SpecimenOptions of a preset: ``"CA"``/``"CB"`` (the Table 2 mix in its Φ72 mm cylinder, docs/spec.md
    §7) or a ``(container, mix)`` pair, with ``flat`` keywords of :data:`FLAT_KEYWORDS` (None: the
    field's default).

    ``group`` defaults to the preset's (a string preset), else the calibration's, else ``"CA"``;
    ``calibration`` is a :class:`~warpdem.calibration.Calibration`, a preset name or a calibration file.
    A bad keyword value raises a ValidationError naming that keyword (``press_margin = 0.6 ...``).
    """
    if isinstance(preset, str):
        if preset not in PRESET_CONTAINERS:
            raise ValidationError(
                f"preset = {preset!r}; allowed: {sorted(PRESET_CONTAINERS)} or (container, mix)"
            )
        container, mix = PRESET_CONTAINERS[preset], PRESET_MIXES[preset]
        group = group or preset
    else:
        try:
            container, mix = preset
        except (TypeError, ValueError):
            raise ValidationError(
                f"preset = {preset!r}; allowed: 'CA', 'CB' or a (container, mix) pair"
            ) from None
        if not isinstance(container, (Cylinder, Prism)) or not isinstance(mix, Mix):
            raise ValidationError(f"preset = {preset!r}; allowed: (Cylinder | Prism, Mix)")
        if calibration is None:
            group = group or "CA"
    if calibration is not None:
        from ..calibration import load_calibration

        calibration = load_calibration(calibration)
        group = group or calibration.group
    unknown = sorted(set(flat) - set(FLAT_KEYWORDS))
    if unknown:
        raise ValidationError(f"{unknown[0]!r} is not a specimen option; allowed: {', '.join(FLAT_KEYWORDS)}")
    values: dict[str, dict] = {name: {} for name in _GROUPS}
    for key, value in flat.items():
        if value is not None:
            where, name = FLAT_KEYWORDS[key]
            values[where][name] = value
    if calibration is not None:
        values["bonding"]["calibration"] = calibration
    aliases = {f"{where}.{name}": key for key, (where, name) in FLAT_KEYWORDS.items()}
    aliases["bonding.gap"] = "bond_gap_tolerance"
    try:
        groups = {name: kind(**values[name]) for name, kind in _GROUPS.items()}
        return SpecimenOptions(container, mix, group=group, scale=scale, seed=seed,
                               deterministic=deterministic, platens=platens, **groups)  # fmt: skip
    except ValidationError as exc:
        raise renamed(exc, aliases) from None
