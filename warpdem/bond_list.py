"""The bond list of a model, its per-bond state arrays and the Warp struct the bond kernels take.

A leaf module (it imports no other part of warpdem but the bond parameters), so that the model, the
solver and bond installation (:mod:`warpdem.bonds`) can all use it without importing each other.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from warpdem.kernels.bonds import BondArrays

from .bond_params import BondModel, ContactClass

#: State arrays of bonds (all bond-sized), saved in checkpoints with the rest of the State.
BOND_STATE_ARRAYS = (
    "bond_status",
    "bond_shear",
    "bond_bending",
    "bond_twisting",
    "bond_opening_at_failure",
    "bond_opening_max",
    "bond_force_at_max",
)


@dataclasses.dataclass(frozen=True)
class Bonds:
    """The bond list of a model (device arrays, bond-sized unless noted; SI units).

    i, j (int32, i < j: particle indices), contact_class (int32, :class:`ContactClass`), kn, ks
    (float64, Pa/m), radius (m; A, I and J from :meth:`section`), tensile, compressive, cohesion (Pa),
    overlap0 (m, U_n at installation), residual_allowed (int32), row_offsets (int32, particle_count + 1:
    bonds of particle p as first member), column_offsets (particle_count + 1) and column (int32, bond
    indices with particle p as second member, ascending), and the scalars tan_phi, residual_exponent,
    removal_fraction. ``bond_model`` is the :class:`BondModel` they were made from, ``seed`` the
    seed of the random variation.

    Frozen: a changed bond list is a new one, set with ``Model.set_bonds`` (``dataclasses.replace`` for
    another bond model), so a Solver sees the change.
    """

    count: int
    bond_model: BondModel
    seed: int
    i: wp.array
    j: wp.array
    contact_class: wp.array
    kn: wp.array
    ks: wp.array
    radius: wp.array
    tensile: wp.array
    compressive: wp.array
    cohesion: wp.array
    overlap0: wp.array
    residual_allowed: wp.array
    row_offsets: wp.array
    column_offsets: wp.array
    column: wp.array

    def section(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-bond area A = pi R^2 [m^2], second moment I = pi R^4 / 4 and polar moment J = 2 I [m^4]
        (numpy). The kernels derive them from ``radius`` (kernels.bonds.bond_section) rather than
        storing them: the bond kernel is bound by memory traffic."""
        r = self.radius.numpy()
        area = np.pi * r * r
        inertia = 0.25 * area * r * r
        return area, inertia, 2.0 * inertia

    def class_counts(self) -> dict:
        """Number of bonds per contact class, e.g. {"MORTAR": 120, "ITZ": 30, "WALL": 0}."""
        classes = self.contact_class.numpy()
        return {c.name: int(np.count_nonzero(classes == c)) for c in ContactClass}


def bond_struct(bonds: Bonds, state) -> BondArrays:
    """The Warp struct the bond kernels take, bound to the bond arrays of ``state`` (a
    :class:`~warpdem.model.State`)."""
    s = BondArrays()
    s.count = bonds.count
    for name in (
        "i",
        "j",
        "contact_class",
        "kn",
        "ks",
        "radius",
        "tensile",
        "compressive",
        "cohesion",
        "overlap0",
        "residual_allowed",
    ):
        setattr(s, name, getattr(bonds, name))
    bm = bonds.bond_model
    s.tan_phi = float(bm.tan_friction)
    s.residual_exponent = float(bm.residual_exponent)
    s.removal_fraction = float(bm.residual_removal_fraction)
    s.contact_offset_weight = float(bm.contact_offset_weight)
    s.status = state.bond_status
    s.shear = state.bond_shear
    s.bending = state.bond_bending
    s.twisting = state.bond_twisting
    s.opening_at_failure = state.bond_opening_at_failure
    s.opening_max = state.bond_opening_max
    s.force_at_max = state.bond_force_at_max
    return s
