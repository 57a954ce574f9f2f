"""Issue 20: no garbage with exit 0, no lost runs. Each test reproduces one defect of the issue (the
number in its docstring) and checks what the user now gets instead.

Cheap checks (pure numpy, in-process CLI with a fault injected) come first; the subprocess tests
(a file-size limit of the kernel, SIGTERM, a lock held by another process) load the small test
specimen and run a few hundred steps each.
"""

from __future__ import annotations

import errno
import json
import math
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
import warp as wp

from warpdem.analysis import (
    MIN_SAMPLES_TO_PEAK,
    QUASI_STATIC_IMBALANCE,
    QUASI_STATIC_KE_RATIO,
    analyse,
    compare_with_experiment,
    crack_propagation_point,
    quasi_static_check,
    reached_peak,
)
from warpdem.bond_params import EXPERIMENT_CA, empirical_compression_curve
from warpdem.solver import SolverOptions

wp.config.quiet = True

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")])}


# -- analysis: known answers ---------------------------------------------------------------------------
def _rising_then_falling(n=301, peak_strain=1.5e-3, peak_stress=3.0e6):
    strain = np.linspace(0.0, 2 * peak_strain, n)
    stress = np.where(strain <= peak_strain, strain / peak_strain, 2.0 - strain / peak_strain) * peak_stress
    return strain, stress


def test_crack_propagation_point_known_answer_uses_the_pre_peak_window():
    """Weak test: the knee at 0.8e-3 before a peak at 1.5e-3, then a crack avalanche after the peak
    (100x the first slope). Noise-free, so the hinge fit must return the knee sample exactly, its stress
    (3 MPa x 0.8/1.5) and the ratio 0.8/1.5. Without the pre-peak window the avalanche wins the fit
    (control arm below: the knee moves past the peak)."""
    strain, stress = _rising_then_falling()
    knee, peak_strain = 0.8e-3, 1.5e-3
    rate = 2e4
    cracks = rate * strain + 14 * rate * np.maximum(0.0, strain - knee)
    cracks += 85 * rate * np.maximum(0.0, strain - peak_strain)
    point = crack_propagation_point(strain, cracks, stress=stress)
    assert point.strain == pytest.approx(knee, abs=1e-12)
    assert point.stress == pytest.approx(3.0e6 * knee / peak_strain, rel=1e-9)
    summary = analyse({"strain": strain, "stress": stress, "cracks_total": cracks}, "tension")
    assert summary["crack_propagation_ratio"] == pytest.approx(knee / peak_strain, rel=1e-9)
    assert point.slope_after / point.slope_before == pytest.approx(15.0, rel=1e-6)
    # control: over the whole curve the fit goes for the avalanche (measured 1.47e-3, near the peak)
    whole = crack_propagation_point(strain, cracks)
    assert whole.strain > 1.4e-3


def test_experiment_comparison_known_answers():
    """Weak test: the comparison with Eq. 37 on curves whose errors are known in closed form: a curve
    5 % above the experiment everywhere (peak error +5 %, RMS 0.05 of f_p) and one 10 % of f_p below it
    after the peak only (peak errors 0, RMS 0.1 sqrt(n_post / n_window) over 0 <= ε <= 2 ε_p: a shrunk
    window or a mean absolute error would give another number)."""
    e = EXPERIMENT_CA
    strain = np.linspace(0.0, 3 * e.peak_strain, 601)  # ε_p and 2 ε_p are samples (200 and 400)
    curve = empirical_compression_curve(strain, e.peak_stress, e.peak_strain, e.chi, e.beta)
    high = compare_with_experiment(strain, 1.05 * curve, e)
    assert high["peak_stress_rel_error"] == pytest.approx(0.05, rel=1e-9)
    assert high["peak_strain_rel_error"] == pytest.approx(0.0, abs=1e-12)
    window = strain <= 2 * e.peak_strain * (1 + 1e-12)
    expected_rms = 0.05 * np.sqrt(np.mean((curve[window] / e.peak_stress) ** 2))
    assert high["curve_rms_rel_error"] == pytest.approx(expected_rms, rel=1e-9)
    low_tail = curve - 0.1 * e.peak_stress * (strain > e.peak_strain * (1 + 1e-12))
    out = compare_with_experiment(strain, low_tail, e)
    assert out["peak_stress_rel_error"] == pytest.approx(0.0, abs=1e-12)
    assert out["peak_strain_rel_error"] == pytest.approx(0.0, abs=1e-12)
    post = window & (strain > e.peak_strain * 1.000001)
    n_window, n_post = np.count_nonzero(window), np.count_nonzero(post)
    assert (n_window, n_post) == (401, 200)
    assert out["curve_rms_rel_error"] == pytest.approx(0.1 * math.sqrt(n_post / n_window), rel=1e-9)


def test_a_curve_without_a_peak_reports_no_peak_and_no_experiment_error():
    """Defect 11: a run killed (or stopped by --max-steps) while the stress still rises used to report its
    last stress as "peak" and an error against the experiment (-51.9 %). Now reached_peak is false, the
    peak keys are NaN, the comparison is None, and the largest stress so far is max_stress_mpa."""
    e = EXPERIMENT_CA
    strain = np.linspace(0.0, 0.7 * e.peak_strain, 71)
    stress = empirical_compression_curve(strain, e.peak_stress, e.peak_strain, e.chi, e.beta)
    series = {"strain": strain, "stress": stress, "cracks_total": np.zeros_like(strain)}
    assert not reached_peak(strain, stress)
    out = analyse(series, "compression", e)
    assert out["reached_peak"] is False and out["experiment"] is None
    assert math.isnan(out["peak_stress_mpa"]) and math.isnan(out["crack_propagation_ratio"])
    assert out["max_stress_mpa"] == pytest.approx(stress[-1] / 1e6)
    # control arm: the whole curve has its peak and its comparison
    strain = np.linspace(0.0, 3 * e.peak_strain, 301)
    stress = empirical_compression_curve(strain, e.peak_stress, e.peak_strain, e.chi, e.beta)
    full = analyse({"strain": strain, "stress": stress, "cracks_total": 0 * strain}, "compression", e)
    assert full["reached_peak"] is True and full["experiment"] is not None
    # a maximum below the floor (seating noise) is no peak either
    assert not reached_peak(strain, stress, floor=2 * e.peak_stress)


def _quasi_static_series(n=151, volume=1e-4, modulus=30e9, peak_strain=1.5e-4):
    """A linear-elastic rise and a drop: work ½ E ε² V; KE a fixed small fraction of it."""
    strain = np.linspace(0.0, 1.5 * peak_strain, n)
    stress = modulus * np.where(strain <= peak_strain, strain, 2 * peak_strain - strain)
    work = volume * 0.5 * modulus * np.minimum(strain, peak_strain) ** 2
    return {
        "strain": strain, "strain_platen": strain.copy(), "stress": stress, "stress_top": stress.copy(),
        "stress_bottom": stress.copy(), "kinetic_energy": 1e-3 * work,
    }  # fmt: skip


def test_quasi_static_check_passes_a_slow_test_and_names_each_failure():
    """Defect 1: each guard on its own: kinetic energy against the work at the peak, the platen
    imbalance, the strain between samples and the samples up to the peak."""
    volume = 1e-4
    good = _quasi_static_series(volume=volume)
    check = quasi_static_check(good, volume, max_strain_step=5e-6)
    assert check["ok"], check["failures"]
    k = int(np.argmax(good["stress"]))
    assert check["ke_work_ratio"] == pytest.approx(1e-3, rel=1e-9)
    assert check["platen_imbalance"] == 0.0 and check["samples_to_peak"] == k + 1

    fast = dict(good, kinetic_energy=good["kinetic_energy"] * (2 * QUASI_STATIC_KE_RATIO / 1e-3))
    assert quasi_static_check(fast, volume)["failures"] == [
        f"kinetic energy {2 * QUASI_STATIC_KE_RATIO:.2f} of the work at the peak (at most "
        f"{QUASI_STATIC_KE_RATIO:g})"
    ]
    lopsided = dict(good, stress_top=good["stress"] * (1 + QUASI_STATIC_IMBALANCE),
                    stress_bottom=good["stress"] * (1 - QUASI_STATIC_IMBALANCE))  # fmt: skip
    # Σ|top − bottom| / Σ mean = 2 x the half-difference: twice the limit
    failures = quasi_static_check(lopsided, volume)["failures"]
    assert len(failures) == 1 and failures[0].startswith(f"platen imbalance {2 * QUASI_STATIC_IMBALANCE:.2f}")
    assert "strain between samples" in quasi_static_check(good, volume, max_strain_step=1e-7)["failures"][0]
    coarse = {name: values[::10] for name, values in good.items()}  # 16 samples, peak at the 11th
    assert quasi_static_check(coarse, volume)["failures"] == [
        f"11 samples up to the peak (at least {MIN_SAMPLES_TO_PEAK})"
    ]


# -- output safety: faults injected in-process -------------------------------------------------------
def _tiny_model():
    from test_checkpoint import make_model

    model = make_model()
    return model, model.state()


def test_a_failed_write_keeps_the_last_good_file_and_removes_the_tmp(tmp_path, monkeypatch):
    """Defect 2 (fault-injecting writer): the disk fills in the middle of a rewrite. The error is one
    OutputError line naming the file and ENOSPC, the previous file is unchanged and no .tmp is left."""
    from warpdem import record

    model, state = _tiny_model()
    path = tmp_path / "results.h5"
    record.save_checkpoint(path, model, state)
    before = path.read_bytes()

    def full_disk(fd, data):
        os.write(fd, bytes(memoryview(data)[: len(data) // 2]))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(record, "_write_all", full_disk)
    with pytest.raises(record.OutputError) as info:
        record.save_checkpoint(path, model, state)
    message = str(info.value)
    assert "\n" not in message and "results.h5" in message and "ENOSPC" in message
    assert "previous complete file is kept" in message
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.h5"]


def test_too_little_free_space_is_refused_before_the_tmp_is_made(tmp_path, monkeypatch):
    from warpdem import record

    model, state = _tiny_model()
    real = record.shutil.disk_usage
    monkeypatch.setattr(record.shutil, "disk_usage", lambda p: real(p)._replace(free=1000))
    with pytest.raises(record.OutputError, match=r"MB needed, 0\.0 MB free \(ENOSPC\); no earlier file"):
        record.save_checkpoint(tmp_path / "a.h5", model, state)
    assert list(tmp_path.iterdir()) == []


def _no_build(*args, **kwargs):
    raise AssertionError("the specimen build started although the command should have stopped before it")


@pytest.mark.parametrize("command", ["run", "specimen"])
def test_an_unwritable_out_is_refused_before_the_build(tmp_path, monkeypatch, command):
    """Defect 3: a read-only --out used to be found at the first write, after the build and the whole
    run. Now the probe write fails first (EROFS injected: as root, permissions cannot make a folder
    read-only), and nothing is built."""
    import warpdem.io.outdir as outdir
    import warpdem.specimen.build as build
    from warpdem.cli import main

    monkeypatch.setattr(build, "build_specimen", _no_build)
    real_open = os.open

    def read_only(path, flags, *args):
        if ".warpdem-write-test" in os.fspath(path):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), os.fspath(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(outdir.os, "open", read_only)
    out = tmp_path / "ro"
    argv = (["run", "tension", "--preset", "CA", "--scale", "0.4", "--out", str(out)] if command == "run"
            else ["specimen", "--preset", "CA", "--scale", "0.4", "--out", str(out / "ca.h5")])  # fmt: skip
    words = r"^error: warpdem .*is not writable: Read-only file system \(EROFS\)"
    with pytest.raises(SystemExit, match=words):
        main([*argv, "--device", "cpu"])


def test_an_out_that_is_a_file_is_refused(tmp_path):
    from warpdem.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SystemExit, match=r"^error: .*cannot be created: .*\(E(NOTDIR|EXIST)\)"):
        main(["run", "tension", "--preset", "CA", "--scale", "0.4", "--out", str(blocker / "run"),
              "--device", "cpu"])  # fmt: skip


def test_overwrite_moves_the_old_run_aside_at_once(tmp_path, monkeypatch):
    """Defect 5: --overwrite kept the old results.h5 until the first checkpoint, so a kill in that window
    and --resume continued the old run. Now the old files move to replaced-<time>/ before anything else
    (here the process is "killed" by Ctrl-C during the build), and --resume finds nothing to continue."""
    import warpdem.specimen.build as build
    from warpdem.cli import main

    out = tmp_path / "run"
    out.mkdir()
    (out / "results.h5").write_bytes(b"old run")
    (out / "summary.json").write_text("{}")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(build, "build_specimen", interrupted)
    argv = ["run", "tension", "--preset", "CA", "--scale", "0.4", "--out", str(out), "--device", "cpu"]
    assert main([*argv, "--overwrite"]) == 130
    assert not (out / "results.h5").exists()
    (aside,) = out.glob("replaced-*")
    assert (aside / "results.h5").read_bytes() == b"old run" and (aside / "summary.json").exists()
    with pytest.raises(SystemExit, match="no results.h5"):
        main(["run", "tension", "--out", str(out), "--resume", "--device", "cpu"])


def test_ctrl_c_during_the_build_is_one_line(tmp_path, monkeypatch, capsys):
    import warpdem.specimen.build as build
    from warpdem.cli import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(build, "build_specimen", interrupted)
    argv = ["specimen", "--preset", "CA", "--scale", "0.4", "--out", str(tmp_path / "ca.h5"), "--device",
            "cpu"]  # fmt: skip
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert err.strip() == "error: interrupted" and "Traceback" not in err
    with pytest.raises(KeyboardInterrupt):
        main([*argv, "--debug"])


# -- CLI validation ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "extra, words",
    [
        (["--rate-factor", "nan"], r"--rate-factor = nan is out of range"),
        (["--rate-factor", "inf"], r"--rate-factor = inf is out of range"),
        (["--mass-scale", "nan"], r"--mass-scale = nan"),
        (["--platen-layer-mass-scale", "inf"], r"--platen-layer-mass-scale = inf"),
        (["--bond-radius-multiplier", "nan"], r"--bond-radius-multiplier = nan"),
        (["--checkpoint-minutes", "nan"], r"--checkpoint-minutes = nan is out of range; allowed: \(0\.0, "),
        (["--checkpoint-minutes", "inf"], r"--checkpoint-minutes = inf"),
        (["--checkpoint-minutes", "0"], r"--checkpoint-minutes = 0\.0"),
        (["--checkpoint-minutes", "-1"], r"--checkpoint-minutes = -1\.0"),
        (["--max-steps", "0"], r"--max-steps = 0"),
        (["--stop-strain-factor", "1"], r"--stop-strain-factor = 1\.0 is out of range; allowed: \(1\.0, 100"),
        (["--seed", "-1"], r"--seed = -1 is out of range; allowed: \[0, 2147483646\]"),
        (["--seed", "99999999999999999999"], r"--seed = 99999999999999999999"),
        (["--scale", "nan"], r"--scale = nan"),
        (["--scale", "0.05"], r"--scale = 0\.05 is out of range for --preset CA; allowed: \[0\.2223, 1\]"),
        (["--scale", "0.1"], r"--scale = 0\.1 is out of range"),
        (["--scale", "1e-9"], r"--scale = 1e-09 is out of range"),
        (["--resume", "--overwrite"], r"--resume and --overwrite exclude each other"),
    ],
)
def test_cli_run_options_are_checked_before_anything_is_built(extra, words, tmp_path, monkeypatch):
    """Defects 4, 9, 10: NaN and inf pass a `<= 0` check; seeds failed after the build; tiny scales gave
    3 particles (0.05), an internal traceback (0.1) or a 17.9 PiB allocation (1e-9). All are one line now,
    before the build (which would fail the test if it started)."""
    import warpdem.specimen.build as build
    from warpdem.cli import main

    monkeypatch.setattr(build, "build_specimen", _no_build)
    argv = ["run", "tension", "--preset", "CA", "--out", str(tmp_path / "x"), "--device", "cpu", *extra]
    with pytest.raises(SystemExit, match=r"^error: warpdem run: " + words):
        main(argv)
    assert not (tmp_path / "x").exists()  # not even the folder


def test_specimen_scale_floor_and_debug_traceback(tmp_path, monkeypatch):
    import warpdem.specimen.build as build
    from warpdem.cli import main
    from warpdem.validation import ValidationError

    monkeypatch.setattr(build, "build_specimen", _no_build)
    argv = ["specimen", "--preset", "CB", "--scale", "0.2", "--out", str(tmp_path / "cb.h5")]
    with pytest.raises(SystemExit, match=r"allowed: \[0\.2223, 1\] \(the cylinder must be at least as wide"):
        main(argv)
    with pytest.raises(ValidationError, match="--scale = 0.2"):
        main([*argv, "--debug"])


def _foreign_files(folder, specimen_file):
    """Files a user might give as --specimen by mistake: (path, words of the error)."""
    from warpdem.record import save_checkpoint

    truncated = folder / "truncated.h5"
    truncated.write_bytes(specimen_file.read_bytes()[:100_000])
    noise = folder / "random.h5"
    noise.write_bytes(np.random.default_rng(0).bytes(5000))
    other = folder / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros(3)
    demo = folder / "demo.h5"
    model, state = _tiny_model()
    save_checkpoint(demo, model, state)
    results = folder / "results.h5"
    with h5py.File(results, "w") as f:
        f.create_group("checkpoint")
        f.create_group("run")
    return [
        (truncated, "cannot be read as a warpdem specimen .*truncated file"),
        (noise, "cannot be read as a warpdem specimen .*file signature not found"),
        (other, "not a warpdem specimen \\(no /checkpoint\\)"),
        (demo, "has no bonds"),
        (results, "is the results.h5 of a loading test, not a specimen"),
    ]


@pytest.fixture(scope="module")
def specimen_file(tmp_path_factory, device):
    """The small test cylinder (Φ30 × 30 mm, 2,158 particles) of test_loading, bonded."""
    from test_specimen_build import SMALL

    from warpdem.record import save_checkpoint
    from warpdem.specimen.build import build_specimen

    folder = tmp_path_factory.mktemp("reliability")
    result = build_specimen(SMALL, seed=3, template_cache=str(folder / "templates"), progress=False,
                            device=device)  # fmt: skip
    path = folder / "small.h5"
    save_checkpoint(path, result.model, result.state, extra_attrs={"preset": "small", "seed": 3})
    return path


def test_foreign_files_as_specimen_give_one_line(specimen_file, tmp_path):
    """Defect 10: a truncated HDF5, random bytes, another HDF5, a demo checkpoint and a results.h5 given
    as --specimen: one line each that says what the file is, and no output folder is made."""
    from warpdem.cli import main

    for path, words in _foreign_files(tmp_path, specimen_file):
        with pytest.raises(SystemExit, match=f"^error: warpdem run: --specimen '{path}'.*{words}"):
            main(["run", "tension", "--specimen", str(path), "--out", str(tmp_path / "out"), "--device",
                  "cpu"])  # fmt: skip
    assert not (tmp_path / "out").exists()


def test_warp_module_lines_only_with_verbose(tmp_path):
    """Quiet by default: Warp's "Module ... load on device" lines need --verbose (log level INFO)."""
    from warpdem import cli

    before = wp.config.log_level
    try:
        with pytest.raises(SystemExit):
            cli.main(["run", "tension", "--out", str(tmp_path / "none"), "--resume", "--device", "cpu"])
        cli._init_warp()
        assert wp.config.log_level == wp.LOG_WARNING
        with pytest.raises(SystemExit):
            cli.main(["run", "tension", "--out", str(tmp_path / "none"), "--resume", "--verbose"])
        cli._init_warp()
        assert wp.config.log_level == wp.LOG_INFO
    finally:
        cli._VERBOSE = False
        wp.config.log_level = before


# -- runs: quasi-static guard, resume options --------------------------------------------------------
def test_a_run_too_fast_to_measure_is_refused(specimen_file, device, tmp_path):
    """Defect 1: `--rate-factor 40 --mass-scale 1e12` exited 0 after 2 series rows with a "peak" of
    74,803 MPa. Now one solver block already strains the specimen beyond MAX_MEASURE_STRAIN, and the
    run says so and stops with a non-zero exit before loading."""
    from warpdem.cli import main

    out = tmp_path / "garbage"
    argv = ["run", "compression", "--specimen", str(specimen_file), "--rate-factor", "40", "--mass-scale",
            "1e12", "--out", str(out), "--device", device]  # fmt: skip
    words = r"^error: warpdem run: not quasi-static: one solver block \(100 steps\)"
    with pytest.raises(SystemExit, match=words):
        main(argv)
    assert not (out / "results.h5").exists()


def test_the_measurement_interval_is_refined_to_bound_the_strain(specimen_file, device, tmp_path):
    """Defect 1: x40 compression with a mass scale of 4 (Δt x 2) measured every 200 steps (the floor),
    9.5e-5 of platen strain, above the bound of 7.5e-5; the automatic interval now gives way to the
    bound, and every row moves the platens by at most MAX_MEASURE_STRAIN (plus the 20-bit rounding
    of Δt)."""
    from warpdem.loading import LoadingOptions, LoadingRun
    from warpdem.loading.run import MAX_MEASURE_STRAIN
    from warpdem.record import load_checkpoint

    model, state, _ = load_checkpoint(specimen_file, device)
    options = LoadingOptions(test="compression", rate_factor=40.0, mass_scale=4.0, max_steps=1000)
    # the conservative step, whose 100-step block fits the bound at x 40 on this small specimen
    run = LoadingRun(model, state, options, tmp_path, SolverOptions(timestep="conservative"))
    run.run(progress=False)
    series, _ = run.arrays()
    every = run.measure_every()
    assert every < 200 and every % 100 == 0  # refined below the floor, in whole blocks
    steps = np.diff(series["strain_platen"])
    assert steps.max() <= MAX_MEASURE_STRAIN["compression"] * (1 + 1e-5)
    # the bound is tight: one more block per measurement would pass it
    assert steps.max() * (every + 100) / every > MAX_MEASURE_STRAIN["compression"]


def test_short_run_reports_no_peak_and_resume_honours_or_refuses_options(specimen_file, device, tmp_path):
    """Defects 8 and 11 through the CLI: a run stopped by --max-steps while the stress rises says
    reached_peak false (no peak, no comparison); --resume refuses a changed --rate-factor, --mass-scale
    or --deterministic by name, and --max-steps extends the run."""
    from warpdem.cli import main

    out = tmp_path / "run"
    base = ["run", "compression", "--specimen", str(specimen_file), "--device", device, "--out", str(out)]
    assert main([*base, "--rate-factor", "20", "--max-steps", "400"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reached_peak"] is False and summary["peak_stress_mpa"] is None
    assert summary["experiment"] is None and summary["max_stress_mpa"] > 0
    assert summary["status"] == "finished" and summary["steps"] == 400
    resume = ["run", "compression", "--out", str(out), "--resume", "--device", device]
    for extra, words in [
        (["--rate-factor", "40"], r"--rate-factor 40\.0 \(the run's: 20\.0\)"),
        (["--mass-scale", "4"], r"--mass-scale 4\.0 \(the run's: 1\.0\)"),
        (["--deterministic"], r"--deterministic True \(the run's: False\)"),
        (["--stop-strain-factor", "1.5"], r"--stop-strain-factor 1\.5 \(the run's: 3\.0\)"),
        (["--max-steps", "300"], r"--max-steps = 300 is out of range for this run"),
    ]:
        with pytest.raises(SystemExit, match=words):
            main([*resume, *extra])
    assert main([*resume, "--rate-factor", "20", "--max-steps", "800"]) == 0  # an equal value is fine
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 800 and summary["stop_reason"] == "max_steps 800"
    with h5py.File(out / "results.h5", "r") as f:
        steps = f["series/step"][...]
    assert np.all(np.diff(steps) > 0) and steps[-1] - steps[0] == 800  # continued, not restarted


# -- subprocesses: a real file-size limit, SIGTERM, a lock held by another process ----------------------
def _run_cli(args, **kwargs):
    return subprocess.run([sys.executable, "-m", "warpdem", *args], env=ENV, capture_output=True, text=True,
                          timeout=600, **kwargs)  # fmt: skip


def test_a_file_size_limit_gives_one_line_not_a_segfault(specimen_file, device, tmp_path):
    """Defect 2 with a real kernel error: RLIMIT_FSIZE (no root, no mount) makes every write past 1 MB fail
    with EFBIG, as a full 1.2 MB tmpfs failed with ENOSPC. h5py writing straight to the file used to
    segfault (rc 139) with dozens of tracebacks; now: exit 1, one line, no .tmp left."""
    import resource

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of the default kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, 1_000_000))

    out = tmp_path / "limited"
    args = ["run", "compression", "--specimen", str(specimen_file), "--rate-factor", "20", "--max-steps",
            "200", "--device", device, "--out", str(out)]  # fmt: skip
    proc = _run_cli(args, preexec_fn=limit)
    assert proc.returncode == 1, proc.stderr[-2000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert errors == [
        f"error: warpdem run: cannot write '{out / 'results.h5'}': File too large (EFBIG); no earlier "
        "file exists"
    ], proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [".warpdem.lock"]


def _wait_for_rows(path, rows, proc, timeout=300):
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        try:
            with h5py.File(path, "r") as f:
                if len(f["series/step"]) >= rows:
                    return int(f["series/step"][-1])
        except (OSError, KeyError):
            pass
        time.sleep(0.2)
    raise AssertionError(f"no {rows} rows in {path} (rc {proc.poll()})")


def test_sigterm_stops_like_ctrl_c_and_a_busy_folder_is_refused(specimen_file, device, tmp_path):
    """Defects 6 and 7: SIGTERM (schedulers, `timeout`) used to kill the run and lose up to 3 minutes;
    now it stops at the next measurement, writes results.h5 (status interrupted) and exits 130. While
    it runs, a second run on the same folder is refused with one line (the lock), and the output has no
    Warp module lines (quiet by default)."""
    out = tmp_path / "term"
    args = ["run", "tension", "--specimen", str(specimen_file), "--rate-factor", "40", "--max-steps",
            "20000", "--device", device, "--out", str(out), "--checkpoint-minutes", "0.005",
            "--timestep", "conservative", "--platen-glue", "spring"]  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "warpdem", *args], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        seen = _wait_for_rows(out / "results.h5", 3, proc)
        second = _run_cli(["run", "tension", "--specimen", str(specimen_file), "--device", device, "--out",
                           str(out), "--overwrite"])  # fmt: skip
        assert second.returncode == 1
        assert (
            second.stderr.strip()
            .splitlines()[-1]
            .startswith(
                f"error: warpdem run: --out '{out}' is in use by another warpdem run (pid {proc.pid}, started"
            )
        )
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr[-2000:]
    assert "Module " not in stdout + stderr and "Traceback" not in stderr
    with h5py.File(out / "results.h5", "r") as f:
        progress = json.loads(f["run"].attrs["progress"])
        last = int(f["series/step"][-1])
    assert progress["status"] == "interrupted" and progress["stop_reason"] == "interrupted (SIGTERM)"
    assert last >= seen
    assert "interrupted: continue with" in stdout
    assert not (out / "results.h5.tmp").exists() and not list(out.glob("replaced-*"))


def test_a_second_sigterm_leaves_the_last_good_file_and_exits_cleanly(specimen_file, device, tmp_path):
    """Defect 7: two signals in a row (a scheduler's SIGTERM, then the user's Ctrl-C): the second aborts at
    once. Whatever it interrupts (a block, the final write, the report), the exit is 130 with one line,
    results.h5 is a complete file of the run and no .tmp is left. (Two signals of one kind that arrive
    while the interpreter is inside one C call are delivered as one, and the run then simply stops at its
    next measurement; two kinds are always two.)"""
    out = tmp_path / "twice"
    # the conservative step and the spring glue: a run long enough (about 20,000 steps) for the two signals
    args = ["run", "tension", "--specimen", str(specimen_file), "--rate-factor", "40", "--max-steps",
            "20000", "--device", device, "--out", str(out), "--checkpoint-minutes", "0.005",
            "--timestep", "conservative", "--platen-glue", "spring"]  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-m", "warpdem", *args], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        seen = _wait_for_rows(out / "results.h5", 3, proc)
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr, stderr[-2000:]
    assert (
        stderr.strip().splitlines()[-1] == f"error: interrupted; {out}/results.h5 is the last complete record"
    )
    with h5py.File(out / "results.h5", "r") as f:
        rows = len(f["series/step"])
        assert int(f["series/step"][-1]) >= seen and rows == len(f["series/strain"])
    assert not (out / "results.h5.tmp").exists()


# -- warpdem verify's command line (weak test: it had none) -------------------------------------------
@pytest.fixture
def fake_cases(monkeypatch):
    """Three cases with known outcomes in place of the real ones (which take minutes)."""
    from warpdem import verification
    from warpdem.verification.core import Check

    def ok(device):
        return [Check("ok", "x [m]", 1.0, 1.0, 0.0, 1e-9, True)]

    def bad(device):
        return [Check("bad", "y [s]", 1.0, 1.5, 0.5, 1e-2, False)]

    def boom(device):
        raise RuntimeError("kernel exploded")

    monkeypatch.setattr(verification, "CASES", {"ok": ok, "bad": bad, "boom": boom})


def test_verify_cli_exit_status_json_and_a_crashing_case(fake_cases, capsys):
    from warpdem.cli import main

    assert main(["verify", "--case", "ok"]) == 0
    assert "1 of 1 checks passed" in capsys.readouterr().out
    assert main(["verify", "--case", "ok", "--case", "bad"]) == 1
    assert "1 of 2 checks passed; 1 FAILED" in capsys.readouterr().out
    assert main(["verify", "--json"]) == 1
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["case"], r["passed"]) for r in rows] == [("ok", True), ("bad", False), ("boom", False)]
    assert rows[2]["error"] == "RuntimeError: kernel exploded"
    assert main(["verify", "--case", "ok", "--case", "boom"]) == 1
    assert "1 of 1 checks passed; 1 FAILED" in capsys.readouterr().out
    with pytest.raises(SystemExit, match=r"^error: warpdem verify: unknown case\(s\) \['nope'\]; known: ok"):
        main(["verify", "--case", "nope"])


def test_the_readme_command_on_a_cpu_runs_the_reduced_test(specimen_file, tmp_path, monkeypatch, capsys):
    """Weak test: `warpdem run compression --preset CA --out DIR`, the README's first command, never ran in
    the suite. Without CUDA it runs the reduced test: the CA specimen built at scale 0.4 and loaded at
    platen speed x 20. The build (minutes) is replaced by the small test specimen; the rest is the
    command's own path, --device left out as in the README."""
    from types import SimpleNamespace

    import warpdem.specimen.build as build
    from warpdem.cli import main
    from warpdem.record import load_checkpoint

    if wp.is_cuda_available():
        pytest.skip("with CUDA the command runs the full test")
    calls = {}

    def small_build(preset, **kwargs):
        calls.update(kwargs, preset=preset)
        model, state, _ = load_checkpoint(specimen_file, "cpu")
        return SimpleNamespace(model=model, state=state, summary={"particles": model.particle_count})

    monkeypatch.setattr(build, "build_specimen", small_build)
    out = tmp_path / "main_job"
    assert main(["run", "compression", "--preset", "CA", "--out", str(out), "--max-steps", "200"]) == 0
    assert (calls["preset"], calls["scale"], calls["seed"], calls["device"]) == ("CA", 0.4, 0, "cpu")
    printed = capsys.readouterr().out
    assert (
        "No CUDA device: running a reduced compression test (specimen scale 0.4, platen speed x 20)"
        in printed
    )
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["preset"], summary["scale"], summary["rate_factor"]) == ("CA", 0.4, 20.0)
    assert summary["reached_peak"] is False and summary["experiment"] is None  # 200 steps: no peak yet


def test_report_on_a_foreign_or_broken_results_file_is_one_line(tmp_path):
    from warpdem.cli import main

    (tmp_path / "results.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(200))  # an HDF5 signature, no file
    with pytest.raises(SystemExit, match=r"^error: warpdem report: .*results.h5"):
        main(["report", str(tmp_path)])
    with h5py.File(tmp_path / "results.h5", "w") as f:
        f["x"] = np.zeros(2)
    with pytest.raises(
        SystemExit, match=r"^error: warpdem report: .* is not the results.h5 of a loading run"
    ):
        main(["report", str(tmp_path)])


def test_a_coarsely_sampled_run_ends_not_quasi_static_with_exit_3(specimen_file, device, tmp_path):
    """Defect 1, the end-of-run guard on a real run: an interval fixed by hand (measure_every=2000, which
    the automatic refinement leaves alone) strains the specimen by 1.9e-5 between samples at x40
    tension, three times the bound. The run ends as "not quasi-static" with the reason, the summary
    says so, and `warpdem run` would exit 3."""
    from types import SimpleNamespace

    from warpdem import cli
    from warpdem.io.outdir import OutputLock
    from warpdem.loading import LoadingOptions, LoadingRun
    from warpdem.record import load_checkpoint

    model, state, _ = load_checkpoint(specimen_file, device)
    # the spring glue and the conservative step, for which this interval is too coarse and the automatic
    # one is not
    conservative = SolverOptions(timestep="conservative")
    options = LoadingOptions(test="tension", rate_factor=40.0, measure_every=2000, max_steps=4000,
                             platen_glue="spring")  # fmt: skip
    run = LoadingRun(model, state, options, tmp_path, conservative)
    tmp_path.mkdir(exist_ok=True)
    status = cli._finish_run(SimpleNamespace(test="tension"), run, tmp_path, OutputLock(tmp_path).acquire())
    assert status == cli.EXIT_NOT_QUASI_STATIC
    progress = run.progress
    assert progress["status"] == "not quasi-static"
    assert progress["stop_reason"].startswith("not quasi-static: strain between samples 1.9")
    assert progress["stop_reason"].endswith("(at most 6.00e-06) (stopped at max_steps 4000)")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "not quasi-static" and not summary["quasi_static"]["ok"]
    # control arm: the same run at the automatic interval passes
    model, state, _ = load_checkpoint(specimen_file, device)
    options = LoadingOptions(test="tension", rate_factor=40.0, max_steps=4000, platen_glue="spring")
    fine = LoadingRun(model, state, options, tmp_path / "fine", conservative)
    assert fine.run(progress=False)["status"] == "finished"


@pytest.mark.parametrize("bodies", [1, 5, 12, 13])
def test_demo_scene_of_few_bodies_has_them_all(bodies):
    """`warpdem demo --bodies N` allows N >= 1; a cylinder of fewer than 13 bodies had no site inside its
    wall (ZeroDivisionError)."""
    from warpdem.scenes import granular_column

    assert granular_column(bodies).body_count == bodies
