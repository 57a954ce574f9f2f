"""The specimen's bodies on the host, between the stages of a build, and the builders made from them.

A build packs its specimen in several models (compaction rounds, presses, the final model), each made
afresh by a :class:`~warpdem.builder.ModelBuilder`; :class:`Bodies` is what carries over from one to the
next (clump templates, scales, poses, sphere positions, radii and phases), independent of any model's
body order. :class:`Templates` holds the clump templates of a mix.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..builder import ModelBuilder
from ..materials import Material
from ..model import Model, Phase, State
from ..rotations import matrix_to_quat, quat_multiply, quat_rotate
from .gradation import Cylinder
from .templates import load_or_make_template

__all__ = [
    "Bodies",
    "Templates",
    "clump_pebbles",
    "clumps_by_template",
    "container_walls",
    "make_builder",
    "read_back",
    "rigid_material",
    "tops",
]


@dataclass
class Bodies:
    """The specimen's bodies as host arrays (independent of any builder / model order)."""

    # clumps
    clump_template: list = field(default_factory=list)  # template key per clump
    clump_component: list = field(default_factory=list)
    clump_scale: list = field(default_factory=list)
    clump_pos: list = field(default_factory=list)  # COM [m]
    clump_quat: list = field(default_factory=list)  # template frame -> world (x, y, z, w)
    # spheres
    sphere_pos: list = field(default_factory=list)
    sphere_radius: list = field(default_factory=list)
    sphere_phase: list = field(default_factory=list)


class Templates:
    """Clump templates by key, with union mass properties cached across builders."""

    def __init__(self, keys, seed, cache_dir):
        self.tpl = {k: load_or_make_template(k, seed, cache_dir) for k in keys}
        self.W = {k: float(t.size[1]) for k, t in self.tpl.items()}
        self.ratio = {}
        for k, t in self.tpl.items():
            self.ratio[k] = t.union_volume() / (math.pi / 6.0 * self.W[k] ** 3)

    def register(self, builder: ModelBuilder) -> dict:
        ids = {}
        for k, t in self.tpl.items():
            ids[k] = t.to_builder(builder)  # mass properties are cached process-wide by the builder
        return ids

    @staticmethod
    def axes_quat(builder: ModelBuilder, tid: int, scale: float, density: float):
        props = builder.templates[tid].mass_properties(scale, density)
        return matrix_to_quat(props.principal_axes), props.center_of_mass


def rigid_material(builder: ModelBuilder, like: Material) -> int:
    """A wall material 1000x stiffer than ``like``: a wall is an entity in series with the particle, so a
    wall of the particle's own modulus halves the contact stiffness and doubles how far the soft packing
    sinks into floor, lid and mantle (measured at full scale: 0.3 mm, which put the height 0.5 mm and the
    diameter 0.7 mm over the container's)."""
    return builder.add_material(
        dataclasses.replace(like, name=f"rigid wall ({like.name})", youngs_modulus=1e3 * like.youngs_modulus)
    )


def container_walls(builder: ModelBuilder, container, material: int) -> None:
    builder.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material)
    if isinstance(container, Cylinder):
        builder.add_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), container.radius, material)
    else:
        h = container.half_extents
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                inward = np.zeros(3)
                inward[axis] = sign
                builder.add_plane(-h[axis] * inward, inward, material)


def make_builder(bodies: Bodies, templates: Templates, mortar: Material, aggregate: Material, gravity):
    """A builder with all specimen bodies; returns (builder, mortar id, aggregate id, clump ids, sphere ids,
    template ids)."""
    b = ModelBuilder(gravity=gravity)
    m_id = b.add_material(mortar)
    a_id = b.add_material(aggregate)
    tids = templates.register(b)
    clump_ids = []
    for key, s, p, q in zip(
        bodies.clump_template, bodies.clump_scale, bodies.clump_pos, bodies.clump_quat, strict=True
    ):
        clump_ids.append(b.add_clump(tids[key], p, a_id, orientation=q, scale=s, phase=Phase.AGGREGATE))
    sphere_ids = np.zeros(0, dtype=np.int64)
    if bodies.sphere_pos:
        pos = np.asarray(bodies.sphere_pos)
        rad = np.asarray(bodies.sphere_radius)
        ph = np.asarray(bodies.sphere_phase)
        sphere_ids = np.empty(len(pos), dtype=np.int64)
        for phase, mat in ((Phase.FINE_AGGREGATE, a_id), (Phase.MORTAR, m_id)):
            sel = np.flatnonzero(ph == phase)
            if len(sel):
                sphere_ids[sel] = b.add_spheres(pos[sel], rad[sel], mat, phase=int(phase))
    return b, m_id, a_id, np.asarray(clump_ids, dtype=np.int64), sphere_ids, tids


def clumps_by_template(bodies: Bodies) -> dict:
    """Indices (into the clump lists of ``bodies``) of the clumps of each template key, ascending."""
    keys = np.asarray(bodies.clump_template)
    return {key: np.flatnonzero(keys == key) for key in dict.fromkeys(bodies.clump_template)}


def read_back(bodies: Bodies, model: Model, state: State, builder, clump_ids, sphere_ids, tids, density):
    """Copy positions (and clump orientations) of the simulated state into ``bodies``."""
    q = state.body_q.numpy()
    rot = state.body_rot.numpy()
    stored = model.body_of_input[clump_ids]
    scale = np.asarray(bodies.clump_scale)
    for key, sel in clumps_by_template(bodies).items():
        # Template frame -> world is body frame -> world times template frame -> body frame (the
        # principal axes are the same at every scale: one conjugate per template).
        q_axes, _ = Templates.axes_quat(builder, tids[key], float(scale[sel[0]]), density)
        conj = q_axes * np.array([-1.0, -1.0, -1.0, 1.0])
        qu = quat_multiply(rot[stored[sel]], conj)
        for k, quat in zip(sel, qu, strict=True):
            bodies.clump_pos[k] = q[stored[k]].copy()
            bodies.clump_quat[k] = quat / np.linalg.norm(quat)  # per row: the 1-D norm's own rounding
    if len(sphere_ids):
        stored = model.body_of_input[sphere_ids]
        bodies.sphere_pos = list(q[stored].copy())


def clump_pebbles(template, scale, pos, quat, com):
    """World pebble centres (..., n, 3) [m] and radii (..., n) [m] of clumps of one template placed with
    their COM at ``pos`` (..., 3) [m]: ``scale`` (...), ``quat`` (..., 4), ``com`` (..., 3) [m] (the
    template-frame COM at that scale); ``...`` is () for one clump or (m,) for m clumps at once."""
    s = np.asarray(scale, dtype=np.float64)[..., None]
    local = template.centers * s[..., None] - np.asarray(com)[..., None, :]
    centres = np.asarray(pos)[..., None, :] + quat_rotate(np.asarray(quat)[..., None, :], local)
    return centres, template.radii * s


def tops(bodies: Bodies, templates: Templates, builder, tids, density):
    """Top z (centre z + radius) of every sphere, and of every clump."""
    sp = np.asarray(bodies.sphere_pos).reshape(-1, 3)
    sr = np.asarray(bodies.sphere_radius)
    sphere_top = sp[:, 2] + sr if len(sr) else np.zeros(0)
    clump_top = np.zeros(len(bodies.clump_template))
    scale = np.asarray(bodies.clump_scale)
    pos = np.asarray(bodies.clump_pos).reshape(-1, 3)
    quat = np.asarray(bodies.clump_quat).reshape(-1, 4)
    for key, sel in clumps_by_template(bodies).items():
        com = np.array([templates.axes_quat(builder, tids[key], s, density)[1] for s in scale[sel]])
        c, r = clump_pebbles(templates.tpl[key], scale[sel], pos[sel], quat[sel], com)
        clump_top[sel] = np.max(c[..., 2] + r, axis=-1)
    return sphere_top, clump_top
