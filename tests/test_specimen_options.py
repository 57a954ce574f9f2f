"""Specimen options (warpdem.specimen.options): validation, presets, the flat keywords of build_specimen, the
command line's defaults. No specimen is built here (tests/test_specimen_build.py builds them)."""

import dataclasses
import inspect

import pytest

from warpdem.bond_params import CALIBRATED_RADIUS_MULTIPLIER
from warpdem.specimen.build import build_specimen
from warpdem.specimen.gradation import PRESET_CONTAINERS, PRESET_MIXES, Cylinder, Prism
from warpdem.specimen.mortar import MORTAR_MIX, ShearPlates, mortar_options
from warpdem.specimen.options import (
    DEFAULT_BOND_GAP,
    FLAT_KEYWORDS,
    MORTAR_DIAMETER,
    BondingOptions,
    CompactionOptions,
    PackingOptions,
    PressOptions,
    SpecimenOptions,
    specimen_options,
)
from warpdem.validation import ValidationError

_CA = dict(container=Cylinder(0.03, 0.03), mix=PRESET_MIXES["CA"])


@pytest.mark.parametrize(
    "kind, fields, message",
    [
        (PressOptions, {"margin": 0.6}, r"^press\.margin = 0\.6 is out of range; allowed: \[0, 0\.5\]$"),
        (PressOptions, {"speed": -1.0}, r"^press\.speed = -1\.0 is out of range; allowed: \[0, inf\)$"),
        (PackingOptions, {"mortar_surplus": 0.9}, r"^packing\.mortar_surplus = 0\.9 .*: \[1, inf\)$"),
        (PackingOptions, {"lattice_spacing": 1.0}, r"^packing\.lattice_spacing = 1\.0 .*: \(1, inf\)$"),
        (PackingOptions, {"mortar_packing": float("nan")}, r"^packing\.mortar_packing = nan is out of"),
        (CompactionOptions, {"damping": 1.0}, r"^compaction\.damping = 1\.0 .*allowed: \[0, 1\)$"),
        (CompactionOptions, {"max_rounds": 0}, r"^compaction\.max_rounds = 0 .*allowed: \[1, inf\)$"),
        (BondingOptions, {"gap": -1e-3}, r"^bonding\.gap \[m\] = -0\.001 is out of .*: \[0, inf\)$"),
        (BondingOptions, {"radius_multiplier": 0.0}, r"^bonding\.radius_multiplier = 0\.0 .*100\.0\]$"),
        (SpecimenOptions, {**_CA, "group": "XX"}, r"^group = 'XX'; allowed: \['CA', 'CB'\]$"),
        (SpecimenOptions, {**_CA, "scale": 0.0}, r"^scale = 0\.0 is out of range; allowed: \(0\.0, inf\)$"),
        (SpecimenOptions, {**_CA, "container": "cylinder"}, r"^container = 'cylinder'; allowed"),
        (SpecimenOptions, {**_CA, "press": {"margin": 0.1}}, r"^press = \{'margin': 0\.1\}; allowed: a Pre"),
    ],
)
def test_every_option_is_checked_with_a_one_line_message(kind, fields, message):
    with pytest.raises(ValidationError, match=message):
        kind(**fields)


def test_options_are_frozen():
    options = specimen_options("CA")
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.press.margin = 0.2
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.seed = 1


def test_bond_gap_is_an_explicit_field_with_the_builder_default():
    """The bond gap defaults to 0.05 x the mortar radius (1.33 mm): 0.0665 mm, the value the builder
    always used; build_specimen's bond_gap_tolerance sets it."""
    assert BondingOptions().gap == DEFAULT_BOND_GAP == 0.05 * (0.5 * MORTAR_DIAMETER)
    assert DEFAULT_BOND_GAP == pytest.approx(0.0665e-3, rel=1e-12)
    assert specimen_options("CA", bond_gap_tolerance=0.2e-3).bonding.gap == 0.2e-3
    assert specimen_options("CA", bond_gap_tolerance=None).bonding.gap == DEFAULT_BOND_GAP


def test_presets_give_specimen_options():
    ca = specimen_options("CB", scale=0.25, seed=5)
    assert (ca.container, ca.mix, ca.group, ca.seed) == (PRESET_CONTAINERS["CB"], PRESET_MIXES["CB"], "CB", 5)
    # the container is stored at scale 1; the scaled one is every dimension x scale
    c = ca.scaled_container
    assert isinstance(c, Cylinder)
    full = PRESET_CONTAINERS["CB"]
    assert (c.diameter, c.height) == (full.diameter * 0.25, full.height * 0.25)
    custom = specimen_options((Prism(0.04, 0.03, 0.05), MORTAR_MIX), press_margin=0.15, max_rounds=2)
    assert custom.group == "CA" and custom.press.margin == 0.15 and custom.compaction.max_rounds == 2
    shear = mortar_options("shear", "MB", scale=0.5, seed=2)
    assert shear.group == "CB" and shear.mix is MORTAR_MIX and isinstance(shear.platens, ShearPlates)
    assert (shear.container.length, shear.scale) == (0.06, 1.0)  # the mortar container carries the scale
    assert mortar_options("compression").platens is True


def test_radius_multiplier_defaults_to_the_group_and_excludes_a_calibration():
    assert BondingOptions().multiplier("CB") == CALIBRATED_RADIUS_MULTIPLIER["CB"]
    assert BondingOptions(radius_multiplier=1.0).multiplier("CB") == 1.0
    with pytest.raises(ValidationError, match=r"^bond_radius_multiplier = 1\.0 with calibration .*of"):
        specimen_options("CA", calibration="concrete-CA", bond_radius_multiplier=1.0)


def test_flat_keywords_name_the_fields_and_their_errors():
    """Every flat keyword is a build_specimen keyword with no default of its own (None: the field's), maps
    to a real field, and a bad value is reported under the keyword's name."""
    params = inspect.signature(build_specimen).parameters
    for key, (where, name) in FLAT_KEYWORDS.items():
        assert params[key].default is None, key
        assert name in {f.name for f in dataclasses.fields(getattr(SpecimenOptions(Cylinder(1, 1),
                        MORTAR_MIX), where))}, key  # fmt: skip
    with pytest.raises(ValidationError, match=r"^press_margin = 0\.6 is out of range; allowed: \[0, 0\.5\]$"):
        build_specimen("CA", press_margin=0.6, progress=False)
    with pytest.raises(ValidationError, match=r"^press_trim = 'bottom' is not allowed; allowed: one of "):
        specimen_options("CA", press_trim="bottom")
    assert specimen_options("CA", press_trim="random").press.trim == "random"
    with pytest.raises(ValidationError, match=r"^bond_gap_tolerance = -1 is out of range"):
        specimen_options("CA", bond_gap_tolerance=-1)
    with pytest.raises(ValidationError, match=r"^'press_height' is not a specimen option; allowed: "):
        specimen_options("CA", press_height=1.0)


def test_cli_defaults_are_the_option_defaults():
    """`warpdem specimen`'s defaults come from the dataclasses, not restated."""
    from warpdem.cli import build_parser

    args = build_parser().parse_args(["specimen", "--preset", "CA", "--out", "x.h5"])
    assert args.press_margin == PressOptions().margin
    assert args.mortar_surplus == PackingOptions().mortar_surplus
    assert args.press_trim == PressOptions().trim == "random"
    assert args.bond_gap_tolerance == BondingOptions().gap == DEFAULT_BOND_GAP
    assert args.bond_radius_multiplier is None  # the group's, chosen by BondingOptions
