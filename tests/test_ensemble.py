"""Ensembles (issue 18): the statistics against hand calculations, a local ensemble of two seeds end to end
(and its resume), and the same ensemble on a real distributed.LocalCluster with a worker killed mid-run."""

import json
import math
import os
import re
import signal
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from warpdem.ensemble import EnsembleSpec, MemberResult, metric_stats, run_ensemble
from warpdem.ensemble.aggregate import aggregate, mean_curve
from warpdem.specimen.gradation import Cylinder, Mix, MixComponent
from warpdem.validation import ValidationError

MM = 1e-3
#: About 780 particles (Φ20 × 20 mm, 10 % fine aggregate spheres, no clumps): a build takes ~6 s on one
#: core and a tension test at x 40 reaches its peak in ~14,000 steps.
TINY = (
    Cylinder(0.02, 0.02),
    Mix((MixComponent("fine aggregate", 4.75 * MM, 6 * MM, 10.0, "sphere", "sphere"),), mortar_percent=90.0),
)


def _spec(device, **kw):
    """Two seeds of a short tension test on TINY. Deterministic, so that a killed and resumed member must
    end bit-identical to one that ran through (on any device); 4,000 steps stop it before the peak, which
    is enough for what these tests check (the statistics' maths is checked on its own below)."""
    # The spring glue and the conservative step: the steps that these tests interrupt were sized for them.
    loading = {"rate_factor": 40.0, "max_steps": 4000, "platen_glue": "spring"}
    options = dict(test="tension", preset=TINY, seeds=(0, 1), loading=loading, device=device,
                   deterministic=True, usd=False, solver={"timestep": "conservative"})  # fmt: skip
    options.update(kw)
    return EnsembleSpec(**options)


# -- statistics on fake members ------------------------------------------------------------------------------
def _fake(seed, status="finished", **summary):
    return MemberResult(seed=seed, params={}, folder=Path(f"/nowhere/seed_{seed}"), status=status,
                        summary=summary)  # fmt: skip


def test_mean_and_sd_of_fake_members_match_the_hand_calculation():
    """Peaks 20, 22, 27 MPa: mean 23, sample sd sqrt((9 + 1 + 16) / 2) = sqrt(13); a member without a
    residual (None: not reached) is left out of that metric only; an unstable member of all of them."""
    members = [
        _fake(0, peak_stress_mpa=20.0, residual_stress_2x_peak_mpa=10.0, cracks_tensile=100),
        _fake(1, peak_stress_mpa=22.0, residual_stress_2x_peak_mpa=None, cracks_tensile=110),
        _fake(2, peak_stress_mpa=27.0, residual_stress_2x_peak_mpa=13.0, cracks_tensile=150),
        _fake(3, status="unstable", peak_stress_mpa=1000.0, residual_stress_2x_peak_mpa=1000.0),
    ]
    (point,) = aggregate(members, curves=False)
    assert point.seeds == [0, 1, 2] and point.left_out == {3: "unstable"}
    peak = point.metrics["peak_stress_mpa"]
    assert peak["n"] == 3
    assert peak["mean"] == pytest.approx(23.0, rel=1e-15)
    assert peak["sd"] == pytest.approx(math.sqrt(13.0), rel=1e-15)
    assert peak["rel_sd"] == pytest.approx(math.sqrt(13.0) / 23.0, rel=1e-15)
    residual = point.metrics["residual_stress_2x_peak_mpa"]
    assert residual["n"] == 2 and residual["mean"] == pytest.approx(11.5)
    assert residual["sd"] == pytest.approx(math.sqrt(4.5))  # (1.5² + 1.5²) / 1
    cracks = point.metrics["cracks_tensile"]
    assert cracks["mean"] == pytest.approx(120.0) and cracks["sd"] == pytest.approx(math.sqrt(700.0))
    assert point.metrics["peak_strain"]["n"] == 0 and point.metrics["peak_strain"]["mean"] is None
    one = metric_stats([5.0])
    assert one == {"mean": 5.0, "sd": None, "rel_sd": None, "n": 1}  # no sd from one seed


def test_grid_points_are_aggregated_separately():
    members = [
        MemberResult(
            0, {"rate_factor": 10.0}, Path("/a/seed_0"), "finished", summary={"peak_stress_mpa": 1.0}
        ),
        MemberResult(
            1, {"rate_factor": 10.0}, Path("/a/seed_1"), "finished", summary={"peak_stress_mpa": 3.0}
        ),
        MemberResult(
            0, {"rate_factor": 20.0}, Path("/b/seed_0"), "finished", summary={"peak_stress_mpa": 5.0}
        ),
    ]
    a, b = aggregate(members, curves=False)
    assert a.params == {"rate_factor": 10.0} and a.metrics["peak_stress_mpa"]["mean"] == 2.0
    assert a.metrics["peak_stress_mpa"]["sd"] == pytest.approx(math.sqrt(2.0))
    assert b.params == {"rate_factor": 20.0} and b.metrics["peak_stress_mpa"]["n"] == 1


def test_mean_curve_of_two_linear_curves_sampled_differently():
    """σ = 2 ε and σ = 4 ε on different strain samples, to strains 1.0 and 0.8: linear interpolation is
    exact, so the mean is 3 ε and the sample sd sqrt(2) ε, on strains up to 0.8 (where both have data)."""
    a = (np.linspace(0.0, 1.0, 11), 2.0 * np.linspace(0.0, 1.0, 11))
    b = (np.linspace(0.0, 0.8, 7), 4.0 * np.linspace(0.0, 0.8, 7))
    c = mean_curve([a, b])
    strain = np.asarray(c["strain"])
    assert strain[-1] == pytest.approx(0.8)
    np.testing.assert_allclose(c["stress_mpa_mean"], 3.0 * strain, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c["stress_mpa_sd"], math.sqrt(2.0) * strain, rtol=1e-12, atol=1e-12)


# -- the spec and the CLI's arguments ------------------------------------------------------------
def test_spec_expands_seeds_times_grid_into_member_folders():
    spec = EnsembleSpec("compression", seeds=(3, 5), grid={"rate_factor": (10.0, 20.0), "scale": (0.3,)},
                        specimen={"scale": 0.4})  # fmt: skip
    members = spec.members()
    assert [m.folder for m in members] == [
        "rate_factor_10__scale_0.3/seed_3", "rate_factor_10__scale_0.3/seed_5",
        "rate_factor_20__scale_0.3/seed_3", "rate_factor_20__scale_0.3/seed_5",
    ]  # fmt: skip
    assert members[2].config["loading"] == {"rate_factor": 20.0}
    assert members[2].config["specimen"] == {"scale": 0.3}  # the grid value replaces the base one
    assert [m.folder for m in EnsembleSpec("tension", seeds=(0, 1)).members()] == ["seed_0", "seed_1"]


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"test": "shear"}, "test = 'shear'"),
        ({"test": "tension", "preset": "CC"}, "preset = 'CC'"),
        ({"test": "tension", "seeds": ()}, r"seeds = \(\) is empty"),
        ({"test": "tension", "seeds": (1, 1)}, "repeats a seed"),
        ({"test": "tension", "seeds": (-1,)}, "-1 is not an integer >= 0"),
        ({"test": "tension", "grid": {"colour": (1, 2)}}, "'colour' is neither"),
        ({"test": "tension", "specimen": {"rate_factor": 2.0}}, "not a build_specimen keyword"),
        ({"test": "tension", "loading": {"rate_factor": 0.0}}, "rate_factor = 0.0 is out of range"),
        ({"test": "tension", "grid": {"scale": (0.5, 1.5)}}, r"scale = 1.5 is out of range.*grid point"),
        ({"test": "compression", "loading": {"platen_layer_mass_scale": 2.0}}, "applies to tension"),
        ({"test": "compression", "fast": True, "loading": {"rate_factor": 4.0}}, "give either fast"),
        ({"test": "tension", "device": "tpu"}, "device = 'tpu'"),
        ({"test": "tension", "checkpoint_minutes": 0.0}, "checkpoint_minutes = 0.0 is out of range"),
        ({"test": "tension", "solver": {"saftey": 0.3}}, "solver: 'saftey' is not a SolverOptions field"),
        (
            {"test": "tension", "solver": {"safety": 1.5}},
            r"safety = 1.5 is out of range; allowed: \(0.0, 1.0\]",
        ),
        ({"test": "tension", "grid": {"safety": (0.5, 0.0)}}, r"safety = 0.0 is out of range.*grid point"),
        ({"test": "tension", "solver": {"timestep": "cfl"}}, "timestep = 'cfl' is not one of conservative"),
        ({"test": "tension", "solver": {"deterministic": True}}, "'deterministic' is the spec's own"),
        (
            {"test": "tension", "solver": {"steps_per_block": 200}, "loading": {"measure_every": 300}},
            "measure_every = 300; allowed: a multiple of steps_per_block = 200",
        ),
        ({"test": "compression", "loading": {"platen_glue": "rigid"}}, "platen_glue = 'rigid' applies to"),
        (
            {"test": "tension", "specimen": {"calibration": "MZ"}},
            "calibration = 'MZ': no such file or preset",
        ),
        (
            {"test": "tension", "specimen": {"calibration": "MA", "bond_radius_multiplier": 1.5}},
            "bond_radius_multiplier = 1.5 with calibration 'MA'; allowed: one of the two",
        ),
        ({"test": "tension", "grid": {"safety": (0.3, 0.3000001)}}, "share the folder name 'safety_0.3'"),
        ({"test": "mortar-bending", "preset": "MA"},
         "test = 'mortar-bending'; allowed: tension, compression, mortar-tension"),
        ({"test": "mortar-tension", "preset": "CA"}, "preset = 'CA'; allowed for mortar-tension: MA, MB"),
        ({"test": "mortar-shear", "preset": "MA", "fast": True}, "fast = True applies to the concrete tests"),
        ({"test": "mortar-shear", "preset": "MA", "deterministic": True}, "deterministic = True applies"),
        ({"test": "mortar-compression", "preset": "MB", "specimen": {"press_margn": 0.1}},
         "'press_margn' is not a build_mortar_specimen keyword"),
        ({"test": "mortar-tension", "preset": "MA", "loading": {"platen_glue": "rigid", "max_steps": 0}},
         "max_steps = 0 is out of range"),
        ({"test": "mortar-tension", "preset": "MA", "specimen": {"bond_radius_multiplier": 1.2}},
         "bond_radius_multiplier applies to the concrete tests; a mortar test takes"),
    ],
)  # fmt: skip
def test_spec_rejects_bad_input_with_a_named_message(kw, words):
    with pytest.raises(ValidationError, match=words):
        EnsembleSpec(**kw)


def test_a_mortar_ensemble_takes_the_mortar_builder_s_keywords_and_the_mortar_loading_defaults():
    """A mortar test's members are built by build_mortar_specimen (its own keywords and the flat specimen
    options it passes on) and loaded with the mortar tests' own defaults (tension: platen layer mass x 10
    and the prism's quasi-static bound), as `warpdem run mortar-tension` does."""
    from warpdem.ensemble.spec import MORTAR_TESTS
    from warpdem.loading.mortar import MORTAR_MAX_MEASURE_STRAIN, MORTAR_TEST_NAMES, mortar_loading_options

    assert sorted(MORTAR_TESTS) == sorted(MORTAR_TEST_NAMES)
    specimen = {"scale": 0.3, "capping_depth": 6e-4, "mortar_surplus": 1.2}
    spec = EnsembleSpec("mortar-tension", preset="MB", seeds=(2,), specimen=specimen,
                        loading={"rate_factor": 40.0}, grid={"safety": (0.3, 0.5)})  # fmt: skip
    assert spec.mortar and [m.folder for m in spec.members()] == ["safety_0.3/seed_2", "safety_0.5/seed_2"]
    assert spec.members()[0].config["preset"] == "MB"
    options = mortar_loading_options("mortar-tension", 40.0)
    assert options.test == "tension" and options.platen_layer_mass_scale == 10.0
    assert options.max_measure_strain == MORTAR_MAX_MEASURE_STRAIN["tension"]


def test_cli_arguments_make_the_spec(monkeypatch):
    from warpdem.cli import build_parser
    from warpdem.ensemble.cli import spec_from_args

    args = build_parser().parse_args(
        [
            "ensemble",
            "tension",
            "--preset",
            "CB",
            "--seeds",
            "0-2,7",
            "--scale",
            "0.5",
            "--rate-factor",
            "20",
            "--grid",
            "mass_scale=1,10",
            "--fast",
            "--device",
            "cpu",
            "--out",
            "X",
        ]  # fmt: skip
    )
    spec, device = spec_from_args(args)
    assert device == "cpu" and spec.preset == "CB" and spec.seeds == (0, 1, 2, 7)
    assert spec.grid == {"mass_scale": (1.0, 10.0)}
    assert spec.specimen == {"scale": 0.5} and spec.loading == {"rate_factor": 20.0}
    # --fast adds the test's fast setting to every member (tension: none beyond the defaults)
    assert spec.members()[0].config["loading"] == {"rate_factor": 20.0, "mass_scale": 1.0}
    # on this machine's CPU without --scale/--rate-factor: the reduced test of `warpdem run`
    from warpdem.cli import CPU_REDUCED_RATE, CPU_REDUCED_SCALE

    spec, _ = spec_from_args(build_parser().parse_args(["ensemble", "compression", "--preset", "CA",
                                                        "--device", "cpu", "--out", "X"]))  # fmt: skip
    assert spec.specimen["scale"] == CPU_REDUCED_SCALE and spec.loading["rate_factor"] == CPU_REDUCED_RATE
    assert spec.seeds == (0, 1, 2)


def test_cli_passes_the_timestep_glue_and_calibration_options_into_the_spec():
    """--timestep, --timestep-safety, --platen-glue and --calibration (as `warpdem run`'s) reach the spec and
    every member's configuration; --grid takes SolverOptions fields, and text values for the rule."""
    from warpdem.cli import build_parser
    from warpdem.ensemble.cli import spec_from_args
    from warpdem.loading import loading_solver_options
    from warpdem.solver import SolverOptions

    base = ["ensemble", "tension", "--preset", "CA", "--scale", "0.4", "--device", "cpu", "--out", "X"]
    args = build_parser().parse_args([*base, "--timestep", "frequency", "--timestep-safety", "0.4",
                                      "--platen-glue", "rigid", "--calibration", "MA"])  # fmt: skip
    spec, _ = spec_from_args(args)
    assert spec.solver == {"timestep": "frequency", "safety": 0.4}
    assert spec.loading == {"platen_glue": "rigid"} and spec.specimen == {"scale": 0.4, "calibration": "MA"}
    config = spec.members()[0].config
    assert config["solver"] == {"timestep": "frequency", "safety": 0.4}
    assert config["specimen"]["calibration"] == "MA" and config["loading"]["platen_glue"] == "rigid"
    options = spec.solver_options({})
    assert (options.timestep, options.safety, options.deterministic) == ("frequency", 0.4, False)
    # a grid over the rule and the factor: the grid's values replace the flags'
    grid = ["--grid", "timestep=conservative,frequency", "--grid", "safety=0.3,0.5"]
    args = build_parser().parse_args([*base, "--timestep", "frequency", *grid])
    spec, _ = spec_from_args(args)
    assert spec.solver == {} and spec.grid == {
        "timestep": ("conservative", "frequency"),
        "safety": (0.3, 0.5),
    }
    members = spec.members()
    assert [m.folder for m in members][:2] == ["timestep_conservative__safety_0.3/seed_0",
                                               "timestep_conservative__safety_0.3/seed_1"]  # fmt: skip
    assert members[-1].config["solver"] == {"timestep": "frequency", "safety": 0.5}
    assert spec.solver_options(members[-1].params).timestep == "frequency"
    # without the flags: no solver options in the configuration (the loading tests' defaults, as `warpdem
    # run`'s), so members started before the ensemble had these options keep theirs and resume
    spec, _ = spec_from_args(build_parser().parse_args(base))
    assert spec.solver == {} and "solver" not in spec.members()[0].config
    assert spec.solver_options({}) == SolverOptions(timestep="frequency") == loading_solver_options()


def test_cli_passes_the_trim_mode_into_the_spec_and_the_grid_keeps_it_as_text():
    """--trim (as `warpdem specimen --trim`) reaches every member's specimen keywords; a grid over it keeps
    the modes as text; a mode that does not exist is refused once, naming the allowed ones."""
    from warpdem.cli import build_parser
    from warpdem.ensemble.cli import spec_from_args
    from warpdem.validation import ValidationError

    base = ["ensemble", "tension", "--preset", "CA", "--scale", "0.4", "--device", "cpu", "--out", "X"]
    spec, _ = spec_from_args(build_parser().parse_args([*base, "--trim", "random"]))
    assert spec.specimen == {"scale": 0.4, "press_trim": "random"}
    assert spec.members()[0].config["specimen"]["press_trim"] == "random"
    spec, _ = spec_from_args(build_parser().parse_args([*base, "--grid", "press_trim=top,random"]))
    assert spec.grid == {"press_trim": ("top", "random")}
    with pytest.raises((ValidationError, SystemExit), match="allowed"):
        spec_from_args(build_parser().parse_args([*base, "--trim", "bottom"]))


def test_a_calibration_file_is_kept_as_its_absolute_path(tmp_path, monkeypatch):
    """A relative calibration file is resolved where the spec is made (a member's process or a Dask worker
    may run elsewhere); a preset name stays a name; a grid names the file's member folder by its name."""
    from warpdem.calibration import load_calibration, save_calibration

    save_calibration(load_calibration("MB"), tmp_path / "fit.json")
    monkeypatch.chdir(tmp_path)
    spec = EnsembleSpec("tension", specimen={"calibration": "fit.json"})
    assert spec.members()[0].config["specimen"]["calibration"] == str(tmp_path / "fit.json")
    spec = EnsembleSpec("tension", grid={"calibration": (None, "MA", "fit.json")})
    assert [m.folder for m in spec.members()] == ["calibration_none/seed_0", "calibration_MA/seed_0",
                                                  "calibration_fit.json/seed_0"]  # fmt: skip
    assert [m.config["specimen"]["calibration"] for m in spec.members()] == [
        None,
        "MA",
        str(tmp_path / "fit.json"),
    ]


def test_a_member_folder_started_with_one_timestep_rule_is_not_resumed_with_another(tmp_path):
    """The solver options are part of a member's identity: another rule (or safety factor) into the same
    folder is refused before anything runs; the same options are accepted."""
    from warpdem.ensemble import MemberError
    from warpdem.ensemble.member import check_config

    def member(**solver):
        return EnsembleSpec("tension", solver=solver).members()[0]

    started = {"config": member(timestep="frequency", safety=0.5).config}
    check_config(tmp_path, started, member(timestep="frequency", safety=0.5))
    for other in ({"timestep": "conservative", "safety": 0.5}, {"timestep": "frequency", "safety": 0.3}, {}):
        assert member(**other).config != started["config"]
        with pytest.raises(MemberError, match="holds a run of"):
            check_config(tmp_path, started, member(**other))


def test_a_member_folder_is_not_resumed_after_its_calibration_file_changed(tmp_path):
    """A calibration file's values are part of a member's identity: the same path with another λ̄ (or
    factor) is refused before anything runs; the same values, or only new provenance, are accepted; a
    record from before the values were kept is resumed on its path."""
    import dataclasses

    from warpdem.calibration import load_calibration, save_calibration
    from warpdem.ensemble import MemberError
    from warpdem.ensemble.member import check_config

    path = tmp_path / "fit.json"
    cal = load_calibration("MA")

    def member():
        return EnsembleSpec("tension", specimen={"calibration": str(path)}).members()[0]

    save_calibration(cal, path)
    started = {"config": member().config}
    assert started["config"]["calibration_values"]["bond_radius_multiplier"] == cal.bond_radius_multiplier
    save_calibration(dataclasses.replace(cal, info={**cal.info, "note": "re-saved"}), path)
    check_config(tmp_path, started, member())
    old = {"config": {k: v for k, v in started["config"].items() if k != "calibration_values"}}
    save_calibration(dataclasses.replace(cal, bond_radius_multiplier=1.5), path)
    check_config(tmp_path, old, member())
    with pytest.raises(MemberError, match="holds a run of"):
        check_config(tmp_path, started, member())
    factors = {**cal.strength_factors, "cohesion": 0.6}
    save_calibration(dataclasses.replace(cal, strength_factors=factors), path)
    with pytest.raises(MemberError, match="holds a run of"):
        check_config(tmp_path, started, member())


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--timestep-safety", "1.5"], r"--timestep-safety = 1.5 is out of range; allowed: \(0.0, 1.0\]"),
        (["--timestep", "cfl"], "invalid choice: 'cfl'"),
        (["--calibration", "MZ"], "--calibration: calibration = 'MZ': no such file or preset"),
        (["--calibration", "MA", "--bond-radius-multiplier", "1.5"], "--calibration or --bond-radius"),
        (["--grid", "solver_colour=1"], "'solver_colour' is neither"),
    ],
)
def test_cli_rejects_bad_solver_and_calibration_options(argv, words, tmp_path, capsys):
    from warpdem.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["ensemble", "tension", "--preset", "CA", "--device", "cpu", "--scale", "0.4", *argv,
              "--out", str(tmp_path / "e")])  # fmt: skip
    # argparse's own errors (a choice) go to stderr with exit status 2, the others are the exit message
    assert re.search(words, str(exc.value.code) + capsys.readouterr().err)


def test_cli_refuses_rigid_glue_in_compression(tmp_path):
    from warpdem.cli import main

    with pytest.raises(SystemExit, match="--platen-glue applies to tension"):
        main(["ensemble", "compression", "--preset", "CA", "--device", "cpu", "--scale", "0.4",
              "--platen-glue", "rigid", "--out", str(tmp_path / "e")])  # fmt: skip


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--seeds", "4-2"], "runs backwards"),
        (["--seeds", "a"], "'a' is not a seed"),
        (["--grid", "rate_factor"], "NAME=V1,V2"),
        (["--grid", "rate_factor=x"], "'x' is not a number"),
        (["--scale", "2"], "scale = 2.0 is out of range"),
        (["--workers", "0"], "workers = 0 is out of range"),
    ],
)
def test_cli_rejects_bad_input_with_a_named_message(argv, words, tmp_path):
    from warpdem.cli import main

    with pytest.raises(SystemExit, match=words):
        main(["ensemble", "tension", "--preset", "CA", "--device", "cpu", "--scale", "0.4", *argv,
              "--out", str(tmp_path / "e")])  # fmt: skip


def test_evaluate_runs_the_seeds_at_one_parameter_point(monkeypatch, tmp_path):
    """evaluate(spec, params): the spec's seeds as a one-point grid at params (replacing the spec's own
    value and grid), in out_dir/<point folder>/seed_<n>; it returns that point's statistics."""
    import warpdem.ensemble.runner as runner

    seen = {}

    def fake_run(spec, out_dir, **kw):
        seen["members"] = spec.members()
        return runner.EnsembleResult(spec, Path(out_dir), [], ["the point"])

    monkeypatch.setattr(runner, "run_ensemble", fake_run)
    spec = EnsembleSpec(
        "tension", seeds=(0, 4), loading={"rate_factor": 20.0}, grid={"mass_scale": (1.0, 4.0)}
    )
    assert (
        runner.evaluate(spec, {"rate_factor": 10.0, "bond_radius_multiplier": 1.5}, tmp_path) == "the point"
    )
    members = seen["members"]
    assert [m.folder for m in members] == [
        "rate_factor_10__bond_radius_multiplier_1.5/seed_0",
        "rate_factor_10__bond_radius_multiplier_1.5/seed_4",
    ]
    assert members[0].config["loading"] == {"rate_factor": 10.0}
    assert members[0].config["specimen"] == {"bond_radius_multiplier": 1.5}


# -- real members --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_ensemble(tmp_path_factory, device):
    out = tmp_path_factory.mktemp("ensemble") / "local"
    seen = []
    result = run_ensemble(
        _spec(device), out, workers=2, progress=lambda done, total, r: seen.append((done, total))
    )
    return result, out, seen


def _series(folder):
    with h5py.File(Path(folder) / "results.h5", "r") as f:
        return {name: f["series"][name][...] for name in f["series"]}


def test_local_ensemble_of_two_seeds_end_to_end(local_ensemble):
    """Two seeds on two local processes: each member is a complete `warpdem run` folder, and the ensemble's
    mean ± sd and table are those of the members' own summary.json files."""
    result, out, seen = local_ensemble
    assert sorted(seen) == [(1, 2), (2, 2)]  # progress: members done / total
    assert result.complete and [m.seed for m in result.members] == [0, 1]
    summaries = []
    for m in result.members:
        folder = out / f"seed_{m.seed}"
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["seed"] == m.seed and summary["steps"] == 4000 and summary["test"] == "tension"
        assert summary["stop_reason"] == "max_steps 4000"
        for name in ("stress_strain.png", "cracks_vs_strain.png"):
            assert (folder / name).stat().st_size > 10_000
        record = json.loads((folder / "member.json").read_text())
        assert record["status"] == "finished" and len(record["attempts"]) == 1
        assert record["attempts"][0]["resumed_from_step"] is None
        summaries.append(summary)
    # two seeds make two specimens: a statistic with nothing to spread over would be no test
    assert (
        summaries[0]["particles"] != summaries[1]["particles"]
        or summaries[0]["bonds"] != summaries[1]["bonds"]
    )
    # 4,000 steps stop these runs before their peak (reached_peak false, peak null): the largest stress
    # so far is what they have, and the peak's statistics count no member
    assert not any(s["reached_peak"] for s in summaries)
    peaks = [s["max_stress_mpa"] for s in summaries]
    (point,) = result.points
    assert point.metrics["peak_stress_mpa"]["n"] == 0 and point.metrics["peak_stress_mpa"]["mean"] is None
    assert point.metrics["max_stress_mpa"]["mean"] == pytest.approx(np.mean(peaks), rel=1e-12)
    assert point.metrics["max_stress_mpa"]["sd"] == pytest.approx(np.std(peaks, ddof=1), rel=1e-12)
    assert point.metrics["max_stress_mpa"]["sd"] > 0
    saved = json.loads((out / "ensemble.json").read_text())
    assert saved["points"][0]["metrics"]["max_stress_mpa"]["mean"] == pytest.approx(np.mean(peaks))
    assert [row["seed"] for row in saved["members"]] == [0, 1]
    lines = (out / "ensemble.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0].startswith("member,seed,status")
    assert (out / "ensemble_curves.png").stat().st_size > 10_000
    # the mean curve is the mean of the members' curves at its strains
    grid = np.asarray(point.curve["strain"])
    curves = [_series(out / f"seed_{s}") for s in (0, 1)]
    expected = np.mean([np.interp(grid, c["strain"], c["stress"] / 1e6) for c in curves], axis=0)
    np.testing.assert_allclose(point.curve["stress_mpa_mean"], expected, rtol=1e-9, atol=1e-9)
    assert "mean (2 seeds)" in result.table()


def test_a_finished_ensemble_is_not_run_again(local_ensemble, device):
    """The same ensemble in the same folder: nothing runs (no new attempt), the same statistics."""
    result, out, _ = local_ensemble
    again = run_ensemble(_spec(device), out, workers=2, progress=lambda *a: pytest.fail("a member ran again"))
    for m in again.members:
        assert len(json.loads((out / f"seed_{m.seed}" / "member.json").read_text())["attempts"]) == 1
    assert again.points[0].metrics == result.points[0].metrics
    # the folder of a member belongs to its configuration
    from warpdem.ensemble import MemberError

    with pytest.raises(MemberError, match="holds a run of"):
        run_ensemble(_spec(device, loading={"rate_factor": 20.0, "max_steps": 4000}), out, workers=1)


def test_dask_local_cluster_runs_the_ensemble_and_a_killed_worker_s_member_resumes(
    local_ensemble, device, tmp_path
):
    """The ensemble on a real LocalCluster (2 worker processes, 1 thread each). The worker process that
    runs seed 0 is killed (SIGKILL) once the member has written its first results.h5; the scheduler runs
    the member again on a worker, the new attempt resumes from that results.h5 and ends bit-identical to
    the local ensemble's seed 0, which ran through."""
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "dask"
    spec = _spec(device, checkpoint_minutes=0.01)  # a results.h5 every 0.6 s
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)  # fmt: skip
    with cluster, distributed.Client(cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
        box = {}

        def run():
            # the address, as `--scheduler ADDRESS` gives it (run_ensemble opens its own client)
            box["result"] = run_ensemble(
                spec, out, scheduler=cluster.scheduler_address, progress=lambda *a: None
            )

        thread = threading.Thread(target=run)
        thread.start()
        member, killed = out / "seed_0", None
        deadline = time.time() + 120
        while time.time() < deadline and thread.is_alive():
            record = member / "member.json"
            if (member / "results.h5").exists() and record.exists():
                attempt = json.loads(record.read_text())["attempts"][-1]
                killed = attempt["launcher_pid"]
                break
            time.sleep(0.05)
        assert killed in worker_pids, "the member did not run in a worker process"
        os.kill(killed, signal.SIGKILL)
        thread.join(timeout=240)
        assert not thread.is_alive(), "the ensemble did not complete"
    result = box["result"]
    assert result.complete
    attempts = json.loads((member / "member.json").read_text())["attempts"]
    assert len(attempts) >= 2
    assert attempts[0]["launcher_pid"] == killed and "ended" not in attempts[0]  # killed mid-run
    assert attempts[-1]["status"] == "finished" and attempts[-1]["resumed_from_step"] > 0
    local, local_out, _ = local_ensemble
    for seed in (0, 1):
        a, b = _series(local_out / f"seed_{seed}"), _series(out / f"seed_{seed}")
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=f"seed {seed}: {name}")
    assert result.points[0].metrics == local.points[0].metrics


def test_a_member_steps_with_the_frequency_rule_rigid_glue_and_calibration_it_was_given(device, tmp_path):
    """One member of 200 steps given timestep "frequency" at safety 0.3, rigid glue and the MA calibration:
    its run saved those solver options, and its step is 0.3 x the critical step 2 / (sqrt(1 + gamma)
    omega_max) of its own specimen (omega_max from the Lanczos/dense estimate on the saved state; the step
    is rounded down to DT_ROUND_BITS = 20 bits, and 200 steps before the peak move the stiffness of the
    saved state from the first one by far less than that); its specimen has MA's λ̄, recorded as
    `warpdem run --calibration` records it (the specimen summary in the run's meta)."""
    from warpdem.calibration import load_calibration
    from warpdem.frequency import estimate_frequency
    from warpdem.record import load_checkpoint

    spec = _spec(device, seeds=(0,), loading={"rate_factor": 40.0, "max_steps": 200, "platen_glue": "rigid"},
                 solver={"timestep": "frequency", "safety": 0.3}, specimen={"calibration": "MA"})  # fmt: skip
    result = run_ensemble(spec, tmp_path, workers=1, progress=lambda *a: None, curves=False)
    assert result.complete, result.members[0].error
    folder = tmp_path / "seed_0"
    record = json.loads((folder / "member.json").read_text())
    assert record["config"]["solver"] == {"timestep": "frequency", "safety": 0.3}
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["steps"] == 200 and summary["platen_glue"] == "rigid"
    assert summary["calibration"] == "MA"  # a concrete test's summary names its calibration too
    with h5py.File(folder / "results.h5", "r") as f:
        saved = dict(f["checkpoint/solver_options"].attrs)
        meta = json.loads(f["run"].attrs["meta"])
    assert saved["timestep"] == "frequency" and float(saved["safety"]) == 0.3 and bool(saved["deterministic"])
    model, state, options = load_checkpoint(folder / "results.h5", "cpu")
    critical = estimate_frequency(model, state, damping=float(options["damping"])).critical_dt
    assert float(state.dt.numpy()[0]) == pytest.approx(0.3 * critical, rel=2.0**-19)
    ma = load_calibration("MA")
    assert meta["specimen_summary"]["calibration"] == "MA"
    assert meta["specimen_summary"]["bond_radius_multiplier"] == pytest.approx(ma.bond_radius_multiplier)


def test_an_interrupted_local_member_resumes_to_the_same_results(
    local_ensemble, device, tmp_path, monkeypatch
):
    """Ctrl-C reaching a member (SIGINT to its process, after its first results.h5): it stops at the next
    measurement with status ``interrupted`` and the ensemble says it is incomplete; the same ensemble again
    resumes it from its results.h5 to the series of the member that ran through."""
    monkeypatch.chdir(tmp_path)
    out = Path("interrupted")  # relative, as a user types it
    spec = _spec(device, seeds=(0,), checkpoint_minutes=0.01)
    box = {}

    def run():
        box["result"] = run_ensemble(spec, out, workers=1, progress=lambda *a: None)

    thread = threading.Thread(target=run)
    thread.start()
    member = out / "seed_0"
    deadline, pid = time.time() + 120, None
    while time.time() < deadline and thread.is_alive():
        if (member / "results.h5").exists() and (member / "member.json").exists():
            pid = json.loads((member / "member.json").read_text())["attempts"][-1]["pid"]
            break
        time.sleep(0.05)
    assert pid is not None, "the member ended before it could be interrupted"
    os.kill(pid, signal.SIGINT)
    thread.join(timeout=120)
    first = box["result"]
    assert not first.complete and first.members[0].status == "interrupted"
    assert first.points[0].seeds == [] and first.points[0].left_out == {0: "interrupted"}
    again = run_ensemble(spec, out, workers=1, progress=lambda *a: None)
    assert again.complete
    attempts = json.loads((member / "member.json").read_text())["attempts"]
    assert [a["status"] for a in attempts] == ["interrupted", "finished"]
    assert attempts[1]["resumed_from_step"] > 0
    a, b = _series(local_ensemble[1] / "seed_0"), _series(member)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_a_mortar_ensemble_member_is_the_run_of_warpdem_run_mortar(tmp_path):
    """`warpdem ensemble mortar-compression --preset MA` (a 12 mm cube, 2,000 steps): its member is the
    very run `warpdem run mortar-compression` makes of the same seed and options (the CPU's sums are
    sequential, so the series are identical), and the ensemble's table is that member's summary."""
    from warpdem.cli import main

    options = ["--scale", "0.3", "--rate-factor", "40", "--max-steps", "2000", "--device", "cpu",
               "--timestep", "conservative"]  # a 100-step block fits the bound at x 40 at this size
    ens = tmp_path / "ens"
    assert main(["ensemble", "mortar-compression", "--preset", "MA", "--seeds", "1", "--no-usd",
                 "--workers", "1", *options, "--out", str(ens)]) == 0  # fmt: skip
    run = tmp_path / "run"
    direct = ["run", "mortar-compression", "--mortar", "MA", "--seed", "1", *options, "--out", str(run)]
    assert main(direct) == 0
    a, b = _series(ens / "seed_1"), _series(run)
    assert len(a["step"]) > 5
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    member = json.loads((ens / "seed_1" / "summary.json").read_text())
    assert member["mortar"]["group"] == "MA" and member["steps"] == 2000
    stats = json.loads((ens / "ensemble.json").read_text())
    assert stats["points"][0]["metrics"]["max_stress_mpa"]["mean"] == pytest.approx(member["max_stress_mpa"])


def test_a_sigint_to_the_ensemble_process_alone_stops_its_members(tmp_path):
    """SIGINT to `warpdem ensemble`'s own process only (as `kill -INT PID` sends it; the members run in
    process groups of their own, so a signal to the terminal's group does not reach them either): the
    command forwards one SIGINT to the running member, which saves its results.h5 and stops, and exits
    with 130 within seconds instead of waiting for the member's end (a 12 mm mortar cube at × 5, about
    110,000 steps: long enough that the member is still running when the signal comes). The command starts
    with SIGINT ignored, as a shell's background job does (``nohup ... &``): it must take it anyway."""
    import subprocess
    import sys

    out = tmp_path / "ens"
    argv = [sys.executable, "-m", "warpdem", "ensemble", "mortar-compression", "--preset", "MA",
            "--seeds", "0", "--scale", "0.3", "--rate-factor", "5", "--max-steps", "200000",
            "--checkpoint-minutes", "0.01", "--workers", "1", "--no-usd", "--device", "cpu",
            "--timestep", "conservative", "--out", str(out)]  # the step that sized the run  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))  # fmt: skip
    member = out / "seed_0"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and not (member / "results.h5").exists():
        time.sleep(0.1)
    assert proc.poll() is None, "the ensemble ended before it could be interrupted"
    sent = time.time()
    os.kill(proc.pid, signal.SIGINT)
    output = proc.communicate(timeout=90)[0].decode(errors="replace")
    assert proc.returncode == 130, output
    assert time.time() - sent < 60, "the ensemble waited for its member to end"
    record = json.loads((member / "member.json").read_text())
    assert record["status"] == "interrupted" and [a["status"] for a in record["attempts"]] == ["interrupted"]
    with h5py.File(member / "results.h5", "r") as f:
        assert 0 < int(f["series"]["step"][-1]) < 100_000
