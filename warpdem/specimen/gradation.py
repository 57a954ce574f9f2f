"""Containers, mixes and locator spheres: where each aggregate of a specimen goes (docs/spec.md §1, §7).

The paper's generation (§7): for each component of the mix, largest first, place non-overlapping
*locator* spheres at random in the container, their diameters uniform within the component's size
range and their number set by the component's volume fraction, corrected for the ratio of the
clump template's volume to the locator's volume. Each coarse locator is later replaced by its clump
template, scaled so that the template's size W equals the locator diameter (:func:`template_scale`)
and turned by the locator's uniformly random rotation; each fine-aggregate locator (4.75-8 mm) is a
single sphere of aggregate material.

Conventions:

* SI units (metres). Containers stand on z = 0 with their axis along +z, centred on x = y = 0:
  a :class:`Cylinder` fills ``x² + y² <= (diameter/2)², 0 <= z <= height``; a :class:`Prism` fills
  ``|x| <= length/2, |y| <= width/2, 0 <= z <= height``.
* Locator count of a component (the rounding is part of the contract, see :func:`locator_count`)::

      N = floor(x + 1/2),   x = (volume_percent / 100) * V_container / (ratio * mean_locator_volume)

  with ``mean_locator_volume = (pi/6) E[d^3] = (pi/6) (d_max^4 - d_min^4) / (4 (d_max - d_min))`` for
  d uniform in [d_min, d_max], and ``ratio = template volume / locator-sphere volume`` (the caller
  passes it per template key, 1.0 for spheres).
* Diameters: uniform in [d_min, d_max]. By default they are *stratified* (one diameter drawn
  uniformly in each of N equal sub-intervals, a Latin-hypercube draw): each is still marginally
  uniform, but the component's total volume then matches N × mean volume closely, so the achieved
  fraction differs from the target by little more than the rounding of N.
* Placement: random sequential addition. Components go largest first (by d_max, then d_min), and
  within a component the largest diameters go first. A candidate centre is drawn uniformly among the
  points where the whole locator (plus ``wall_clearance``) is inside the container, and accepted if it
  overlaps no earlier locator (centre distance >= r_i + r_j + ``gap``), tested with a uniform-grid hash.
* Failure: if a locator finds no place after ``max_attempts`` candidates, :class:`PlacementError` is
  raised, naming the component and the fraction reached; with ``allow_incomplete=True`` the locators
  placed so far are returned instead, with ``LocatorSet.complete = False`` and the component in
  ``LocatorSet.failed_component``.
* Deterministic by seed: ``rng`` may be an int seed or a ``numpy.random.Generator``.

No scipy here: the GPU machine has only numpy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..rotations import random_quaternions
from ..validation import ValidationError, require_range

__all__ = [
    "Cylinder",
    "Prism",
    "MixComponent",
    "Mix",
    "MIX_CA",
    "MIX_CB",
    "PRESET_CONTAINERS",
    "PRESET_MIXES",
    "LocatorSet",
    "PlacementError",
    "place_locators",
    "locator_count",
    "mean_locator_volume",
    "template_scale",
]

# Relative tolerance of the "fully inside" test (rounding of sqrt and of the uniform draws).
_INSIDE_RTOL = 1e-12


class PlacementError(RuntimeError):
    """A locator could not be placed without overlap within ``max_attempts`` candidates."""


def _rng(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def _require_margin(name: str, margin) -> float:
    require_range(name, margin, 0.0)
    return float(margin)


# --------------------------------------------------------------------------------------------- containers


@dataclass(frozen=True)
class Cylinder:
    """Right circular cylinder, axis +z through x = y = 0, from z = 0 to z = height [m]."""

    diameter: float
    height: float

    def __post_init__(self) -> None:
        require_range("Cylinder.diameter", self.diameter, 0.0, low_inclusive=False)
        require_range("Cylinder.height", self.height, 0.0, low_inclusive=False)

    @property
    def radius(self) -> float:
        return 0.5 * float(self.diameter)

    @property
    def volume(self) -> float:
        return math.pi * self.radius**2 * float(self.height)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (lo, hi)."""
        r = self.radius
        return np.array([-r, -r, 0.0]), np.array([r, r, float(self.height)])

    def contains(self, points, radii=0.0, clearance: float = 0.0) -> np.ndarray:
        """True where the sphere (centre ``points`` (N, 3), radius ``radii``) lies wholly inside, at
        least ``clearance`` from the wall."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        reach = np.broadcast_to(np.asarray(radii, dtype=np.float64), p.shape[:1]) + float(clearance)
        tol = _INSIDE_RTOL * max(self.radius, float(self.height))
        rho = np.hypot(p[:, 0], p[:, 1])
        return (
            (rho + reach <= self.radius + tol)
            & (p[:, 2] - reach >= -tol)
            & (p[:, 2] + reach <= float(self.height) + tol)
        )

    def random_points(self, n: int, rng, margin: float = 0.0) -> np.ndarray:
        """``n`` points uniform in the cylinder shrunk by ``margin`` on every face (the centres of
        spheres of radius ``margin`` that fit wholly inside)."""
        margin = _require_margin("margin", margin)
        r_in = self.radius - margin
        h_in = float(self.height) - 2.0 * margin
        if r_in < 0.0 or h_in < 0.0:
            raise ValidationError(
                f"margin = {margin!r} is out of range; allowed: [0, {min(self.radius, 0.5 * self.height)}] "
                f"for {self!r}"
            )
        rng = _rng(rng)
        u = rng.random((int(n), 3))
        rho = r_in * np.sqrt(u[:, 0])
        theta = 2.0 * math.pi * u[:, 1]
        return np.stack([rho * np.cos(theta), rho * np.sin(theta), margin + h_in * u[:, 2]], axis=1)


@dataclass(frozen=True)
class Prism:
    """Rectangular box: ``|x| <= length/2``, ``|y| <= width/2``, ``0 <= z <= height`` [m]."""

    length: float
    width: float
    height: float

    def __post_init__(self) -> None:
        for name in ("length", "width", "height"):
            require_range(f"Prism.{name}", getattr(self, name), 0.0, low_inclusive=False)

    @property
    def half_extents(self) -> np.ndarray:
        return np.array([0.5 * float(self.length), 0.5 * float(self.width), 0.5 * float(self.height)])

    @property
    def volume(self) -> float:
        return float(self.length) * float(self.width) * float(self.height)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        h = self.half_extents
        return np.array([-h[0], -h[1], 0.0]), np.array([h[0], h[1], float(self.height)])

    def contains(self, points, radii=0.0, clearance: float = 0.0) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        reach = np.broadcast_to(np.asarray(radii, dtype=np.float64), p.shape[:1]) + float(clearance)
        lo, hi = self.bounds()
        tol = _INSIDE_RTOL * float(np.max(hi - lo))
        return np.all(p - reach[:, None] >= lo - tol, axis=1) & np.all(p + reach[:, None] <= hi + tol, axis=1)

    def random_points(self, n: int, rng, margin: float = 0.0) -> np.ndarray:
        margin = _require_margin("margin", margin)
        lo, hi = self.bounds()
        lo = lo + margin
        hi = hi - margin
        if np.any(hi < lo):
            most = 0.5 * min(self.length, self.width, self.height)
            raise ValidationError(f"margin = {margin!r} is out of range; allowed: [0, {most}] for {self!r}")
        return lo + (hi - lo) * _rng(rng).random((int(n), 3))


Container = Cylinder | Prism


# --------------------------------------------------------------------------------------------- mixes

_KINDS = ("clump", "sphere")


@dataclass(frozen=True)
class MixComponent:
    """One aggregate component: diameters uniform in [d_min, d_max] [m], ``volume_percent`` of the
    specimen volume. ``kind`` is ``"clump"`` (a coarse aggregate; ``template`` names its clump template,
    e.g. ``"A"``) or ``"sphere"`` (a fine aggregate: the locator is the particle; ``template`` is
    ``"sphere"``)."""

    name: str
    d_min: float
    d_max: float
    volume_percent: float
    kind: str = "clump"
    template: str | None = None

    def __post_init__(self) -> None:
        where = f"MixComponent {self.name!r}"
        require_range(f"{where}: d_min", self.d_min, 0.0, low_inclusive=False)
        require_range(f"{where}: d_max", self.d_max, float(self.d_min))
        require_range(f"{where}: volume_percent", self.volume_percent, 0.0, 100.0)
        if self.kind not in _KINDS:
            raise ValidationError(f"{where}: kind = {self.kind!r}; allowed: {_KINDS}")
        if self.kind == "sphere":
            if self.template not in (None, "sphere"):
                raise ValidationError(
                    f"{where}: template = {self.template!r}; a sphere component takes 'sphere'"
                )
            object.__setattr__(self, "template", "sphere")
        elif not isinstance(self.template, str) or not self.template or self.template == "sphere":
            raise ValidationError(
                f"{where}: template = {self.template!r}; a clump component needs a template key (e.g. 'A')"
            )

    @property
    def mean_locator_volume(self) -> float:
        return mean_locator_volume(self.d_min, self.d_max)


@dataclass(frozen=True)
class Mix:
    """Aggregate components plus the mortar (and voids) share, in volume % of the specimen."""

    components: tuple[MixComponent, ...]
    mortar_percent: float = 0.0

    def __post_init__(self) -> None:
        comps = tuple(self.components)
        object.__setattr__(self, "components", comps)
        if not comps:
            raise ValidationError("Mix.components = () is empty; allowed: one or more MixComponent")
        for i, c in enumerate(comps):
            if not isinstance(c, MixComponent):
                raise ValidationError(f"Mix.components[{i}] = {c!r} is not a MixComponent")
        require_range("Mix.mortar_percent", self.mortar_percent, 0.0, 100.0)
        total = self.aggregate_percent + float(self.mortar_percent)
        require_range("Mix: sum of volume_percent and mortar_percent", round(total, 9), 0.0, 100.0)

    @property
    def aggregate_percent(self) -> float:
        return float(sum(c.volume_percent for c in self.components))

    def placement_order(self) -> list[int]:
        """Component indices, largest first (by d_max, then d_min; ties keep the mix order)."""
        return sorted(
            range(len(self.components)),
            key=lambda i: (-self.components[i].d_max, -self.components[i].d_min, i),
        )


_MM = 1e-3


def _table2(percents: Sequence[float], mortar: float) -> Mix:
    a1, a2, a3, a4, fine = percents
    return Mix(
        components=(
            MixComponent("aggregate 1", 14 * _MM, 16 * _MM, a1, "clump", "A"),
            MixComponent("aggregate 2", 12 * _MM, 14 * _MM, a2, "clump", "B"),
            MixComponent("aggregate 3", 10 * _MM, 12 * _MM, a3, "clump", "C"),
            MixComponent("aggregate 4", 8 * _MM, 10 * _MM, a4, "clump", "D"),
            MixComponent("fine aggregate", 4.75 * _MM, 8 * _MM, fine, "sphere", "sphere"),
        ),
        mortar_percent=mortar,
    )


#: Table 2, Group CA (volume % of the specimen).
MIX_CA = _table2((7.058, 7.058, 7.058, 7.057, 11.469), 60.300)
#: Table 2, Group CB.
MIX_CB = _table2((7.353, 7.353, 7.353, 7.353, 11.948), 58.640)

PRESET_CONTAINERS = {"CA": Cylinder(0.072, 0.1556), "CB": Cylinder(0.072, 0.1554)}
PRESET_MIXES = {"CA": MIX_CA, "CB": MIX_CB}


# --------------------------------------------------------------------------------------------- formulas


def mean_locator_volume(d_min: float, d_max: float) -> float:
    """(pi/6) E[d^3] for d uniform in [d_min, d_max]."""
    a, b = float(d_min), float(d_max)
    if b - a <= 1e-15 * max(b, 1.0):
        return math.pi / 6.0 * b**3
    return math.pi / 6.0 * (b**4 - a**4) / (4.0 * (b - a))


def locator_count(component: MixComponent, container_volume: float, ratio: float = 1.0) -> int:
    """N = floor(x + 1/2), x = (volume_percent/100) V / (ratio × mean locator volume)."""
    require_range("container_volume", container_volume, 0.0, low_inclusive=False)
    require_range(f"template_volume_ratio[{component.template!r}]", ratio, 0.0, low_inclusive=False)
    x = component.volume_percent / 100.0 * float(container_volume) / (ratio * component.mean_locator_volume)
    return int(math.floor(x + 0.5))


def template_scale(template_W: float, locator_diameter):
    """Scale factor for a clump template so that its size W equals the locator diameter:
    ``locator_diameter / template_W`` (works on arrays of diameters)."""
    require_range("template_W", template_W, 0.0, low_inclusive=False)
    if np.ndim(locator_diameter):
        return np.asarray(locator_diameter, dtype=np.float64) / float(template_W)
    return float(locator_diameter) / float(template_W)


# --------------------------------------------------------------------------------------------- placement


@dataclass
class LocatorSet:
    """Placed locators, in placement order (largest component first).

    Per locator: ``component`` (index into ``mix.components``), ``centres`` (N, 3) [m], ``diameters``
    (N,) [m], ``quaternions`` (N, 4) (x, y, z, w; uniformly random rotations). Per component (indexed
    like ``mix.components``): ``target_counts``, ``placed_counts``, ``ratios``, ``target_percent``,
    ``achieved_percent`` (sum of locator volumes × ratio / container volume × 100).
    """

    container: Cylinder | Prism
    mix: Mix
    component: np.ndarray
    centres: np.ndarray
    diameters: np.ndarray
    quaternions: np.ndarray
    ratios: np.ndarray
    target_counts: np.ndarray
    placed_counts: np.ndarray
    complete: bool = True
    failed_component: int | None = None
    attempts: int = 0
    order: list[int] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.diameters.shape[0])

    @property
    def radii(self) -> np.ndarray:
        return 0.5 * self.diameters

    @property
    def target_percent(self) -> np.ndarray:
        return np.array([c.volume_percent for c in self.mix.components], dtype=np.float64)

    @property
    def locator_volumes(self) -> np.ndarray:
        return math.pi / 6.0 * self.diameters**3

    @property
    def achieved_percent(self) -> np.ndarray:
        vol = np.bincount(self.component, weights=self.locator_volumes, minlength=len(self.mix.components))
        return 100.0 * vol * self.ratios / self.container.volume

    @property
    def locator_percent(self) -> np.ndarray:
        """Volume % of the locator spheres themselves (no ratio): the packing the placement had to reach."""
        vol = np.bincount(self.component, weights=self.locator_volumes, minlength=len(self.mix.components))
        return 100.0 * vol / self.container.volume

    def summary(self) -> str:
        lines = [f"{'component':<16}{'N target':>9}{'N placed':>9}{'target %':>10}{'achieved %':>11}"]
        ach = self.achieved_percent
        for i, c in enumerate(self.mix.components):
            lines.append(
                f"{c.name:<16}{self.target_counts[i]:>9d}{self.placed_counts[i]:>9d}"
                f"{c.volume_percent:>10.3f}{ach[i]:>11.3f}"
            )
        lines.append(f"locator packing {self.locator_percent.sum():.2f} % of {self.container!r}")
        return "\n".join(lines)


class _GridHash:
    """Uniform grid for the overlap test, rebuilt for each component (``reset``).

    Each stored locator i is listed in every cell that its box ``c_i ± (R_i + r_query + gap)`` touches,
    ``r_query`` being the largest radius that will be queried until the next reset. A candidate of
    radius ``r <= r_query`` can then only clash with the locators listed in its own cell, so a query
    reads one row of indices. Rows have a common capacity, grown by doubling; row ``ncell`` is a
    permanently empty sentinel.
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray, capacity: int) -> None:
        self.lo = lo
        self.hi = hi
        self.centres = np.zeros((max(capacity, 1), 3))
        self.radii = np.zeros(max(capacity, 1))
        self.n = 0

    def reset(self, cell: float, r_query: float, gap: float) -> None:
        extent = self.hi - self.lo
        cell = max(cell, float(np.prod(extent) / 2e6) ** (1.0 / 3.0))  # at most ~2e6 cells
        self.cell = cell
        self.reach = r_query + gap
        self.dims = np.maximum(1, np.ceil(extent / cell).astype(np.int64))
        self.ncell = int(np.prod(self.dims))
        self.count = np.zeros(self.ncell + 1, dtype=np.int64)
        self.items = np.full((self.ncell + 1, 8), -1, dtype=np.int64)
        for i in range(self.n):
            self._insert(i)

    def _cell_of(self, p: np.ndarray) -> np.ndarray:
        c = np.clip(np.floor((p - self.lo) / self.cell).astype(np.int64), 0, self.dims - 1)
        return (c[..., 0] * self.dims[1] + c[..., 1]) * self.dims[2] + c[..., 2]

    def free(self, p: np.ndarray, r: float, gap: float) -> np.ndarray:
        """Which candidate centres p (K, 3) of radius r (<= r_query) overlap no stored locator."""
        cells = self._cell_of(p)
        cap = int(self.count[cells].max()) if self.n else 0
        if cap == 0:
            return np.ones(p.shape[0], dtype=bool)
        idx = self.items[cells, :cap]  # (K, cap), -1 where empty
        valid = idx >= 0
        safe = np.where(valid, idx, 0)
        d = self.centres[safe] - p[:, None, :]
        dist2 = np.einsum("kcx,kcx->kc", d, d)
        reach = r + self.radii[safe] + gap
        return ~(valid & (dist2 < reach * reach)).any(axis=1)

    def _insert(self, i: int) -> None:
        ext = self.radii[i] + self.reach
        c0 = np.clip(
            np.floor((self.centres[i] - ext - self.lo) / self.cell).astype(np.int64), 0, self.dims - 1
        )
        c1 = np.clip(
            np.floor((self.centres[i] + ext - self.lo) / self.cell).astype(np.int64), 0, self.dims - 1
        )
        ix, iy, iz = np.meshgrid(
            np.arange(c0[0], c1[0] + 1),
            np.arange(c0[1], c1[1] + 1),
            np.arange(c0[2], c1[2] + 1),
            indexing="ij",
        )
        cells = ((ix * self.dims[1] + iy) * self.dims[2] + iz).ravel()
        k = self.count[cells]
        cap = self.items.shape[1]
        if int(k.max()) >= cap:
            grown = np.full((self.items.shape[0], 2 * cap), -1, dtype=np.int64)
            grown[:, :cap] = self.items
            self.items = grown
        self.items[cells, k] = i
        self.count[cells] = k + 1

    def add(self, p: np.ndarray, r: float) -> None:
        i = self.n
        self.centres[i] = p
        self.radii[i] = r
        self.n += 1
        self._insert(i)


def _resolve_ratios(mix: Mix, template_volume_ratio: Mapping[str, float] | None) -> np.ndarray:
    ratios = []
    for c in mix.components:
        if template_volume_ratio is None:
            ratio = 1.0
        elif c.template in template_volume_ratio:
            ratio = template_volume_ratio[c.template]
        elif c.kind in template_volume_ratio:
            ratio = template_volume_ratio[c.kind]
        elif c.kind == "sphere":
            ratio = 1.0
        else:
            raise ValidationError(
                f"template_volume_ratio has no entry for template {c.template!r} (component {c.name!r}); "
                f"keys given: {sorted(template_volume_ratio)}"
            )
        require_range(f"template_volume_ratio[{c.template!r}]", ratio, 0.0, low_inclusive=False)
        ratios.append(float(ratio))
    return np.array(ratios)


def place_locators(
    container: Cylinder | Prism,
    mix: Mix,
    template_volume_ratio: Mapping[str, float] | None = None,
    rng=0,
    max_attempts: int = 200_000,
    *,
    gap: float = 0.0,
    wall_clearance: float = 0.0,
    stratified: bool = True,
    allow_incomplete: bool = False,
) -> LocatorSet:
    """Place non-overlapping locator spheres for every component of ``mix`` in ``container``.

    Args:
        container: a :class:`Cylinder` or :class:`Prism`.
        mix: the :class:`Mix` (components with their size ranges and volume %).
        template_volume_ratio: template volume / locator-sphere volume, keyed by the component's
            ``template`` key (e.g. ``"A"``), or by its ``kind`` (``"clump"``, ``"sphere"``) as a fallback.
            Spheres default to 1.0; a clump component without an entry is an error. ``None``: 1.0 for all.
        rng: int seed or ``numpy.random.Generator``.
        max_attempts: candidate centres tried per locator before giving up.
        gap: minimum surface-to-surface distance between locators [m].
        wall_clearance: minimum distance from a locator to the container wall [m].
        stratified: stratified (Latin-hypercube) uniform diameters; False: independent uniform draws.
        allow_incomplete: on failure return what was placed (``complete=False``) instead of raising.

    Raises:
        ValidationError: bad inputs (each message names the parameter, its value and the allowed range).
        PlacementError: a locator found no place within ``max_attempts`` (unless ``allow_incomplete``).
    """
    if not isinstance(container, (Cylinder, Prism)):
        raise ValidationError(f"container = {container!r}; allowed: Cylinder or Prism")
    if not isinstance(mix, Mix):
        raise ValidationError(f"mix = {mix!r}; allowed: a Mix")
    require_range("max_attempts", max_attempts, 1)
    max_attempts = int(max_attempts)
    require_range("gap", gap, 0.0)
    require_range("wall_clearance", wall_clearance, 0.0)
    gap = float(gap)
    wall_clearance = float(wall_clearance)
    rng = _rng(rng)
    ratios = _resolve_ratios(mix, template_volume_ratio)
    volume = container.volume
    ncomp = len(mix.components)
    targets = np.array(
        [locator_count(c, volume, ratios[i]) for i, c in enumerate(mix.components)], dtype=np.int64
    )
    order = mix.placement_order()

    # Every locator must fit inside the container on its own.
    lo, hi = container.bounds()
    inner = 0.5 * float(np.min(hi - lo)) - wall_clearance
    for i in order:
        c = mix.components[i]
        if targets[i] > 0 and 0.5 * c.d_max > inner:
            raise ValidationError(
                f"MixComponent {c.name!r}: d_max = {c.d_max!r} is out of range; allowed: (0, {2 * inner}] "
                f"to fit in {container!r} with wall_clearance = {wall_clearance!r}"
            )

    # Diameters, per component, largest first within the component.
    diam_by_comp: dict[int, np.ndarray] = {}
    for i in order:
        c, n = mix.components[i], int(targets[i])
        if stratified and n > 0:
            u = (rng.permutation(n) + rng.random(n)) / n
        else:
            u = rng.random(n)
        diam_by_comp[i] = np.sort(c.d_min + (c.d_max - c.d_min) * u)[::-1]

    total = int(targets.sum())
    active = [i for i in order if targets[i] > 0]
    grid = _GridHash(lo, hi, total)
    comp_out = np.empty(total, dtype=np.int64)
    diam_out = np.empty(total)
    placed = np.zeros(ncomp, dtype=np.int64)
    attempts_total = 0
    failed: int | None = None

    for i in active:
        c = mix.components[i]
        grid.reset(cell=c.d_max + gap, r_query=0.5 * c.d_max, gap=gap)
        batch = 8
        for d in diam_by_comp[i]:
            r = 0.5 * float(d)
            tried = 0
            ok_at = -1
            while tried < max_attempts:
                k = min(batch, max_attempts - tried)
                cand = container.random_points(k, rng, margin=r + wall_clearance)
                free = grid.free(cand, r, gap)
                hit = np.flatnonzero(free)
                if hit.size:
                    ok_at = int(hit[0])
                    tried += ok_at + 1
                    break
                tried += k
                batch = min(2 * batch, 4096)
            attempts_total += tried
            if ok_at < 0:
                failed = i
                break
            # Keep the batch near the expected number of tries (acceptance falls as the packing fills).
            batch = int(min(4096, max(8, 2 * tried)))
            comp_out[grid.n] = i
            diam_out[grid.n] = d
            grid.add(cand[ok_at], r)
            placed[i] += 1
        if failed is not None:
            break

    n = grid.n
    result = LocatorSet(
        container=container,
        mix=mix,
        component=comp_out[:n].copy(),
        centres=grid.centres[:n].copy(),
        diameters=diam_out[:n].copy(),
        quaternions=random_quaternions(n, rng),
        ratios=ratios,
        target_counts=targets,
        placed_counts=placed,
        complete=failed is None,
        failed_component=failed,
        attempts=attempts_total,
        order=order,
    )
    if failed is not None and not allow_incomplete:
        c = mix.components[failed]
        ach = result.achieved_percent
        raise PlacementError(
            f"component {c.name!r} ({c.d_min * 1e3:g}-{c.d_max * 1e3:g} mm): locator {placed[failed] + 1} of "
            f"{targets[failed]} found no place after max_attempts = {max_attempts} candidates; reached "
            f"{ach[failed]:.3f} % of the target {c.volume_percent:.3f} % (locator packing "
            f"{result.locator_percent.sum():.2f} % of the container)"
        )
    return result
