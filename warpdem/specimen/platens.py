"""Loading platens ("ball-walls", docs/spec.md §1): one rigid, kinematic clump of pebbles per end face.

Each platen is a single layer of equal pebbles (radius 0.9 mm) on a hexagonal lattice whose
neighbour spacing is ``2 r - max_overlap`` (1.35 mm by default: neighbours overlap by exactly
0.45 mm, the paper's limit), lying in a horizontal plane and covering the specimen's end face
(a disc for a :class:`~warpdem.specimen.gradation.Cylinder`, a rectangle for a
:class:`~warpdem.specimen.gradation.Prism`). A lattice site is kept when its centre lies within the
face grown by ``margin`` (default: one pebble radius, so the pebble discs cover the face edge).

:func:`add_platens` puts the bottom platen's pebble centres at ``z_bottom - r`` and the top one's at
``z_top + r``, so the platen faces touch the specimen's end planes z_bottom and z_top. Both are
``Phase.PLATEN`` clumps flagged kinematic (they move only at a prescribed velocity).

Only numpy. SI units (m).
"""

from __future__ import annotations

import math

import numpy as np

from ..model import Phase
from ..validation import ValidationError, require_range
from .gradation import Cylinder, Prism

__all__ = ["PLATEN_PEBBLE_RADIUS", "PLATEN_MAX_OVERLAP", "platen_pebbles", "add_platens"]

#: Platen pebble radius [m] (docs/spec.md §1: ball-walls of 0.9 mm radius spheres).
PLATEN_PEBBLE_RADIUS = 0.9e-3
#: Overlap of neighbouring platen pebbles [m] (docs/spec.md §1: up to 0.45 mm).
PLATEN_MAX_OVERLAP = 0.45e-3


def _face(face) -> tuple[str, tuple[float, ...]]:
    if isinstance(face, Cylinder):
        return "disc", (face.radius,)
    if isinstance(face, Prism):
        return "rect", (0.5 * float(face.length), 0.5 * float(face.width))
    if np.ndim(face) == 0:
        require_range("platen face radius [m]", face, 0.0, low_inclusive=False)
        return "disc", (float(face),)
    half = np.asarray(face, dtype=np.float64).ravel()
    if half.shape != (2,) or np.any(~(half > 0)):
        raise ValidationError(
            f"face = {face!r}; allowed: a Cylinder, a Prism, a disc radius [m] "
            "or (half_length, half_width) [m]"
        )
    return "rect", (float(half[0]), float(half[1]))


def platen_pebbles(
    face,
    z: float = 0.0,
    pebble_radius: float = PLATEN_PEBBLE_RADIUS,
    max_overlap: float = PLATEN_MAX_OVERLAP,
    margin: float | None = None,
) -> np.ndarray:
    """Pebble centres (n, 3) [m] of one platen: a hexagonal lattice in the plane at height ``z``.

    Args:
        face: a :class:`Cylinder` or a disc radius [m] (disc face, centred on the z axis), or a
            :class:`Prism` or ``(half_length, half_width)`` [m] (rectangular face).
        z: height of the pebble centres [m].
        pebble_radius: r [m] > 0. max_overlap: neighbour overlap [m], in [0, 2 r): spacing 2 r - overlap.
        margin: keep sites whose centre lies within the face grown by ``margin`` [m] (default ``r``).
    """
    require_range("pebble_radius [m]", pebble_radius, 0.0, low_inclusive=False)
    r = float(pebble_radius)
    require_range("max_overlap [m]", max_overlap, 0.0, 2.0 * r, high_inclusive=False)
    margin = r if margin is None else float(margin)
    require_range("margin [m]", margin, -r, low_inclusive=True)
    shape, dims = _face(face)
    s = 2.0 * r - float(max_overlap)
    row = s * math.sqrt(3.0) / 2.0
    if shape == "disc":
        hx = hy = dims[0] + margin
    else:
        hx, hy = dims[0] + margin, dims[1] + margin
    nj = int(math.ceil(hy / row)) + 1
    ni = int(math.ceil(hx / s)) + 2
    j = np.arange(-nj, nj + 1)
    i = np.arange(-ni, ni + 1)
    jj, ii = np.meshgrid(j, i, indexing="ij")
    x = (ii + 0.5 * (jj % 2)).ravel() * s
    y = jj.ravel() * row
    if shape == "disc":
        keep = x * x + y * y <= (dims[0] + margin) ** 2 * (1.0 + 1e-12)
    else:
        keep = (np.abs(x) <= hx * (1 + 1e-12)) & (np.abs(y) <= hy * (1 + 1e-12))
    pts = np.column_stack([x[keep], y[keep], np.full(int(keep.sum()), float(z))])
    if len(pts) == 0:
        raise ValidationError(f"face {face!r} is too small for one platen pebble")
    return pts


def add_platens(
    builder,
    container,
    z_bottom: float,
    z_top: float,
    material: int,
    pebble_radius: float = PLATEN_PEBBLE_RADIUS,
    max_overlap: float = PLATEN_MAX_OVERLAP,
    margin: float | None = None,
    velocity_bottom=(0.0, 0.0, 0.0),
    velocity_top=(0.0, 0.0, 0.0),
) -> tuple[int, int]:
    """Add the bottom and top platens to ``builder``; returns their builder body indices (bottom, top).

    One clump template (the lattice of :func:`platen_pebbles`) serves both platens; each platen is a
    kinematic ``Phase.PLATEN`` clump with its pebble centres at ``z_bottom - r`` and ``z_top + r``
    (faces on the specimen's end planes). ``material`` is a builder material index (its density only
    sets the platen's nominal mass: a kinematic body ignores forces).

    The builder computes the union mass properties of the lattice once per (scale, density) (about
    1.6 s for the 2,587 pebbles of a Φ72 mm face on one CPU core); both platens share it.
    """
    require_range("z_top - z_bottom [m]", float(z_top) - float(z_bottom), 0.0, low_inclusive=False)
    r = float(pebble_radius)
    pts = platen_pebbles(container, 0.0, r, max_overlap, margin)
    radii = np.full(len(pts), r)
    template = builder.add_clump_template(pts, radii, name="platen")
    density = builder.materials[material].density
    com = builder.templates[template].mass_properties(1.0, density).center_of_mass
    ids = []
    for z, v in ((float(z_bottom) - r, velocity_bottom), (float(z_top) + r, velocity_top)):
        ids.append(
            builder.add_clump(
                template,
                np.array([0.0, 0.0, z]) + com,
                material,
                velocity=v,
                phase=Phase.PLATEN,
                kinematic=True,
            )
        )
    return ids[0], ids[1]
