"""Bond installation and the persistent bond list (docs/spec.md §3), independent of the neighbour search.

``install_bonds(model, state, bond_model)`` bonds every pair of particles (of different bodies) whose
gap is within the bond model's tolerance, records U_n at installation, the bond geometry, the contact
class (mortar / ITZ / wall, from the particles' phases), stiffnesses and strengths with the seeded
random variation, and attaches the list to the model (``model.set_bonds``) and its state arrays to the
state. Bonds are stored sorted by (i, j), so bond rows of a particle are contiguous (the neighbour
search looks pairs up there, and the deterministic mode gathers forces by row and column).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .bond_list import Bonds
from .bond_params import BondModel, ContactClass
from .model import Model, Phase, State
from .solver.neighbours import candidate_pairs


def classify_pairs(phase_i: np.ndarray, phase_j: np.ndarray) -> np.ndarray:
    """Contact class of particle pairs from their phases (docs/spec.md §1): platen -> WALL; mortar-mortar ->
    MORTAR; anything with an aggregate (coarse or fine) -> ITZ. Other phases count as mortar."""
    platen = (phase_i == Phase.PLATEN) | (phase_j == Phase.PLATEN)
    aggregate_i = (phase_i == Phase.AGGREGATE) | (phase_i == Phase.FINE_AGGREGATE)
    aggregate_j = (phase_j == Phase.AGGREGATE) | (phase_j == Phase.FINE_AGGREGATE)
    out = np.full(len(phase_i), int(ContactClass.MORTAR), dtype=np.int32)
    out[aggregate_i | aggregate_j] = int(ContactClass.ITZ)
    out[platen] = int(ContactClass.WALL)
    return out


def find_bond_pairs(model: Model, state: State, gap_tolerance: float) -> np.ndarray:
    """Particle pairs (k, 2), i < j, of different bodies with gap (distance - R_i - R_j) <= tolerance [m].

    Uses the engine's own neighbour list with the tolerance as its skin
    (:func:`warpdem.solver.neighbours.candidate_pairs`), so it scales like a simulation step and runs
    on the model's device.
    """
    pairs = candidate_pairs(model, state, max(float(gap_tolerance), 1e-12))
    x = state.particle_x.numpy()
    r = model.particle_radius.numpy()
    gap = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1) - r[pairs[:, 0]] - r[pairs[:, 1]]
    pairs = pairs[gap <= gap_tolerance]
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order]


def install_bonds(
    model: Model, state: State, bond_model: BondModel, seed: int = 0, pairs=None, classes=None
) -> Bonds:
    """Bond the touching pairs of ``state`` and attach the bond list to ``model`` and ``state``.

    Args:
        model, state: the scene and the packed configuration to bond.
        bond_model: bond parameters (:class:`~warpdem.bond_params.BondModel`); its gap tolerance picks the
            pairs unless ``pairs`` is given.
        seed: seed of the 3 % random variation of strengths and modulus (reproducible).
        pairs: optional (k, 2) particle pairs to bond instead of the touching ones.
        classes: optional (k,) contact classes instead of the phase-based ones.

    Returns:
        The :class:`Bonds`; also set as ``model.bonds`` (with ``model.features.bonds`` on), and the
        bond state arrays are added to ``state`` (all bonds intact, no force).
    """
    if getattr(model, "bonds", None) is not None:
        raise ValueError("install_bonds: this model already has bonds; use add_bonds to bond more pairs")
    if pairs is None:
        pairs = find_bond_pairs(model, state, bond_model.bond_gap_tolerance)
    pairs = _normalised_pairs(pairs, model.particle_count)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))  # the random variation is drawn in bond order
    if classes is not None:
        classes = np.asarray(classes, dtype=np.int32)[order]
    fields = _bond_fields(model, state, bond_model, pairs[order], classes, np.random.default_rng(seed))
    return _attach(model, state, bond_model, int(seed), fields)


def add_bonds(model: Model, state: State, pairs, seed: int = 1, classes=None) -> Bonds:
    """Bond more pairs in a model that has bonds already, before loading starts (e.g. the platen bonds
    of a tension test on a specimen stored without them). The existing bonds keep their values; the
    new ones get the model's :class:`BondModel` and their own random variation (``seed``). Pairs that
    are bonded already, and repeated pairs, are skipped; the variation is drawn in (i, j) order, as in
    :func:`install_bonds`. All bonds must still be intact and unloaded.

    Returns:
        The merged :class:`Bonds` (also set as ``model.bonds``); ``state``'s bond arrays are reset.
    """
    old = model.bonds
    if old is None:
        raise ValueError("add_bonds: the model has no bonds yet; use install_bonds")
    if np.any(state.bond_status.numpy() != 0) or np.any(state.bond_shear.numpy() != 0):
        raise ValueError("add_bonds: bonds have been loaded already (status or shear force set)")
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if len(pairs) == 0:
        raise ValueError("add_bonds: pairs is empty; allowed: a (k, 2) array of particle pairs, k >= 1")
    pairs = _normalised_pairs(pairs, model.particle_count)
    pairs, first = np.unique(pairs, axis=0, return_index=True)  # sorted by (i, j), duplicates dropped
    if classes is not None:
        classes = np.asarray(classes, dtype=np.int32)[first]
    existing = np.stack([old.i.numpy(), old.j.numpy()], axis=1).astype(np.int64)
    key = existing[:, 0] * model.particle_count + existing[:, 1]
    new_key = pairs[:, 0] * model.particle_count + pairs[:, 1]
    keep = ~np.isin(new_key, key)
    if classes is not None:
        classes = np.asarray(classes, dtype=np.int32)[keep]
    pairs = pairs[keep]
    if len(pairs) == 0:
        return old
    fields = _bond_fields(model, state, old.bond_model, pairs, classes, np.random.default_rng(seed))
    merged = {name: np.concatenate([getattr(old, name).numpy(), fields[name]]) for name in fields}
    return _attach(model, state, old.bond_model, old.seed, merged)


_PER_BOND_FIELDS = (
    "i", "j", "contact_class", "kn", "ks", "radius",
    "tensile", "compressive", "cohesion", "overlap0", "residual_allowed",
)  # fmt: skip


def _normalised_pairs(pairs, n_particles: int) -> np.ndarray:
    """(k, 2) int64 pairs with i < j, checked to be distinct valid particle indices."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2).copy()
    if len(pairs) == 0:
        raise ValueError("install_bonds: no pair to bond (no particles within the gap tolerance)")
    swap = pairs[:, 0] > pairs[:, 1]
    pairs[swap] = pairs[swap][:, ::-1]
    bad = (pairs < 0) | (pairs >= n_particles)
    if np.any(bad) or np.any(pairs[:, 0] == pairs[:, 1]):
        raise ValueError(f"install_bonds: pairs must be distinct particle indices in [0, {n_particles - 1}]")
    return pairs


def _bond_fields(model: Model, state: State, bond_model: BondModel, pairs, classes, rng) -> dict:
    """Per-bond numpy arrays (the fields of :data:`_PER_BOND_FIELDS`) for ``pairs`` in the given order."""
    pairs = _normalised_pairs(pairs, model.particle_count)
    body = model.particle_body.numpy()
    if np.any(body[pairs[:, 0]] == body[pairs[:, 1]]):
        raise ValueError("install_bonds: a pair joins two pebbles of the same clump (a rigid body)")
    phase = model.particle_phase.numpy()
    if classes is None:
        classes = classify_pairs(phase[pairs[:, 0]], phase[pairs[:, 1]])
    classes = np.asarray(classes, dtype=np.int32)
    radius = model.particle_radius.numpy()
    ra = radius[pairs[:, 0]]
    rb = radius[pairs[:, 1]]
    x = state.particle_x.numpy()
    geometry = bond_model.geometry(ra, rb)
    kn, ks = bond_model.stiffness(ra, rb, classes)
    tensile, compressive, cohesion = bond_model.strengths(classes)
    strength_factor, modulus_factor = bond_model.random_factors(len(pairs), rng)
    n = len(pairs)
    return dict(
        i=pairs[:, 0].astype(np.int32),
        j=pairs[:, 1].astype(np.int32),
        contact_class=classes,
        kn=kn * modulus_factor,
        ks=ks * modulus_factor,
        radius=np.broadcast_to(geometry.radius, n).astype(np.float64),
        tensile=np.broadcast_to(tensile, n) * strength_factor,
        compressive=np.broadcast_to(compressive, n) * strength_factor,
        cohesion=np.broadcast_to(cohesion, n) * strength_factor,
        overlap0=ra + rb - np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1),
        residual_allowed=(classes == int(ContactClass.MORTAR)).astype(np.int32),
    )


def _attach(model: Model, state: State, bond_model: BondModel, seed: int, fields: dict) -> Bonds:
    """Sort the bonds by (i, j), build the row/column indices, upload, and attach to model and state."""
    order = np.lexsort((fields["j"], fields["i"]))
    fields = {name: np.ascontiguousarray(fields[name][order]) for name in _PER_BOND_FIELDS}
    n_particles = model.particle_count
    i, j = fields["i"], fields["j"]
    counts = np.bincount(i, minlength=n_particles)
    row_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    column = np.lexsort((np.arange(len(i)), j)).astype(np.int32)  # by j, then bond index
    column_counts = np.bincount(j, minlength=n_particles)
    column_offsets = np.concatenate([[0], np.cumsum(column_counts)]).astype(np.int32)
    dev = model.device
    int_fields = ("i", "j", "contact_class", "residual_allowed")

    def arr(values, dtype):
        return wp.array(np.ascontiguousarray(values), dtype=dtype, device=dev)

    arrays = {
        name: arr(fields[name], wp.int32 if name in int_fields else wp.float64) for name in _PER_BOND_FIELDS
    }
    bonds = Bonds(
        count=len(i),
        bond_model=bond_model,
        seed=int(seed),
        row_offsets=arr(row_offsets, wp.int32),
        column_offsets=arr(column_offsets, wp.int32),
        column=arr(column, wp.int32),
        **arrays,
    )
    model.set_bonds(bonds)  # a Solver made before follows (warpdem/solver/lifecycle.py)
    state.add_bond_arrays()
    return bonds
