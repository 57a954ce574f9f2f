"""USD output: particles as one ``UsdGeom.Points`` prim per phase, walls as translucent meshes, one time
sample per frame.

``pxr`` (the ``usd-core`` package) is imported inside the functions only, so ``import warpdem.io.usd``
works without it and the error comes when a writer is made.

Stage layout::

    /World                              Xform, default prim; attrs warpdem:time (double, s) and
                                        warpdem:step (int64), time-sampled per frame
        /particles/<phase>              Points: mortar, fine_aggregate, aggregate, platen, other
                                        (only the phases present); points, extent (time-sampled),
                                        widths (static, diameters), primvars:displayColor (vertex),
                                        warpdem:particleIndex (static int[]: model particle index of
                                        each point, to map per-particle data onto the points)
        /walls/wall_<k>                 Mesh: a large quad for a plane, an open tube for a cylinder

Time codes are frame indices 0, 1, 2, ... (``startTimeCode`` 0, ``endTimeCode`` the last frame);
``fps`` sets how fast a viewer plays them. Lengths are written in stage units: metres divided by
``meters_per_unit`` (positions, widths, extents, walls).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from warpdem.model import Model, Phase, WallKind

#: Default display colours (linear RGB in [0, 1]) per phase.
PHASE_COLORS = {
    Phase.MORTAR: (0.74, 0.70, 0.62),  # grey-beige
    Phase.FINE_AGGREGATE: (0.80, 0.68, 0.50),  # tan
    Phase.AGGREGATE: (0.22, 0.22, 0.24),  # basalt dark grey
    Phase.PLATEN: (0.27, 0.51, 0.71),  # steel blue
    Phase.OTHER: (0.95, 0.95, 0.95),  # white
}
_PLANE_COLOR = (0.80, 0.80, 0.82)
_PLANE_OPACITY = 0.5
_CYLINDER_COLOR = (0.60, 0.65, 0.70)
_CYLINDER_OPACITY = 0.2
_CYLINDER_SEGMENTS = 64


@dataclass
class _PhaseGroup:
    name: str
    indices: np.ndarray  # particle indices of this phase (model order)
    half_widths: np.ndarray  # (k,) float32, stage units
    default_colors: np.ndarray  # (k, 3) float32
    points_attr: object
    extent_attr: object
    color_primvar: object


def _basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors u, v with u x v = normal (normal of unit length)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


class UsdWriter:
    """Writes a Model's particles and walls to a USD stage, one time sample per :meth:`write_frame`.

    Args:
        path: output file; ``.usda`` (text), ``.usd`` or ``.usdc`` (binary crate: use it for large
            scenes, ~12 bytes per point per frame). An existing file is overwritten.
        model: the scene; its particle phases, radii and walls are read once here.
        fps: playback rate of the frames (timeCodesPerSecond and framesPerSecond); default 24.
        up_axis: "Z" (the warpdem convention: gravity along -z) or "Y".
        meters_per_unit: stage length unit in metres (1.0: metres, 1e-3: millimetres); lengths are
            divided by it.
        phase_colors: overrides of :data:`PHASE_COLORS`, ``{Phase: (r, g, b)}``.
        save_every: save the file every this many frames (``None``: only at :meth:`close`). Frames are
            held in memory until saved; a ``.usd``/``.usdc`` crate file is appended to on each save,
            which bounds memory for long runs of large scenes (1e6 points: ~12 MB per frame in memory
            otherwise). A ``.usda`` is rewritten whole on each save, so keep it for small outputs.
        phases: write only particles of these :class:`Phase` values (e.g. aggregates and platens, as the
            paper's Fig. 3); ``None``: all.

    Example::

        with UsdWriter("run.usdc", model, fps=30) as usd:
            solver.advance(state, 10_000, callback=lambda s, n: usd.write_frame(s))

    Cost: about 0.1 s per frame of 1e6 points (CPU, float32 conversion plus USD copies).
    """

    def __init__(
        self,
        path,
        model: Model,
        fps: float | None = None,
        up_axis: str = "Z",
        meters_per_unit: float = 1.0,
        phase_colors: dict | None = None,
        save_every: int | None = None,
        phases=None,
    ):
        from pxr import Sdf, Usd, UsdGeom

        self.path = os.fspath(path)
        ext = os.path.splitext(self.path)[1].lower()
        if ext not in (".usda", ".usd", ".usdc"):
            raise ValueError(f"UsdWriter: path {self.path!r} must end in .usda, .usd or .usdc")
        if up_axis not in ("Y", "Z"):
            raise ValueError(f"UsdWriter: up_axis = {up_axis!r}; allowed: 'Y', 'Z'")
        if not (meters_per_unit > 0 and np.isfinite(meters_per_unit)):
            raise ValueError(f"UsdWriter: meters_per_unit = {meters_per_unit!r} must be finite and > 0")
        if fps is not None and not (fps > 0 and np.isfinite(fps)):
            raise ValueError(f"UsdWriter: fps = {fps!r} must be finite and > 0")
        if save_every is not None and int(save_every) < 1:
            raise ValueError(f"UsdWriter: save_every = {save_every!r} must be >= 1 or None")
        self.save_every = None if save_every is None else int(save_every)
        self.model = model
        self.fps = float(fps) if fps is not None else 24.0
        self.scale = 1.0 / float(meters_per_unit)
        self.frame_count = 0
        self.phases = None if phases is None else {int(p) for p in phases}

        layer = Sdf.Layer.Find(os.path.abspath(self.path))
        if layer is not None:
            # Still open in this process (e.g. a stage read back earlier): reuse the layer, emptied,
            # since Sdf refuses to create a second layer with the same identifier.
            layer.Clear()
            stage = Usd.Stage.Open(layer)
        else:
            stage = Usd.Stage.CreateNew(self.path)
        self._stage = stage
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up_axis == "Z" else UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, float(meters_per_unit))
        stage.SetTimeCodesPerSecond(self.fps)
        stage.SetFramesPerSecond(self.fps)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(0)
        layer = stage.GetRootLayer()
        layer.customLayerData = {"creator": "warpdem", "length_unit_m": float(meters_per_unit)}

        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        world_prim = world.GetPrim()
        self._time_attr = world_prim.CreateAttribute("warpdem:time", Sdf.ValueTypeNames.Double, custom=True)
        self._step_attr = world_prim.CreateAttribute("warpdem:step", Sdf.ValueTypeNames.Int64, custom=True)
        UsdGeom.Scope.Define(stage, "/World/particles")

        colors = dict(PHASE_COLORS)
        colors.update(phase_colors or {})
        self._groups = self._define_particles(stage, colors)
        self._last_color_sample = None  # (kind, frame) of the last displayColor time sample
        self._walls = self._define_walls(stage)

    # -- setup ----------------------------------------------------------------------------------------
    def _define_particles(self, stage, colors: dict) -> list[_PhaseGroup]:
        from pxr import Sdf, UsdGeom, Vt

        model = self.model
        phase = model.particle_phase.numpy()
        radius = model.particle_radius.numpy()
        known = {int(p) for p in Phase}
        # Phase codes outside the enum (future phases) are drawn with "other".
        phase = np.where(np.isin(phase, list(known)), phase, int(Phase.OTHER))
        groups = []
        for p in Phase:
            idx = np.flatnonzero(phase == int(p))
            if len(idx) == 0 or (self.phases is not None and int(p) not in self.phases):
                continue
            name = p.name.lower()
            prim = UsdGeom.Points.Define(stage, f"/World/particles/{name}")
            widths = (2.0 * radius[idx] * self.scale).astype(np.float32)
            prim.CreateWidthsAttr().Set(Vt.FloatArray.FromNumpy(widths))
            prim.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
            default_colors = np.tile(np.asarray(colors[p], dtype=np.float32), (len(idx), 1))
            primvar = UsdGeom.PrimvarsAPI(prim.GetPrim()).CreatePrimvar(
                "displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex
            )
            primvar.Set(Vt.Vec3fArray.FromNumpy(default_colors))
            index_attr = prim.GetPrim().CreateAttribute(
                "warpdem:particleIndex", Sdf.ValueTypeNames.IntArray, custom=True
            )
            index_attr.Set(Vt.IntArray.FromNumpy(idx.astype(np.int32)))
            groups.append(
                _PhaseGroup(
                    name,
                    idx,
                    0.5 * widths,
                    default_colors,
                    prim.CreatePointsAttr(),
                    prim.CreateExtentAttr(),
                    primvar,
                )
            )
        return groups

    def _define_walls(self, stage) -> list:
        """Walls as meshes sized to the initial particles; returns [(translate op, wall)] of moving ones."""
        from pxr import Gf, Sdf, UsdGeom, Vt

        model = self.model
        if model.wall_count == 0:
            return []
        UsdGeom.Scope.Define(stage, "/World/walls")
        x = np.asarray(model.initial["particle_x"], dtype=np.float64)
        centroid = x.mean(axis=0)
        span = max(float(np.linalg.norm(x.max(axis=0) - x.min(axis=0))), 10.0 * model.radius_max)
        kinds = model.wall_kind.numpy()
        axes = model.wall_axis.numpy()
        radii = model.wall_radius.numpy()
        velocities = model.wall_velocity.numpy()
        moving = []
        for k in range(model.wall_count):
            point = np.asarray(model.wall_point_initial[k], dtype=np.float64)
            axis = axes[k] / np.linalg.norm(axes[k])
            u, v = _basis(axis)
            if kinds[k] == WallKind.CYLINDER:
                s = (x - point) @ axis
                pad = 0.1 * span
                lo, hi = s.min() - pad, s.max() + pad
                angles = np.linspace(0.0, 2.0 * np.pi, _CYLINDER_SEGMENTS, endpoint=False)
                ring = radii[k] * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)
                verts = np.concatenate([point + lo * axis + ring, point + hi * axis + ring])
                n = _CYLINDER_SEGMENTS
                a = np.arange(n)
                b = (a + 1) % n
                indices = np.stack([a, b, b + n, a + n], axis=1).ravel()
                counts = np.full(n, 4)
                color, opacity = _CYLINDER_COLOR, _CYLINDER_OPACITY
            else:
                # A square 3 x the cloud's size, centred under the cloud, wound so its normal is +axis.
                centre = centroid - np.dot(centroid - point, axis) * axis
                half = 1.5 * span
                verts = np.array(
                    [
                        centre - half * u - half * v,
                        centre + half * u - half * v,
                        centre + half * u + half * v,
                        centre - half * u + half * v,
                    ]
                )
                indices = np.arange(4)
                counts = np.array([4])
                color, opacity = _PLANE_COLOR, _PLANE_OPACITY
            mesh = UsdGeom.Mesh.Define(stage, f"/World/walls/wall_{k}")
            verts_f = (verts * self.scale).astype(np.float32)
            mesh.CreatePointsAttr().Set(Vt.Vec3fArray.FromNumpy(verts_f))
            mesh.CreateFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
            mesh.CreateFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(indices.astype(np.int32)))
            mesh.CreateExtentAttr().Set(
                Vt.Vec3fArray(
                    [Gf.Vec3f(*verts_f.min(axis=0).tolist()), Gf.Vec3f(*verts_f.max(axis=0).tolist())]
                )
            )
            mesh.CreateDoubleSidedAttr().Set(True)
            mesh.CreateSubdivisionSchemeAttr().Set(UsdGeom.Tokens.none)
            mesh.CreateDisplayColorAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*color)]))
            mesh.CreateDisplayOpacityAttr().Set(Vt.FloatArray([opacity]))
            kind_attr = mesh.GetPrim().CreateAttribute(
                "warpdem:wallKind", Sdf.ValueTypeNames.String, custom=True
            )
            kind_attr.Set(WallKind(int(kinds[k])).name.lower())
            if np.any(velocities[k] != 0.0):
                moving.append((mesh.AddTranslateOp(), k))
        return moving

    # -- frames ---------------------------------------------------------------------------------------
    @property
    def stage(self):
        """The ``Usd.Stage`` being written (None after :meth:`close`)."""
        return self._stage

    def write_frame(self, state, time: float | None = None, colors=None) -> int:
        """Add a time sample at time code = frame index; returns that index.

        Args:
            state: a :class:`~warpdem.model.State` of the model (particle positions are read from it).
            time: simulated time [s] to record in ``/World.warpdem:time``; default ``state.time``.
            colors: optional (particle_count, 3) RGB in [0, 1], per particle in model order, overriding
                displayColor at this frame (e.g. colour by displacement); frames without it show the
                phase colours.
        """
        from pxr import Gf, Usd, Vt

        if self._stage is None:
            raise RuntimeError(f"UsdWriter({self.path!r}) is closed")
        n = self.model.particle_count
        x = state.particle_x.numpy()
        if colors is not None:
            colors = np.asarray(colors, dtype=np.float32)
            if colors.shape != (n, 3):
                raise ValueError(f"write_frame: colors has shape {colors.shape}; it must be ({n}, 3)")
        frame = self.frame_count
        code = Usd.TimeCode(frame)
        for g in self._groups:
            pts = (x[g.indices] * self.scale).astype(np.float32)
            g.points_attr.Set(Vt.Vec3fArray.FromNumpy(pts), code)
            lo = (pts - g.half_widths[:, None]).min(axis=0)
            hi = (pts + g.half_widths[:, None]).max(axis=0)
            g.extent_attr.Set(Vt.Vec3fArray([Gf.Vec3f(*lo.tolist()), Gf.Vec3f(*hi.tolist())]), code)
        self._write_colors(frame, colors)
        if self._walls:
            offsets = (state.wall_point.numpy() - self.model.wall_point_initial) * self.scale
            for op, k in self._walls:
                op.Set(Gf.Vec3d(*offsets[k].tolist()), code)
        self._time_attr.Set(float(state.time if time is None else time), code)
        self._step_attr.Set(int(state.step), code)
        self._stage.SetEndTimeCode(frame)
        self.frame_count += 1
        if self.save_every is not None and self.frame_count % self.save_every == 0:
            self.save()
        return frame

    def _write_colors(self, frame: int, colors) -> None:
        """Time-sample displayColor only around frames with overrides.

        USD holds the first/last sample outside the sampled range and interpolates linearly between
        samples, so once a frame has an override, the frames that show the phase colours need default
        samples bracketing them: one at the frame before an override (unless it was sampled) and one at
        the first plain frame after an override. Runs without overrides store no colour samples at all.
        """
        last = self._last_color_sample  # None, or (kind, frame) of the last displayColor sample
        if colors is None:
            if last is not None and last[0] == "override":
                self._set_colors(frame, None)
            return
        if frame > 0 and (last is None or last[1] < frame - 1):
            self._set_colors(frame - 1, None)
        self._set_colors(frame, colors)

    def _set_colors(self, frame: int, colors) -> None:
        from pxr import Usd, Vt

        code = Usd.TimeCode(frame)
        for g in self._groups:
            values = g.default_colors if colors is None else np.ascontiguousarray(colors[g.indices])
            g.color_primvar.Set(Vt.Vec3fArray.FromNumpy(values), code)
        self._last_color_sample = ("default" if colors is None else "override", frame)

    # -- output ---------------------------------------------------------------------------------------
    def save(self) -> None:
        """Write what is there so far to ``path`` (the writer stays open)."""
        if self._stage is None:
            raise RuntimeError(f"UsdWriter({self.path!r}) is closed")
        self._stage.GetRootLayer().Save()

    def close(self) -> None:
        """Save the stage and release it (idempotent)."""
        if self._stage is not None:
            self._stage.GetRootLayer().Save()
            self._stage = None
            self._groups = []
            self._walls = []

    def __enter__(self) -> UsdWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


__all__ = ["UsdWriter", "PHASE_COLORS"]
