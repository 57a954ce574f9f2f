"""Calibration files (warpdem.calibration): schema, validation, presets, and what a calibration does to
the bonds; the calibrator's pieces that need no simulation (residuals, objective, prior Jacobian)."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from warpdem.bond_params import BOND_CA, BOND_CB, CALIBRATED_RADIUS_MULTIPLIER
from warpdem.calibrate import TESTS, CalibrationSetup, _prior_jacobian, objective, residuals
from warpdem.calibration import SCHEMA, Calibration, load_calibration, preset_names, save_calibration
from warpdem.validation import ValidationError


def test_concrete_ca_preset_is_todays_fit():
    cal = load_calibration("concrete-CA")
    assert cal.group == "CA"
    assert cal.bond_radius_multiplier == CALIBRATED_RADIUS_MULTIPLIER["CA"] == 1.6
    assert cal.strength_factors == {"tensile": 1.0, "compressive": 1.0, "cohesion": 1.0}
    bm = cal.bond_model()
    # λ̄ only: the strengths are the mortar's, one to one (Table 4).
    assert (bm.tensile_strength, bm.compressive_strength, bm.cohesion) == (3.02e6, 31.3e6, 9.73e6)
    assert bm.radius_multiplier == 1.6


@pytest.mark.parametrize("name, group", [("MA", "CA"), ("MB", "CB")])
def test_mortar_presets_ship_and_validate(name, group):
    assert name in preset_names()
    cal = load_calibration(name)
    assert cal.name == name and cal.group == group
    info = cal.to_dict()
    assert info["schema"] == SCHEMA
    # Provenance the calibrator writes: what it was fitted on, with which seeds, and how well.
    for key in ("fitted_on", "seeds", "residuals", "targets_mpa", "results_mpa"):
        assert key in info, key


def test_apply_scales_exactly_the_strengths_and_radius():
    cal = Calibration("x", "CB", 1.3, {"tensile": 2.0, "compressive": 0.5, "cohesion": 1.5})
    bm = cal.apply(BOND_CB)
    assert bm.radius_multiplier == 1.3
    assert bm.tensile_strength == pytest.approx(2.0 * 4.17e6, rel=1e-15)
    assert bm.compressive_strength == pytest.approx(0.5 * 52.2e6, rel=1e-15)
    assert bm.cohesion == pytest.approx(1.5 * 16.7e6, rel=1e-15)
    # E, nu and every option stay the group's.
    same = dataclasses.replace(
        bm, radius_multiplier=1.0, tensile_strength=4.17e6, compressive_strength=52.2e6, cohesion=16.7e6
    )
    assert same == BOND_CB


def test_round_trip_through_a_file(tmp_path):
    cal = Calibration("mine", "CA", 1.45, {"cohesion": 1.2}, {"fitted_on": "a test", "seeds": [3, 4]})
    path = save_calibration(cal, tmp_path / "c.json")
    back = load_calibration(path)
    assert back == cal
    assert back.strength_factors["tensile"] == 1.0  # a missing factor is 1


@pytest.mark.parametrize(
    "change, message",
    [
        ({"schema": "warpdem.calibration/0"}, "schema"),
        ({"group": "CC"}, "group"),
        ({"bond_radius_multiplier": 0.0}, "bond_radius_multiplier"),
        ({"bond_radius_multiplier": "big"}, "bond_radius_multiplier"),
        ({"strength_factors": {"tensile": -1.0}}, "strength_factors.tensile"),
        ({"strength_factors": {"bending": 2.0}}, "bending"),
        ({"strength_factors": [1, 2]}, "strength_factors"),
    ],
)
def test_bad_file_names_the_field(tmp_path, change, message):
    data = {"schema": SCHEMA, "name": "bad", "group": "CA", "bond_radius_multiplier": 1.6}
    data.update(change)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValidationError, match=message):
        load_calibration(path)


def test_missing_field_unknown_name_and_bad_json(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"schema": SCHEMA, "name": "x", "group": "CA"}))
    with pytest.raises(ValidationError, match="bond_radius_multiplier"):
        load_calibration(path)
    with pytest.raises(ValidationError, match="no such file or preset"):
        load_calibration("no-such-calibration")
    path.write_text("{not json")
    with pytest.raises(ValidationError, match="not valid JSON"):
        load_calibration(path)


def test_residuals_objective_and_scatter():
    setup = CalibrationSetup(mortar="MA")
    t = setup.targets  # 3.02, 31.3, 9.73
    per_seed = [
        {"seed": 0, "tension": t[0] * 1.1, "compression": t[1] * 0.5, "shear": t[2]},
        {"seed": 1, "tension": t[0] * 0.9, "compression": t[1] * 0.5, "shear": t[2]},
    ]
    res = residuals(per_seed, t)
    # mean 1.0 x target in tension: r = 0; compression: ln 0.5.
    np.testing.assert_allclose(res["r"], [0.0, math.log(0.5), 0.0], atol=1e-12)
    # sample std / mean of (1.1, 0.9) = 0.1 sqrt(2) / 1.
    assert res["scatter"][0] == pytest.approx(0.1 * math.sqrt(2.0), rel=1e-12)
    assert objective(res["r"]) == pytest.approx(math.log(0.5) ** 2 / 3.0, rel=1e-12)
    # A run without a peak (NaN) counts as a peak of 1e-3 MPa, a miss, not as a perfect one: with one of
    # the two seeds missing, the mean halves.
    per_seed[0]["shear"] = float("nan")
    assert residuals(per_seed, t)["r"][2] == pytest.approx(math.log((1e-3 + t[2]) / 2 / t[2]), rel=1e-12)


def test_a_run_capped_before_its_peak_counts_with_its_largest_stress():
    """--max-steps: a finished run that the cap stopped before its peak gives its largest stress (a lower
    bound of the peak), not a huge miss; a peak is the peak; an unstable or interrupted run, or a peak
    that is NaN, is NaN (the residuals make that a huge miss)."""
    from warpdem.calibrate import peak_of

    nan = math.nan
    peaked = {"reached_peak": True, "peak_stress_mpa": 3.1, "max_stress_mpa": 3.1, "status": "finished",
              "stop_reason": "1.25 x peak strain"}  # fmt: skip
    assert peak_of(peaked) == 3.1
    assert math.isnan(peak_of({**peaked, "peak_stress_mpa": nan}))
    capped = {"reached_peak": False, "peak_stress_mpa": nan, "max_stress_mpa": 2.4, "status": "finished",
              "stop_reason": "max_steps 60000"}  # fmt: skip
    assert peak_of(capped) == 2.4
    assert math.isnan(peak_of({**capped, "max_stress_mpa": None}))
    for status in ("unstable", "interrupted", "not quasi-static"):
        assert math.isnan(peak_of({**capped, "status": status})), status
    assert math.isnan(peak_of({**capped, "stop_reason": "strain cap 0.02"}))


def test_prior_jacobian():
    jac = _prior_jacobian(("bond_radius_multiplier", "tensile", "compressive", "cohesion"))
    assert TESTS == ("tension", "compression", "shear")
    np.testing.assert_array_equal(jac[:, 0], [2.0, 2.0, 2.0])  # strength ∝ bond area ∝ λ̄²
    np.testing.assert_array_equal(jac[:, 1:], np.eye(3))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mortar": "MC"}, "mortar"),
        ({"scale": 0.0}, "scale"),
        ({"seeds": ()}, "seeds"),
        ({"params": ("tensile", "bending")}, "params"),
        ({"rate_factor": -1.0}, "rate_factor"),
        ({"solver": {"rule": "frequency"}}, "solver"),
        ({"solver": {"safety": 2.0}}, "safety"),
    ],
)
def test_bad_setup(kwargs, message):
    with pytest.raises(ValidationError, match=message):
        CalibrationSetup(**kwargs)


def test_bond_ca_keeps_the_papers_radius():
    """The presets do not change BOND_CA itself (λ̄ = 1: docs/spec.md §10's worked numbers)."""
    load_calibration("concrete-CA").bond_model()
    assert BOND_CA.radius_multiplier == 1.0


def test_a_calibration_reaches_the_installed_bonds():
    """build_specimen(calibration=...) installs bonds with the calibration's λ̄ and strengths (mean of the
    3 % random variation: within 1.5 % for ~200 bonds, 5 standard errors)."""
    from warpdem.bond_params import ContactClass
    from warpdem.specimen.mortar import build_mortar_specimen

    cal = Calibration("t", "CA", 1.3, {"tensile": 2.0, "compressive": 0.5, "cohesion": 1.5})
    result = build_mortar_specimen("compression", "MA", scale=0.3, seed=0, calibration=cal)
    assert result.summary["calibration"] == "t"
    bonds = result.model.bonds
    mortar = bonds.contact_class.numpy() == int(ContactClass.MORTAR)
    assert mortar.sum() > 100
    np.testing.assert_allclose(bonds.radius.numpy()[mortar], 1.3 * 1.33e-3, rtol=1e-12)
    for name, value in (("tensile", 2.0 * 3.02e6), ("compressive", 0.5 * 31.3e6), ("cohesion", 1.5 * 9.73e6)):
        assert getattr(bonds, name).numpy()[mortar].mean() == pytest.approx(value, rel=0.015), name
    with pytest.raises(ValidationError, match="bond_radius_multiplier"):
        build_mortar_specimen("compression", "MA", scale=0.3, calibration=cal, bond_radius_multiplier=1.0)


# fmt: off
@pytest.mark.parametrize(
    "argv, message",
    [
        (["specimen", "--preset", "CA", "--calibration", "nope", "--out", "x.h5"], "no such file or preset"),
        (["specimen", "--preset", "CA", "--calibration", "concrete-CA", "--bond-radius-multiplier", "1",
          "--out", "x.h5"], "not both"),
        (["run", "compression", "--preset", "CA", "--calibration", "concrete-CA", "--bond-radius-multiplier",
          "1", "--out", "o"], "not both"),
        (["run", "compression", "--specimen", "s.h5", "--calibration", "MA", "--out", "o"], "--preset only"),
    ],
)
# fmt: on
def test_cli_calibration_errors(tmp_path, monkeypatch, argv, message):
    from warpdem.cli import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match=message):
        main(argv + ["--device", "cpu"])


def test_an_evaluation_is_three_mortar_ensembles_with_the_whole_setup_in_each_member(tmp_path):
    """An evaluation's runs are the members of one ensemble per mortar test over the setup's seeds; what a
    run depends on (size, rate, cap, stop, step rule, the mortar fill, the calibration file's values) is
    in each member's configuration, so a folder is only resumed by the run it was started for."""
    from warpdem.calibrate import evaluation_specs
    from warpdem.specimen.mortar import MORTAR_ONLY_SURPLUS

    cal_file = save_calibration(load_calibration("MA"), tmp_path / "calibration.json")
    setup = CalibrationSetup(mortar="MB", scale=0.3, rate_factor=40.0, seeds=(0, 3), max_steps=5000,
                             solver={"timestep": "frequency", "safety": 0.4}, device="cpu")  # fmt: skip
    specs = evaluation_specs(cal_file, setup)
    assert list(specs) == list(TESTS)
    for test, spec in specs.items():
        assert spec.test == f"mortar-{test}" and spec.preset == "MB" and spec.seeds == (0, 3)
        assert spec.specimen == {"scale": 0.3, "calibration": str(cal_file.resolve()),
                                 "mortar_surplus": MORTAR_ONLY_SURPLUS}  # fmt: skip
        assert spec.loading == {"rate_factor": 40.0, "stop_strain_factor": 1.25, "max_steps": 5000}
        assert spec.solver_options({}).timestep == "frequency" and spec.solver_options({}).safety == 0.4
        assert spec.device == "cpu" and not spec.usd
        members = spec.members()
        assert [m.folder for m in members] == ["seed_0", "seed_3"]
        assert members[0].config["calibration_values"]["strength_factors"] == dict(
            sorted(load_calibration("MA").strength_factors.items())
        )


def _fake_launches(monkeypatch, status="finished", peak=1.0):
    """Replace the member processes by a record of what they were given: each writes the member.json and
    summary.json a finished (or ``status``) member leaves."""
    from warpdem.ensemble import member as member_module
    from warpdem.ensemble import runner

    launched = []

    def fake_launch(spec, member, root):
        launched.append((spec.test, member.seed, spec.solver_options(member.params).timestep))
        folder = Path(root) / member.folder
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "member.json").write_text(json.dumps({"config": member.config, "status": status}))
        summary = {"status": status, "reached_peak": True, "peak_stress_mpa": peak, "peak_strain": 1e-3,
                   "particles": 10, "wall_seconds": 2.0, "stop_reason": "1.25 x peak strain"}  # fmt: skip
        (folder / "summary.json").write_text(json.dumps(summary))
        return member_module.result_of(member, Path(root))

    monkeypatch.setattr(runner, "launch_member", fake_launch)
    return launched


def test_evaluate_reuses_finished_runs_and_refuses_a_folder_of_another_setup(tmp_path, monkeypatch):
    """The same evaluation again runs nothing (every member finished); another timestep rule in the same
    folder is refused by name instead of overwriting the runs there."""
    from warpdem.calibrate import evaluate
    from warpdem.ensemble import MemberError

    launched = _fake_launches(monkeypatch, peak=2.5)
    cal = load_calibration("MA")
    setup = CalibrationSetup(seeds=(0,), workers=1, solver={"timestep": "frequency", "safety": 0.4})
    seen = []
    rows = evaluate(cal, setup=setup, out_root=tmp_path, on_run=lambda run, done, total: seen.append(done))
    assert sorted(launched) == sorted((f"mortar-{t}", 0, "frequency") for t in TESTS)
    assert rows[0]["seed"] == 0 and all(rows[0][t] == 2.5 for t in TESTS) and seen == [1, 2, 3]
    assert sorted(r["test"] for r in rows[0]["runs"]) == sorted(TESTS)
    evaluate(cal, setup=setup, out_root=tmp_path)
    assert len(launched) == 3  # nothing run again
    named = r"holds a run of another configuration: solver \{'timestep': 'frequency'"
    with pytest.raises(MemberError, match=named):
        evaluate(cal, setup=CalibrationSetup(seeds=(0,), workers=1), out_root=tmp_path)
    assert len(launched) == 3


@pytest.mark.parametrize("status, error", [("interrupted", "RunInterrupted"), ("failed", "RunFailed")])
def test_an_interrupted_or_failed_run_leaves_the_evaluation_without_a_result(
    tmp_path, monkeypatch, status, error
):
    """A run stopped by a signal is no result (RunInterrupted: the next call resumes it); a run whose
    process failed stops the fit with its folder named (RunFailed), instead of counting as a miss."""
    import warpdem.calibrate as calibrate_module

    _fake_launches(monkeypatch, status=status)
    setup = CalibrationSetup(seeds=(0,), workers=1)
    with pytest.raises(getattr(calibrate_module, error), match="seed 0"):
        calibrate_module.evaluate(load_calibration("MA"), setup=setup, out_root=tmp_path)


def test_calibrate_refuses_workers_with_a_scheduler():
    with pytest.raises(ValidationError, match="workers applies to local runs"):
        CalibrationSetup(workers=2, scheduler="tcp://127.0.0.1:8786")


def test_an_evaluation_runs_on_a_dask_cluster(tmp_path):
    """`warpdem calibrate --scheduler ADDRESS`: an evaluation's three mortar runs (12 mm cube, 12 x 12 x
    48 mm prism, 36 x 12 x 12 mm beam; 1,500 steps each, before any peak) go to a real LocalCluster and come
    back as results: each capped run counts with its largest stress (> 0), its member folder holds a whole
    run, and the same evaluation again runs nothing."""
    distributed = pytest.importorskip("distributed")
    from warpdem.calibrate import evaluate

    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)  # fmt: skip
    with cluster:
        # the conservative step: its 100-step block fits the quasi-static bound at x 40 at this size
        setup = CalibrationSetup(scale=0.3, rate_factor=40.0, seeds=(0,), max_steps=1500, device="cpu",
                                 scheduler=cluster.scheduler_address,
                                 solver={"timestep": "conservative"})  # fmt: skip
        rows = evaluate(load_calibration("MA"), setup=setup, out_root=tmp_path)
        for run in rows[0]["runs"]:
            assert run["status"] == "finished" and not run["reached_peak"], run
            assert run["peak_mpa"] > 0.0 and rows[0][run["test"]] == run["peak_mpa"]
            folder = Path(run["folder"])
            assert (folder / "results.h5").exists() and (folder / "member.json").exists()
        assert sorted(r["test"] for r in rows[0]["runs"]) == sorted(TESTS)
        again = evaluate(load_calibration("MA"), setup=setup, out_root=tmp_path,
                         on_run=lambda *a: pytest.fail("a finished run ran again"))  # fmt: skip
        assert again[0]["tension"] == rows[0]["tension"]


def test_a_calibration_into_the_folder_of_another_setup_is_refused_before_any_file_changes(
    tmp_path, monkeypatch
):
    """`--out` of a calibration with other seeds (or cap, rate, ...): refused by name before history.jsonl,
    calibration.json or any run changes; the iterations, workers and device may change freely."""
    from warpdem.calibrate import calibrate

    launched = _fake_launches(monkeypatch, peak=3.0)
    setup = CalibrationSetup(seeds=(0,), workers=1, max_steps=1000)
    calibrate(setup, tmp_path, iterations=0)
    files = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    with pytest.raises(ValidationError, match=r"another setup: max_steps 1000 \(the folder's\) against 2000; "
                       r"seeds \[0\] \(the folder's\) against \[0, 1\]"):  # fmt: skip
        calibrate(dataclasses.replace(setup, seeds=(0, 1), max_steps=2000), tmp_path, iterations=0)
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == files
    calibrate(dataclasses.replace(setup, workers=2, device="cuda"), tmp_path, iterations=0)
    assert len(launched) == 3  # the same runs, reused
