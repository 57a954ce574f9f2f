"""``warpdem calibrate`` at a reduced size (CI smoke test): tiny specimens (a 14 mm cube, a 14 x 14 x 56
mm prism, a 42 x 14 x 14 mm beam), one seed, one optimiser iteration; the optimiser must lower the
objective and write its files; run again into the same folder, it reuses every finished run. About 6
minutes on one CPU core (two evaluations of three tests)."""

import json

import pytest

from warpdem.calibration import load_calibration


def test_calibrate_lowers_the_residual(tmp_path, monkeypatch):
    from warpdem.cli import main

    out = tmp_path / "cal"
    # the conservative step: its 100-step block fits the quasi-static bound at x 40 at this size
    argv = ["calibrate", "--mortar", "MA", "--scale", "0.35", "--rate-factor", "40", "--seeds", "0",
            "--iterations", "1", "--device", "cpu", "--out", str(out),
            "--timestep", "conservative"]  # fmt: skip
    code = main(argv)
    assert code == 0
    history = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert len(history) == 2  # the start and one iteration
    start, best = history[0]["objective"], min(e["objective"] for e in history)
    # The start (concrete-CA: factors 1) misses the strengths by tens of per cent at this size; the
    # prior's step (each factor x target / model) must lower J (measured in the docs' smoke run).
    assert start > 0.1**2 / 3
    assert best < start
    cal = load_calibration(out / "calibration.json")
    assert cal.name == "MA" and cal.group == "CA"
    assert cal.info["objective"] == pytest.approx(best)
    assert (out / "convergence.png").stat().st_size > 0

    # The same command again (a calibration cut short and restarted): every run finished with the same
    # configuration, so none is repeated, and the fit comes out the same.
    def no_new_run(*args, **kwargs):
        raise AssertionError("a finished run was repeated")

    monkeypatch.setattr("warpdem.ensemble.runner.launch_member", no_new_run)
    assert main(argv) == 0
    again = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert [e["objective"] for e in again] == [e["objective"] for e in history]
