"""Loading tests (issue 5): analysis on synthetic curves, the protocols on a small built specimen, resume
after an interruption, and the report files."""

import json
import math
import re

import numpy as np
import pytest

from warpdem.analysis import (
    analyse,
    compare_with_experiment,
    crack_propagation_point,
    peak,
    residual_stress,
)
from warpdem.bond_params import EXPERIMENT_CA, ContactClass, empirical_compression_curve
from warpdem.model import Phase
from warpdem.validation import ValidationError

# -- analysis on synthetic curves ------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_crack_propagation_point_finds_a_noisy_knee(seed):
    """Slow linear rise, then a 15x steeper one from a known knee, with Poisson-like noise: the hinge fit
    finds the knee within 3 % of the peak strain (the noise moves it by a sample or two)."""
    rng = np.random.default_rng(seed)
    strain = np.linspace(0.0, 1.5e-3, 151)
    knee = rng.uniform(0.4e-3, 1.0e-3)
    rate = 2e4  # cracks per unit strain before the knee
    clean = rate * strain + 14 * rate * np.maximum(0.0, strain - knee)
    cracks = np.maximum.accumulate(clean + rng.normal(0.0, np.sqrt(clean + 1.0)))
    stress = np.where(strain < 1.5e-3, 1.0, 0.0)  # peak at the end: the window is the whole curve
    stress[-1] = 2.0
    point = crack_propagation_point(strain, cracks, stress=stress)
    assert point is not None
    assert abs(point.strain - knee) < 0.03 * 1.5e-3
    assert point.slope_after > 5 * point.slope_before


def test_crack_propagation_point_needs_cracks_and_samples():
    strain = np.linspace(0, 1e-3, 50)
    assert crack_propagation_point(strain, np.zeros(50)) is None  # no cracks
    assert crack_propagation_point(strain[:5], np.arange(5.0) * 10) is None  # too few samples
    with pytest.raises(ValueError, match="differ"):
        crack_propagation_point(strain, np.zeros(10))


def test_crack_band_finds_the_slab_where_the_cracks_gather():
    from warpdem.analysis import crack_band

    rng = np.random.default_rng(1)
    # 60 events on a plane at 0.87 of the height of a 0.1 m specimen, 40 spread evenly
    z = np.concatenate([0.02 + 0.087 + rng.normal(0, 1e-3, 60), 0.02 + rng.uniform(0, 0.1, 40)])
    band = crack_band(z, 0.02, 0.12)
    assert band["height_fraction"] == pytest.approx(0.85)  # the slab [0.8, 0.9)
    assert 0.6 <= band["share"] <= 0.7  # the plane's 60 and about 4 of the spread 40
    even = crack_band(np.linspace(0.0, 1.0, 1000, endpoint=False) + 5e-4, 0.0, 1.0)
    assert even["share"] == pytest.approx(0.1)
    assert math.isnan(crack_band([], 0.0, 1.0)["share"])


def test_peak_and_residual_stress_on_a_piecewise_linear_curve():
    strain = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0]) * 1e-4
    stress = np.array([0.0, 2.0, 3.0, 2.0, 1.0, 0.5]) * 1e6
    assert peak(strain, stress) == (3e6, 2e-4, 2)
    assert residual_stress(strain, stress, 4e-4) == pytest.approx(1e6)
    assert residual_stress(strain, stress, 3.5e-4) == pytest.approx(1.5e6)  # interpolated
    assert math.isnan(residual_stress(strain, stress, 6e-4))  # not reached


def test_the_empirical_curve_compares_with_itself_exactly():
    e = EXPERIMENT_CA
    strain = np.linspace(0.0, 3 * e.peak_strain, 301)
    stress = empirical_compression_curve(strain, e.peak_stress, e.peak_strain, e.chi, e.beta)
    out = compare_with_experiment(strain, stress, e)
    assert abs(out["peak_stress_rel_error"]) < 1e-12
    assert abs(out["peak_strain_rel_error"]) < 1e-12
    assert out["curve_rms_rel_error"] < 1e-12
    summary = analyse({"strain": strain, "stress": stress, "cracks_total": np.zeros_like(strain)},
                      "compression", e)  # fmt: skip
    assert summary["residual_stress_2x_peak_mpa"] == pytest.approx(
        empirical_compression_curve(2 * e.peak_strain, e.peak_stress, e.peak_strain, e.chi, e.beta) / 1e6,
        rel=1e-3,
    )


# -- protocols on a small specimen -------------------------------------------------------------------


@pytest.fixture(scope="module")
def specimen_file(tmp_path_factory, device):
    """The small cylinder of the specimen tests (Φ30 × 30 mm, 8 % clumps D, 8 % fine), bonded."""
    from test_specimen_build import SMALL

    from warpdem.record import save_checkpoint
    from warpdem.specimen.build import build_specimen

    folder = tmp_path_factory.mktemp("loading")
    result = build_specimen(SMALL, seed=3, template_cache=str(folder / "templates"), progress=False,
                            device=device)  # fmt: skip
    path = folder / "small.h5"
    save_checkpoint(path, result.model, result.state, extra_attrs={"preset": "small", "seed": 3})
    return path


def _load(path, device):
    from warpdem.record import load_checkpoint

    model, state, _ = load_checkpoint(path, device)
    return model, state


def test_radial_displacement_ignores_a_sideways_drift_of_the_specimen():
    """Compression maps show u_r: a uniform lateral expansion u = e (x, y) gives u_r = e r, also when the
    whole specimen drifts sideways as well (the drift is removed, not shown as one-sided bulging)."""
    from warpdem.loading.report import displacement_component

    rng = np.random.default_rng(3)
    angle, radius = rng.uniform(0, 2 * np.pi, 400), np.sqrt(rng.uniform(0, 1, 400)) * 0.036
    x0 = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(0, 0.15, 400)])
    x0 = np.vstack([x0, [[0.05, 0.05, 0.0]]])  # a platen pebble far off: not part of the specimen's mean
    phase = np.full(len(x0), int(Phase.MORTAR))
    phase[-1] = int(Phase.PLATEN)
    x0[:400, :2] -= x0[:400, :2].mean(axis=0)  # the specimen's centroid on the axis
    expansion, drift = 1e-3, np.array([2e-5, -1e-5])
    u = np.zeros_like(x0)
    u[:400, :2] = expansion * x0[:400, :2] + drift
    u[-1, :2] = [1e-3, 1e-3]
    results = {"options": {"test": "compression"}, "x_start": x0, "particle_phase": phase}
    value, label = displacement_component(results, u)
    centre = 0.5 * (x0[:400].min(axis=0) + x0[:400].max(axis=0))
    r = np.linalg.norm(x0[:400, :2] - centre[:2], axis=1)
    # The bounding-box centre is within a few mm of the centroid, so u_r = e (r + small offset term).
    np.testing.assert_allclose(
        value[:400],
        expansion * np.einsum("ij,ij->i", x0[:400, :2], (x0[:400, :2] - centre[:2])) / r,
        rtol=1e-9,
        atol=1e-12,
    )
    assert "radial" in label


def test_tension_protocol_bonds_the_platens_stronger_and_stiffer(specimen_file, device):
    from warpdem.loading import LoadingOptions, prepare_specimen

    model, state = _load(specimen_file, device)
    n = model.bonds.count
    facts = prepare_specimen(model, state, LoadingOptions(test="tension", platen_glue="spring"))
    classes = model.bonds.contact_class.numpy()
    wall = classes == ContactClass.WALL
    assert facts["platen_bonds_added"] == np.count_nonzero(wall) == model.bonds.count - n > 20
    tensile = model.bonds.tensile.numpy()
    mortar = classes == ContactClass.MORTAR
    # 100x strength: the ratio of means is 100 up to the 3 % random variation of each set.
    assert tensile[wall].mean() / tensile[mortar].mean() == pytest.approx(100.0, rel=0.03)
    v = state.body_v.numpy()
    assert v[facts["platen_top"]][2] == pytest.approx(2.5e-4)
    assert v[facts["platen_bottom"]][2] == pytest.approx(-2.5e-4)
    assert facts["area_m2"] == pytest.approx(math.pi * 0.015**2, rel=0.03)
    # Free bodies start on the velocity field of uniform straining between the platens (no start-up
    # stress wave): linear in z, -v at the bottom platen, +v at the top one.
    z = state.body_q.numpy()[:, 2]
    free = model.body_inv_mass.numpy() > 0.0
    zb, zt = z[facts["platen_bottom"]], z[facts["platen_top"]]
    expected = 2.5e-4 * (2.0 * (z[free] - zb) / (zt - zb) - 1.0)
    np.testing.assert_allclose(v[free, 2], expected, rtol=1e-12, atol=1e-18)
    assert np.all(v[free, :2] == 0.0)
    # and at rest with the option off
    model, state = _load(specimen_file, device)
    prepare_specimen(model, state, LoadingOptions(test="tension", initial_velocity_field=False))
    assert np.all(state.body_v.numpy()[model.body_inv_mass.numpy() > 0.0] == 0.0)


def test_compression_protocol_sets_platen_friction_and_no_platen_bonds(specimen_file, device):
    from warpdem.loading import LoadingOptions, prepare_specimen

    model, state = _load(specimen_file, device)
    facts = prepare_specimen(model, state, LoadingOptions(test="compression"))
    friction = model.particle_friction.numpy()
    assert np.all(friction[model.particle_phase.numpy() == Phase.PLATEN] == 0.15)
    assert facts["platen_bonds"] == 0
    assert state.body_v.numpy()[facts["platen_top"]][2] == pytest.approx(-2.5e-3)
    # The escape radius (LoadingOptions.ignore_escaped): a largest radius beyond the specimen particles'
    # reach from the axis, and nothing has escaped at the start
    from warpdem.loading.protocol import escaped_particles

    specimen = model.particle_phase.numpy() != Phase.PLATEN
    x, r = state.particle_x.numpy()[specimen], model.particle_radius.numpy()[specimen]
    reach = np.hypot(x[:, 0], x[:, 1]) + r
    assert facts["escape_radius_m"] == pytest.approx(reach.max() + r.max(), rel=1e-12)
    assert escaped_particles(model, state, facts["escape_radius_m"]) == 0
    kept = LoadingOptions(test="compression", ignore_escaped=False)
    off = prepare_specimen(*_load(specimen_file, device), kept)
    assert off["escape_radius_m"] is None


def test_mass_scaling_multiplies_masses_and_the_automatic_step_by_its_square_root(specimen_file, device):
    from warpdem.loading import LoadingOptions, prepare_specimen
    from warpdem.solver import Solver

    dts = []
    for scale in (1.0, 100.0):
        model, state = _load(specimen_file, device)
        mass0 = model.body_mass.numpy().copy()
        facts = prepare_specimen(model, state, LoadingOptions(test="compression", mass_scale=scale))
        assert facts["mass_scale"] == scale
        np.testing.assert_allclose(model.body_mass.numpy(), scale * mass0, rtol=1e-15)
        inv = model.body_inv_mass.numpy()
        kinematic = inv == 0.0
        assert kinematic.sum() == 2  # the platens stay kinematic
        np.testing.assert_allclose(inv[~kinematic] * model.body_mass.numpy()[~kinematic], 1.0, rtol=1e-14)
        solver = Solver(model)
        solver.prepare(state)
        dts.append(float(state.dt.numpy()[0]))
    # dt = f min sqrt(m / K): masses x 100 -> dt x 10, up to the solver's 20-bit rounding of dt
    assert dts[1] / dts[0] == pytest.approx(10.0, rel=1e-5)


def test_tension_run_is_quasi_static_before_the_peak_and_counts_every_failure(
    specimen_file, device, tmp_path
):  # noqa: E501
    """Rate x 40 on the small specimen: before the peak the two platens carry the same force (mean
    imbalance < 10 %), the contact-based strain follows the platen displacement (stiff glued platens:
    within 3 %),
    the stress rises then falls (the stop rule ends the run past 3 x the peak strain), and every crack
    event is a bond that is no longer intact."""
    from warpdem.loading import LoadingOptions, LoadingRun, loading_solver_options

    model, state = _load(specimen_file, device)
    # Blocks and measurements of 50 steps: at x 40 the default 100 give this small specimen 18-20
    # samples up to its peak, at the quasi-static guard's minimum of 20, so the guard would decide the
    # run on its sampling alone (measured: 36 samples with 50).
    options = LoadingOptions(test="tension", rate_factor=40.0, measure_every=50)
    run = LoadingRun(model, state, options, tmp_path, loading_solver_options(steps_per_block=50))
    progress = run.run(progress=False)
    series, cracks = run.arrays()
    assert progress["status"] == "finished" and "peak strain" in progress["stop_reason"]
    k = int(np.argmax(series["stress"]))
    pre = slice(len(series["stress"]) // 4, k)  # after the start-up wave, before the peak
    # Single-step force samples carry the elastic waves of a x40 rate: the mean imbalance is the check
    # (measured 0.011); a platen lagging the other would show as a steady offset.
    assert np.mean(series["platen_imbalance"][pre]) < 0.10
    np.testing.assert_allclose(series["strain"][pre], series["strain_platen"][pre], rtol=0.03)
    assert series["strain"][-1] >= 3 * series["strain"][k]
    assert series["stress"][-1] < 0.9 * series["stress"][k]
    final_counts = run.bond_counts()
    failed = final_counts["residual"] + final_counts["broken"]
    assert len(cracks["bond"]) == failed == series["cracks_total"][-1]
    assert series["cracks_tensile"][-1] > series["cracks_shear"][-1]  # tension breaks bonds in tension
    # The quasi-static guard passes this run (issue 20): measured KE/W 2.4e-3 at the peak, imbalance 0.008.
    check = progress["quasi_static"]
    assert check["ok"] and check["ke_work_ratio"] < 0.01 and check["platen_imbalance"] < 0.05
    assert check["samples_to_peak"] == k + 1
    # The report and its USD stage (framesPerSecond, extents = ComputeExtent, particle indices, no NaN).
    from warpdem.loading.report import write_report

    summary = write_report(tmp_path)
    assert summary["reached_peak"] is True and summary["status"] == "finished"
    assert summary["peak_stress_mpa"] == pytest.approx(series["stress"][k] / 1e6)
    if (tmp_path / "loading.usdc").exists():
        from test_usd import check_loading_stage

        stage = check_loading_stage(tmp_path)
        assert stage.GetPrimAtPath("/World/states/peak/force_chains").IsValid()


def test_the_automatic_measurement_interval_follows_the_strain(specimen_file, device, tmp_path):
    """measure_every=None: the interval is the steps that strain the specimen by measure_strain at the
    first timestep (2 v / H0 per second), in whole blocks, and the series is sampled at exactly it."""
    from warpdem.loading import LoadingOptions, LoadingRun

    model, state = _load(specimen_file, device)
    options = LoadingOptions(test="compression", measure_strain=4.0e-6, max_steps=1)
    run = LoadingRun(model, state, options, tmp_path)
    run.run(progress=False)
    dt = run.progress["measure_every_dt"]  # the first timestep
    assert dt == pytest.approx(float(run.state.dt.numpy()[0]), rel=0.05)
    expected = 4.0e-6 / (2.0 * options.speed / run.gauge.h0 * dt)
    every = run.measure_every()
    assert every % 100 == 0 and expected <= every < expected + 100
    assert every > 200  # the test means something: not the floor
    np.testing.assert_array_equal(np.diff(run.arrays()[0]["step"]), [every])
    assert run.progress["measure_every"] == every  # kept for a resume


def interrupt_after_measurements(run, count: int) -> None:
    """Make ``run`` behave as if Ctrl-C came right after its ``count``-th measurement."""
    measure = run._measure

    def measure_then_interrupt():
        row = measure()
        if len(run.series["step"]) == count:
            run._on_interrupt(None, None)
        return row

    run._measure = measure_then_interrupt


def test_an_interrupted_run_resumes_to_the_same_results(specimen_file, device, tmp_path):
    """A run stopped by Ctrl-C (simulated after 6 measurements) and resumed from its results.h5 ends
    bit-identical to a run that was never interrupted. This tests the resume (the state, counters and
    schedules it restores). Deterministic mode is what makes it hold on CUDA; on the CPU atomics are
    sequential, so there it would hold without it too (tests/test_deterministic.py has the control arms)."""
    from warpdem.loading import LoadingOptions, LoadingRun
    from warpdem.solver import SolverOptions

    options = LoadingOptions(test="tension", rate_factor=40.0, max_steps=3000)
    solver_options = SolverOptions(deterministic=True)
    model, state = _load(specimen_file, device)
    whole = LoadingRun(model, state, options, tmp_path / "whole", solver_options)
    whole.run(progress=False)

    model, state = _load(specimen_file, device)
    part = LoadingRun(model, state, options, tmp_path / "part", solver_options)
    interrupt_after_measurements(part, 6)
    assert part.run(progress=False)["status"] == "interrupted"
    resumed = LoadingRun.resume(tmp_path / "part", device=device)
    assert resumed.state.step == 5 * whole.measure_every()
    assert resumed.run(progress=False)["status"] == "finished"
    a, ca = whole.arrays()
    b, cb = resumed.arrays()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    np.testing.assert_array_equal(ca["bond"], cb["bond"])
    np.testing.assert_array_equal(whole.state.body_q.numpy(), resumed.state.body_q.numpy())
    # /frames too (issue 20, defect 12): the frame of the state Ctrl-C stopped at is not on the schedule,
    # and the resumed run drops it again, so its frames fall at the uninterrupted run's steps.
    for name in ("step", "strain"):
        np.testing.assert_array_equal(whole.frames[name], resumed.frames[name], err_msg=name)
    np.testing.assert_array_equal(
        np.stack(whole.frames["displacement"]), np.stack(resumed.frames["displacement"])
    )
    assert 5 * whole.measure_every() not in whole.frames["step"]  # the stop frame would show there
    # The solver counters carry over the resume: the same blocks and rebuilds as the uninterrupted run.
    for counter in ("blocks", "rebuilds", "escaped_particles"):
        assert resumed.progress["timing"][counter] == whole.progress["timing"][counter], counter
    # and the escape radius is the specimen's, the same after the resume
    assert resumed.solver_options.escape_radius == whole.solver_options.escape_radius
    assert whole.solver_options.escape_radius == whole.specimen["escape_radius_m"] > 0


def test_cli_run_and_report_write_every_output(specimen_file, device, tmp_path):
    """`warpdem run compression --specimen` (a short run) then `warpdem report`: summary keys, figures and
    a USD stage whose crack instancer shows the cutaway half of the cracks."""
    from warpdem.cli import _saved_run, main
    from warpdem.loading.report import SUMMARY_KEYS

    out = tmp_path / "run"
    args = ["run", "compression", "--specimen", str(specimen_file), "--rate-factor", "20", "--device", device,
            "--out", str(out), "--max-steps", "3000", "--stop-strain-factor", "1.5"]  # fmt: skip
    assert main(args) == 0
    assert _saved_run(out / "results.h5")["options"]["stop_strain_factor"] == 1.5  # the flag reached the run
    summary = json.loads((out / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(summary)
    assert summary["test"] == "compression" and summary["steps"] == 3000
    assert summary["stop_reason"] == "max_steps 3000"
    # 3000 steps at x20 reach 2e-4 of the ~3e-3 peak strain: no peak is claimed (issue 20, defect 11)
    assert summary["reached_peak"] is False and summary["peak_stress_mpa"] is None
    assert summary["max_stress_mpa"] > 0 and summary["quasi_static"]["ok"]
    timing = summary["timing"]  # where the wall time went: phases add up to at most the wall time
    assert timing["blocks"] == 3000 // 100 and timing["advance_seconds"] > 0 and timing["measure_seconds"] > 0
    assert timing["advance_seconds"] + timing["measure_seconds"] <= summary["wall_seconds"]
    for name in ("stress_strain.png", "cracks_vs_strain.png", "crack_maps.png", "displacement_slices.png"):
        assert (out / name).stat().st_size > 10_000
    with pytest.raises(SystemExit, match="exists"):
        main(args)
    # `warpdem report` regenerates what was deleted (a report that did nothing used to pass here)
    written = ["summary.json", "stress_strain.png", "cracks_vs_strain.png", "crack_maps.png",
               "displacement_slices.png"]  # fmt: skip
    if (out / "loading.usdc").exists():
        written.append("loading.usdc")
    for name in written:
        (out / name).unlink()
    assert main(["report", str(out)]) == 0
    for name in written:
        assert (out / name).stat().st_size > 1000, name
    assert json.loads((out / "summary.json").read_text()) == summary
    _check_results_schema(out)
    pytest.importorskip("pxr")
    from test_usd import check_loading_stage

    stage = check_loading_stage(out)
    points = stage.GetPrimAtPath("/World/particles/mortar").GetAttribute("points")
    assert len(points.Get(stage.GetEndTimeCode())) > 0 and stage.GetPrimAtPath("/World/cracks").IsValid()


def _elastic_column_block(device, n=3, m=8):
    """An n x n x m simple-cubic lattice of touching mortar spheres (radius R), all lattice neighbours
    bonded, with a kinematic platen clump of n x n spheres of the same radius touching each end column
    (Phase.PLATEN). No random variation, so every bond has k̄_n Ā exactly."""
    import dataclasses

    from warpdem import MORTAR_CA, ModelBuilder
    from warpdem.bond_params import BOND_CA
    from warpdem.bonds import install_bonds

    r = 1.33e-3
    b = ModelBuilder()
    mat = b.add_material(MORTAR_CA)
    xy = (
        (np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2) - (n - 1) / 2)
        * 2
        * r
    )
    for k in range(m):
        for x, y in xy:
            b.add_sphere((x, y, r + 2 * r * k), r, mat)
    template = b.add_clump_template(np.c_[xy, np.zeros(len(xy))], np.full(len(xy), r))
    b.add_clump(template, (0.0, 0.0, -r), mat, phase=int(Phase.PLATEN), kinematic=True)
    b.add_clump(template, (0.0, 0.0, 2 * r * m + r), mat, phase=int(Phase.PLATEN), kinematic=True)
    model = b.finalize(device)
    state = model.state()
    bond_model = dataclasses.replace(BOND_CA, strength_cv=0.0, modulus_cv=0.0)
    phase = model.particle_phase.numpy()
    from warpdem.bonds import find_bond_pairs

    pairs = find_bond_pairs(model, state, 1e-8)
    specimen = (phase[pairs[:, 0]] != Phase.PLATEN) & (phase[pairs[:, 1]] != Phase.PLATEN)
    install_bonds(model, state, bond_model, pairs=pairs[specimen])
    return model, state, bond_model, r


def test_elastic_block_modulus_matches_the_bond_chain_hand_calculation(device, tmp_path):
    """Tension on an elastic bonded column block, well below failure. Each of the n² columns is a chain
    of m − 1 bonds of stiffness k = k̄_n Ā between two platen bonds 10x stiffer; the contact points sit at
    the bond mid-planes, so the gauge length H₀ = 2 R m spans the m − 1 bonds and half of each platen bond:
    ΔH = (F/k)(m − 1 + 2 · 0.5/10). With σ = n² F / A and A = (2 R n)² (the bounding square),
    E = σ / ε = n² k H₀ / (A (m − 0.9)). The stress–strain slope (least squares over the run) matches it
    within 2 %: measured +1.05 % at this rate (x4) and +0.63 % at x1, so the excess is the dynamics of the
    pull, not the gauge; the gauge's own kinematics are checked exactly by the ratio of contact strain
    to platen strain, (m − 0.9)/(m − 0.8) (lateral bonds carry no axial load in a cubic lattice)."""
    from warpdem.loading import LoadingOptions, LoadingRun

    n, m = 3, 8
    model, state, bond_model, r = _elastic_column_block(device, n, m)
    options = LoadingOptions(test="tension", rate_factor=4.0, max_steps=6000, platen_bond_gap=1e-8,
                             platen_glue="spring")  # fmt: skip
    run = LoadingRun(model, state, options, tmp_path)
    run.run(progress=False)
    series, cracks = run.arrays()
    assert len(cracks["bond"]) == 0  # elastic: nothing broke
    assert run.specimen["platen_bonds_added"] == 2 * n * n  # one glued bond per column end
    geometry = bond_model.geometry(r, r)
    k = bond_model.stiffness(r, r)[0] * geometry.area
    area = (2 * r * n) ** 2
    assert run.specimen["area_m2"] == pytest.approx(area, rel=1e-9)
    expected = n * n * k * (2 * r * m) / (area * (m - 0.9))
    strain, stress = series["strain"][2:], series["stress"][2:]
    slope = np.polyfit(strain, stress, 1)[0]
    assert slope == pytest.approx(expected, rel=0.02)
    ratio = series["strain"][-1] / series["strain_platen"][-1]
    assert ratio == pytest.approx((m - 0.9) / (m - 0.8), rel=2e-3)


def test_rigid_glue_moves_the_end_layers_with_the_platens_and_sums_their_reactions(device, tmp_path):
    """The elastic column block with rigid glue (LoadingOptions.platen_glue): the end layer of each column
    moves exactly with its platen, so the m − 1 bonds between the glued layers take all of the elongation
    of the gauge length H₀ = 2 R m: E = n² k H₀ / (A (m − 1)). The slope matches within 0.5 % (measured
    +0.008 % at x1), which the spring glue's (m − 0.9) would miss by 1.4 %; the reaction must include
    the glued bodies' forces (without them the platens carry nothing), and no platen bond is added."""
    from warpdem.loading import LoadingOptions, LoadingRun

    n, m = 3, 8
    model, state, bond_model, r = _elastic_column_block(device, n, m)
    options = LoadingOptions(test="tension", max_steps=6000, platen_bond_gap=1e-8, platen_glue="rigid")
    run = LoadingRun(model, state, options, tmp_path)
    bottom, top = run.specimen["platen_bottom"], run.specimen["platen_top"]
    q0 = state.body_q.numpy().copy()
    run.run(progress=False)
    series, cracks = run.arrays()
    assert len(cracks["bond"]) == 0
    assert run.specimen["glued_bodies"] == 2 * n * n and run.specimen["platen_bonds_added"] == 0
    moved = state.body_q.numpy() - q0
    glued = np.flatnonzero(model.body_flags.numpy() & 1)
    glued = glued[~np.isin(glued, (bottom, top))]
    assert len(glued) == 2 * n * n
    end = np.where(q0[glued, 2] > q0[:, 2].mean(), top, bottom)
    np.testing.assert_allclose(moved[glued], moved[end], rtol=0, atol=1e-15)  # rigidly with the platen
    np.testing.assert_array_equal(series["strain"], series["strain_platen"])
    k = bond_model.stiffness(r, r)[0] * bond_model.geometry(r, r).area
    area = (2 * r * n) ** 2
    expected = n * n * k * (2 * r * m) / (area * (m - 1))
    slope = np.polyfit(series["strain"][2:], series["stress"][2:], 1)[0]
    assert slope == pytest.approx(expected, rel=0.005)


@pytest.mark.parametrize(
    "options, words",
    [
        (dict(test="compression", platen_glue="rigid"), "platen_glue = 'rigid' applies to tension"),
        (dict(test="tension", platen_glue="glued"), "platen_glue = 'glued'; allowed: spring, rigid"),
        (dict(test="tension", platen_glue="rigid", platen_layer_mass_scale=10.0), "needs platen_glue"),
    ],
)
def test_platen_glue_options_are_checked(options, words):
    from warpdem.loading import LoadingOptions

    with pytest.raises(ValidationError, match=re.escape(words)):
        LoadingOptions(**options)


def test_a_killed_run_resumes_to_the_same_results(specimen_file, device, tmp_path):
    """`kill -9` in the middle of a run, then `--resume`: the same series and cracks as a run that was
    never killed (results.h5 is rewritten atomically every 0.3 s here), and it resumed rather than
    restarted. --deterministic makes this hold on CUDA; on the CPU it tests the resume alone."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import h5py

    base = [sys.executable, "-m", "warpdem", "run", "tension", "--specimen", str(specimen_file), "--device",
            device, "--rate-factor", "40", "--max-steps", "6000", "--deterministic"]  # fmt: skip
    from warpdem.cli import EXIT_NOT_QUASI_STATIC

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")])}
    # The run passes its peak within the 6,000 steps; whether the quasi-static guard passes it (exit 0) or
    # not (EXIT_NOT_QUASI_STATIC: at x 40 this small specimen peaks within about 20 samples) is the run's
    # verdict, which the resumed run must repeat.
    whole = subprocess.run(base + ["--out", str(tmp_path / "whole")], capture_output=True, env=env)
    assert whole.returncode in (0, EXIT_NOT_QUASI_STATIC), whole.stderr
    killed = tmp_path / "killed"
    proc = subprocess.Popen(base + ["--out", str(killed), "--checkpoint-minutes", "0.005"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.time() + 120
    step = 0
    while time.time() < deadline and step < 1000 and proc.poll() is None:
        time.sleep(0.2)
        try:
            with h5py.File(killed / "results.h5", "r") as f:
                step = int(f["series/step"][-1])
        except (OSError, KeyError):
            continue
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 0 < step < 6000
    resumed = subprocess.run(base[:5] + ["--out", str(killed), "--resume", "--device", device],
                             capture_output=True, env=env, text=True)  # fmt: skip
    assert resumed.returncode == whole.returncode, resumed.stderr
    # it resumed (from the killed run's last write, at a measurement after the start), not restarted
    line = next(x for x in resumed.stdout.splitlines() if x.startswith("resuming the tension test"))
    assert int(line.rsplit("at step ", 1)[1]) >= step > 0
    with h5py.File(tmp_path / "whole" / "results.h5", "r") as a, h5py.File(killed / "results.h5", "r") as b:
        for name in a["series"]:
            np.testing.assert_array_equal(a["series"][name][...], b["series"][name][...], err_msg=name)
        np.testing.assert_array_equal(a["cracks/bond"][...], b["cracks/bond"][...])


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "tension", "--out", "X"], "exactly one of --preset"),
        (["run", "tension", "--preset", "CA", "--specimen", "a.h5", "--out", "X"], "exactly one of --preset"),
        (["run", "tension", "--specimen", "missing.h5", "--out", "X"], "does not exist"),
        (["run", "compression", "--preset", "CA", "--rate-factor", "0", "--out", "X"], "--rate-factor = 0.0"),
        (["run", "compression", "--preset", "CA", "--scale", "2", "--out", "X"], "--scale = 2.0"),
        (["run", "tension", "--out", "nowhere", "--resume"], "no results.h5"),
        (["run", "tension", "--preset", "CA", "--mass-scale", "0.5", "--out", "X"], "--mass-scale = 0.5"),
        (
            ["run", "tension", "--specimen", "a.h5", "--bond-radius-multiplier", "1", "--out", "X"],
            "--preset only",
        ),
        (["run", "tension", "--preset", "CA", "--fast", "--rate-factor", "4", "--out", "X"], "either --fast"),
        (["run", "tension", "--out", "X", "--resume", "--fast"], "--fast applies to a new run"),
        (["run", "compression", "--preset", "CA", "--fast", "--out", "X"], "without CUDA give --scale"),
        (["run", "compression", "--preset", "CA", "--platen-layer-mass-scale", "5", "--out", "X"], "tension"),
        (["run", "tension", "--preset", "CA", "--platen-layer-mass-scale", "0.5", "--out", "X"], "= 0.5"),
    ],
)
def test_cli_run_rejects_bad_input_with_a_named_message(args, words, tmp_path, monkeypatch):
    from warpdem.cli import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match=words):
        main([*args, "--device", "cpu"])


def test_timing_counts_each_block_once_over_several_run_calls(specimen_file, device, tmp_path):
    """A LoadingRun continued with a larger max_steps (as bench_loading.py does after its warm-up)
    reports the solver's own block count, not the first call's counted twice."""
    import dataclasses

    from warpdem.loading import LoadingOptions, LoadingRun

    model, state = _load(specimen_file, device)
    options = LoadingOptions(test="compression", rate_factor=40.0, max_steps=400)
    run = LoadingRun(model, state, options, tmp_path / "twice", checkpoint_seconds=1e9)
    run.run(progress=False)
    run.options = dataclasses.replace(options, max_steps=1000)
    run.run(progress=False)
    assert run.progress["timing"]["blocks"] == run.solver.stats["blocks"] == 10
    assert run.progress["timing"]["rebuilds"] == run.solver.rebuild_count


def test_a_steady_measurement_reads_the_device_once(specimen_file, device, tmp_path, monkeypatch):
    """Between two measurements of a loading run, outside the solver's blocks (each makes its own block
    report read, and drains crack events after a block with failures), the run reads the device once:
    the measurement record (kernels/measure.py). Counted over four measurements after a warm-up: every
    ``wp.array.numpy()`` of an array on the run's device and every ``wp.copy`` from it into host memory.
    The record's clock, timestep, kinetic energy and bond counts are the state's own."""
    import dataclasses

    import warp as wp

    from warpdem.loading import LoadingOptions, LoadingRun

    model, state = _load(specimen_file, device)
    # One block per measurement; frames only at the start (a frame reads the positions).
    options = LoadingOptions(test="compression", rate_factor=40.0, max_steps=200, measure_every=100)
    run = LoadingRun(model, state, options, tmp_path, checkpoint_seconds=1e9, frame_strain=1.0)
    run.run(progress=False)  # warm-up: the first measurement, kernel loads, graph capture
    run_device = wp.get_device(device)
    reads, inside_block, after_measurement = [0], [False], []

    numpy, copy = wp.array.numpy, wp.copy

    def counting_numpy(array):
        reads[0] += array.device == run_device and not inside_block[0]
        return numpy(array)

    def counting_copy(dest, src, *args, **kwargs):
        from_device = dest.device.is_cpu and src.device == run_device and not src.device.is_cpu
        reads[0] += from_device and not inside_block[0]
        return copy(dest, src, *args, **kwargs)

    run_block, measure = run.solver.blocks.run_block, run._measure

    def uncounted_block(*args, **kwargs):
        inside_block[0] = True
        try:
            return run_block(*args, **kwargs)
        finally:
            inside_block[0] = False

    def counted_measure():
        row = measure()
        after_measurement.append(reads[0])
        return row

    monkeypatch.setattr(wp.array, "numpy", counting_numpy)
    monkeypatch.setattr(wp, "copy", counting_copy)
    monkeypatch.setattr(run.solver.blocks, "run_block", uncounted_block)
    monkeypatch.setattr(run, "_measure", counted_measure)
    run.options = dataclasses.replace(options, max_steps=600)
    run.run(progress=False)
    monkeypatch.undo()
    assert len(after_measurement) == 4
    assert np.diff(after_measurement).tolist() == [1, 1, 1]
    reading = run.gauge.reading
    assert reading.step == run.state.step == 600
    assert reading.dt == float(run.state.dt.numpy()[0])
    assert reading.kinetic == run.solver.kinetic_energy(run.state) > 0.0
    assert reading.bond_counts == run.solver.bond_counts(run.state)


def test_the_measurement_record_reads_contact_rows_beyond_its_guess_with_a_second_read(device):
    """A record with more contact rows than the last measurement's count plus the margin: the first read
    takes the header, body rows and the guessed rows, a second the rest, and the reading holds every
    row, keys of a 10-million-particle model exact; the next read of as many rows is one copy."""
    from warpdem.kernels import measure as slots
    from warpdem.loading.measurement import ROW_MARGIN, MeasurementRecord

    n = 10_000_000
    record = MeasurementRecord(device, 3, particle_count=n)
    rows = ROW_MARGIN + 5
    record.fit(2 * rows)
    values = np.zeros(record.array.shape[0])
    values[slots.REC_STEP], values[slots.REC_DT], values[slots.REC_ROW_COUNT] = 600, 2.5e-8, rows
    values[slots.RECORD_HEADER : record.rows_start] = [0.1, -4.0, 0.2, 5.0, 0.3, -6.0]
    keys = (n - 1) * n + np.arange(rows, dtype=np.int64)  # near 1e14: float64 holds them exactly
    contacts = np.stack([keys, 1e-3 * np.arange(rows), np.arange(rows) % 2], axis=1)
    values[record.rows_start : record.rows_start + 3 * rows] = contacts.ravel()
    record.array.assign(values)
    copies = []
    copy = record._copy
    record._copy = lambda start, stop: copies.append((start, stop)) or copy(start, stop)
    reading = record.read()
    guessed = record.rows_start + 3 * ROW_MARGIN
    assert copies == [(0, guessed), (guessed, record.rows_start + 3 * rows)]
    assert reading.step == 600 and reading.dt == 2.5e-8
    np.testing.assert_array_equal(reading.body_z, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(reading.body_force_z, [-4.0, 5.0, -6.0])
    np.testing.assert_array_equal(reading.contact_key, keys)
    np.testing.assert_array_equal(reading.contact_z, 1e-3 * np.arange(rows))
    np.testing.assert_array_equal(reading.contact_end, np.arange(rows) % 2)
    copies.clear()
    record.read()
    assert len(copies) == 1
    with pytest.raises(ValueError, match="particle_count = 100000000"):
        MeasurementRecord(device, 2, particle_count=100_000_000)


@pytest.mark.parametrize("test", ["compression", "tension"])
def test_cli_fast_runs_at_the_fast_setting(specimen_file, device, tmp_path, test):
    """`--fast` is the recommended fast setting of each test (FAST_SETTING): compression at a higher
    platen speed, tension the defaults (rigid glue, the frequency step); the run uses it and the summary
    says so."""
    from warpdem.cli import main
    from warpdem.loading import FAST_SETTING
    from warpdem.loading.protocol import DEFAULT_PLATEN_SPEED

    out = tmp_path / "fast"
    args = ["run", test, "--specimen", str(specimen_file), "--fast", "--device", device,
            "--out", str(out), "--max-steps", "200"]  # fmt: skip
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    setting = FAST_SETTING[test]
    assert summary["fast"] is True
    assert summary["rate_factor"] == setting.get("rate_factor", 1.0)
    assert summary["platen_layer_mass_scale"] == setting.get("platen_layer_mass_scale", 1.0)
    expected_speed = setting.get("rate_factor", 1.0) * DEFAULT_PLATEN_SPEED[test]
    assert summary["platen_speed_m_per_s"] == pytest.approx(expected_speed, rel=1e-12)
    from warpdem.cli import _saved_run

    assert _saved_run(out / "results.h5")["solver"]["timestep"] == "frequency"  # the loading default
    assert summary["platen_glue"] == ("rigid" if test == "tension" else "none")


def test_the_loading_defaults_are_the_frequency_step_and_rigid_glue():
    """The loading tests' defaults (docs/loading.md): the frequency rule, rigid glue in tension (spring
    glue when a layer mass scale asks for its layer), the spring glue in the mortar tension test (the
    basis of its calibrations); the generic Solver keeps the conservative rule; an explicit choice wins."""
    from warpdem.loading import LoadingOptions, loading_solver_options
    from warpdem.loading.mortar import mortar_loading_options
    from warpdem.solver import SolverOptions

    assert loading_solver_options().timestep == "frequency" and loading_solver_options().safety == 0.5
    assert loading_solver_options(timestep="conservative").timestep == "conservative"
    assert SolverOptions().timestep == "conservative"
    assert LoadingOptions(test="tension").platen_glue == "rigid"
    assert LoadingOptions(test="tension", platen_layer_mass_scale=10.0).platen_glue == "spring"
    assert LoadingOptions(test="tension", platen_glue="spring").platen_glue == "spring"
    assert LoadingOptions(test="compression").platen_glue == "spring"  # unused there
    mortar = mortar_loading_options("tension", 20.0)
    assert (mortar.platen_glue, mortar.platen_layer_mass_scale) == ("spring", 10.0)
    mortar = mortar_loading_options("tension", 20.0, platen_glue="rigid")
    assert (mortar.platen_glue, mortar.platen_layer_mass_scale) == ("rigid", 1.0)


def test_platen_layer_mass_scale_makes_the_platen_bonded_bodies_heavier(specimen_file, device):
    """Tension: the free bodies bonded to a platen (and only they) get mass and inertia x the factor,
    and the automatic Δt, which their stiff platen bonds set, grows."""
    from warpdem.loading import LoadingOptions, prepare_specimen
    from warpdem.loading.protocol import platen_layer
    from warpdem.solver import Solver

    dts, masses = [], []
    for factor in (1.0, 10.0):
        model, state = _load(specimen_file, device)
        mass_before = model.body_mass.numpy().copy()
        options = LoadingOptions(test="tension", platen_layer_mass_scale=factor, platen_glue="spring")
        facts = prepare_specimen(model, state, options)
        layer = platen_layer(model, facts["platen_bottom"], facts["platen_top"])
        ratio = model.body_mass.numpy() / mass_before
        assert len(layer) > 0
        np.testing.assert_allclose(ratio[layer], factor, rtol=1e-12)
        np.testing.assert_array_equal(np.delete(ratio, layer), 1.0)
        solver = Solver(model)
        solver.prepare(state)
        dts.append(float(state.dt.numpy()[0]))
        masses.append(ratio)
    assert dts[1] > 1.5 * dts[0]
    with pytest.raises(ValidationError, match="applies to tension"):
        LoadingOptions(test="compression", platen_layer_mass_scale=2.0)


def _check_results_schema(out):
    """results.h5 holds a loadable checkpoint and consistent series, cracks and frames (docs/loading.md)."""
    import h5py

    from warpdem.events import EVENT_FIELDS
    from warpdem.loading import read_results
    from warpdem.loading.run import SERIES_COLUMNS
    from warpdem.record import load_checkpoint

    results = read_results(out)
    n = len(results["series"]["step"])
    assert set(results["series"]) == set(SERIES_COLUMNS) and n >= 2
    assert all(len(v) == n for v in results["series"].values())
    assert np.all(np.diff(results["series"]["step"]) > 0)
    assert set(results["cracks"]) == set(EVENT_FIELDS)
    k = len(results["cracks"]["step"])
    assert all(len(v) == k for v in results["cracks"].values())
    assert k == results["series"]["cracks_total"][-1]
    model, state, _ = load_checkpoint(out / "results.h5")
    assert state.step == int(results["series"]["step"][-1])
    with h5py.File(out / "results.h5", "r") as f:
        frames = f["frames/displacement"]
        assert frames.shape == (len(results["frames"]["step"]), model.particle_count, 3)
        assert frames.dtype == np.float32
        assert f["frames/step"][-1] == state.step  # the state the run stopped at
    for key in ("options", "meta", "specimen", "progress"):
        assert isinstance(results[key], dict)


def test_an_unstable_run_stops_with_a_message_and_keeps_its_records(specimen_file, device, tmp_path):
    """A timestep far above the critical one blows up: the run stops with the solver's message (step and
    body), keeps what it measured in results.h5 with status "unstable", and refuses to resume."""
    from warpdem.loading import LoadingOptions, LoadingRun, read_results
    from warpdem.solver import SolverOptions

    model, state = _load(specimen_file, device)
    run = LoadingRun(model, state, LoadingOptions(test="tension", rate_factor=40.0), tmp_path,
                     SolverOptions(dt=2e-6, steps_per_block=1))  # fmt: skip
    progress = run.run(progress=False)
    assert progress["status"] == "unstable"
    assert "step" in progress["stop_reason"]
    saved = read_results(tmp_path)
    assert saved["progress"]["status"] == "unstable" and len(saved["series"]["step"]) >= 1
    with pytest.raises(RuntimeError, match="unstable"):
        LoadingRun.resume(tmp_path, device=device)
