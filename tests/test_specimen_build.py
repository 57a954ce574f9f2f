"""Specimen assembly (warpdem.specimen.build / platens): platen lattice, a small bonded specimen."""

import math

import numpy as np
import pytest

from warpdem.model import Phase
from warpdem.specimen.build import SUMMARY_KEYS, build_specimen
from warpdem.specimen.gradation import Cylinder, Mix, MixComponent, Prism
from warpdem.specimen.platens import platen_pebbles

MM = 1e-3


def _neighbour_distances(p):
    d = np.linalg.norm(p[:, None, :2] - p[None, :, :2], axis=-1)
    np.fill_diagonal(d, np.inf)
    return d


@pytest.mark.parametrize("face", [Cylinder(0.02, 0.04), Prism(0.02, 0.012, 0.03)])
def test_platen_lattice_spacing_overlap_and_coverage(face):
    r = 0.9e-3
    p = platen_pebbles(face, z=0.01, pebble_radius=r, max_overlap=0.45e-3)
    assert np.allclose(p[:, 2], 0.01)
    d = _neighbour_distances(p)
    nearest = d.min(axis=1)
    assert np.allclose(nearest, 1.35e-3, rtol=1e-9)  # 2 r - overlap: neighbours overlap by exactly 0.45 mm
    assert np.all(2 * r - d[np.isfinite(d)] <= 0.45e-3 + 1e-12)
    # every point of the end face lies under a pebble
    rng = np.random.default_rng(1)
    if isinstance(face, Cylinder):
        rho = face.radius * np.sqrt(rng.random(4000))
        th = 2 * math.pi * rng.random(4000)
        q = np.column_stack([rho * np.cos(th), rho * np.sin(th)])
    else:
        q = (rng.random((4000, 2)) - 0.5) * np.array([face.length, face.width])
    dq = np.linalg.norm(q[:, None] - p[None, :, :2], axis=-1).min(axis=1)
    assert dq.max() < r


SMALL_MIX = Mix(
    (
        MixComponent("aggregate 4", 8 * MM, 10 * MM, 8.0, "clump", "D"),
        MixComponent("fine aggregate", 4.75 * MM, 8 * MM, 8.0, "sphere", "sphere"),
    ),
    mortar_percent=84.0,
)
SMALL = (Cylinder(0.03, 0.03), SMALL_MIX)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    cache = tmp_path_factory.mktemp("templates")
    return build_specimen(SMALL, seed=3, template_cache=str(cache), progress=False), str(cache)


def test_small_specimen_builds(small):
    res, _ = small
    s = res.summary
    for key in SUMMARY_KEYS:
        assert key in s, key
    model, state = res.model, res.state
    phase = model.particle_phase.numpy()
    x = state.particle_x.numpy()
    r = model.particle_radius.numpy()
    spec = phase != Phase.PLATEN
    # counts add up
    assert (
        s["particles"]
        == model.particle_count
        == s["mortar"] + s["fine_aggregates"] + s["pebbles"] + s["platen_pebbles"]
    )
    assert s["clumps"] >= 1 and s["fine_aggregates"] >= 1 and s["mortar"] > 100
    assert s["platen_pebbles"] == np.count_nonzero(phase == Phase.PLATEN)
    # no interpenetration beyond the limit (0.1 mm: a few percent of the mortar radius)
    assert 0.0 < s["max_overlap_mm"] < 0.1
    # inside the container (radial), above the floor
    c = res.container
    tol = 0.1 * MM
    assert np.all(np.hypot(x[spec, 0], x[spec, 1]) + r[spec] <= c.radius + tol)
    assert np.all(x[spec, 2] - r[spec] >= -tol)
    # height: mortar and fines are trimmed to the target; a clump may stand a little above it
    assert abs(s["height_mm"] - 30.0) < 3.0
    assert abs(s["diameter_mm"] - 30.0) < 0.5
    vf = s["volume_fraction_percent"]
    assert set(vf) == {"aggregate_1", "fine_aggregate", "mortar_solid"}
    # The stone count is the target's rounded to whole stones (gradation.locator_count: N = floor(x +
    # 1/2)) and the diameters are stratified, so the fraction misses the 8 % target by at most half a
    # stone's share plus the stratified draw's spread (one sd: sqrt(N) 3 d^2 w / sqrt(12) over N d^3 with
    # stratum width w = 2 mm / N, 0.6 % of the total for N = 10; 2 % is 3 sd). Measured (2026-12-17,
    # CPU): 8.415 % from 10 stones of 0.84 % each (x = 9.51 rounded up: 0.49 of a stone).
    stone = vf["aggregate_1"] / s["clumps"]
    assert abs(vf["aggregate_1"] - 8.0) <= 0.5 * stone + 0.02 * 8.0
    assert vf["mortar_solid"] > 20.0
    # bonds with their classes
    classes = s["bond_classes"]
    assert s["bonds"] == model.bonds.count > 0
    assert classes["MORTAR"] > 0 and classes["ITZ"] > 0 and classes["WALL"] == 0
    assert s["contacts_per_particle"] > 0.3
    # platens: kinematic PLATEN clumps below and above the specimen
    flags = model.body_flags.numpy()
    for b in res.platen_bodies:
        assert flags[b] & 1
    zp = x[phase == Phase.PLATEN, 2]
    assert np.isclose(zp.min(), -0.9e-3) and zp.max() > 0.029


def test_small_specimen_axial_profile_and_pictures(small, tmp_path):
    from warpdem.specimen.pictures import write_specimen_pictures

    res, _ = small
    ends = res.summary["axial_profile"]
    assert ends["end_depth_mm"] == pytest.approx(0.1 * res.summary["target_height_mm"])
    # a bonded specimen has bonds across every section; end ratios are over the interior's mean
    assert 0.0 < ends["weakest_plane_capacity_ratio"] <= 1.0
    assert ends["bottom_end_capacity_ratio"] > 0.0 and ends["top_end_capacity_ratio"] > 0.0
    for key in ("solid_fraction_bottom_slab", "solid_fraction_top_slab", "solid_fraction_interior"):
        assert 0.3 < ends[key] < 0.8, key  # a dense packing, not a gas and not above close packing
    profile = res.extra["axial_profile"]  # the summary's numbers come from it; the pictures reuse it
    assert profile.summary(end_depth=0.1 * res.summary["target_height_mm"] * 1e-3) == pytest.approx(ends)
    out = write_specimen_pictures(res.model, res.state, tmp_path / "small", "small", profile)
    for key in ("slice", "profile"):
        assert out[key].stat().st_size > 10_000, key  # a drawn PNG, not an empty figure
    pytest.importorskip("pxr")
    from test_usd import check_stage_in_metres

    phase = res.model.particle_phase.numpy()
    for key, phases in (("usd", None), ("usd_aggregates", {Phase.AGGREGATE, Phase.PLATEN})):
        check_stage_in_metres(out[key], res.model, res.state, phases)
    assert np.count_nonzero(phase == Phase.AGGREGATE) > 0  # so the aggregates' stage has stones


def test_small_specimen_pressed_and_bonded_within_tolerance(small):
    res, _ = small
    s = res.summary
    # the lid presses the packing (clumps included) down to the target height
    assert s["press_steps"] > 0
    assert abs(s["height_mm"] - 30.0) < 0.5  # the height tolerance
    # bonds at gap <= 0.05 x mortar radius: at least the touching pairs
    assert s["bond_gap_tolerance_mm"] == pytest.approx(0.05 * 1.33)
    assert s["contacts_per_particle"] >= s["touching_contacts_per_particle"] > 0.3
    assert s["bonds_per_particle"] == pytest.approx(s["bonds"] / s["particles"])


def test_bond_gap_selects_exactly_the_pairs_within_it(small):
    """The bonding stage's candidate pairs for a bond gap g are exactly the pairs of different bodies
    whose gap (centre distance - R_i - R_j) is <= g, found here by brute force over all 2,158 particles;
    a wider gap takes more pairs (measured 2026-12-17, CPU: 3,094 at the default 0.0665 mm, 4,174 at
    0.3 mm)."""
    from warpdem.specimen.build import bond
    from warpdem.specimen.options import DEFAULT_BOND_GAP, specimen_options
    from warpdem.specimen.packing import prepare
    from warpdem.specimen.summary import FinalModel

    res, _ = small
    x, r = res.state.particle_x.numpy(), res.model.particle_radius.numpy()
    body = res.model.particle_body.numpy()
    i, j = np.triu_indices(len(x), 1)
    gap = np.linalg.norm(x[j] - x[i], axis=1) - r[i] - r[j]
    final = FinalModel(res.model, res.state, None, 0, 0.0)
    counts = []
    for g in (DEFAULT_BOND_GAP, 0.3e-3):
        setup = prepare(specimen_options(SMALL, seed=3, bond_gap_tolerance=g, install=False), "cpu")
        network = bond(setup, final)
        hit = (gap <= g) & (body[i] != body[j])
        expected = set(zip(i[hit].tolist(), j[hit].tolist(), strict=True))
        assert {tuple(p) for p in network.pairs.tolist()} == expected
        assert network.bond_model.bond_gap_tolerance == g and network.bonds == 0
        counts.append(len(network.pairs))
    assert counts[0] == res.summary["contacts"] and counts[1] > counts[0]


def test_small_specimen_bonds_use_the_calibrated_radius_multiplier(small):
    from warpdem.bond_params import CALIBRATED_RADIUS_MULTIPLIER

    res, _ = small
    lam = CALIBRATED_RADIUS_MULTIPLIER["CA"]
    assert res.summary["bond_radius_multiplier"] == lam
    b = res.model.bonds
    i, j = b.i.numpy(), b.j.numpy()
    r = res.model.particle_radius.numpy()
    # R̄ = λ̄ sqrt(R_A R_B) (Eq. 1 times λ̄) per bond, to rounding (A, I, J follow from R̄ in the kernels)
    np.testing.assert_allclose(b.radius.numpy(), lam * np.sqrt(r[i] * r[j]), rtol=1e-12)


def test_small_specimen_reproducible(small):
    res, cache = small
    again = build_specimen(SMALL, seed=3, template_cache=cache, progress=False)
    a = res.state.particle_x.numpy()
    b = again.state.particle_x.numpy()
    assert a.shape == b.shape
    assert np.array_equal(np.sort(a, axis=0), np.sort(b, axis=0))
    assert again.summary["bonds"] == res.summary["bonds"]


def _trim_column(n=3000, height=0.05, seed=0):
    """A loose column standing to 1.1 x height [m]: sphere tops, centre z, which are mortar."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.0, 1.1 * height, n)
    r = np.where(rng.random(n) < 0.8, 1.33e-3, 3e-3)
    return z + r, z, r < 2e-3


def test_trim_modes_remove_the_top_rule_count_of_mortar():
    """Every trim mode removes as many mortar spheres as the top rule (top above (1 + margin) H) and no
    other sphere; "top" removes exactly those, "random" draws over the whole height, "upper" only from
    centres above (1 - UPPER_TRIM_FRACTION) H; one generator seed, one choice."""
    from warpdem.specimen.compaction import trim_keep
    from warpdem.specimen.options import UPPER_TRIM_FRACTION

    H, margin = 0.05, 0.03
    top, z, mortar = _trim_column(height=H)
    rule = mortar & (top > H * (1 + margin))
    n = int(np.count_nonzero(rule))
    assert n > 50
    assert np.array_equal(trim_keep(top, z, mortar, H, margin, "top"), ~rule)
    for mode in ("random", "upper"):
        keep = trim_keep(top, z, mortar, H, margin, mode, np.random.default_rng(5))
        removed = ~keep
        assert np.count_nonzero(removed) == n, mode
        assert not np.any(removed & ~mortar), mode
        assert np.array_equal(keep, trim_keep(top, z, mortar, H, margin, mode, np.random.default_rng(5)))
        # not the top rule's spheres: most of the removed ones lie below the trim line
        assert np.count_nonzero(removed & ~rule) > n / 2, mode
    random_removed = ~trim_keep(top, z, mortar, H, margin, "random", np.random.default_rng(5))
    # uniform over the mortar: the removed share below H / 2 is the mortar's share there, 0.47, to 4
    # binomial sds (0.034 at n = 219)
    share = np.count_nonzero(mortar & (z < H / 2)) / np.count_nonzero(mortar)
    assert abs(np.count_nonzero(random_removed & (z < H / 2)) / n - share) < 0.14
    upper_removed = ~trim_keep(top, z, mortar, H, margin, "upper", np.random.default_rng(5))
    assert np.all(z[upper_removed] > H * (1 - UPPER_TRIM_FRACTION))


def test_small_specimen_top_trim_removes_the_default_count(small):
    """The same tiny specimen with trim "top": the packing before the trim is the default's ("random"),
    so it removes the same number of mortar spheres and keeps the same mortar count, but not the same
    spheres. Each summary says which trim made it."""
    res, cache = small
    top = build_specimen(SMALL, seed=3, template_cache=cache, progress=False, press_trim="top")
    assert res.summary["press_trim"] == "random" and top.summary["press_trim"] == "top"
    assert res.summary["mortar_removed"] > 0
    assert top.summary["mortar_removed"] == res.summary["mortar_removed"]
    assert top.summary["mortar"] == res.summary["mortar"]
    assert top.summary["fine_aggregates"] == res.summary["fine_aggregates"]
    assert 0.0 < top.summary["max_overlap_mm"] < 0.1
    q_default = res.state.particle_x.numpy()
    q_top = top.state.particle_x.numpy()
    assert q_default.shape != q_top.shape or not np.array_equal(q_default, q_top)


def test_bad_preset():
    from warpdem.validation import ValidationError

    with pytest.raises(ValidationError):
        build_specimen("XX", progress=False)
    with pytest.raises(ValidationError, match="press_margin"):
        build_specimen("CA", press_margin=0.6, progress=False)


def test_specimen_cli_rejects_bad_arguments(tmp_path):
    from warpdem.cli import main

    with pytest.raises(SystemExit, match="--bond-radius-multiplier = -1.0 is out of range"):
        main(["specimen", "--preset", "CA", "--bond-radius-multiplier", "-1", "--device", "cpu",
              "--out", str(tmp_path / "ca.h5")])  # fmt: skip
    with pytest.raises(SystemExit, match="must end in .h5"):
        main(["specimen", "--preset", "CA", "--device", "cpu", "--out", str(tmp_path / "ca.txt")])
    with pytest.raises(SystemExit, match=r"--mortar-surplus = 0.9 is out of range; allowed: \[1, inf\)"):
        main(["specimen", "--preset", "CA", "--mortar-surplus", "0.9", "--device", "cpu",
              "--out", str(tmp_path / "ca.h5")])  # fmt: skip
    with pytest.raises(SystemExit, match=r"--press-margin = -0.1 is out of range; allowed: \[0, 0.5\]"):
        main(["specimen", "--preset", "CA", "--press-margin", "-0.1", "--device", "cpu",
              "--out", str(tmp_path / "ca.h5")])  # fmt: skip
    with pytest.raises(SystemExit, match=r"--trim = 'bottom' is not allowed; allowed: one of \('top', "):
        main(["specimen", "--preset", "CA", "--trim", "bottom", "--device", "cpu",
              "--out", str(tmp_path / "ca.h5")])  # fmt: skip
    with pytest.raises(SystemExit, match=r"--bond-gap = -1e-05 is out of range; allowed: \[0, inf\)"):
        main(["specimen", "--preset", "CA", "--bond-gap=-1e-5", "--device", "cpu",
              "--out", str(tmp_path / "ca.h5")])  # fmt: skip
    with pytest.raises(SystemExit, match="scale"):
        main(
            [
                "specimen",
                "--preset",
                "CA",
                "--scale",
                "1.5",
                "--device",
                "cpu",
                "--out",
                str(tmp_path / "ca.h5"),
            ]
        )


def test_small_specimen_deterministic_build_is_reproducible(device, tmp_path):
    """With ``deterministic`` the packing sums in a fixed order, so two builds of one seed are the same to
    the bit on any device. Run with WARPDEM_TEST_DEVICE=cuda, this is what atomics break: two GPU builds
    without the flag differ (docs/validation.md). On the CPU Warp's atomics run in a fixed sequential
    order, so two builds without the flag would pass too: there this test shows only that a seeded
    build is repeatable (nothing unseeded, no dependence on timing or thread count)."""
    tiny = (Cylinder(0.022, 0.022), SMALL_MIX)  # 1,000 particles: two builds in ~35 s on the 2-core CPU
    first, second = (
        build_specimen(
            tiny, seed=3, device=device, template_cache=str(tmp_path), progress=False, deterministic=True
        )
        for _ in range(2)
    )
    assert first.summary["deterministic"] and first.summary["bonds"] == second.summary["bonds"] > 0
    for name in ("particle_x", "body_q"):
        assert np.array_equal(getattr(first.state, name).numpy(), getattr(second.state, name).numpy()), name
    for name in ("i", "j", "radius", "tensile", "overlap0"):
        a, b = (getattr(r.model.bonds, name).numpy() for r in (first, second))
        assert np.array_equal(a, b), name


def test_specimen_cli_builds_the_smallest_allowed_specimen(tmp_path, capsys):
    """``warpdem specimen``'s success path at the smallest scale the CLI allows (CA at d_max / 72 mm =
    0.2222: Φ16 x 35 mm, 737 particles; 29 s build, 37 s in all on the shared 2-core CPU, 2026-12-17):
    exit 0, a specimen file that loads with the summary's counts, the pictures, both USD stages in metres
    matching the saved state, and the output lock released."""
    import json

    from warpdem.cli import main
    from warpdem.cli_checks import minimum_scale
    from warpdem.io.outdir import OutputLock
    from warpdem.record import load_checkpoint

    floor = minimum_scale("CA")
    out = tmp_path / "ca.h5"
    args = ["specimen", "--preset", "CA", "--scale", repr(floor), "--seed", "0", "--device", "cpu"]
    assert main([*args, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    summary = json.loads(out.with_suffix(".json").read_text())
    assert f"specimen CA (scale {floor}, seed 0) on cpu: {summary['particles']} particles" in printed
    model, state, _ = load_checkpoint(out, device="cpu")
    assert model.particle_count == summary["particles"] and model.bonds.count == summary["bonds"] > 0
    assert abs(summary["diameter_mm"] - 72.0 * floor) < 2.0  # the container's 16 mm, a pebble's spill
    for name in ("ca_slice.png", "ca_profile.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    pytest.importorskip("pxr")
    from test_usd import check_stage_in_metres

    check_stage_in_metres(tmp_path / "ca.usdc", model, state)
    check_stage_in_metres(tmp_path / "ca_aggregates.usdc", model, state, {Phase.AGGREGATE, Phase.PLATEN})
    OutputLock(tmp_path, name=".ca.h5.lock").acquire().release()  # free again: no run holds it


def test_a_specimen_file_being_built_is_refused_by_its_name(tmp_path, capsys):
    """Two builds of one file are refused before any work, and the refusal names the file (a refusal that
    named the folder read as if the folder were busy, though another file's build there is fine)."""
    from warpdem.cli import main
    from warpdem.cli_checks import minimum_scale
    from warpdem.io.outdir import OutputLock

    out = tmp_path / "ca.h5"
    args = ["specimen", "--preset", "CA", "--scale", repr(minimum_scale("CA")), "--device", "cpu"]
    with OutputLock(tmp_path, name=".ca.h5.lock"), pytest.raises(SystemExit) as refused:
        main([*args, "--out", str(out)])
    err = f"{refused.value}{capsys.readouterr().err}"
    assert f"--out {str(out)!r} is in use by another warpdem run" in err and "another file" in err
    assert not out.exists()
    with OutputLock(tmp_path, name=".ca.h5.lock"):  # another file of the folder is not held by it
        OutputLock(tmp_path, name=".cb.h5.lock", target=tmp_path / "cb.h5").acquire().release()
