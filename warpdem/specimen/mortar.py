"""Mortar-only specimens of the paper's mortar tests (docs/spec.md §7, "Mortar tests"; docs/calibration.md).

The specimens are built by :func:`~warpdem.specimen.build.build_specimen` with a mix that has no
aggregate at all (one empty sphere component, 100 % mortar), so the 2.66 mm mortar spheres are packed,
compacted, pressed and bonded by exactly the rules of the concrete's mortar (docs/specimen.md):

* ``compression``: 40 x 40 x 40 mm cube, platens on the two z faces
  (:func:`~warpdem.specimen.platens.add_platens`);
* ``tension``: 40 x 40 x 160 mm prism, 160 mm along z (the load), platens on the z faces;
* ``shear``: the short-beam direct shear test (Mörsch), 120 x 40 x 40 mm (length x, width y, height z),
  with :func:`shear_plates`: two support plates under the ends and one loading plate on top at
  mid-span, all rigid kinematic clumps of platen pebbles.

Shear plates **[choice]** (docs/spec.md leaves them open): the loading plate is ``load_width`` wide (default
40 mm, a third of the beam) and centred; each support runs from ``gap`` beyond the loading plate's edge
to the beam's end (default gap 2 mm, so each support is 38 mm wide). The beam shears on the two vertical
sections through the gaps, each b x h = 40 x 40 mm²; the cohesion is c = P_max / (2 b h).
Plate edges are the pebble silhouettes: the outermost pebble centre lies one pebble radius inside.

End capping **[choice]** (all three tests): the ball-wall platens are a lattice of 0.9 mm pebbles. The
builder leaves the top platen where the compaction lid stopped, and the packing settles away from the
lid (0.79 mm on a 56 mm MB prism: its tension glue, reaching 0.665 mm, found no pair at the top); and a
face packed flat touches the lattice only above pebble centres (a 20 mm cube uncapped had 2-10
contacts per end until the platens had closed in by 1.4 % strain, so its "peak" was the crushing of a
few end spheres). A laboratory caps or grinds the faces for the same reason. :func:`cap_platens` seats
each platen rigidly on the outermost end particle, then moves each pebble towards the specimen (at most
``depth``, one mortar radius) until it touches the nearest end sphere, so the rigid platen's face
follows the specimen's end face (docs/calibration.md).

Mortar groups: ``MA`` is the mortar of concrete Group CA (its materials and strengths in
:data:`~warpdem.bond_params.GROUP_PRESETS`), ``MB`` that of CB.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import Phase
from ..validation import ValidationError, require_range
from .gradation import Mix, MixComponent, Prism
from .options import SpecimenOptions, specimen_options
from .platens import PLATEN_MAX_OVERLAP, PLATEN_PEBBLE_RADIUS, platen_pebbles

__all__ = [
    "CAPPING_DEPTH",
    "cap_platens",
    "MORTAR_GROUPS",
    "MORTAR_MIX",
    "MORTAR_ONLY_TRIM",
    "MORTAR_TARGETS_MPA",
    "MORTAR_TESTS",
    "ShearPlates",
    "build_mortar_specimen",
    "mortar_container",
    "mortar_options",
    "shear_plates",
]

#: Mortar group -> concrete group whose mortar it is (materials, base bond strengths).
MORTAR_GROUPS = {"MA": "CA", "MB": "CB"}
#: Measured mortar strengths [MPa] (docs/spec.md §7): tensile σ_t, compressive σ_c, cohesion c.
MORTAR_TARGETS_MPA = {
    "MA": {"tension": 3.02, "compression": 31.3, "shear": 9.73},
    "MB": {"tension": 4.17, "compression": 52.2, "shear": 16.7},
}
#: Test -> container at full size [m]: Prism(length x, width y, height z); z is the load axis.
MORTAR_TESTS = {
    "compression": Prism(0.040, 0.040, 0.040),
    "tension": Prism(0.040, 0.040, 0.160),
    "shear": Prism(0.120, 0.040, 0.040),
}
#: Largest move [m] of a platen pebble towards the specimen by :func:`cap_platens`.
CAPPING_DEPTH = 1.33e-3
#: ``mortar_surplus`` of the mortar-only specimens **[choice]**: mortar spheres made x the estimate that
#: fills the container at the concrete's mortar packing (0.50). One size of frictionless sphere with
#: nothing to hold it up compacts to about 0.62 under the 100 g compaction, so the concrete's surplus
#: (1.08: 0.54 of the volume) left the top underfilled: full-size cube top slab 0.18 solid against 0.61
#: inside, a weakest plane at 0.51 of the mean capacity, and a full-size prism that broke at its top at
#: 0.7 MPa (docs/calibration.md, "Filling the container"). 1.30 (0.65 of the volume) fills it at the
#: compacted density, and the trim takes the rest off the top.
MORTAR_ONLY_SURPLUS = 1.30
#: ``press_trim`` of the mortar-only specimens **[choice]**: ``"top"``, not the concrete's ``"random"``.
#: Their surplus (:data:`MORTAR_ONLY_SURPLUS`) is meant to be taken off the top: drawn at random, about a
#: quarter of the spheres would go from everywhere and leave the whole packing loose. Without aggregates
#: nothing stands proud of the trim line, so the top trim does not weaken their top end the way it does
#: the concrete's (docs/specimen.md, "Axial profile"). The fits MA and MB were made on these specimens.
MORTAR_ONLY_TRIM = "top"
#: No aggregate: one sphere component of 0 % (a Mix needs one) and 100 % mortar.
MORTAR_MIX = Mix((MixComponent("no aggregate", 4.75e-3, 8.0e-3, 0.0, "sphere"),), mortar_percent=100.0)


def mortar_container(test: str, scale: float = 1.0) -> Prism:
    """The container of ``test`` with every dimension times ``scale`` (> 0)."""
    if test not in MORTAR_TESTS:
        raise ValidationError(f"test = {test!r}; allowed: {', '.join(MORTAR_TESTS)}")
    require_range("scale", scale, 0.0, low_inclusive=False)
    c = MORTAR_TESTS[test]
    return Prism(c.length * scale, c.width * scale, c.height * scale)


class ShearPlates:
    """The plates of the short-beam shear test, as a ``platens`` function of ``build_specimen``.

    Args:
        load_width: width [m] of the upper loading plate (along the beam), centred at mid-span; ``None``:
            a third of the beam's length (40 mm at full size).
        gap: clear distance [m] along the beam between the loading plate's edge and each support's inner
            edge, >= 0; ``None``: 2 mm x (beam length / 120 mm).
        pebble_radius, max_overlap: platen pebbles (:func:`~warpdem.specimen.platens.platen_pebbles`).

    Calling it adds two kinematic PLATEN clumps (bottom: both supports in one rigid body; top: the loading
    plate) and returns their builder indices, so the loading code sees the usual two platens.
    """

    def __init__(self, load_width=None, gap=None, pebble_radius=PLATEN_PEBBLE_RADIUS,
                 max_overlap=PLATEN_MAX_OVERLAP):  # fmt: skip
        if load_width is not None:
            require_range("load_width [m]", load_width, 0.0, low_inclusive=False)
        if gap is not None:
            require_range("gap [m]", gap, 0.0)
        self.load_width, self.gap = load_width, gap
        self.pebble_radius, self.max_overlap = float(pebble_radius), float(max_overlap)
        self.layout: dict = {}

    def geometry(self, container: Prism) -> dict:
        """Plate edges along x [m]: loading plate [-a, a], supports [a + gap, L/2] and mirror."""
        length = float(container.length)
        load = length / 3.0 if self.load_width is None else float(self.load_width)
        gap = 2.0e-3 * length / 0.120 if self.gap is None else float(self.gap)
        a = 0.5 * load
        support = 0.5 * length - a - gap
        if support <= 2.0 * self.pebble_radius:
            raise ValidationError(
                f"shear plates: load_width = {load:g} m and gap = {gap:g} m leave supports {support:g} m "
                f"wide; allowed: load_width + 2 gap < beam length {length:g} m - 4 pebble radii"
            )
        return {
            "beam_length_m": length,
            "load_width_m": load,
            "gap_m": gap,
            "support_width_m": support,
            "load_plate_x_m": (-a, a),
            "support_x_m": (a + gap, 0.5 * length),
            "sheared_section_m2": float(container.width) * float(container.height),
        }

    def _patch(self, x0: float, x1: float, half_width: float, z: float) -> np.ndarray:
        r = self.pebble_radius
        pts = platen_pebbles((0.5 * (x1 - x0) - r, half_width), z, r, self.max_overlap, margin=0.0)
        pts[:, 0] += 0.5 * (x0 + x1)
        return pts

    def __call__(self, builder, container, z_bottom: float, z_top: float, material: int) -> tuple[int, int]:
        if not isinstance(container, Prism):
            raise ValidationError(f"shear plates: container = {container!r}; allowed: a Prism (the beam)")
        geo = self.geometry(container)
        self.layout = geo
        r = self.pebble_radius
        half_w = 0.5 * float(container.width)
        s0, s1 = geo["support_x_m"]
        bottom = np.vstack([self._patch(s0, s1, half_w, 0.0), self._patch(-s1, -s0, half_w, 0.0)])
        top = self._patch(*geo["load_plate_x_m"], half_w, 0.0)
        density = builder.materials[material].density
        ids = []
        for pts, z in ((bottom, float(z_bottom) - r), (top, float(z_top) + r)):
            tid = builder.add_clump_template(pts, np.full(len(pts), r), name="shear plate")
            com = builder.templates[tid].mass_properties(1.0, density).center_of_mass
            ids.append(
                builder.add_clump(
                    tid, np.array([0.0, 0.0, z]) + com, material, phase=Phase.PLATEN, kinematic=True
                )
            )
        return ids[0], ids[1]


def cap_platens(model, state, depth: float = CAPPING_DEPTH) -> dict:
    """Seat each platen on the specimen (move it rigidly along z until its face reaches the outermost
    specimen particle), then move each platen pebble along z towards the specimen until it touches the
    nearest specimen particle, if that is at most ``depth`` [m] away (module docstring, "End capping").
    Changes ``state.body_q`` of the platens and ``model.particle_offset`` and ``state.particle_x`` of the
    PLATEN particles in place; call before the loading protocol.

    Returns: {"seated_m": rigid move of each platen [m], "moved": pebbles moved, "mean_shift_m",
    "max_shift_m"}.
    """
    from ..rotations import quat_rotate

    require_range("depth [m]", depth, 0.0)
    phase = model.particle_phase.numpy()
    body = model.particle_body.numpy()
    x = state.particle_x.numpy()
    r = model.particle_radius.numpy()
    offset = model.particle_offset.numpy().copy()  # a live view on the CPU: the model changes by assign
    rot = state.body_rot.numpy()
    spec = np.flatnonzero(phase != Phase.PLATEN)
    zc = 0.5 * (x[spec, 2].min() + x[spec, 2].max())
    shifts = []
    seat = {}
    body_q = state.body_q.numpy()
    for b in np.unique(body[phase == Phase.PLATEN]):
        peb = np.flatnonzero(body == b)
        up = 1.0 if x[peb, 2].mean() < zc else -1.0  # towards the specimen
        # First the whole platen: the builder leaves the top one where the lid stopped, and the packing
        # settles away from the lid under gravity (measured: more than 1.2 mm on a 56 mm prism). Move it
        # until its face reaches the specimen's outermost particle.
        if up > 0:
            gap = float((x[spec, 2] - r[spec]).min() - (x[peb, 2] + r[peb]).max())
        else:
            gap = float((x[peb, 2] - r[peb]).min() - (x[spec, 2] + r[spec]).max())
        gap = max(gap, 0.0)
        body_q[b, 2] += up * gap
        x[peb, 2] += up * gap
        seat[int(b)] = gap
        reach = r[peb].max() + r[spec].max() + depth
        near = spec[np.abs(x[spec, 2] - x[peb, 2].mean()) < reach + r[spec].max()]
        if len(near) == 0:
            continue
        dh2 = (x[peb, None, 0] - x[None, near, 0]) ** 2 + (x[peb, None, 1] - x[None, near, 1]) ** 2
        touch2 = (r[peb, None] + r[None, near]) ** 2
        dz = np.sqrt(np.maximum(touch2 - dh2, 0.0))
        # Distance the pebble can travel along +-z before touching particle q (inf if never).
        travel = np.where(dh2 < touch2, up * (x[None, near, 2] - x[peb, None, 2]) - dz, np.inf)
        move = travel.min(axis=1)
        move = np.where((move > 0.0) & (move <= depth), move, 0.0)
        world = np.zeros((len(peb), 3))
        world[:, 2] = up * move
        conj = rot[b] * np.array([-1.0, -1.0, -1.0, 1.0])
        offset[peb] += quat_rotate(np.broadcast_to(conj, (len(peb), 4)), world)
        x[peb] += world
        shifts.append(move[move > 0.0])
    model.assign("particle_offset", offset)
    state.particle_x.assign(x)
    state.body_q.assign(body_q)
    moved = np.concatenate(shifts) if shifts else np.zeros(0)
    return {
        "seated_m": list(seat.values()),
        "moved": int(len(moved)),
        "mean_shift_m": float(moved.mean()) if len(moved) else 0.0,
        "max_shift_m": float(moved.max()) if len(moved) else 0.0,
    }


def shear_plates(builder, container, z_bottom, z_top, material) -> tuple[int, int]:
    """:class:`ShearPlates` with the default widths (40 mm loading plate, 2 mm gaps at full size)."""
    return ShearPlates()(builder, container, z_bottom, z_top, material)


def mortar_options(
    test: str,
    mortar: str = "MA",
    scale: float = 1.0,
    seed: int = 0,
    calibration=None,
    plates: ShearPlates | None = None,
    **flat,
) -> SpecimenOptions:
    """The :class:`~warpdem.specimen.options.SpecimenOptions` of the mortar-only specimen of ``test``
    (``"compression"``, ``"tension"``, ``"shear"``): its container at ``scale`` (> 0, every dimension),
    :data:`MORTAR_MIX`, the concrete group of ``mortar`` (``"MA"``/``"MB"``), the platens (the shear
    test's ``plates``, default :class:`ShearPlates`), ``seed``, ``calibration`` (object, preset name or
    file; ``None``: the group's defaults, λ̄ = CALIBRATED_RADIUS_MULTIPLIER and the strengths of Table 4),
    and ``flat`` keywords of :func:`~warpdem.specimen.options.specimen_options` (``mortar_surplus``
    defaults to :data:`MORTAR_ONLY_SURPLUS`, ``press_trim`` to :data:`MORTAR_ONLY_TRIM`). The container
    carries the scale, so the options' own ``scale`` is 1."""
    if mortar not in MORTAR_GROUPS:
        raise ValidationError(f"mortar = {mortar!r}; allowed: {', '.join(MORTAR_GROUPS)}")
    container = mortar_container(test, scale)
    if flat.get("mortar_surplus") is None:  # None is "the default" here as everywhere
        flat["mortar_surplus"] = MORTAR_ONLY_SURPLUS
    if flat.get("press_trim") is None:
        flat["press_trim"] = MORTAR_ONLY_TRIM
    platens = True
    if test == "shear":
        platens = plates if plates is not None else ShearPlates()
    return specimen_options((container, MORTAR_MIX), seed=seed, group=MORTAR_GROUPS[mortar],
                            calibration=calibration, platens=platens, **flat)  # fmt: skip


def build_mortar_specimen(
    test: str,
    mortar: str = "MA",
    scale: float = 1.0,
    seed: int = 0,
    device="cpu",
    calibration=None,
    progress: bool = False,
    plates: ShearPlates | None = None,
    capping: bool = True,
    capping_depth: float = CAPPING_DEPTH,
    template_cache=None,
    **build_options,
):
    """A bonded mortar-only specimen of ``test``: :func:`~warpdem.specimen.build.build` of
    :func:`mortar_options`, then capped.

    Args:
        test, mortar, scale, seed, calibration, plates: :func:`mortar_options`.
        capping: :func:`cap_platens` with ``capping_depth`` [m] (module docstring).
        template_cache: directory of the HDF5 template cache (the mix has no clumps: unused).
        build_options: flat keywords of :func:`~warpdem.specimen.options.specimen_options`
            (``deterministic``, ``press_margin``, ...).

    Returns:
        the :class:`~warpdem.specimen.build.SpecimenResult`; its summary gains ``mortar``, ``mortar_test``
        and, for the shear test, ``shear_plates`` (the plate layout).
    """
    from .build import build

    options = mortar_options(test, mortar, scale, seed, calibration, plates, **build_options)
    result = build(options, device=device, template_cache=template_cache, progress=progress)
    result.summary["mortar_group"] = mortar
    result.summary["mortar_test"] = test
    if capping:
        result.summary["capping"] = cap_platens(result.model, result.state, capping_depth)
    if test == "shear":
        result.summary["shear_plates"] = options.platens.layout
    return result


def mortar_result(summary: dict, mortar: str, test: str) -> dict:
    """The ``mortar`` block of a loading summary: the measured target and the relative error of the peak
    (here, beside the targets, so that the report needs nothing of the loading's mortar runner)."""
    target = MORTAR_TARGETS_MPA[mortar][test]
    peak = summary.get("peak_stress_mpa")
    ok = peak is not None and math.isfinite(peak)
    return {
        "group": mortar,
        "test": test,
        "quantity": {"tension": "sigma_t", "compression": "sigma_c", "shear": "c"}[test],
        "target_mpa": target,
        "model_mpa": peak if ok else None,
        "rel_error": (peak - target) / target if ok else None,
    }
