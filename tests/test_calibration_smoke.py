"""``warpdem calibrate`` at a reduced size (CI smoke test): tiny specimens, one seed, two optimiser
iterations; the optimiser must lower the objective and write its files."""

import json

import pytest

from warpdem.calibration import load_calibration


def test_calibrate_lowers_the_residual(tmp_path):
    from warpdem.cli import main

    out = tmp_path / "cal"
    code = main(["calibrate", "--mortar", "MA", "--scale", "0.35", "--rate-factor", "40", "--seeds", "0",
                 "--iterations", "2", "--device", "cpu", "--out", str(out)])  # fmt: skip
    assert code == 0
    history = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert len(history) == 3  # the start and two iterations
    start, best = history[0]["objective"], min(e["objective"] for e in history)
    # The start (concrete-CA: factors 1) misses at least one strength by over 20 % at this size; the
    # prior's step (each factor x target / model) must remove most of that.
    assert start > 0.2**2 / 3
    assert best < 0.5 * start
    cal = load_calibration(out / "calibration.json")
    assert cal.name == "MA" and cal.group == "CA"
    assert cal.info["objective"] == pytest.approx(best)
    assert (out / "convergence.png").stat().st_size > 0
