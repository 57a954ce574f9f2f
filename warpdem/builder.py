"""ModelBuilder: Python lists in, a validated Model on a device out."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.kernels.features import Features

from .massprops import MassProperties, grid_neighbour_pairs, union_mass_properties
from .materials import Material
from .model import Model, Phase, WallKind
from .rotations import matrix_to_quat, quat_multiply, quat_rotate, quat_rotate_inverse
from .validation import ValidationError, require_range, require_vector

#: Union mass properties at scale 1 and unit density, by pebbles: specimens add the same template at many
#: scales to several builders (packing, then the final model), and each union integral costs ~0.1-1 s.
_MASS_PROPERTIES_CACHE: dict = {}


@dataclass
class ClumpTemplate:
    """Pebbles of a clump shape in the template's own frame (metres), before scaling."""

    name: str
    centers: np.ndarray  # (n, 3) m
    radii: np.ndarray  # (n,) m

    def mass_properties(self, scale: float, density: float) -> MassProperties:
        """Union mass properties of the template scaled by ``scale`` with ``density`` [kg/m^3].

        The union integral is done once per template (cached process-wide by the pebbles' bytes) at scale
        1 and unit density, and scaled exactly: volume s^3, mass rho s^3 V, centre of mass s c, inertia
        rho s^5 I, same principal axes. A specimen has hundreds of clumps of four templates, each at its
        own scale; integrating each one took 30 s of a full-scale CA build.
        """
        key = (self.centers.tobytes(), self.radii.tobytes())
        unit = _MASS_PROPERTIES_CACHE.get(key)
        if unit is None:
            unit = union_mass_properties(self.centers, self.radii, 1.0)
            _MASS_PROPERTIES_CACHE[key] = unit
        s, rho = float(scale), float(density)
        return MassProperties(
            volume=unit.volume * s**3,
            mass=unit.mass * rho * s**3,
            center_of_mass=unit.center_of_mass * s,
            inertia=unit.inertia * (rho * s**5),
            principal_moments=unit.principal_moments * (rho * s**5),
            principal_axes=unit.principal_axes,
        )


def _touches_another(centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """For each sphere (centres (n, 3) [m], radii (n,) [m]), whether another one touches or overlaps it
    (centre distance <= r_i + r_j). Candidates from a grid (massprops.grid_neighbour_pairs, cells 1 %
    above 2 max(r)), not a dense n x n matrix: the ~41k pebbles of a platen under a 252 mm cube made
    that 40 GB and most of a minute."""
    i, j = grid_neighbour_pairs(centers, 2.02 * float(radii.max()))
    hit = (i != j) & (np.linalg.norm(centers[i] - centers[j], axis=-1) <= radii[i] + radii[j])
    touched = np.zeros(len(centers), dtype=bool)
    touched[i[hit]] = True
    return touched


@dataclass
class _BodyBlock:
    """The n consecutive bodies of one ``add_*`` call, as arrays (SI units).

    Bodies are kept in blocks, not one object each: :meth:`ModelBuilder.add_spheres` of a million mortar
    spheres then costs a few array copies, and :meth:`ModelBuilder.finalize` concatenates a few blocks
    instead of walking a million Python objects (which made every model of a 1M-particle specimen cost
    seconds of host time per build).
    """

    position: np.ndarray  # (n, 3) centre of mass, world [m]
    orientation: np.ndarray  # (n, 4) quaternion (x, y, z, w): principal frame -> world
    velocity: np.ndarray  # (n, 3) [m/s]
    angular_velocity: np.ndarray  # (n, 3) [rad/s], world
    mass: np.ndarray  # (n,) [kg]
    inertia: np.ndarray  # (n, 3) principal moments [kg m^2]
    particle_count: np.ndarray  # (n,) particles per body
    offsets: np.ndarray  # (sum particle_count, 3) particle centres in the principal frame [m], body by body
    radii: np.ndarray  # (sum particle_count,) [m]
    material: np.ndarray  # (n,) material index
    phase: np.ndarray  # (n,) Phase
    kinematic: np.ndarray  # (n,) bool
    clump: np.ndarray  # (n,) bool

    @classmethod
    def one(cls, position, orientation, velocity, angular_velocity, mass, inertia, offsets, radii, material,
            phase, kinematic, clump) -> _BodyBlock:  # fmt: skip
        """A block of a single body (vectors as (3,)/(4,), offsets (k, 3), radii (k,), scalars)."""
        return cls(
            position[None],
            orientation[None],
            velocity[None],
            angular_velocity[None],
            np.array([mass], dtype=np.float64),
            inertia[None],
            np.array([len(radii)]),
            offsets,
            radii,
            np.array([material]),
            np.array([phase]),
            np.array([kinematic]),
            np.array([clump]),
        )


def morton_order(points: np.ndarray) -> np.ndarray:
    """Permutation that sorts ``points`` (n, 3) along a 3-D Morton (Z-order) curve, 21 bits per axis."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    lo = points.min(axis=0)
    span = np.maximum(points.max(axis=0) - lo, 1e-300)
    cells = ((points - lo) / span * (2**21 - 1)).astype(np.uint64)

    def spread(v: np.ndarray) -> np.ndarray:
        # Insert two zero bits between the 21 bits of v (standard magic-number bit interleave).
        v = v & np.uint64(0x1FFFFF)
        v = (v | (v << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
        v = (v | (v << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
        v = (v | (v << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
        v = (v | (v << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
        v = (v | (v << np.uint64(2))) & np.uint64(0x1249249249249249)
        return v

    code = spread(cells[:, 0]) | (spread(cells[:, 1]) << np.uint64(1)) | (spread(cells[:, 2]) << np.uint64(2))
    return np.argsort(code, kind="stable")


#: Smallest critical timestep sqrt(m / k) [s] a free body may have with its own nominal contact stiffness
#: (one contact with a like particle). The paper's smallest pebbles (basalt, 0.45 mm) have ~1e-7 s; a micron
#: grain of the stiffest, lightest solids ~1e-11 s. Below 1e-12 s the mass is "near zero" for this engine: the
#: automatic step of the whole scene (the minimum over bodies) would need ~1e9 steps per simulated
#: millisecond. It is almost always a mistake: a placeholder density, or a radius in the wrong unit.
MIN_CRITICAL_TIMESTEP = 1.0e-12


def _check_free_body_masses(mass, inertia, nominal_stiffness, kinematic, order) -> None:
    """Reject free bodies with non-positive, non-finite or near-zero mass or inertia (named messages).

    ``order`` maps stored to builder indices (messages name builder indices).
    """
    free = ~np.asarray(kinematic)
    for label, values in (("mass [kg]", mass[:, None]), ("principal moment of inertia [kg m^2]", inertia)):
        bad = free & ~np.all(np.isfinite(values) & (values > 0.0), axis=1)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            value = values[k].tolist() if values.shape[1] > 1 else float(values[k, 0])
            raise ValidationError(
                f"body {int(order[k])}: {label} = {value} is out of range; allowed: (0, inf) "
                "(check the material density and the radii)"
            )
    critical = np.sqrt(mass / nominal_stiffness)
    light = free & (critical < MIN_CRITICAL_TIMESTEP)
    if np.any(light):
        k = int(np.flatnonzero(light)[0])
        raise ValidationError(
            f"body {int(order[k])}: mass [kg] = {mass[k]:.4g} is near zero: with its contact stiffness "
            f"{nominal_stiffness[k]:.4g} N/m its critical timestep sqrt(m/k) = {critical[k]:.4g} s; "
            f"allowed: >= {MIN_CRITICAL_TIMESTEP:g} s (the automatic step of the whole scene follows its "
            "lightest body; check the density [kg/m^3] and radius [m] units)"
        )


def _warn_if_low_precision(name: str, values) -> None:
    """Warn when coordinates arrive in less than float64 (e.g. float32 points read from a USD file)."""
    dtype = getattr(values, "dtype", None)
    if dtype is None or dtype.kind != "f" or dtype.itemsize >= 8:
        return
    largest = float(np.max(np.abs(values))) if np.size(values) else 0.0
    rounding = 0.5 * float(np.spacing(dtype.type(largest)))
    warnings.warn(
        f"{name} are {dtype.name}: each coordinate carries a rounding error of up to {rounding:.3g} m "
        f"(half the {dtype.name} spacing at the largest coordinate, {largest:.4g} m). That is comparable to "
        "the bond gap tolerance (1e-8 m), so touching pairs may be left unbonded; a loading step moves a "
        "platen ~1e-11 m. The engine computes in float64: pass float64 positions where they exist.",
        UserWarning,
        stacklevel=3,
    )


class ModelBuilder:
    """Collects materials, spheres, clumps and walls, then builds a :class:`Model` with :meth:`finalize`.

    Indices returned by ``add_*`` are *builder* indices; the model stores bodies in Morton order, and
    ``model.body_index(i)`` gives the stored index of builder body ``i``.

    Example::

        b = ModelBuilder(gravity=(0, 0, -9.81))
        mortar = b.add_material(MORTAR_CA)
        b.add_sphere((0, 0, 0.01), 1.33e-3, mortar)
        b.add_plane((0, 0, 0), (0, 0, 1), mortar)
        model = b.finalize("cpu")
    """

    def __init__(self, gravity=(0.0, 0.0, 0.0)):
        self.gravity = require_vector("gravity [m/s^2]", gravity)
        self.materials: list[Material] = []
        self.templates: list[ClumpTemplate] = []
        self._blocks: list[_BodyBlock] = []
        self._n_bodies = 0
        self._walls: list[dict] = []

    # -- materials and templates ----------------------------------------------------------------------
    def add_material(self, material: Material) -> int:
        """Register a material; returns its index."""
        if not isinstance(material, Material):
            raise ValidationError(f"material = {material!r} must be a warpdem.materials.Material")
        self.materials.append(material)
        return len(self.materials) - 1

    def add_clump_template(self, centers, radii, name: str = "") -> int:
        """Register a clump shape: pebble centres (n, 3) [m] and radii (n,) [m] in the template frame."""
        centers = np.asarray(centers, dtype=np.float64)
        radii = np.asarray(radii, dtype=np.float64)
        label = f"clump template {len(self.templates)} '{name}'"
        if centers.ndim != 2 or centers.shape[1] != 3 or len(centers) == 0:
            raise ValidationError(
                f"{label}: centers has shape {centers.shape}; it must be (n, 3) with n >= 1"
            )
        if radii.shape != (len(centers),):
            raise ValidationError(f"{label}: radii has shape {radii.shape}; it must be ({len(centers)},)")
        if not np.all(np.isfinite(centers)):
            raise ValidationError(f"{label}: centers contain non-finite values")
        bad = np.flatnonzero(~(np.isfinite(radii) & (radii > 0)))
        if len(bad):
            raise ValidationError(f"{label}: pebble {bad[0]} radius = {radii[bad[0]]!r} m; allowed: (0, inf)")
        if len(centers) > 1:
            # A pebble must touch the rest of the clump: a clump of disjoint parts is almost surely a mistake.
            lonely = np.flatnonzero(~_touches_another(centers, radii))
            if len(lonely):
                raise ValidationError(f"{label}: pebble {lonely[0]} touches no other pebble of the clump")
        self.templates.append(ClumpTemplate(name or f"template{len(self.templates)}", centers, radii))
        return len(self.templates) - 1

    # -- bodies ---------------------------------------------------------------------------------------
    def _check_material(self, what: str, material: int) -> int:
        if not (0 <= int(material) < len(self.materials)):
            raise ValidationError(
                f"{what}: material = {material!r}; allowed: a registered material index in "
                f"[0, {len(self.materials) - 1}]"
            )
        return int(material)

    def add_sphere(
        self,
        position,
        radius: float,
        material: int,
        velocity=(0.0, 0.0, 0.0),
        angular_velocity=(0.0, 0.0, 0.0),
        phase: int = Phase.OTHER,
        kinematic: bool = False,
    ) -> int:
        """Add a free sphere; returns its builder body index.

        Args:
            position: centre [m]. radius: [m] > 0. material: index from :meth:`add_material`.
            velocity: [m/s]; angular_velocity: [rad/s] (world frame).
            phase: :class:`~warpdem.model.Phase`. kinematic: move at ``velocity`` regardless of forces.
        """
        i = self._n_bodies
        what = f"sphere {i}"
        pos = require_vector(f"{what}: position [m]", position)
        require_range(f"{what}: radius [m]", radius, low=0.0, low_inclusive=False)
        mat = self.materials[self._check_material(what, material)]
        mass = mat.density * 4.0 / 3.0 * np.pi * radius**3
        inertia = np.full(3, 0.4 * mass * radius**2)
        self._add_block(
            _BodyBlock.one(
                pos,
                np.array([0.0, 0.0, 0.0, 1.0]),
                require_vector(f"{what}: velocity [m/s]", velocity),
                require_vector(f"{what}: angular_velocity [rad/s]", angular_velocity),
                mass,
                inertia,
                np.zeros((1, 3)),
                np.array([float(radius)]),
                int(material),
                int(phase),
                bool(kinematic),
                False,
            )
        )
        return i

    def add_spheres(
        self,
        positions,
        radii,
        material: int,
        velocities=None,
        phase: int = Phase.OTHER,
        kinematic: bool = False,
    ) -> np.ndarray:
        """Add many free spheres at once (positions (n, 3) [m], radii (n,) or scalar [m], velocities (n, 3)).

        Validated as a whole (vectorised), for scenes of millions of spheres; returns builder indices.
        """
        first = self._n_bodies
        _warn_if_low_precision(f"spheres {first}..: positions", positions)
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        n = len(positions)
        radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,))
        velocities = (
            np.zeros_like(positions)
            if velocities is None
            else np.asarray(velocities, dtype=np.float64).reshape(n, 3)
        )
        mat_index = self._check_material(f"spheres {first}..{first + n - 1}", material)
        for label, values in (("position [m]", positions), ("velocity [m/s]", velocities)):
            bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
            if len(bad):
                raise ValidationError(f"sphere {first + bad[0]}: {label} = {values[bad[0]]} is not finite")
        bad = np.flatnonzero(~(np.isfinite(radii) & (radii > 0)))
        if len(bad):
            raise ValidationError(
                f"sphere {first + bad[0]}: radius [m] = {radii[bad[0]]!r} is out of range; allowed: (0, inf)"
            )
        mass = self.materials[mat_index].density * 4.0 / 3.0 * np.pi * radii**3
        # r^2 by np.float_power (libm pow per element), as the former per-sphere scalar ``r ** 2`` did: the
        # array ``radii**2`` is an exact square and differs in the last bit for ~0.1 % of the radii.
        inertia = 0.4 * mass * np.float_power(radii, 2.0)
        self._add_block(
            _BodyBlock(
                positions.copy(),
                np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (n, 4)),
                velocities.copy(),
                np.zeros((n, 3)),
                mass,
                np.repeat(inertia[:, None], 3, axis=1),
                np.ones(n, dtype=np.int64),
                np.zeros((n, 3)),
                radii.copy(),
                np.full(n, mat_index),
                np.full(n, int(phase)),
                np.full(n, bool(kinematic)),
                np.zeros(n, dtype=bool),
            )
        )
        return np.arange(first, first + n, dtype=np.int64)

    def add_clump(
        self,
        template: int,
        position,
        material: int,
        orientation=(0.0, 0.0, 0.0, 1.0),
        scale: float = 1.0,
        velocity=(0.0, 0.0, 0.0),
        angular_velocity=(0.0, 0.0, 0.0),
        phase: int = Phase.AGGREGATE,
        kinematic: bool = False,
    ) -> int:
        """Add a rigid clump of a template's pebbles; returns its builder body index.

        Args:
            template: index from :meth:`add_clump_template`.
            position: world position [m] of the clump's centre of mass.
            material: its density sets mass and inertia, its E, nu, mu the pebbles' contacts.
            orientation: unit quaternion (x, y, z, w) rotating the template frame to the world.
            scale: length factor applied to the template (pebble centres and radii), > 0.
            velocity [m/s], angular_velocity [rad/s] (world); phase; kinematic: as :meth:`add_sphere`.
        """
        i = self._n_bodies
        what = f"clump {i}"
        if not (0 <= int(template) < len(self.templates)):
            raise ValidationError(
                f"{what}: template = {template!r}; allowed: a registered template index in "
                f"[0, {len(self.templates) - 1}]"
            )
        require_range(f"{what}: scale", scale, low=0.0, low_inclusive=False)
        q_user = require_vector(f"{what}: orientation (x, y, z, w)", orientation, 4)
        norm = np.linalg.norm(q_user)
        if abs(norm - 1.0) > 1e-6:
            raise ValidationError(
                f"{what}: orientation = {tuple(orientation)} has norm {norm:.6g}; it must be 1"
            )
        tpl = self.templates[int(template)]
        mat = self.materials[self._check_material(what, material)]
        props = tpl.mass_properties(scale, mat.density)
        axes = props.principal_axes  # columns: principal axes in the template frame
        offsets = (tpl.centers * scale - props.center_of_mass) @ axes  # principal-frame coordinates
        q_body = quat_multiply(q_user / norm, matrix_to_quat(axes))
        self._add_block(
            _BodyBlock.one(
                require_vector(f"{what}: position [m]", position),
                q_body / np.linalg.norm(q_body),
                require_vector(f"{what}: velocity [m/s]", velocity),
                require_vector(f"{what}: angular_velocity [rad/s]", angular_velocity),
                props.mass,
                np.asarray(props.principal_moments, dtype=np.float64),
                offsets,
                tpl.radii * scale,
                int(material),
                int(phase),
                bool(kinematic),
                len(offsets) > 1,
            )
        )
        return i

    # -- walls ----------------------------------------------------------------------------------------
    def add_plane(self, point, normal, material: int, velocity=(0.0, 0.0, 0.0)) -> int:
        """Add an infinite plane through ``point`` [m]; ``normal`` points to where the particles are."""
        i = len(self._walls)
        what = f"wall {i} (plane)"
        n = require_vector(f"{what}: normal", normal)
        if np.linalg.norm(n) < 1e-12:
            raise ValidationError(f"{what}: normal = {tuple(normal)} has zero length")
        self._walls.append(
            dict(
                kind=WallKind.PLANE,
                point=require_vector(f"{what}: point [m]", point),
                axis=n / np.linalg.norm(n),
                radius=0.0,
                velocity=require_vector(f"{what}: velocity [m/s]", velocity),
                material=self._check_material(what, material),
            )
        )
        return i

    def add_cylinder(self, point, axis, radius: float, material: int, velocity=(0.0, 0.0, 0.0)) -> int:
        """Add an infinite cylinder surface (axis through ``point`` [m], ``radius`` [m]), particles inside."""
        i = len(self._walls)
        what = f"wall {i} (cylinder)"
        a = require_vector(f"{what}: axis", axis)
        if np.linalg.norm(a) < 1e-12:
            raise ValidationError(f"{what}: axis = {tuple(axis)} has zero length")
        require_range(f"{what}: radius [m]", radius, low=0.0, low_inclusive=False)
        self._walls.append(
            dict(
                kind=WallKind.CYLINDER,
                point=require_vector(f"{what}: point [m]", point),
                axis=a / np.linalg.norm(a),
                radius=float(radius),
                velocity=require_vector(f"{what}: velocity [m/s]", velocity),
                material=self._check_material(what, material),
            )
        )
        return i

    def _add_block(self, block: _BodyBlock) -> None:
        self._blocks.append(block)
        self._n_bodies += len(block.mass)

    @property
    def body_count(self) -> int:
        return self._n_bodies

    # -- finalize -------------------------------------------------------------------------------------
    def finalize(self, device=None, spatial_sort: bool = True) -> Model:
        """Validate and build the :class:`Model` on ``device`` ("cpu", "cuda", "cuda:0"; default: Warp's).

        Args:
            spatial_sort: store bodies in Morton order of their initial positions (faster kernels).
        """
        if not self._n_bodies:
            raise ValidationError("the scene has no bodies: add spheres or clumps before finalize()")
        device = wp.get_device(device)

        def column(name: str) -> np.ndarray:  # one body or particle attribute, in builder order
            return np.concatenate([getattr(block, name) for block in self._blocks])

        n_bodies = self._n_bodies
        order = morton_order(column("position")) if spatial_sort else np.arange(n_bodies)
        counts_in = column("particle_count")
        counts = counts_in[order].astype(np.int32)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32)
        n_particles = int(counts.sum())
        # Particle k of stored body b is particle k of builder body order[b]: gather the builder-order
        # particle table body by body, in stored order.
        starts_in = np.concatenate([[0], np.cumsum(counts_in)[:-1]])
        gather = np.repeat(starts_in[order], counts) + (np.arange(n_particles) - np.repeat(starts, counts))

        mats = self.materials
        p_body = np.repeat(np.arange(n_bodies, dtype=np.int32), counts)
        p_offset = column("offsets")[gather]
        p_radius = column("radii")[gather]
        p_material = np.repeat(column("material")[order].astype(np.int32), counts)
        p_phase = np.repeat(column("phase")[order].astype(np.int32), counts)
        e = np.array([m.youngs_modulus for m in mats])[p_material]
        nu = np.array([m.poisson_ratio for m in mats])[p_material]
        p_kn = 4.0 * e * p_radius
        p_ks = 2.0 * e * p_radius / (1.0 + nu)
        p_mu = np.array([m.friction for m in mats])[p_material]

        mass = column("mass")[order]
        inertia = column("inertia")[order]
        kinematic = column("kinematic")[order]
        clump = column("clump")[order]
        flags = (kinematic.astype(np.int32) * 1) | (clump.astype(np.int32) * 2)
        # One contact with a like particle, k = (k_n + k_s) / 2 of the largest pebble: floor of the timestep.
        nominal = np.maximum.reduceat(0.5 * (p_kn + p_ks), starts)
        _check_free_body_masses(mass, inertia, nominal, kinematic, order)
        inv_mass = np.where(kinematic, 0.0, 1.0 / mass)
        inv_inertia = np.where(kinematic[:, None], 0.0, 1.0 / inertia)
        min_radius = np.minimum.reduceat(p_radius, starts)

        rot = column("orientation")[order]
        pos = column("position")[order]
        vel = column("velocity")[order]
        omega = column("angular_velocity")[order]
        # World angular momentum L = R I R^T omega (the integrator's variable for clumps).
        momentum = quat_rotate(rot, inertia * quat_rotate_inverse(rot, omega))
        particle_x = pos[p_body] + quat_rotate(rot[p_body], p_offset)

        walls = self._walls
        n_walls = len(walls)
        features = Features(
            clumps=bool(np.any(counts > 1)),
            walls=n_walls > 0,
            moving_walls=any(np.any(w["velocity"] != 0) for w in walls),
            kinematic=bool(np.any(kinematic)),
        )

        def arr(values, dtype, empty_shape=None):
            values = np.asarray(values)
            if values.size == 0:
                values = np.zeros(
                    empty_shape or (1,), dtype=values.dtype if values.dtype != object else float
                )
            return wp.array(values, dtype=dtype, device=device)

        wall_mats = [mats[w["material"]] for w in walls]
        body_of_input = np.empty(n_bodies, dtype=np.int64)
        body_of_input[order] = np.arange(n_bodies)
        return Model(
            device=device,
            features=features,
            body_count=n_bodies,
            particle_count=n_particles,
            wall_count=n_walls,
            gravity=self.gravity.copy(),
            materials=list(mats),
            radius_max=float(p_radius.max()),
            body_mass=arr(mass, wp.float64),
            body_inv_mass=arr(inv_mass, wp.float64),
            body_inertia=arr(inertia, wp.vec3d),
            body_inv_inertia=arr(inv_inertia, wp.vec3d),
            body_flags=arr(flags, wp.int32),
            body_min_radius=arr(min_radius, wp.float64),
            body_nominal_stiffness=arr(nominal, wp.float64),
            body_particle_start=arr(starts, wp.int32),
            body_particle_count=arr(counts, wp.int32),
            body_input_index=np.asarray(order, dtype=np.int64),
            body_of_input=body_of_input,
            particle_body=arr(p_body, wp.int32),
            particle_offset=arr(p_offset, wp.vec3d),
            particle_radius=arr(p_radius, wp.float64),
            particle_material=arr(p_material, wp.int32),
            particle_phase=arr(p_phase, wp.int32),
            particle_kn=arr(p_kn, wp.float64),
            particle_ks=arr(p_ks, wp.float64),
            particle_friction=arr(p_mu, wp.float64),
            wall_kind=arr([int(w["kind"]) for w in walls], wp.int32),
            wall_axis=arr([w["axis"] for w in walls], wp.vec3d, (1, 3)),
            wall_radius=arr([w["radius"] for w in walls], wp.float64),
            wall_velocity=arr([w["velocity"] for w in walls], wp.vec3d, (1, 3)),
            wall_youngs_modulus=arr([m.youngs_modulus for m in wall_mats], wp.float64),
            wall_poisson_ratio=arr([m.poisson_ratio for m in wall_mats], wp.float64),
            wall_friction=arr([m.friction for m in wall_mats], wp.float64),
            wall_point_initial=np.array([w["point"] for w in walls]).reshape(-1, 3),
            initial=dict(
                body_q=pos,
                body_rot=rot,
                body_v=vel,
                body_w=omega,
                body_momentum=momentum,
                particle_x=particle_x,
            ),
        )
