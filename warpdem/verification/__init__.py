"""Verification cases: named checks of the engine against closed forms and invariants.

``CASES`` maps each fixed case name to its function ``case(device) -> list[Check]``; ``warpdem verify``
and the pytest suite both run them.
"""

from __future__ import annotations

from .bond import BOND_CASES
from .bond_structures import STRUCTURE_CASES
from .clump_inertia import case_clump_inertia
from .core import Check
from .engine import (
    case_clump_torque_free,
    case_energy_drift,
    case_grid_pairs,
    case_impact_duration,
    case_impact_restitution,
    case_incline_slip,
    case_local_damping,
    case_timestep_blowup,
)

CASES = {
    "grid-pairs": case_grid_pairs,
    "impact-duration": case_impact_duration,
    "impact-restitution": case_impact_restitution,
    "energy-drift": case_energy_drift,
    "incline-slip": case_incline_slip,
    "clump-inertia": case_clump_inertia,
    "clump-torque-free": case_clump_torque_free,
    "local-damping": case_local_damping,
    "timestep-blowup": case_timestep_blowup,
    **BOND_CASES,
    **STRUCTURE_CASES,
}

__all__ = ["CASES", "Check"]
