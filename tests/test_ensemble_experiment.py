"""Seed sets against the experiment (warpdem.ensemble.experiment): grouping, statistics and refusals on fake
summaries (no simulation)."""

import math

import pytest

from warpdem.ensemble.experiment import peak_sets
from warpdem.validation import ValidationError

EXPERIMENT_CA = {"group": "CA", "peak_stress_mpa": 24.54, "peak_strain": 1.54e-3}


def _summary(preset, test, seed, peak, status="finished", experiment=None):
    return (f"{preset}_{test}_s{seed}.json",
            {"preset": preset, "test": test, "seed": seed, "peak_stress_mpa": peak, "status": status,
             "experiment": experiment})  # fmt: skip


def test_sets_group_by_preset_and_test_with_hand_calculated_statistics():
    """CA compression peaks 20, 22, 27 MPa: mean 23, sample sd sqrt((9 + 1 + 16) / 2) = sqrt(13), and
    (23 − 24.54) / 24.54 from the experiment; a run that went unstable is left out; tension has no
    experiment; sets come compression first, then by preset, whatever the order of the files."""
    summaries = [
        _summary("CB", "tension", 0, 3.0),
        _summary("CA", "tension", 1, 2.5),
        _summary("CA", "compression", 2, 27.0, experiment=EXPERIMENT_CA),
        _summary("CA", "compression", 0, 20.0, experiment=EXPERIMENT_CA),
        _summary("CA", "compression", 3, 1000.0, status="unstable", experiment=EXPERIMENT_CA),
        _summary("CA", "compression", 1, 22.0, experiment=EXPERIMENT_CA),
        _summary("CA", "tension", 0, 2.0),
        _summary("CB", "compression", 0, float("nan")),  # finished but no peak: left out
    ]
    sets = peak_sets(summaries)
    assert [(s.preset, s.test) for s in sets] == [
        ("CA", "compression"),
        ("CB", "compression"),
        ("CA", "tension"),
        ("CB", "tension"),
    ]
    ca_c, cb_c, ca_t, cb_t = sets
    assert ca_c.seeds == [2, 0, 1] and ca_c.left_out == {3: "unstable"}
    assert ca_c.stats["mean"] == pytest.approx(23.0, rel=1e-15)
    assert ca_c.stats["sd"] == pytest.approx(math.sqrt(13.0), rel=1e-14)
    assert ca_c.stats["n"] == 3
    assert ca_c.experiment_mpa == 24.54
    assert ca_c.mean_error == pytest.approx((23.0 - 24.54) / 24.54, rel=1e-14)
    assert cb_c.seeds == [] and cb_c.left_out == {0: "finished"} and cb_c.stats["mean"] is None
    assert cb_c.mean_error is None
    assert ca_t.stats["mean"] == pytest.approx(2.25, rel=1e-15) and ca_t.experiment_mpa is None
    assert ca_t.mean_error is None
    assert cb_t.stats["n"] == 1 and cb_t.stats["sd"] is None  # one seed: no sample sd


def test_a_seed_twice_or_two_experiments_in_one_set_is_refused():
    """Two runs of one specimen (e.g. two timestep rules) in one set, or two experiment values, would make
    the mean meaningless: one-line errors naming the file."""
    with pytest.raises(ValidationError, match=r"b\.json: seed 0 is already in the CA compression set"):
        peak_sets([("a.json", _summary("CA", "compression", 0, 20.0)[1]),
                   ("b.json", _summary("CA", "compression", 0, 21.0)[1])])  # fmt: skip
    other = {**EXPERIMENT_CA, "peak_stress_mpa": 30.0}
    with pytest.raises(ValidationError, match="experiment peak 30.0 MPa differs"):
        peak_sets([_summary("CA", "compression", 0, 20.0, experiment=EXPERIMENT_CA),
                   _summary("CA", "compression", 1, 21.0, experiment=other)])  # fmt: skip
    with pytest.raises(ValidationError, match="has no 'seed'"):
        peak_sets([("x.json", {"preset": "CA", "test": "compression", "peak_stress_mpa": 20.0})])
    with pytest.raises(ValidationError, match="test 'shear' is not one of compression, tension"):
        peak_sets([_summary("CA", "shear", 0, 20.0)])
