"""The mortar tests (issue 17): mortar-only specimens, the elastic modulus of the cube and the prism
against the bond network's affine estimate, the statics of the short-beam shear set-up on an elastic
beam, and an end-to-end CPU run through the CLI.

Small specimens (scale 0.3: a 12 mm cube, a 12 x 12 x 48 mm prism, a 36 x 12 x 12 mm beam) keep each
run within a minute on one CPU core.
"""

import json
import math

import numpy as np
import pytest
from test_loading import interrupt_after_measurements

from warpdem.bond_params import ContactClass
from warpdem.calibration import Calibration
from warpdem.loading import LoadingOptions, LoadingRun
from warpdem.model import Phase
from warpdem.specimen.elasticity import affine_stiffness, isotropic_affine_moduli
from warpdem.specimen.mortar import MORTAR_TESTS, ShearPlates, build_mortar_specimen, mortar_container
from warpdem.validation import ValidationError

SCALE = 0.3
#: Bonds 20 x stronger than the mortar's: the elastic tests stay far from any bond failure.
ELASTIC = Calibration("elastic", "CA", 1.6, {"tensile": 20.0, "compressive": 20.0, "cohesion": 20.0})


def _small_strain_modulus(series, fraction=0.3):
    """Least-squares slope of stress against strain over the last (1 - fraction) of the loading (the
    first part holds the start-up transient of the platens)."""
    strain, stress = series["strain"], series["stress"]
    sel = strain >= fraction * strain.max()
    return float(np.polyfit(strain[sel], stress[sel], 1)[0])


def test_mortar_containers_and_bad_names():
    assert (MORTAR_TESTS["compression"].length, MORTAR_TESTS["compression"].height) == (0.04, 0.04)
    assert (MORTAR_TESTS["tension"].width, MORTAR_TESTS["tension"].height) == (0.04, 0.16)
    assert (MORTAR_TESTS["shear"].length, MORTAR_TESTS["shear"].height) == (0.12, 0.04)
    assert mortar_container("tension", 0.5).height == pytest.approx(0.08)
    with pytest.raises(ValidationError, match="test"):
        mortar_container("bending")
    with pytest.raises(ValidationError, match="mortar"):
        build_mortar_specimen("compression", "MC")
    with pytest.raises(ValidationError, match="gap"):
        ShearPlates(gap=-1e-3)


def test_mortar_only_specimens_keep_the_top_trim_and_the_concrete_trims_at_random():
    """The mortar-only surplus (1.30) is meant to come off the top; the concrete's default is "random"
    (docs/specimen.md, "Axial profile"). An explicit press_trim still wins."""
    from warpdem.specimen.mortar import MORTAR_ONLY_TRIM, mortar_options
    from warpdem.specimen.options import specimen_options

    assert MORTAR_ONLY_TRIM == "top"
    for test in MORTAR_TESTS:
        assert mortar_options(test).press.trim == "top"
    assert mortar_options("compression", press_trim="random").press.trim == "random"
    assert specimen_options("CA").press.trim == specimen_options("CB").press.trim == "random"


def test_shear_plate_layout_at_full_size():
    geo = ShearPlates().geometry(MORTAR_TESTS["shear"])
    assert geo["load_width_m"] == pytest.approx(0.040)
    assert geo["gap_m"] == pytest.approx(0.002)
    assert geo["support_width_m"] == pytest.approx(0.038)
    assert geo["support_x_m"] == pytest.approx((0.022, 0.060))
    assert geo["sheared_section_m2"] == pytest.approx(0.04 * 0.04)
    with pytest.raises(ValidationError, match="supports"):
        ShearPlates(load_width=0.1, gap=0.01).geometry(MORTAR_TESTS["shear"])


@pytest.fixture(scope="module")
def prism_tension(tmp_path_factory):
    """An elastic 12 x 12 x 48 mm prism pulled to a strain of ~5e-5 between glued platens."""
    result = build_mortar_specimen("tension", "MA", scale=SCALE, seed=1, calibration=ELASTIC)
    network = affine_stiffness(result.model, result.state)
    options = LoadingOptions(test="tension", rate_factor=20.0, max_steps=6000)
    run = LoadingRun(result.model, result.state, options, tmp_path_factory.mktemp("prism"))
    run.run(progress=False)
    series, _ = run.arrays()
    return result, network, series


def test_mortar_specimen_is_mortar_only(prism_tension):
    result, _, _ = prism_tension
    s = result.summary
    phase = result.model.particle_phase.numpy()
    assert s["clumps"] == 0 and s["fine_aggregates"] == 0
    assert set(np.unique(phase)) == {int(Phase.MORTAR), int(Phase.PLATEN)}
    np.testing.assert_allclose(result.model.particle_radius.numpy()[phase == Phase.MORTAR], 1.33e-3)
    # The container fills at the compacted density (MORTAR_ONLY_SURPLUS): the compacted column stands
    # above the trim height, so the trim, not a shortage of spheres, sets the top. With the concrete's
    # surplus (1.08) this prism lost 1 sphere of about 380 to the trim and a full-size prism was 13 % short of
    # its top (docs/calibration.md, "Filling the container"); measured here 39 removed, 417 kept.
    assert s["mortar_removed"] >= 0.01 * s["mortar"]
    assert 56.0 < s["volume_fraction_percent"]["mortar_solid"] < 66.0  # measured 59.5
    assert abs(s["height_mm"] - 48.0) < 1.0  # measured 47.96 (the press stops 0.15 mm + a jitter above)
    # Every specimen bond is mortar-mortar (no ITZ without aggregate).
    classes = result.model.bonds.contact_class.numpy()
    assert set(np.unique(classes)) <= {int(ContactClass.MORTAR), int(ContactClass.WALL)}


def test_prism_modulus_against_the_bond_network(prism_tension):
    """Small-strain modulus of the glued prism against the affine estimate of its bond network.

    The affine field over-estimates the stiffness of a disordered network (the particles relax
    non-affinely), and glued ends lie between uniaxial stress (E_z) and uniaxial strain (M_zz): the
    measured modulus must be below M_zz (rigorous). Measured (seed 1, 395 spheres, 6.0 bonded
    neighbours per sphere, capped platens): E = 41.1 GPa against E_z = 44.0 and M_zz = 45.5 GPa
    (0.93). The lower bound 0.25 E_z only catches a broken gauge or area (a factor of 2 or more): with
    the top end glued at 23 pairs (before seating) the same prism measured 14.5 GPa, so at this size
    the end condition, not the network, sets most of the gap below the bound (docs/calibration.md).
    """
    _, network, series = prism_tension
    assert series["cracks_total"][-1] == 0  # elastic
    assert series["strain"].max() > 1e-5
    e = _small_strain_modulus(series)
    ratio = e / network["E_z"]
    print(f"prism: E = {e / 1e9:.2f} GPa, affine E_z = {network['E_z'] / 1e9:.2f}, M_zz = "
          f"{network['M_zz'] / 1e9:.2f} GPa, ratio {ratio:.3f}")  # fmt: skip
    assert 0.25 * network["E_z"] < e < network["M_zz"]
    # Gravity compaction leaves more bonds along z than an isotropic fabric: the full tensor's E_z is
    # above the isotropic formula's E of the same A and B (measured 44.0 against 32.9 GPa).
    iso = isotropic_affine_moduli(network["A"], network["B"])
    assert network["E_z"] > iso["E"]


class _Array:
    def __init__(self, values):
        self.values = values

    def numpy(self):
        return self.values


def test_affine_stiffness_of_an_isotropic_network_is_the_closed_form():
    """20,000 bonds with random isotropic directions: the tensor of affine_stiffness gives the isotropic
    closed form's E, ν and M (λ = (A - B)/15, μ = (2A + 3B)/30) within the sampling error of the
    directions (measured 0.5 %; tolerance 2 %)."""
    from types import SimpleNamespace

    rng = np.random.default_rng(0)
    n = 20_000
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    x = np.zeros((2 * n, 3))
    x[1::2] = normals * 2.66e-3
    kn = 7.67e12
    bonds = SimpleNamespace(
        i=_Array(np.arange(0, 2 * n, 2)), j=_Array(np.arange(1, 2 * n, 2)),
        contact_class=_Array(np.zeros(n, int)),
        radius=_Array(np.full(n, 1.33e-3)), kn=_Array(np.full(n, kn)), ks=_Array(np.full(n, kn / 2.4)),
    )  # fmt: skip
    model = SimpleNamespace(bonds=bonds, particle_phase=_Array(np.zeros(2 * n, int)),
                            particle_radius=_Array(np.full(2 * n, 1.33e-3)))  # fmt: skip
    net = affine_stiffness(model, SimpleNamespace(particle_x=_Array(x)), volume=1e-3)
    iso = isotropic_affine_moduli(net["A"], net["B"])
    assert net["E_z"] == pytest.approx(iso["E"], rel=0.02)
    assert net["M_zz"] == pytest.approx(iso["M"], rel=0.02)
    assert net["nu_zx"] == pytest.approx(iso["nu"], rel=0.05)
    # K_s / K_n = 1 / (2 (1 + 0.2)) = 1/2.4: ν = λ / (2 (λ + μ)) = (A - B) / (4A + B) = 0.13208.
    assert iso["nu"] == pytest.approx(0.13208, abs=1e-5)


def test_cube_modulus_against_the_bond_network(tmp_path):
    """A 20 mm cube (scale 0.5: a 12 mm cube has too few spheres per edge to pack) in compression
    between capped frictional platens: the prism's bounds. Measured (seed 2): E = 27.3 GPa against
    E_z = 32.2 and M_zz = 33.5 GPa (0.85)."""
    result = build_mortar_specimen("compression", "MA", scale=0.5, seed=2, calibration=ELASTIC)
    network = affine_stiffness(result.model, result.state)
    run = LoadingRun(result.model, result.state, LoadingOptions(test="compression", rate_factor=20.0,
                                                                max_steps=6000), tmp_path)  # fmt: skip
    run.run(progress=False)
    series, _ = run.arrays()
    assert series["cracks_total"][-1] == 0
    e = _small_strain_modulus(series)
    print(f"cube: E = {e / 1e9:.2f} GPa, affine E_z = {network['E_z'] / 1e9:.2f}, M_zz = "
          f"{network['M_zz'] / 1e9:.2f} GPa")  # fmt: skip
    assert 0.25 * network["E_z"] < e < network["M_zz"]


def _section_shear(model, state, x_cut: float) -> float:
    """Vertical force [N] that the particles with x > x_cut exert, through the intact bonds crossing the
    plane x = x_cut, on those with x < x_cut (bond normal force from the elongation, Eq. 22, plus the
    stored shear force)."""
    b = model.bonds
    i, j = b.i.numpy(), b.j.numpy()
    x = state.particle_x.numpy()
    phase = model.particle_phase.numpy()
    intact = state.bond_status.numpy() == 0
    spec = (phase[i] != Phase.PLATEN) & (phase[j] != Phase.PLATEN)
    crossing = intact & spec & ((x[i, 0] < x_cut) != (x[j, 0] < x_cut))
    i, j = i[crossing], j[crossing]
    r = model.particle_radius.numpy()
    d = x[j] - x[i]
    dist = np.linalg.norm(d, axis=1)
    n = d / dist[:, None]
    area = np.pi * b.radius.numpy()[crossing] ** 2
    fn = b.kn.numpy()[crossing] * area * (b.overlap0.numpy()[crossing] - (r[i] + r[j] - dist))
    force_on_j = -fn[:, None] * n + state.bond_shear.numpy()[crossing]
    # Force on the left member: -force_on_j if j is on the right, force_on_j if j is on the left.
    left_is_j = x[j, 0] < x_cut
    on_left = np.where(left_is_j[:, None], force_on_j, -force_on_j)
    return float(on_left[:, 2].sum())


def test_shear_setup_statics_on_an_elastic_beam(tmp_path):
    """Short-beam set-up on an elastic beam (bonds 20 x stronger): the loading plate's reaction P is
    carried half by each support, so the shear force on each sheared section (mid-gap) is P/2, and by
    symmetry zero at mid-span. The DEM beam is random, so it is symmetric only on average, and a few
    dozen bonds cross a 12 x 12 mm section: measured (seed 0, P = 1435 N) 0.503 P and 0.496 P on the two
    sections and 0.028 P at mid-span (with the seated, capped plates: P = 1667 N, 0.494 P, 0.506 P and
    0.017 P). Tolerances: 0.08 P on the sections, 0.1 P at mid-span (a support
    carrying the whole load, or a section force from a wrong bond force sign, misses by 0.5 P)."""
    plates = ShearPlates()
    result = build_mortar_specimen("shear", "MA", scale=SCALE, seed=0, calibration=ELASTIC, plates=plates)
    geo = result.summary["shear_plates"]
    options = LoadingOptions(test="shear", rate_factor=5.0, max_steps=5000)
    run = LoadingRun(result.model, result.state, options, tmp_path)
    run.run(progress=False)
    series, _ = run.arrays()
    assert series["cracks_total"][-1] == 0
    # P from the top plate's reaction: "stress" is P / (2 b h).
    area = run.specimen["area_m2"]
    assert area == pytest.approx(2 * geo["sheared_section_m2"], rel=0.05)
    p_top = series["stress_top"][-1] * area
    p_bottom = series["stress_bottom"][-1] * area
    assert p_top > 0
    assert p_bottom == pytest.approx(p_top, rel=0.05)  # the supports together carry the load
    x_gap = geo["load_plate_x_m"][1] + 0.5 * geo["gap_m"]
    v_left = _section_shear(result.model, run.state, -x_gap)
    v_right = _section_shear(result.model, run.state, x_gap)
    v_mid = _section_shear(result.model, run.state, 0.0)
    print(f"P = {p_top:.1f} N; V(-gap) = {v_left / p_top:+.3f} P, V(+gap) = {v_right / p_top:+.3f} P, "
          f"V(0) = {v_mid / p_top:+.3f} P")  # fmt: skip
    # The left part is pushed up by its support: the right part pulls it down by P/2, and vice versa.
    assert -v_left == pytest.approx(0.5 * p_top, abs=0.08 * p_top)
    assert v_right == pytest.approx(0.5 * p_top, abs=0.08 * p_top)
    assert abs(v_mid) < 0.1 * p_top


def test_cli_mortar_shear_end_to_end(tmp_path):
    """``warpdem run mortar-shear`` on a small beam to failure: the report files, a cohesion with the
    target beside it, and a failure (cracks, a stress drop) before the strain cap."""
    from warpdem.cli import main

    out = tmp_path / "shear"
    code = main(["run", "mortar-shear", "--mortar", "MA", "--scale", "0.3", "--rate-factor", "40",
                 "--seed", "3", "--device", "cpu", "--out", str(out),
                 "--timestep", "conservative"])  # fmt: skip
    assert code == 0
    for name in ("results.h5", "summary.json", "stress_strain.png", "cracks_vs_strain.png"):
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["test"] == "shear" and summary["status"] == "finished"
    # 3 x the peak strain, or the 2 % strain cap when the peak comes after 0.67 % (measured 0.65 %)
    assert summary["stop_reason"] in ("3 x peak strain", "strain cap 0.02")
    m = summary["mortar"]
    assert m["quantity"] == "c" and m["target_mpa"] == 9.73
    assert m["model_mpa"] == pytest.approx(summary["peak_stress_mpa"]) and m["model_mpa"] > 0.3
    assert summary["cracks_total"] > 0
    # Failed: the stress at the end is below the peak (the run stops past it, at 3 x its strain or the cap).
    from warpdem.loading import read_results

    assert read_results(out)["series"]["stress"][-1] / 1e6 < 0.9 * summary["peak_stress_mpa"]
    assert math.isfinite(m["rel_error"])


def test_cli_mortar_test_takes_the_timestep_rule(tmp_path):
    """``--timestep`` / ``--timestep-safety`` reach a mortar test's solver (its checkpoint keeps them), a
    ``--resume`` with other settings is refused by name, and ``--deterministic`` is refused instead of
    ignored."""
    import h5py

    from warpdem.cli import main

    out = tmp_path / "cube"
    code = main(["run", "mortar-compression", "--mortar", "MA", "--scale", "0.3", "--rate-factor", "10",
                 "--max-steps", "100", "--timestep", "frequency", "--timestep-safety", "0.4",
                 "--device", "cpu", "--out", str(out)])  # fmt: skip
    assert code == 0
    with h5py.File(out / "results.h5") as f:
        attrs = dict(f["checkpoint/solver_options"].attrs)
    assert attrs["timestep"] == "frequency" and attrs["safety"] == pytest.approx(0.4)
    # --resume keeps the run's own settings: another rule (or --deterministic) is refused by name
    resume = ["run", "mortar-compression", "--resume", "--device", "cpu", "--out", str(out)]
    with pytest.raises(SystemExit, match=r"--timestep conservative \(the run's: frequency\)"):
        main(resume + ["--timestep", "conservative"])
    with pytest.raises(SystemExit, match="--deterministic True"):
        main(resume + ["--deterministic"])
    with pytest.raises(SystemExit, match="found a compression test"):
        main(["run", "mortar-tension", "--resume", "--device", "cpu", "--out", str(out)])
    with pytest.raises(SystemExit, match="--deterministic applies to the concrete tests"):
        main(["run", "mortar-compression", "--mortar", "MA", "--deterministic", "--device", "cpu",
              "--out", str(tmp_path / "det")])  # fmt: skip


def test_cli_mortar_tension_takes_the_glue_options(tmp_path):
    """``--platen-glue rigid`` reaches a mortar tension test (its summary keeps it; the spring glue's
    layer mass x 10 is not added to it), ``--platen-layer-mass-scale`` reaches the options too (rigid glue
    refuses it, as in the concrete tests), and another mortar test refuses them before it builds anything."""
    import json

    from warpdem.cli import main

    out = tmp_path / "prism"
    code = main(["run", "mortar-tension", "--mortar", "MA", "--scale", "0.3", "--rate-factor", "40",
                 "--max-steps", "100", "--platen-glue", "rigid", "--device", "cpu",
                 "--out", str(out)])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["platen_glue"] == "rigid" and summary["platen_layer_mass_scale"] == 1.0
    with pytest.raises(SystemExit, match="platen_layer_mass_scale = 4 needs platen_glue = 'spring'"):
        main(["run", "mortar-tension", "--mortar", "MA", "--platen-glue", "rigid",
              "--platen-layer-mass-scale", "4", "--device", "cpu", "--out", str(tmp_path)])  # fmt: skip
    with pytest.raises(SystemExit, match="platen_glue = 'rigid' applies to"):
        main(["run", "mortar-shear", "--mortar", "MA", "--platen-glue", "rigid", "--device", "cpu",
              "--out", str(tmp_path / "beam")])  # fmt: skip
    assert not (tmp_path / "beam" / "results.h5").exists()


def test_cli_mortar_argument_errors(tmp_path, capsys):
    from warpdem.cli import main

    with pytest.raises(SystemExit, match="needs --mortar"):
        main(["run", "mortar-tension", "--device", "cpu", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--preset applies to the concrete tests"):
        main(["run", "mortar-tension", "--mortar", "MA", "--preset", "CA", "--device", "cpu",
              "--out", str(tmp_path)])  # fmt: skip
    with pytest.raises(SystemExit, match="--calibration"):
        main(["run", "mortar-tension", "--mortar", "MA", "--calibration", "nope", "--device", "cpu",
              "--out", str(tmp_path)])  # fmt: skip
    with pytest.raises(SystemExit, match="--mortar applies to the mortar tests"):
        main(
            ["run", "tension", "--mortar", "MA", "--preset", "CA", "--device", "cpu", "--out", str(tmp_path)]
        )


def test_interrupted_shear_test_resumes_to_the_same_results(tmp_path):
    """The shear protocol's state (capped plate offsets in the model, the sheared-section area in the
    run record) survives a Ctrl-C and --resume: deterministic mode ends bit-identical to an
    uninterrupted run."""
    from warpdem.solver import SolverOptions

    options = LoadingOptions(test="shear", rate_factor=40.0, max_steps=2000)
    solver_options = SolverOptions(deterministic=True)
    runs = {}
    for name in ("whole", "part"):
        result = build_mortar_specimen("shear", "MA", scale=SCALE, seed=4)
        runs[name] = LoadingRun(result.model, result.state, options, tmp_path / name, solver_options)
    runs["whole"].run(progress=False)
    part = runs["part"]
    interrupt_after_measurements(part, 6)
    assert part.run(progress=False)["status"] == "interrupted"
    resumed = LoadingRun.resume(tmp_path / "part")
    assert resumed.specimen["area_m2"] == runs["whole"].specimen["area_m2"]
    assert resumed.run(progress=False)["status"] == "finished"
    a, _ = runs["whole"].arrays()
    b, _ = resumed.arrays()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_cli_mortar_tests_check_and_lock_their_output_folder(tmp_path):
    """``run mortar-*`` checks --out before anything is built (a file in its place: one line naming
    --out) and refuses a folder another run holds, as the concrete tests do."""
    from warpdem.cli import main
    from warpdem.io.outdir import OutputLock

    blocked = tmp_path / "a_file"
    blocked.write_text("not a folder")
    with pytest.raises(SystemExit, match="--out"):
        main(["run", "mortar-shear", "--mortar", "MA", "--device", "cpu", "--out", str(blocked)])
    held = tmp_path / "held"
    held.mkdir()
    with OutputLock(held), pytest.raises(SystemExit, match="lock|in use|another"):
        main(["run", "mortar-shear", "--mortar", "MA", "--device", "cpu", "--out", str(held)])


def test_a_run_whose_timestep_outgrows_the_measurement_bound_ends_not_quasi_static(tmp_path):
    """A 12 mm cube at × 40: the automatic timestep grows as the cube cracks, until one solver block (100
    steps) strains it by more than the measurement bound. The run then ends as ``not quasi-static`` with
    exit 3, and its series, summary and figures are written (before, it died with an error and left only
    the last checkpoint). Control: the bound held at the first timestep, since the run started."""
    import json

    import h5py

    from warpdem.cli import main

    out = tmp_path / "nq"
    # the conservative step, which grows as bonds break
    code = main(["run", "mortar-compression", "--mortar", "MA", "--scale", "0.3", "--rate-factor", "40",
                 "--max-steps", "30000", "--device", "cpu", "--out", str(out),
                 "--timestep", "conservative"])  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    assert code == 3 and summary["status"] == "not quasi-static"
    assert "one solver block (100 steps) strains the specimen" in summary["stop_reason"]
    for name in ("stress_strain.png", "cracks_vs_strain.png"):
        assert (out / name).stat().st_size > 10_000, name
    with h5py.File(out / "results.h5", "r") as f:
        steps = f["series"]["step"][...]
        strain = f["series"]["strain"][...]
    assert len(steps) > 10 and int(steps[-1]) == summary["steps"] < 30000
    assert strain[-1] > strain[1] > 0.0  # it loaded the cube before it stopped
