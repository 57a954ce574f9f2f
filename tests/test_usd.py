"""USD writer: prims per phase, time-sampled points equal to the state, widths = diameters."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpdem.builder import ModelBuilder
from warpdem.materials import Material
from warpdem.model import Phase
from warpdem.solver import Solver

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

from warpdem.io.usd import PHASE_COLORS, UsdWriter  # noqa: E402

wp.config.quiet = True


def make_model():
    """Spheres (mortar and other) and a two-pebble aggregate clump on a plane: clumps + walls kernels."""
    b = ModelBuilder(gravity=(0.0, 0.0, -9.81))
    m = b.add_material(Material("m", 2200.0, 20.4e9, 0.2, 0.5))
    r = 1.0e-3
    b.add_sphere((0.0, 0.0, r), r, m, velocity=(0.4, 0.0, 0.0), phase=Phase.MORTAR)
    b.add_sphere((3 * r, 0.0, r), 0.8 * r, m, phase=Phase.MORTAR)
    b.add_sphere((r, 2.5 * r, 1.5 * r), 1.2 * r, m)  # Phase.OTHER
    t = b.add_clump_template([[0.0, 0.0, 0.0], [1.5e-3, 0.0, 0.0]], [1.0e-3, 1.0e-3])
    b.add_clump(t, (6 * r, 0.0, r), m, angular_velocity=(0.0, 0.0, 5.0))  # Phase.AGGREGATE
    b.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), m)
    return b.finalize("cpu")


def test_frames_round_trip(tmp_path):
    model = make_model()
    state = model.state()
    solver = Solver(model, steps_per_block=10)
    path = tmp_path / "run.usda"
    positions, times, steps = [], [], []
    colors = np.tile(np.array([[1.0, 0.0, 0.0]], dtype=np.float32), (model.particle_count, 1))
    with UsdWriter(path, model, fps=30) as usd:
        for frame in range(3):
            if frame:
                solver.advance(state, 20)
            assert usd.write_frame(state, colors=colors if frame == 1 else None) == frame
            positions.append(state.particle_x.numpy().copy())
            times.append(state.time)
            steps.append(state.step)
    assert not np.array_equal(positions[0], positions[2])  # the scene moved

    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 30
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == 2
    phase = model.particle_phase.numpy()
    radius = model.particle_radius.numpy()
    present = {Phase.MORTAR: 2, Phase.OTHER: 1, Phase.AGGREGATE: 2}  # the clump is its two pebbles
    for p in Phase:
        prim = stage.GetPrimAtPath(f"/World/particles/{p.name.lower()}")
        if p not in present:
            assert not prim.IsValid(), p
            continue
        assert prim.IsValid() and prim.IsA(UsdGeom.Points), p
        points = UsdGeom.Points(prim)
        idx = np.flatnonzero(phase == int(p))
        assert len(idx) == present[p]
        assert np.array_equal(np.asarray(prim.GetAttribute("warpdem:particleIndex").Get()), idx)
        widths = np.asarray(points.GetWidthsAttr().Get())
        np.testing.assert_array_equal(widths, (2.0 * radius[idx]).astype(np.float32))
        color = points.GetDisplayColorPrimvar()
        assert color.GetInterpolation() == UsdGeom.Tokens.vertex
        for frame in range(3):
            got = np.asarray(points.GetPointsAttr().Get(frame))
            assert got.shape == (len(idx), 3)
            np.testing.assert_array_equal(got, positions[frame][idx].astype(np.float32))
            lo, hi = (np.asarray(e) for e in points.GetExtentAttr().Get(frame))
            assert np.all(lo <= got.min(axis=0)) and np.all(hi >= got.max(axis=0))
            want = colors[idx] if frame == 1 else np.tile(PHASE_COLORS[p], (len(idx), 1))
            np.testing.assert_allclose(np.asarray(color.Get(frame)), want, rtol=0, atol=1e-7)
    world = stage.GetPrimAtPath("/World")
    assert stage.GetDefaultPrim() == world
    for frame in range(3):
        assert world.GetAttribute("warpdem:time").Get(frame) == times[frame]
        assert world.GetAttribute("warpdem:step").Get(frame) == steps[frame]
    wall = stage.GetPrimAtPath("/World/walls/wall_0")
    assert wall.IsValid() and wall.IsA(UsdGeom.Mesh)
    assert np.allclose(np.asarray(UsdGeom.Mesh(wall).GetPointsAttr().Get())[:, 2], 0.0)


def test_errors_and_binary_format(tmp_path):
    model = make_model()
    with pytest.raises(ValueError, match="usda"):
        UsdWriter(tmp_path / "run.abc", model)
    path = tmp_path / "run.usdc"
    usd = UsdWriter(path, model, meters_per_unit=1e-3)
    state = model.state()
    with pytest.raises(ValueError, match="colors"):
        usd.write_frame(state, colors=np.zeros((1, 3)))
    usd.write_frame(state, time=0.5)
    usd.close()
    usd.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        usd.write_frame(state)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1e-3
    got = np.asarray(UsdGeom.Points(stage.GetPrimAtPath("/World/particles/mortar")).GetPointsAttr().Get(0))
    idx = np.flatnonzero(model.particle_phase.numpy() == int(Phase.MORTAR))
    np.testing.assert_allclose(got, (state.particle_x.numpy()[idx] * 1e3).astype(np.float32), rtol=1e-6)
    assert stage.GetPrimAtPath("/World").GetAttribute("warpdem:time").Get(0) == 0.5


def test_color_overrides_only_at_their_frames(tmp_path):
    """USD interpolates/holds time samples: frames without colors must still show the phase colours."""
    model = make_model()
    state = model.state()
    path = tmp_path / "colors.usdc"
    n = model.particle_count
    overrides = {2: 0.1, 3: 0.2, 5: 0.3, 8: 0.4}
    with UsdWriter(path, model) as usd:
        for frame in range(9):
            value = overrides.get(frame)
            usd.write_frame(state, colors=None if value is None else np.full((n, 3), value))
    stage = Usd.Stage.Open(str(path))
    prim = UsdGeom.Points(stage.GetPrimAtPath("/World/particles/mortar"))
    primvar = prim.GetDisplayColorPrimvar()
    default = np.asarray(PHASE_COLORS[Phase.MORTAR], dtype=np.float32)
    for frame in range(9):
        want = overrides.get(frame)
        got = np.asarray(primvar.Get(frame))
        expected = default if want is None else np.float32(want)
        np.testing.assert_array_equal(got, np.broadcast_to(expected, got.shape), err_msg=f"frame {frame}")
    # Between two plain frames the colours stay the phase colours (no ramp towards the next override).
    np.testing.assert_allclose(np.asarray(primvar.Get(0.5)), np.broadcast_to(default, (2, 3)), atol=1e-7)
    np.testing.assert_allclose(np.asarray(primvar.Get(6.5)), np.broadcast_to(default, (2, 3)), atol=1e-7)


def test_cylinder_and_moving_wall(tmp_path):
    """A cylinder becomes a translucent tube; a moving plane gets a time-sampled translation."""
    b = ModelBuilder()
    m = b.add_material(Material("m", 2200.0, 20.4e9, 0.2, 0.5))
    b.add_sphere((0.0, 0.0, 0.002), 1.0e-3, m, phase=Phase.PLATEN)
    b.add_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.01, m)
    b.add_plane((0.0, 0.0, 0.004), (0.0, 0.0, -1.0), m, velocity=(0.0, 0.0, -0.1))
    model = b.finalize("cpu")
    state = model.state()  # no solver: the writer only reads arrays, so no kernels compile here
    path = tmp_path / "walls.usda"
    with UsdWriter(path, model) as usd:
        usd.write_frame(state)
        state.wall_point.assign(model.wall_point_initial + np.array([0.0, 0.0, -1.0e-4]))
        usd.write_frame(state)
    stage = Usd.Stage.Open(str(path))
    tube = UsdGeom.Mesh(stage.GetPrimAtPath("/World/walls/wall_0"))
    pts = np.asarray(tube.GetPointsAttr().Get())
    np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), 0.01, rtol=1e-6)
    assert list(tube.GetDisplayOpacityAttr().Get()) == pytest.approx([0.2])
    plane = UsdGeom.Xformable(stage.GetPrimAtPath("/World/walls/wall_1"))
    z = [plane.ComputeLocalToWorldTransform(t).ExtractTranslation()[2] for t in (0, 1)]
    assert z == pytest.approx([0.0, -1.0e-4])
    assert stage.GetPrimAtPath("/World/particles/platen").IsValid()
    # Writing again to a path whose layer is still open here (the stage above) replaces it.
    with UsdWriter(path, model) as usd:
        usd.write_frame(state)
    assert Usd.Stage.Open(str(path)).GetEndTimeCode() == 0


def check_stage(path) -> Usd.Stage:
    """What every stage warpdem writes must satisfy (issue 20): z up, framesPerSecond set and equal to
    timeCodesPerSecond, every Boundable's authored extent equal to what ``ComputeExtentFromPlugins``
    gives (widths included) at every time sample, and no NaN or infinity in any float attribute."""
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.HasAuthoredMetadata("framesPerSecond"), "framesPerSecond unset"
    assert stage.GetFramesPerSecond() == stage.GetTimeCodesPerSecond()
    checked = 0
    for prim in stage.Traverse():
        for attr in prim.GetAttributes():
            samples = attr.GetTimeSamples() or [Usd.TimeCode.Default()]
            for t in samples:
                value = attr.Get(t)
                if value is None or not hasattr(value, "__len__") or isinstance(value, str):
                    if isinstance(value, float):
                        assert np.isfinite(value), f"{attr.GetPath()} at {t}"
                    continue
                try:
                    arr = np.asarray(value, dtype=float)
                except (TypeError, ValueError):
                    continue
                assert np.all(np.isfinite(arr)), f"{attr.GetPath()} at {t}"
        if not prim.IsA(UsdGeom.Boundable) or prim.IsA(UsdGeom.Gprim) and not prim.IsA(UsdGeom.PointBased):
            continue  # implicit shapes (the crack disc prototypes) compute their own extent
        boundable = UsdGeom.Boundable(prim)
        extent = boundable.GetExtentAttr()
        assert extent.HasAuthoredValue(), f"{prim.GetPath()} has no extent"
        for t in extent.GetTimeSamples() or [Usd.TimeCode.Default()]:
            want = UsdGeom.Boundable.ComputeExtentFromPlugins(boundable, t)
            np.testing.assert_allclose(np.asarray(extent.Get(t)), np.asarray(want), rtol=1e-6, atol=1e-9,
                                       err_msg=f"{prim.GetPath()} at {t}")  # fmt: skip
            checked += 1
    assert checked > 0
    return stage


def test_writer_stages_pass_the_stage_checks(tmp_path):
    """The UsdWriter's stages (the demo's and the specimen pictures' writer), .usda and .usdc."""
    model = make_model()
    state = model.state()
    for name in ("run.usda", "run.usdc"):
        with UsdWriter(tmp_path / name, model, fps=30) as usd:
            usd.write_frame(state)
            usd.write_frame(state)
        check_stage(tmp_path / name)


def check_loading_stage(out_dir) -> Usd.Stage:
    """A loading test's stage against its results.h5: the stage checks, each particle once with its
    warpdem:particleIndex and its results.h5 position, the colour scale and vector scale stored, every
    crack written once, and force chains of both signs where the state has them."""
    import h5py

    from warpdem.loading import read_results

    stage = check_stage(out_dir / "loading.usdc")
    results = read_results(out_dir)
    test = results["options"]["test"]
    x0, phase = results["x_start"], results["particle_phase"]
    last = int(stage.GetEndTimeCode())
    with h5py.File(out_dir / "results.h5", "r") as f:
        u_last = f["frames/displacement"][last]
    seen = []
    for p in Phase:
        prim = stage.GetPrimAtPath(f"/World/particles/{p.name.lower()}")
        if not prim.IsValid():
            continue
        idx = np.asarray(prim.GetAttribute("warpdem:particleIndex").Get())
        assert np.all(phase[idx] == int(p)), p
        np.testing.assert_array_equal(np.asarray(UsdGeom.Points(prim).GetPointsAttr().Get(last)),
                                      (x0[idx] + u_last[idx].astype(float)).astype(np.float32))  # fmt: skip
        seen.append(idx)
    seen = np.concatenate(seen)
    assert len(np.unique(seen)) == len(seen)
    if test == "tension":
        assert len(seen) == results["particle_count"]
    scale = stage.GetPrimAtPath("/World/particles").GetAttribute("warpdem:displacementColorScale").Get()
    assert scale > 0.0
    instanced = 0
    for prim in stage.GetPrimAtPath("/World/cracks").GetChildren():
        if prim.IsA(UsdGeom.PointInstancer):
            instanced += len(UsdGeom.PointInstancer(prim).GetPositionsAttr().Get())
    if test == "tension":
        assert instanced == len(results["cracks"]["step"])
    states = stage.GetPrimAtPath("/World/states")
    for state in states.GetChildren() if states.IsValid() else []:
        vectors = state.GetChild("displacement_vectors")
        assert vectors.GetAttribute("warpdem:vectorScale").Get() > 0.0
    return stage


def test_force_chains_keep_the_strongest_of_each_sign():
    """Issue 20: in compression the compressive forces are the larger ones, so a common 80th-percentile
    cut drew no tension chain; each sign now has its own cut (here 100 compressive forces of 1-100 N and
    10 tensile ones of 0.1-1 N: numpy's 80th percentiles are 80.2 N and 0.82 N, so the 20 strongest
    compressive and the 2 strongest tensile forces are drawn)."""
    from warpdem.io.usd_loading import strongest_per_sign

    force = np.concatenate([-np.arange(1.0, 101.0), 0.1 * np.arange(1.0, 11.0)])
    kept = strongest_per_sign(force, np.ones(len(force), bool))
    np.testing.assert_array_equal(
        np.sort(force[kept]), np.concatenate([-np.arange(100.0, 80.0, -1.0), [0.9, 1.0]])
    )
    # only what ``keep`` allows is drawn
    assert not np.any(strongest_per_sign(force, force < 0) & (force > 0))
    # control: one common cut keeps no tensile force at all
    assert not np.any(force[np.abs(force) >= np.percentile(np.abs(force), 80.0)] > 0)


def check_stage_in_metres(path, model, state, phases=None) -> Usd.Stage:
    """A one-frame stage of ``model`` at ``state`` (the specimen pictures): the stage checks, metres
    (metersPerUnit 1, as the loading and demo stages, so that stages opened together line up), every
    particle of ``phases`` (None: all) once with its warpdem:particleIndex, at its position and with its
    diameter in metres."""
    stage = check_stage(path)
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetRootLayer().customLayerData["length_unit_m"] == 1.0
    phase = model.particle_phase.numpy()
    x = state.particle_x.numpy()
    radius = model.particle_radius.numpy()
    wanted = set(Phase) if phases is None else set(phases)
    seen = []
    for p in Phase:
        prim = stage.GetPrimAtPath(f"/World/particles/{p.name.lower()}")
        if p not in wanted or not np.any(phase == int(p)):
            assert not prim.IsValid(), p
            continue
        idx = np.asarray(prim.GetAttribute("warpdem:particleIndex").Get())
        np.testing.assert_array_equal(idx, np.flatnonzero(phase == int(p)))
        points = UsdGeom.Points(prim)
        np.testing.assert_array_equal(np.asarray(points.GetPointsAttr().Get(0)), x[idx].astype(np.float32))
        widths = np.asarray(points.GetWidthsAttr().Get())
        np.testing.assert_array_equal(widths, (2 * radius[idx]).astype(np.float32))
        seen.append(idx)
    assert seen, "no particles drawn"
    seen = np.concatenate(seen)
    assert len(np.unique(seen)) == len(seen)
    return stage


def test_specimen_picture_stages_are_in_metres(tmp_path):
    """Issue 20: the specimen pictures' stages were in millimetres while the loading and demo stages are
    in metres; both (all phases, aggregates + platens) now pass the stage checks in metres."""
    from warpdem.specimen.pictures import write_specimen_pictures

    model = make_model()
    state = model.state()
    out = write_specimen_pictures(model, state, tmp_path / "scene", "scene")
    assert out["note"] == "" and out["profile"] is None  # no bonds: no axial profile
    check_stage_in_metres(out["usd"], model, state)
    check_stage_in_metres(out["usd_aggregates"], model, state, {Phase.AGGREGATE, Phase.PLATEN})
    # control: a millimetre stage of the same scene fails the metre check
    with UsdWriter(tmp_path / "mm.usdc", model, meters_per_unit=1e-3) as usd:
        usd.write_frame(state)
    with pytest.raises(AssertionError):
        check_stage_in_metres(tmp_path / "mm.usdc", model, state)


def test_demo_writes_a_binary_stage_unless_asked_for_text(tmp_path):
    """Issue 20: the demo wrote .usda, 3.6x larger than the same stage as .usdc; .usdc is the default
    now and ``usd="demo.usda"`` still gives text. A 20-body pour of 2 frames (a few seconds)."""
    from warpdem.demo import run_demo

    for name in ("demo.usdc", "demo.usda"):
        kwargs = {} if name == "demo.usdc" else {"usd": name}
        summary = run_demo(device="cpu", out_dir=str(tmp_path / name), bodies=20, frames=2,
                           simulated_time=2e-3, **kwargs)  # fmt: skip
        path = tmp_path / name / name
        assert summary["usd"] == str(path) and path.is_file()
        stage = check_stage(path)
        assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and stage.GetEndTimeCode() == 2
    assert (tmp_path / "demo.usdc" / "demo.usdc").read_bytes()[:8] == b"PXR-USDC"  # a crate file
    assert (tmp_path / "demo.usda" / "demo.usda").read_bytes()[:5] == b"#usda"
    with pytest.raises(ValueError, match="usd = 'demo.abc'"):
        run_demo(device="cpu", out_dir=str(tmp_path / "x"), bodies=20, usd="demo.abc")
