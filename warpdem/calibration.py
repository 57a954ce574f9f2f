"""Calibration files: the micro-parameters fitted to a mix's laboratory tests (docs/calibration.md).

A calibration says how the bonds of a specimen deviate from the paper's one-to-one assignment of the
macroscopic mortar strengths to the bonds (docs/spec.md §3, Table 4): the bond radius multiplier λ̄
(R̄ = λ̄ sqrt(R_A R_B)) and one factor on each bond strength (σ̄_t, σ̄_c, c of the group's
:class:`~warpdem.bond_params.BondModel`). It is a JSON file with a versioned schema::

    {
      "schema": "warpdem.calibration/1",
      "name": "MA",
      "group": "CA",                      # materials (E, nu, density) and base strengths
      "bond_radius_multiplier": 1.6,
      "strength_factors": {"tensile": 1.0, "compressive": 1.0, "cohesion": 1.0},
      "fitted_on": "...", "targets_mpa": {...}, "results_mpa": {...}, "residuals": {...},
      "seeds": [0, 1], "notes": "..."
    }

Only ``schema``, ``name``, ``group`` and ``bond_radius_multiplier`` are required; a missing strength
factor is 1. :func:`load_calibration` takes a file path or a preset name (:data:`PRESETS`) and
validates everything (one-line errors naming the field, the value and the allowed range).

Presets: ``concrete-CA`` (λ̄ = :data:`~warpdem.bond_params.CALIBRATED_RADIUS_MULTIPLIER` of CA, all
factors 1: the fit on the CA cylinder's compression peak), and ``MA``, ``MB`` (the mortar fits of
``warpdem calibrate``, stored as ``warpdem/calibrations/MA.json`` and ``MB.json``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from .bond_params import CALIBRATED_RADIUS_MULTIPLIER, GROUP_PRESETS, BondModel
from .validation import ValidationError, require_range

__all__ = [
    "SCHEMA",
    "STRENGTH_KEYS",
    "PRESETS",
    "Calibration",
    "load_calibration",
    "preset_names",
    "save_calibration",
]

#: The schema tag this module reads and writes.
SCHEMA = "warpdem.calibration/1"
#: Keys of ``strength_factors``: the bond strength each multiplies.
STRENGTH_KEYS = ("tensile", "compressive", "cohesion")
#: Allowed range of λ̄ and of the strength factors (a fit outside it is a sign of a broken objective).
FACTOR_RANGE = (0.05, 20.0)
_PRESET_DIR = Path(__file__).with_name("calibrations")


@dataclass(frozen=True)
class Calibration:
    """A calibration (module docstring). ``apply`` turns a group's BondModel into the calibrated one.

    Attributes:
        name: label (preset name or the file's ``name``).
        group: ``"CA"`` or ``"CB"``: materials and base strengths of :data:`GROUP_PRESETS`.
        bond_radius_multiplier: λ̄ > 0.
        strength_factors: {"tensile", "compressive", "cohesion"} -> factor on σ̄_t, σ̄_c, c.
        info: the rest of the file (provenance: fitted_on, targets, residuals, seeds, notes).
    """

    name: str
    group: str
    bond_radius_multiplier: float
    strength_factors: dict = field(default_factory=lambda: {k: 1.0 for k in STRENGTH_KEYS})
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.group not in GROUP_PRESETS:
            raise ValidationError(
                f"calibration {self.name!r}: group = {self.group!r}; allowed: {sorted(GROUP_PRESETS)}"
            )
        lo, hi = FACTOR_RANGE
        require_range(
            f"calibration {self.name!r}: bond_radius_multiplier", self.bond_radius_multiplier, lo, hi
        )
        factors = dict(self.strength_factors)
        unknown = sorted(set(factors) - set(STRENGTH_KEYS))
        if unknown:
            raise ValidationError(
                f"calibration {self.name!r}: strength_factors key(s) {unknown}; "
                f"allowed: {list(STRENGTH_KEYS)}"
            )
        for key in STRENGTH_KEYS:
            factors.setdefault(key, 1.0)
            require_range(f"calibration {self.name!r}: strength_factors.{key}", factors[key], lo, hi)
            factors[key] = float(factors[key])
        object.__setattr__(self, "strength_factors", factors)
        object.__setattr__(self, "bond_radius_multiplier", float(self.bond_radius_multiplier))

    def apply(self, bond_model: BondModel) -> BondModel:
        """``bond_model`` with this λ̄ and its strengths times the factors (E, nu and the options stay)."""
        f = self.strength_factors
        return dataclasses.replace(
            bond_model,
            radius_multiplier=self.bond_radius_multiplier,
            tensile_strength=bond_model.tensile_strength * f["tensile"],
            compressive_strength=bond_model.compressive_strength * f["compressive"],
            cohesion=bond_model.cohesion * f["cohesion"],
        )

    def bond_model(self) -> BondModel:
        """The group's BondModel, calibrated."""
        return self.apply(GROUP_PRESETS[self.group][2])

    def to_dict(self) -> dict:
        out = {
            "schema": SCHEMA,
            "name": self.name,
            "group": self.group,
            "bond_radius_multiplier": self.bond_radius_multiplier,
            "strength_factors": dict(self.strength_factors),
        }
        out.update({k: v for k, v in self.info.items() if k not in out})
        return out

    @classmethod
    def from_dict(cls, data: dict, source: str = "calibration") -> Calibration:
        if not isinstance(data, dict):
            raise ValidationError(f"{source}: the file holds {type(data).__name__}; allowed: a JSON object")
        schema = data.get("schema")
        if schema != SCHEMA:
            raise ValidationError(f"{source}: schema = {schema!r}; allowed: {SCHEMA!r}")
        for key in ("name", "group", "bond_radius_multiplier"):
            if key not in data:
                raise ValidationError(f"{source}: the field {key!r} is missing; it is required")
        factors = data.get("strength_factors", {})
        if not isinstance(factors, dict):
            raise ValidationError(f"{source}: strength_factors = {factors!r}; allowed: an object of factors")
        info = {
            k: v
            for k, v in data.items()
            if k not in ("schema", "name", "group", "bond_radius_multiplier", "strength_factors")
        }
        return cls(str(data["name"]), str(data["group"]), data["bond_radius_multiplier"], factors, info)


def _concrete_ca() -> Calibration:
    return Calibration(
        "concrete-CA",
        "CA",
        CALIBRATED_RADIUS_MULTIPLIER["CA"],
        info={
            "fitted_on": "CA cylinder, uniaxial compression peak (24.54 MPa), full scale, 2-core CPU at 10 x "
            "and 40 x the paper's rate (docs/validation.md)",
            "notes": "λ̄ only; the bond strengths are the mortar's (Table 4, factors 1)",
        },
    )


def preset_names() -> list[str]:
    """Names :func:`load_calibration` accepts besides a file path."""
    names = ["concrete-CA"]
    if _PRESET_DIR.is_dir():
        names += sorted(p.stem for p in _PRESET_DIR.glob("*.json"))
    return names


#: The named calibrations (computed on access by :func:`load_calibration`; listed by :func:`preset_names`).
PRESETS = ("concrete-CA", "MA", "MB")


def load_calibration(source) -> Calibration:
    """A :class:`Calibration` from a preset name (:func:`preset_names`) or a JSON file path.

    Raises:
        ValidationError: unknown name / missing file, bad JSON, wrong schema, a field out of range.
    """
    if isinstance(source, Calibration):
        return source
    text = str(source)
    if text == "concrete-CA":
        return _concrete_ca()
    path = Path(text)
    if not path.suffix and (_PRESET_DIR / f"{text}.json").exists():
        path = _PRESET_DIR / f"{text}.json"
    if not path.exists():
        raise ValidationError(
            f"calibration = {text!r}: no such file or preset; allowed: a JSON file or one of {preset_names()}"
        )
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValidationError(f"calibration {text!r}: not valid JSON ({exc})") from None
    return Calibration.from_dict(data, source=f"calibration {text!r}")


def save_calibration(calibration: Calibration, path) -> Path:
    """Write ``calibration`` as JSON (indented); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def clean(value):
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        if hasattr(value, "item"):
            return clean(value.item())
        return value

    path.write_text(json.dumps(clean(calibration.to_dict()), indent=2) + "\n")
    return path
