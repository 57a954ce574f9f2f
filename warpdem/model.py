"""Model (what does not change per step) and State (what does), as struct-of-arrays on one device.

Layout, after newton / warp.sim:

* a **body** is a rigid body: a free sphere or a clump of pebbles; it carries mass, inertia, pose and
  velocities;
* a **particle** is a sphere that collides: a free sphere is a body with one particle at its centre,
  a clump is a body with several. Contacts are found between particles and act on their bodies.

Bodies are stored in spatially coherent (Morton) order, and each body's particles are contiguous;
``Model.body_input_index`` maps back to the order in which the builder received them (a random order
measured 2-3x slower in a prototype, so the order is the engine's, not the user's).

Lifecycle: a Model changes after it is made only through :meth:`Model.assign` (an array, in place),
:meth:`Model.set_bonds` (the bond list) or :meth:`Model.changed` (after writing an array by other means).
Each bumps ``Model.revision`` and names the part that changed (:data:`MODEL_PARTS`); a Solver made
earlier checks the revision once per block and refreshes what it derived from that part
(warpdem/solver/lifecycle.py). Setting a field directly raises an AttributeError.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.kernels.enums import BodyFlag, Phase, WallKind  # noqa: F401 (re-exported: warpdem.model.Phase)
from warpdem.kernels.features import Features

from .bond_list import BOND_STATE_ARRAYS
from .validation import ValidationError

#: The parts of a model that may change after it is made (what a Solver refreshes; solver/lifecycle.py).
MODEL_PARTS = ("bonds", "masses", "friction", "stiffness", "walls", "geometry")

#: The arrays :meth:`Model.assign` may change, with their part. The others (sizes, indices, radii, phases,
#: flags, the particle -> body map) define the scene's structure: neighbour grids, gathers, bond classes
#: and feature flags are derived from them, so a changed structure is a new model (ModelBuilder).
CHANGEABLE_ARRAYS = {
    "body_mass": "masses",
    "body_inv_mass": "masses",
    "body_inertia": "masses",
    "body_inv_inertia": "masses",
    # only the kinematic bit (rigid glue makes specimen bodies move with a platen); a body's clump bit is
    # fixed: the kernels' pebble layout follows it
    "body_flags": "masses",
    "particle_friction": "friction",
    "wall_friction": "friction",
    "particle_kn": "stiffness",
    "particle_ks": "stiffness",
    "body_nominal_stiffness": "stiffness",
    "wall_youngs_modulus": "stiffness",
    "wall_poisson_ratio": "stiffness",
    "wall_velocity": "walls",
    "particle_offset": "geometry",
}


@dataclass
class Model:
    """Static description of a scene on one device (SI units; arrays are Warp arrays unless noted).

    Bodies (``body_count``):
        body_mass (float64, kg), body_inv_mass (float64, 1/kg; 0 for kinematic bodies),
        body_inertia (vec3d, kg m^2: principal moments; a sphere's three are equal),
        body_inv_inertia (vec3d, 1/(kg m^2)), body_flags (int32: 1 kinematic, 2 clump),
        body_min_radius (float64, m: smallest particle of the body, for the runaway check),
        body_nominal_stiffness (float64, N/m: stiffness of one contact with a like particle, the floor of
        the timestep estimate), body_particle_start / body_particle_count (int32),
        body_input_index (numpy int64: builder index of each stored body),
        body_of_input (numpy int64: stored index of each builder body).
    Particles (``particle_count``):
        particle_body (int32), particle_offset (vec3d, m: centre in the body's principal frame),
        particle_radius (float64, m), particle_material (int32), particle_phase (int32, :class:`Phase`),
        particle_kn / particle_ks (float64, N/m: entity stiffnesses, Eq. 18-19), particle_friction (float64).
    Walls (``wall_count``):
        wall_kind (int32, :class:`WallKind`), wall_axis (vec3d: plane normal into the domain, or cylinder
        axis), wall_radius (float64, m; cylinders), wall_velocity (vec3d, m/s),
        wall_youngs_modulus (float64, Pa), wall_poisson_ratio (float64), wall_friction (float64).
        Initial wall points are in ``wall_point_initial`` (numpy); the current ones live in the State.
    """

    device: wp.context.Device
    features: Features
    body_count: int
    particle_count: int
    wall_count: int
    gravity: np.ndarray
    materials: list
    radius_max: float

    body_mass: wp.array
    body_inv_mass: wp.array
    body_inertia: wp.array
    body_inv_inertia: wp.array
    body_flags: wp.array
    body_min_radius: wp.array
    body_nominal_stiffness: wp.array
    body_particle_start: wp.array
    body_particle_count: wp.array
    body_input_index: np.ndarray
    body_of_input: np.ndarray

    particle_body: wp.array
    particle_offset: wp.array
    particle_radius: wp.array
    particle_material: wp.array
    particle_phase: wp.array
    particle_kn: wp.array
    particle_ks: wp.array
    particle_friction: wp.array

    wall_kind: wp.array
    wall_axis: wp.array
    wall_radius: wp.array
    wall_velocity: wp.array
    wall_youngs_modulus: wp.array
    wall_poisson_ratio: wp.array
    wall_friction: wp.array
    wall_point_initial: np.ndarray

    initial: dict  # numpy arrays of the initial state, in stored order (see ModelBuilder.finalize)
    bonds: object = None  # warpdem.bonds.Bonds once install_bonds() has run, else None

    def __post_init__(self):
        #: Bumped by every change after creation (:meth:`changed`); a Solver compares it once per block.
        object.__setattr__(self, "revision", 0)
        object.__setattr__(self, "_changes", [])  # (revision, part), in order
        object.__setattr__(self, "_sealed", True)
        # Host arrays are read-only: gravity is a by-value kernel argument (captured graphs keep it) and
        # the others map indices, so an in-place write would go unnoticed or corrupt the maps.
        for name in ("gravity", "body_input_index", "body_of_input", "wall_point_initial"):
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    def __setattr__(self, name, value):
        # A field set directly would bypass the revision, and a Solver would keep stale parts.
        if getattr(self, "_sealed", False) and name in _MODEL_FIELDS:
            raise AttributeError(
                f"Model.{name} cannot be set after the model is made; use model.assign({name!r}, values) "
                "for an array, model.set_bonds(bonds) for the bond list"
            )
        object.__setattr__(self, name, value)

    # -- changes after creation -----------------------------------------------------------------------
    def assign(self, name: str, values) -> None:
        """Overwrite the model array ``name`` in place with ``values`` (numpy-like, the array's shape:
        (n,) for scalars, (n, 3) for vectors; SI units as in the class docstring) and record the change.

        In place, so kernels and captured graphs keep their pointers. A wall velocity that becomes
        non-zero turns ``features.moving_walls`` on (a Solver then rebuilds its parts).
        """
        part = CHANGEABLE_ARRAYS.get(name)
        if part is None:
            raise ValidationError(
                f"model array {name!r} cannot change after the model is made; allowed: "
                f"{', '.join(CHANGEABLE_ARRAYS)}"
            )
        array = getattr(self, name)
        values = np.asarray(values)
        vector = wp.types.type_is_vector(array.dtype)
        shape = tuple(array.shape) + ((array.dtype._length_,) if vector else ())
        if values.shape != shape:
            raise ValidationError(f"model.assign({name!r}): values of shape {values.shape}; allowed: {shape}")
        bad = np.flatnonzero(~np.isfinite(values.astype(np.float64)))
        if bad.size:
            raise ValidationError(
                f"model.assign({name!r}): entry {int(bad[0])} (flat) is {values.flat[bad[0]]!r}; allowed: "
                "finite numbers"
            )
        if name == "body_flags":
            old = array.numpy()
            changed = np.flatnonzero((old ^ values) & ~int(BodyFlag.KINEMATIC))
            if changed.size:
                raise ValidationError(
                    f"model.assign('body_flags'): body {int(changed[0])} changes a bit other than KINEMATIC "
                    f"({int(old[changed[0]])} -> {int(values[changed[0]])}); allowed: the kinematic bit only"
                )
        array.assign(values)
        if name == "wall_velocity" and not self.features.moving_walls and np.any(values != 0.0):
            object.__setattr__(self, "features", dataclasses.replace(self.features, moving_walls=True))
        if name == "body_flags" and not self.features.kinematic and np.any(values & int(BodyFlag.KINEMATIC)):
            object.__setattr__(self, "features", dataclasses.replace(self.features, kinematic=True))
        self.changed(part)

    def set_bonds(self, bonds) -> None:
        """Replace the bond list (a :class:`~warpdem.bond_list.Bonds`, or None for none) and switch
        ``features.bonds`` to match; :func:`warpdem.bonds.install_bonds` and ``add_bonds`` call this."""
        object.__setattr__(self, "bonds", bonds)
        object.__setattr__(self, "features", dataclasses.replace(self.features, bonds=bonds is not None))
        self.changed("bonds")

    def changed(self, part: str) -> None:
        """Record that ``part`` (one of :data:`MODEL_PARTS`) changed: :meth:`assign` and :meth:`set_bonds`
        call it; call it yourself after writing a model array by other means (e.g. from a kernel)."""
        if part not in MODEL_PARTS:
            raise ValidationError(f"model part {part!r} is unknown; allowed: {', '.join(MODEL_PARTS)}")
        object.__setattr__(self, "revision", self.revision + 1)
        self._changes.append((self.revision, part))

    def changes_since(self, revision: int) -> frozenset:
        """The parts changed after ``revision`` (empty if none)."""
        return frozenset(part for rev, part in self._changes if rev > revision)

    def state(self, pair_capacity: int | None = None) -> State:
        """A new State at the builder's initial conditions.

        Args:
            pair_capacity: initial size of the candidate-pair buffer; it grows by itself when exceeded.
        """
        if pair_capacity is None:
            pair_capacity = 8 * self.particle_count + 64
        return State.from_initial(self, pair_capacity)

    def body_index(self, input_index: int) -> int:
        """Stored index of the body that the builder returned as ``input_index``."""
        return int(self.body_of_input[input_index])


_MODEL_FIELDS = frozenset(f.name for f in dataclasses.fields(Model))

_STATE_ARRAYS = (
    "pair_bond",
    "body_q",
    "body_rot",
    "body_v",
    "body_w",
    "body_momentum",
    "body_force",
    "body_torque",
    "particle_x_at_build",
    "wall_point",
    "wall_point_at_build",
    "wall_near",
    "wall_shear",
    "pair_offsets",
    "pair_i",
    "pair_j",
    "pair_shear",
    "clock_time",
    "clock_step",
    "dt",
)


class State:
    """Everything that changes per step, on the model's device; the solver updates it in place.

    Attributes:
        body_q (vec3d, m): centre of mass. body_rot (quatd): principal frame -> world (clumps).
        body_v (vec3d, m/s) and body_w (vec3d, rad/s, world frame): velocities at the half step.
        body_momentum (vec3d, kg m^2/s): world angular momentum of clumps at the half step.
        body_force (vec3d, N), body_torque (vec3d, N m): the sums of the last step (kept for reactions).
        particle_x (vec3d, m): particle centres (the same array as body_q when there are no clumps).
        particle_x_at_build (vec3d, m): particle centres at the last neighbour rebuild (skin check).
        wall_point (vec3d, m): current wall reference points; wall_point_at_build (vec3d, m): at the last
        rebuild; wall_near (int32): 1 for particles within the skin of a wall at the last rebuild.
        wall_shear (vec3d, N): shear history of particle-wall contacts, ``[particle * wall_count + wall]``.
        pair_offsets (int32, particle_count + 1), pair_i, pair_j (int32), pair_shear (vec3d, N): the
        candidate pairs in CSR order with their shear history; pair_offsets[-1] is the pair count.
        clock_time (float64[1], s), clock_step (int64[1]), dt (float64[1], s: the current step).
    """

    def __init__(self, model: Model):
        self.model = model
        #: True once a solver has built the candidate-pair list for these positions (saved in checkpoints,
        #: so that a resumed run does not rebuild at another step than the uninterrupted one would).
        self.neighbour_list_valid = False
        #: Raised whenever the pair list is filled from outside the solver (assign, load_arrays, new pair
        #: buffers), so that what a solver derived from the list (deterministic mode's columns) is
        #: rebuilt even when the State object is the same.
        self.pair_revision = 0

    @classmethod
    def from_initial(cls, model: Model, pair_capacity: int) -> State:
        s = cls(model)
        dev = model.device
        init = model.initial
        s.body_q = wp.array(init["body_q"], dtype=wp.vec3d, device=dev)
        s.body_rot = wp.array(init["body_rot"], dtype=wp.quatd, device=dev)
        s.body_v = wp.array(init["body_v"], dtype=wp.vec3d, device=dev)
        s.body_w = wp.array(init["body_w"], dtype=wp.vec3d, device=dev)
        s.body_momentum = wp.array(init["body_momentum"], dtype=wp.vec3d, device=dev)
        s.body_force = wp.zeros(model.body_count, dtype=wp.vec3d, device=dev)
        s.body_torque = wp.zeros(model.body_count, dtype=wp.vec3d, device=dev)
        if model.features.clumps:
            s.particle_x = wp.array(init["particle_x"], dtype=wp.vec3d, device=dev)
        else:
            s.particle_x = s.body_q
        s.particle_x_at_build = wp.array(init["particle_x"], dtype=wp.vec3d, device=dev)
        wall_points = model.wall_point_initial if model.wall_count else np.zeros((1, 3))
        s.wall_point = wp.array(wall_points, dtype=wp.vec3d, device=dev)
        s.wall_point_at_build = wp.array(wall_points, dtype=wp.vec3d, device=dev)
        # Until the first rebuild every particle counts as near a wall (safe).
        s.wall_near = wp.ones(model.particle_count if model.wall_count else 1, dtype=wp.int32, device=dev)
        s.wall_shear = wp.zeros(max(1, model.particle_count * model.wall_count), dtype=wp.vec3d, device=dev)
        s.pair_offsets = wp.zeros(model.particle_count + 1, dtype=wp.int32, device=dev)
        s.pair_i = wp.zeros(pair_capacity, dtype=wp.int32, device=dev)
        s.pair_j = wp.zeros(pair_capacity, dtype=wp.int32, device=dev)
        s.pair_shear = wp.zeros(pair_capacity, dtype=wp.vec3d, device=dev)
        s.pair_bond = wp.full(pair_capacity if model.bonds is not None else 1, -1, dtype=wp.int32, device=dev)
        if model.bonds is not None:
            s.add_bond_arrays()
        s.clock_time = wp.zeros(1, dtype=wp.float64, device=dev)
        s.clock_step = wp.zeros(1, dtype=wp.int64, device=dev)
        s.dt = wp.zeros(1, dtype=wp.float64, device=dev)
        return s

    # -- buffers --------------------------------------------------------------------------------------
    @property
    def pair_capacity(self) -> int:
        return self.pair_j.shape[0]

    def grow_pairs(self, capacity: int) -> None:
        """Reallocate the candidate-pair buffers to ``capacity`` (contents are rebuilt by the solver;
        used to grow on overflow and to fit the buffer after the first build)."""
        dev = self.model.device
        self.pair_revision += 1
        self.pair_i = wp.zeros(capacity, dtype=wp.int32, device=dev)
        self.pair_j = wp.zeros(capacity, dtype=wp.int32, device=dev)
        self.pair_shear = wp.zeros(capacity, dtype=wp.vec3d, device=dev)
        self.pair_bond = wp.full(
            capacity if self.model.bonds is not None else 1, -1, dtype=wp.int32, device=dev
        )

    def add_bond_arrays(self) -> None:
        """Allocate the bond state (all intact, no force) for ``model.bonds``; pair_bond per pair slot."""
        count = self.model.bonds.count
        dev = self.model.device
        self.bond_status = wp.zeros(count, dtype=wp.int32, device=dev)
        self.bond_shear = wp.zeros(count, dtype=wp.vec3d, device=dev)
        self.bond_bending = wp.zeros(count, dtype=wp.vec3d, device=dev)
        self.bond_twisting = wp.zeros(count, dtype=wp.float64, device=dev)
        self.bond_opening_at_failure = wp.zeros(count, dtype=wp.float64, device=dev)
        self.bond_opening_max = wp.zeros(count, dtype=wp.float64, device=dev)
        self.bond_force_at_max = wp.zeros(count, dtype=wp.float64, device=dev)
        if self.pair_bond.shape[0] != self.pair_capacity:
            self.pair_bond = wp.full(self.pair_capacity, -1, dtype=wp.int32, device=dev)
        self.neighbour_list_valid = False  # pairs must learn which of them are bonded

    @property
    def array_names(self) -> tuple:
        """Names of this state's arrays (bond arrays included when the model has bonds)."""
        if self.model.bonds is None:
            return _STATE_ARRAYS
        return _STATE_ARRAYS + BOND_STATE_ARRAYS

    def clone(self) -> State:
        """A deep copy on the same device."""
        s = State(self.model)
        for name in self.array_names:
            setattr(s, name, wp.clone(getattr(self, name)))
        s.particle_x = wp.clone(self.particle_x) if self.model.features.clumps else s.body_q
        s.neighbour_list_valid = self.neighbour_list_valid
        return s

    def assign(self, other: State) -> None:
        """Copy ``other`` into this state's arrays (same shapes; pointers stay, so graphs stay valid)."""
        for name in self.array_names:
            wp.copy(getattr(self, name), getattr(other, name))
        if self.model.features.clumps:
            wp.copy(self.particle_x, other.particle_x)
        self.neighbour_list_valid = other.neighbour_list_valid
        self.pair_revision += 1

    # -- host views -----------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s] (reads the device)."""
        return float(self.clock_time.numpy()[0])

    @property
    def step(self) -> int:
        """Steps taken so far (reads the device)."""
        return int(self.clock_step.numpy()[0])

    @property
    def pair_count(self) -> int:
        """Number of candidate pairs in the list (touching or within the skin)."""
        return int(self.pair_offsets.numpy()[-1])

    def arrays(self) -> dict:
        """Copies of all state arrays as numpy, by name (checkpoints, outputs).

        Copies, because on the CPU ``wp.array.numpy()`` is a live view that later steps overwrite.
        """
        out = {name: getattr(self, name).numpy().copy() for name in self.array_names}
        out["particle_x"] = self.particle_x.numpy().copy()
        return out

    def load_arrays(self, arrays: dict) -> None:
        """Fill this state from :meth:`arrays` output (resizes the pair buffers as needed)."""
        cap = arrays["pair_j"].shape[0]
        if cap != self.pair_capacity:
            self.grow_pairs(cap)
        self.pair_revision += 1
        dev = self.model.device
        for name in self.array_names:
            current = getattr(self, name)
            setattr(self, name, wp.array(arrays[name], dtype=current.dtype, device=dev))
        if self.model.features.clumps:
            self.particle_x = wp.array(arrays["particle_x"], dtype=wp.vec3d, device=dev)
        else:
            self.particle_x = self.body_q

    STATE_ARRAYS = _STATE_ARRAYS
