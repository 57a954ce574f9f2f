"""USD stage of a loading test (``DIR/loading.usdc``), written from ``results.h5`` by ``warpdem report``.

Stage layout (z up, metres, ``framesPerSecond`` = ``timeCodesPerSecond`` = 12; time code = displacement
frame index, ``/World.warpdem:strain`` and ``warpdem:step`` time-sampled)::

    /World/particles/<phase>      Points, positions and extent (``UsdGeom.Points.ComputeExtent``) per
                                  frame; ``warpdem:particleIndex`` (int[]): the results.h5 particle index of
                                  each point. Tension: all particles; compression: the cutaway half
                                  y >= centre (the paper shows a cut specimen). Variant set "colouring" on
                                  /World/particles: "phase" (default: frame 0 is the undeformed specimen,
                                  which the displacement colouring shows all white) or "displacement"
                                  (axial u_z in tension, radial u_r in compression, blue - white - red,
                                  symmetric about 0, one scale for all frames: ``/World/particles.
                                  warpdem:displacementColorScale`` [m], the largest 99th percentile of |u|
                                  over the frames; larger values show in the end colours).
    /World/cracks/frame_<k>       PointInstancer: one flat disc per crack event that appeared between
                                  frames k-1 and k, at its position, its axis along the event normal;
                                  invisible before frame k. Each crack is written once (rewriting the
                                  whole list per frame was 38 % of the file). Prototypes in
                                  /World/cracks/prototypes: tensile (orange), shear (purple), compressive
                                  (green), colours apart from the displacement colouring's blue and red.
    /World/states/<state>/displacement_vectors   BasisCurves (linear segments x -> x + s u; s, stored as
                                  ``warpdem:vectorScale``, makes the longest 5 mm), visible only at that
                                  state's frame.
    /World/states/<state>/force_chains           BasisCurves between particle centres for the bond and
                                  contact forces above the 80th percentile of their own sign (tension and
                                  compression apart: a common cut left no tension chain in compression),
                                  width ∝ |F| (largest: one mortar diameter), red tension, blue
                                  compression; visible only at its frame.

Every Boundable has an extent equal to ``ComputeExtent`` (widths included).
``<state>`` is crack_propagation, peak, triple_peak (those the run reached).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from ..analysis import displacement_component
from ..model import Phase
from .usd import PHASE_COLORS

#: Crack discs: tensile orange, shear purple, compressive green (apart from the displacement colours).
MODE_RGB = {0: (1.0, 0.55, 0.0), 2: (0.58, 0.25, 0.80), 1: (0.17, 0.63, 0.17)}
#: Force chains: tension red, compression blue.
FORCE_RGB = {1: (0.84, 0.15, 0.16), -1: (0.12, 0.47, 0.71)}
#: Playback rate of the frames (framesPerSecond and timeCodesPerSecond).
FRAMES_PER_SECOND = 12
MODE_PROTOTYPE = {0: "tensile", 2: "shear", 1: "compressive"}


def diverging_colors(values: np.ndarray, limit: float) -> np.ndarray:
    """Blue (−limit) – white (0) – red (+limit), (n, 3) float32."""
    t = np.clip(values / limit if limit > 0 else 0.0 * values, -1.0, 1.0)[:, None]
    white = np.ones(3)
    blue, red = np.array([0.23, 0.30, 0.75]), np.array([0.71, 0.02, 0.15])
    out = np.where(t < 0, white + (-t) * (blue - white), white + t * (red - white))
    return out.astype(np.float32)


def _quat_z_to(normals: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) rotating +z onto each normal."""
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(np.broadcast_to(z, n.shape), n)
    w = 1.0 + n[:, 2]
    q = np.concatenate([w[:, None], axis], axis=1)
    flip = w < 1e-9  # normal = -z: half turn about x
    q[flip] = (0.0, 1.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def strongest_per_sign(force: np.ndarray, keep: np.ndarray, percentile: float = 80.0) -> np.ndarray:
    """The force chains drawn: among ``keep``, the forces at or above the ``percentile`` of |F| of their
    own sign (tension > 0, compression < 0). One cut for both signs left no tension chain in a
    compression test, where the compressive forces are the larger ones."""
    strong = np.zeros(len(force), bool)
    for sign in (1.0, -1.0):
        mine = keep & (np.sign(force) == sign)
        if mine.any():
            strong |= mine & (np.abs(force) >= np.percentile(np.abs(force[mine]), percentile))
    return strong


def touching_pairs(x: np.ndarray, r: np.ndarray, body: np.ndarray) -> np.ndarray:
    """(k, 2) particle pairs of different bodies that overlap, by a uniform cell grid (numpy only)."""
    cell = 2.0 * float(r.max())
    keys = np.floor((x - x.min(axis=0)) / cell).astype(np.int64)
    dims = keys.max(axis=0) + 2
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    order = np.argsort(flat, kind="stable")
    sorted_flat = flat[order]
    out = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                neighbour = ((keys[:, 0] + dx) * dims[1] + (keys[:, 1] + dy)) * dims[2] + (keys[:, 2] + dz)
                lo = np.searchsorted(sorted_flat, neighbour, "left")
                hi = np.searchsorted(sorted_flat, neighbour, "right")
                counts = hi - lo
                i = np.repeat(np.arange(len(x)), counts)
                starts = np.repeat(lo, counts)
                offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
                j = order[starts + offsets]
                keep = i < j
                out.append(np.stack([i[keep], j[keep]], axis=1))
    pairs = np.concatenate(out) if out else np.zeros((0, 2), dtype=np.int64)
    pairs = pairs[body[pairs[:, 0]] != body[pairs[:, 1]]]
    d = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    return pairs[d < r[pairs[:, 0]] + r[pairs[:, 1]]]


def force_chain_segments(model_group: h5py.Group, x: np.ndarray, broken: np.ndarray) -> tuple:
    """(i, j, signed force [N], tension positive) of intact bonds and of touching unbonded or broken pairs
    at positions ``x``; ``broken`` marks bonds that had failed by then."""
    r = model_group["particle_radius"][...]
    kn = model_group["particle_kn"][...]
    body = model_group["particle_body"][...]
    segments_i, segments_j, forces = [], [], []
    bonded = set()
    if "bonds" in model_group:
        g = model_group["bonds"]
        bi, bj = g["i"][...], g["j"][...]
        overlap = r[bi] + r[bj] - np.linalg.norm(x[bj] - x[bi], axis=1)
        area = np.pi * g["radius"][...] ** 2  # A = pi R^2 (kernels.bonds.bond_section)
        force = g["kn"][...] * area * (g["overlap0"][...] - overlap)
        intact = ~broken
        segments_i.append(bi[intact])
        segments_j.append(bj[intact])
        forces.append(force[intact])
        bonded = set(zip(bi[intact].tolist(), bj[intact].tolist(), strict=True))
        offset = dict(
            zip(zip(bi.tolist(), bj.tolist(), strict=True), np.maximum(g["overlap0"][...], 0.0), strict=True)
        )
    else:
        offset = {}
    pairs = touching_pairs(x, r, body)
    if len(pairs):
        keep = np.array([(int(a), int(b)) not in bonded for a, b in pairs], dtype=bool)
        pairs = pairs[keep]
        overlap = r[pairs[:, 0]] + r[pairs[:, 1]] - np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
        overlap -= np.array([offset.get((int(a), int(b)), 0.0) for a, b in pairs])
        k = kn[pairs[:, 0]] * kn[pairs[:, 1]] / (kn[pairs[:, 0]] + kn[pairs[:, 1]])
        contact = overlap > 0
        segments_i.append(pairs[contact, 0])
        segments_j.append(pairs[contact, 1])
        forces.append(-k[contact] * overlap[contact])
    if not forces:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    return np.concatenate(segments_i), np.concatenate(segments_j), np.concatenate(forces)


def write_loading_stage(out_dir, results: dict, states: dict, max_vectors: int = 5000) -> Path:
    """Write ``DIR/loading.usdc`` (module docstring); returns its path."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    out_dir = Path(out_dir)
    path = out_dir / "loading.usdc"
    layer = Sdf.Layer.Find(str(path.resolve()))
    if layer is not None:
        layer.Clear()
        stage = Usd.Stage.Open(layer)
    else:
        stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    strain_attr = world.GetPrim().CreateAttribute("warpdem:strain", Sdf.ValueTypeNames.Double, custom=True)
    step_attr = world.GetPrim().CreateAttribute("warpdem:step", Sdf.ValueTypeNames.Int64, custom=True)

    test = results["options"]["test"]
    x0 = results["x_start"]
    phase = results["particle_phase"]
    radius = results["particle_radius"]
    spec = phase != Phase.PLATEN
    centre = 0.5 * (x0[spec].min(axis=0) + x0[spec].max(axis=0))
    shown = np.ones(len(x0), dtype=bool) if test == "tension" else x0[:, 1] >= centre[1]
    frame_steps = results["frames"]["step"]
    frame_strains = results["frames"]["strain"]
    n_frames = len(frame_steps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(max(n_frames - 1, 0))
    stage.SetTimeCodesPerSecond(FRAMES_PER_SECOND)
    stage.SetFramesPerSecond(FRAMES_PER_SECOND)

    particles = UsdGeom.Scope.Define(stage, "/World/particles").GetPrim()
    groups = []
    for p in Phase:
        idx = np.nonzero(shown & (phase == int(p)))[0]
        if len(idx) == 0:
            continue
        prim = UsdGeom.Points.Define(stage, f"/World/particles/{p.name.lower()}")
        widths = Vt.FloatArray.FromNumpy((2.0 * radius[idx]).astype(np.float32))
        prim.CreateWidthsAttr().Set(widths)
        index = prim.GetPrim().CreateAttribute(
            "warpdem:particleIndex", Sdf.ValueTypeNames.IntArray, custom=True
        )
        index.Set(Vt.IntArray.FromNumpy(idx.astype(np.int32)))
        color = prim.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
        groups.append((p, idx, prim, color, widths))
    vset = particles.GetVariantSets().AddVariantSet("colouring")
    for variant in ("phase", "displacement"):
        vset.AddVariant(variant)
    with h5py.File(out_dir / "results.h5", "r") as f:
        displacement = f["frames/displacement"]
        model_group = f["checkpoint/model"]
        all_x = []
        for k in range(n_frames):
            u = displacement[k].astype(float)
            x = x0 + u
            all_x.append(x)
            code = Usd.TimeCode(k)
            strain_attr.Set(float(frame_strains[k]), code)
            step_attr.Set(int(frame_steps[k]), code)
            for _, idx, prim, _, widths in groups:
                pts = Vt.Vec3fArray.FromNumpy(x[idx].astype(np.float32))
                prim.GetPointsAttr().Set(pts, code)
                # The extent of these points with their own widths (not the largest radius of any phase).
                prim.GetExtentAttr().Set(UsdGeom.Points.ComputeExtent(pts, widths), code)
        values = [displacement_component(results, all_x[k] - x0)[0] for k in range(n_frames)]
        # One colour scale for every frame (rescaling per frame made each frame look equally deformed).
        visible = spec & shown
        limit = max((float(np.percentile(np.abs(v[visible]), 99.0)) for v in values if visible.any()),
                    default=0.0)  # fmt: skip
        scale_attr = particles.CreateAttribute("warpdem:displacementColorScale", Sdf.ValueTypeNames.Double,
                                               custom=True)  # fmt: skip
        scale_attr.Set(limit)
        vset.SetVariantSelection("displacement")
        with vset.GetVariantEditContext():
            for k in range(n_frames):
                colors = diverging_colors(values[k], limit)
                for _, idx, _, color, _ in groups:
                    color.Set(Vt.Vec3fArray.FromNumpy(colors[idx]), Usd.TimeCode(k))
        vset.SetVariantSelection("phase")
        with vset.GetVariantEditContext():
            for p, idx, _, color, _ in groups:
                color.Set(Vt.Vec3fArray.FromNumpy(np.tile(np.float32(PHASE_COLORS[p]), (len(idx), 1))))

        # Cracks: one instancer per frame with the cracks new at that frame, each written once.
        cracks = results["cracks"]
        UsdGeom.Xform.Define(stage, "/World/cracks")
        bond_radius = (
            float(np.median(radius[phase == Phase.MORTAR])) if np.any(phase == Phase.MORTAR) else 1e-3
        )
        targets = []
        for mode in (0, 2, 1):
            disc = UsdGeom.Cylinder.Define(stage, f"/World/cracks/prototypes/{MODE_PROTOTYPE[mode]}")
            disc.CreateRadiusAttr().Set(bond_radius)
            disc.CreateHeightAttr().Set(0.08 * bond_radius)
            disc.CreateAxisAttr().Set(UsdGeom.Tokens.z)
            disc.CreateDisplayColorAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*MODE_RGB[mode])]))
            targets.append(disc.GetPath())
        # Prototypes are not drawn where they are defined, only through the instancers.
        UsdGeom.Imageable(stage.GetPrimAtPath("/World/cracks/prototypes")).CreateVisibilityAttr(
            UsdGeom.Tokens.invisible
        )
        proto_of_mode = {0: 0, 2: 1, 1: 2}
        quats = _quat_z_to(cracks["normal"]) if len(cracks["mode"]) else np.zeros((0, 4))
        previous_step = -np.inf
        for k in range(n_frames):
            sel = np.nonzero((cracks["step"] > previous_step) & (cracks["step"] <= frame_steps[k]))[0]
            previous_step = frame_steps[k]
            if test == "compression":
                sel = sel[cracks["position"][sel, 1] >= centre[1]]
            if len(sel) == 0:
                continue
            inst = UsdGeom.PointInstancer.Define(stage, f"/World/cracks/frame_{k}")
            inst.CreatePrototypesRel().SetTargets(targets)
            inst.CreatePositionsAttr().Set(
                Vt.Vec3fArray.FromNumpy(cracks["position"][sel].astype(np.float32))
            )
            inst.CreateOrientationsAttr().Set(
                Vt.QuathArray(
                    [Gf.Quath(float(q[0]), float(q[1]), float(q[2]), float(q[3])) for q in quats[sel]]
                )
            )
            inst.CreateProtoIndicesAttr().Set(
                Vt.IntArray([proto_of_mode.get(int(m), 0) for m in cracks["mode"][sel]])
            )
            inst.CreateExtentAttr().Set(
                inst.ComputeExtentAtTime(Usd.TimeCode.Default(), Usd.TimeCode.Default())
            )
            if k > 0:
                vis = inst.CreateVisibilityAttr()
                vis.Set(UsdGeom.Tokens.invisible, Usd.TimeCode(0))
                vis.Set(UsdGeom.Tokens.invisible, Usd.TimeCode(k - 1))
                vis.Set(UsdGeom.Tokens.inherited, Usd.TimeCode(k))

        # Displacement vectors and force chains at the key states.
        bond_step = None
        if "bonds" in model_group and len(cracks["bond"]):
            bond_step = np.full(int(model_group["bonds"].attrs["count"]), np.iinfo(np.int64).max)
            np.minimum.at(bond_step, cracks["bond"].astype(np.int64), cracks["step"].astype(np.int64))
        rng = np.random.default_rng(0)
        preset_failed = np.zeros(0, bool)
        if "bonds" in model_group:
            status = f["checkpoint/state/bond_status"][...]
            preset_failed = status != 0
            if len(cracks["bond"]):
                preset_failed[cracks["bond"].astype(np.int64)] = False
        for name, (_, frame) in states.items():
            scope = UsdGeom.Scope.Define(stage, f"/World/states/{name}")
            vis = scope.CreateVisibilityAttr()
            vis.Set(UsdGeom.Tokens.invisible, Usd.TimeCode(0))
            if frame > 0:
                vis.Set(UsdGeom.Tokens.invisible, Usd.TimeCode(frame - 1))
            vis.Set(UsdGeom.Tokens.inherited, Usd.TimeCode(frame))
            if frame + 1 < n_frames:
                vis.Set(UsdGeom.Tokens.invisible, Usd.TimeCode(frame + 1))
            x = all_x[frame]
            u = x - x0
            idx = np.nonzero(spec & shown)[0]
            if len(idx) > max_vectors:
                idx = np.sort(rng.choice(idx, max_vectors, replace=False))
            length = np.linalg.norm(u[idx], axis=1)
            scale = 5e-3 / max(float(length.max(initial=0.0)), 1e-30)
            widths = np.full(len(idx), 0.15 * bond_radius)
            colors = diverging_colors(length, float(length.max(initial=1e-30)))
            path_vectors = f"/World/states/{name}/displacement_vectors"
            vectors = _segments(stage, path_vectors, x[idx], x[idx] + scale * u[idx], widths, colors)
            vectors.GetPrim().CreateAttribute(
                "warpdem:vectorScale", Sdf.ValueTypeNames.Double, custom=True
            ).Set(scale)
            broken = np.zeros(0, bool)
            if "bonds" in model_group:
                count = int(model_group["bonds"].attrs["count"])
                broken = np.zeros(count, bool) if bond_step is None else bond_step <= frame_steps[frame]
                # Bonds failed without an event were installed failed (the compression platen contacts).
                broken |= preset_failed
            si, sj, force = force_chain_segments(model_group, x, broken)
            keep = np.ones(len(force), bool)
            if test == "compression":
                keep = (x[si, 1] >= centre[1]) & (x[sj, 1] >= centre[1])
            keep = strongest_per_sign(force, keep)
            fmax = max(float(np.abs(force[keep]).max(initial=0.0)), 1e-30)
            colors = np.where(force[keep][:, None] > 0, np.float32(FORCE_RGB[1]), np.float32(FORCE_RGB[-1]))
            _segments(stage, f"/World/states/{name}/force_chains", x[si[keep]], x[sj[keep]],
                      2.0 * bond_radius * np.abs(force[keep]) / fmax, colors.astype(np.float32))  # fmt: skip
    stage.GetRootLayer().Save()
    return path


def _segments(stage, prim_path: str, a: np.ndarray, b: np.ndarray, widths: np.ndarray, colors: np.ndarray):
    """Linear BasisCurves, one two-point curve per segment a[k] -> b[k], with per-curve widths and colours."""
    from pxr import UsdGeom, Vt

    curves = UsdGeom.BasisCurves.Define(stage, prim_path)
    curves.CreateTypeAttr().Set(UsdGeom.Tokens.linear)
    n = len(a)
    pts = np.empty((2 * n, 3), dtype=np.float32)
    pts[0::2], pts[1::2] = a, b
    curves.CreatePointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    curves.CreateCurveVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(n, 2, dtype=np.int32)))
    w = curves.CreateWidthsAttr()
    w.Set(Vt.FloatArray.FromNumpy(np.asarray(widths, dtype=np.float32)))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.uniform)
    color = curves.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform)
    color.Set(Vt.Vec3fArray.FromNumpy(np.asarray(colors, dtype=np.float32).reshape(n, 3)))
    if n:
        # The points' bounds padded by half the widest curve, as ComputeExtent does (widths included).
        curves.CreateExtentAttr().Set(UsdGeom.Curves.ComputeExtent(curves.GetPointsAttr().Get(), w.Get()))
    return curves
