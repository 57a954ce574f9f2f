"""Materials of bodies and walls, with units and validation.

The bond parameters and the macro -> micro relations of the bonded-particle model (Eq. 18-21,
Table 4) join this module with the bond model; here are the entity properties every contact needs.
"""

from __future__ import annotations

from dataclasses import dataclass

from .validation import require_finite, require_range


@dataclass(frozen=True)
class Material:
    """Elastic and frictional properties of a body or wall material.

    Attributes:
        name: label used in messages and outputs.
        density: mass density rho [kg/m^3], > 0.
        youngs_modulus: Young's modulus E [Pa], > 0; sets the entity stiffnesses of Eq. 18-19,
            k_n = 4 E R and k_s = 2 E R / (1 + nu).
        poisson_ratio: Poisson's ratio nu, in [0, 0.5).
        friction: Coulomb friction coefficient mu >= 0 (a pair takes the smaller: docs/spec.md §4.1).
    """

    name: str
    density: float
    youngs_modulus: float
    poisson_ratio: float
    friction: float

    def __post_init__(self):
        where = f"material '{self.name}'"
        require_range(f"{where}: density [kg/m^3]", self.density, low=0.0, low_inclusive=False)
        require_range(f"{where}: youngs_modulus [Pa]", self.youngs_modulus, low=0.0, low_inclusive=False)
        require_range(f"{where}: poisson_ratio", self.poisson_ratio, low=0.0, high=0.5, high_inclusive=False)
        require_range(f"{where}: friction", self.friction, low=0.0)
        require_finite(f"{where}: density", self.density)

    def normal_stiffness(self, radius: float) -> float:
        """Entity normal stiffness k_n = 4 E R [N/m] of a sphere of ``radius`` [m] (Eq. 18)."""
        return 4.0 * self.youngs_modulus * radius

    def shear_stiffness(self, radius: float) -> float:
        """Entity shear stiffness k_s = 2 E R / (1 + nu) [N/m] of a sphere of ``radius`` [m] (Eq. 19)."""
        return 2.0 * self.youngs_modulus * radius / (1.0 + self.poisson_ratio)

    def with_friction(self, friction: float) -> Material:
        """A copy with another friction coefficient (e.g. frictionless packing, platen mu_w)."""
        return Material(self.name, self.density, self.youngs_modulus, self.poisson_ratio, friction)


#: Basalt aggregate of the paper (Table 5): 2680 kg/m^3, E = 73.0 GPa, nu = 0.25, mu = 0.60.
AGGREGATE_BASALT = Material("aggregate", 2680.0, 73.0e9, 0.25, 0.60)
#: Group CA mortar (Table 5): 2200 kg/m^3, E = 20.4 GPa, nu = 0.20, mu = 1.02.
MORTAR_CA = Material("mortar-CA", 2200.0, 20.4e9, 0.20, 1.02)
#: Group CB mortar (Table 5): 2200 kg/m^3, E = 25.9 GPa, nu = 0.20, mu = 1.02.
MORTAR_CB = Material("mortar-CB", 2200.0, 25.9e9, 0.20, 1.02)

__all__ = ["Material", "AGGREGATE_BASALT", "MORTAR_CA", "MORTAR_CB"]
