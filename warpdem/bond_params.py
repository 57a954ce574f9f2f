"""Modified parallel bond (MPB) parameters and the macro -> micro relations (docs/spec.md §3, §4, §7).

Everything here is plain numpy / Python in SI units (m, N, Pa, rad); the kernels receive the
per-bond arrays this module computes. Equation numbers (Eq. N) are the paper's.

* :class:`ContactClass` — the class of a contact: ``MORTAR``, ``ITZ``, ``WALL``.
* :class:`BondModel` — the *macroscopic* mortar properties (E, nu, sigma_t, sigma_c, c, phi)
  and the model options (ITZ factors, bond radius rule, random variation, residual state,
  platen bonds, bonding tolerance), with the micro relations as vectorised methods:
  :meth:`BondModel.radius` (Eq. 1), :meth:`BondModel.geometry` (Eq. 12, 26-28),
  :meth:`BondModel.stiffness` (Eq. 20-21), :meth:`BondModel.strengths` (Table 4),
  :meth:`BondModel.shear_strength` (Eq. 36), :meth:`BondModel.random_factors`.
* :func:`mohr_coulomb_strength` (Eq. 36), :func:`residual_normal_force` (Eq. 8),
  :func:`empirical_compression_curve` (Eq. 37).
* Presets :data:`BOND_CA`, :data:`BOND_CB`, :data:`GROUP_PRESETS`, :data:`EXPERIMENT_CA`,
  :data:`CALIBRATED_RADIUS_MULTIPLIER` (the specimens' calibrated λ̄, a deviation).
* :func:`two_ball_closed_forms` — closed-form numbers of one bond between two balls, for the
  bond verification cases (docs/spec.md §10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from warpdem.kernels.enums import ContactClass

from .materials import AGGREGATE_BASALT, MORTAR_CA, MORTAR_CB, Material
from .validation import ValidationError, require_finite, require_range

#: Allowed values of :attr:`BondModel.bond_radius`.
BOND_RADIUS_RULES = ("geometric", "arithmetic", "min")
#: Allowed values of :attr:`BondModel.residual_shear_cap` (docs/spec.md §4.2 [choice]).
RESIDUAL_SHEAR_CAPS = ("cohesion",)
#: Allowed values of :attr:`BondModel.broken_contact_reference` (deviates from docs/spec.md §4.1).
BROKEN_CONTACT_REFERENCES = ("installed", "touching")


class BondGeometry(NamedTuple):
    """Bond cross-section and beam length (Eq. 1, 12, 26-28); arrays or floats, SI units."""

    radius: np.ndarray  #: bond radius R̄ [m]
    area: np.ndarray  #: cross-section area Ā = pi R̄^2 [m^2]
    inertia: np.ndarray  #: bending moment of inertia Ī = pi R̄^4 / 4 [m^4]
    polar: np.ndarray  #: polar moment of inertia J̄ = 2 Ī [m^4]
    length: np.ndarray  #: beam length L = R_A + R_B [m]


class BondStiffness(NamedTuple):
    """Bond stiffnesses per unit area (Eq. 20-21) [Pa/m]."""

    normal: np.ndarray  #: k̄_n [Pa/m]
    shear: np.ndarray  #: k̄_s [Pa/m]


class BondStrengths(NamedTuple):
    """Bond strengths (Table 4) [Pa]."""

    tensile: np.ndarray  #: σ̄_t [Pa]
    compressive: np.ndarray  #: σ̄_c [Pa]
    cohesion: np.ndarray  #: c [Pa]


def _require_choice(name: str, value, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValidationError(f"{name} = {value!r} is not allowed; allowed: one of {allowed}")


def _positive_array(name: str, value) -> np.ndarray:
    """``value`` as float64, every entry finite and > 0."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValidationError(f"{name} = {value!r} is not a number (or array of numbers)") from None
    require_finite(name, arr)
    if np.any(arr <= 0.0):
        raise ValidationError(f"{name} = {value!r} is out of range; allowed: (0.0, inf) for every entry")
    return arr


def _class_array(contact_class) -> np.ndarray:
    """Contact classes as an int array, every entry a :class:`ContactClass` value."""
    try:
        raw = np.asarray(contact_class)
        arr = raw.astype(np.int64)
    except (TypeError, ValueError):
        raise ValidationError(f"contact_class = {contact_class!r} is not a ContactClass") from None
    if raw.dtype.kind not in "biu" or np.any((arr < 0) | (arr > max(ContactClass))):
        raise ValidationError(
            f"contact_class = {contact_class!r} is out of range; allowed: "
            + ", ".join(f"{c.value} ({c.name})" for c in ContactClass)
        )
    return arr


def _scalar_or_array(arr: np.ndarray):
    """A 0-d result back as a Python float, anything else as an array."""
    return float(arr) if np.ndim(arr) == 0 else arr


def mohr_coulomb_strength(cohesion, mean_compression, tan_phi):
    """Mohr-Coulomb shear strength of a bond, τ̄ = c + σ̄ tan φ, clipped at τ̄ >= 0 (Eq. 36).

    Args:
        cohesion: the bond's cohesion c [Pa] (its own, after ITZ factor and random variation).
        mean_compression: mean normal stress σ̄ = -F̄_n / Ā [Pa], *compression positive*.
        tan_phi: tan of the friction angle φ.

    Returns:
        τ̄ [Pa], broadcast over the inputs; never negative (docs/spec.md §3 [choice]): a bond in
        tension beyond c / tan φ has no shear strength left.
    """
    tau = np.asarray(cohesion, dtype=np.float64) + np.asarray(mean_compression, dtype=np.float64) * tan_phi
    return _scalar_or_array(np.maximum(tau, 0.0))


def residual_normal_force(opening, peak_opening, area, tensile_strength, exponent=0.7):
    """Residual normal force of a mortar bond after tensile failure, at a new maximum opening (Eq. 8).

    F̄_n^res = Ā σ̄_t (δ / δ_p)^(-ð) [N] (tension positive), valid for δ >= δ_max >= δ_p
    (docs/spec.md §4.2; partly closed bonds carry no force, which the kernel handles).

    Args:
        opening: δ [m] (> 0). peak_opening: δ_p [m] (> 0), the opening at tensile failure.
        area: Ā [m^2]. tensile_strength: σ̄_t [Pa]. exponent: ð (> 0).
    """
    delta = np.asarray(opening, dtype=np.float64)
    delta_p = np.asarray(peak_opening, dtype=np.float64)
    f = np.asarray(area, dtype=np.float64) * tensile_strength * (delta / delta_p) ** (-float(exponent))
    return _scalar_or_array(f)


@dataclass(frozen=True)
class BondModel:
    """Macroscopic mortar properties and options of the modified parallel bond (docs/spec.md §3-4).

    The bond micro-parameters follow from these by :meth:`radius`, :meth:`geometry`,
    :meth:`stiffness` and :meth:`strengths`; all methods are vectorised over numpy arrays.

    Attributes:
        youngs_modulus: mortar Young's modulus E [Pa], > 0 (Eq. 20-21).
        poisson_ratio: mortar Poisson's ratio nu, in [0, 0.5).
        tensile_strength: mortar tensile strength σ_t [Pa], > 0 (Table 4).
        compressive_strength: mortar compressive strength σ_c [Pa], > 0 (Table 4).
        cohesion: mortar cohesion c [Pa], > 0 (Table 4, Eq. 36).
        friction_angle_deg: bond friction angle φ [deg], in [0, 90); 35 for all bonds.
        itz_stiffness_factor: ξ, in (0, 1]; ITZ bonds get ξ k̄_n, ξ k̄_s (Eq. 20-21).
        itz_strength_factor: λ (= λ1 = λ2 = λ3), in (0, 1]; ITZ bonds get λ σ_t, λ σ_c, λ c.
        bond_radius: rule for R̄ (Eq. 1): "geometric" sqrt(R_A R_B) (default), "arithmetic"
            (R_A + R_B) / 2, or "min" min(R_A, R_B).
        radius_multiplier: λ̄ > 0; R̄ is the rule's value times λ̄ (L is not scaled).
        strength_cv: ℵ_s, coefficient of variation of the per-bond strength factor, in [0, 0.3].
        modulus_cv: ℵ_e, coefficient of variation of the per-bond modulus factor, in [0, 0.3].
        variation_truncation: the normal factors are truncated at ± this many standard deviations
            (> 0; values outside are resampled). ``variation_truncation * cv`` must stay < 1 so
            that every factor is positive.
        residual_exponent: ð > 0, attenuation exponent of the residual force (Eq. 8).
        residual_removal_fraction: in [0, 1); a residual bond is removed when F̄_n^im falls below
            this fraction of Ā σ̄_t (0 = never removed by this rule).
        residual_shear_cap: τ̄ of the residual shear cap |F̄_s| <= (τ̄ / σ̄_t) |F̄_n^im| (Eq. 9-10);
            only "cohesion" (τ̄ = the bond's c) for now (docs/spec.md §4.2 [choice]).
        wall_strength_factor: > 0; platen bonds (tension test) get this times the mortar strengths.
        wall_stiffness_factor: > 0; platen bonds get this times the mortar bond stiffnesses.
        bond_gap_tolerance: [m], >= 0. At bonding, a pair is bonded when its gap
            (distance - R_A - R_B) is <= this value. The default 1e-8 m (1e-5 of a mortar radius)
            bonds the pairs that touch or overlap (docs/spec.md §7, "bond every touching pair")
            including those that floating-point rounding leaves a hair apart (measured: an exact
            touching lattice bonded only half its pairs with 0.0).
        broken_contact_reference: where the linear contact of a failed bond starts to push.
            ``"installed"`` (default, **deviation** from docs/spec.md §4.1): at the overlap the pair was
            bonded at, F_n = k (U_n - max(U_n0, 0)), so a packed specimen is stress-free before and
            after failure. ``"touching"``: the literal F_n = k U_n. Measured on a Φ30 mm specimen
            compacted with soft moduli: overlaps up to 0.1 mm make that k U_n0 ≈ 5 kN against a bond
            strength of 17 N, and the first failure set off an avalanche (2,838 of 2,975 bonds broke
            within 800 steps at 0.66 MPa). See docs/model.md.
    """

    youngs_modulus: float
    poisson_ratio: float
    tensile_strength: float
    compressive_strength: float
    cohesion: float
    friction_angle_deg: float = 35.0
    itz_stiffness_factor: float = 0.45
    itz_strength_factor: float = 0.45
    bond_radius: str = "geometric"
    radius_multiplier: float = 1.0
    strength_cv: float = 0.03
    modulus_cv: float = 0.03
    variation_truncation: float = 3.0
    residual_exponent: float = 0.7
    residual_removal_fraction: float = 0.01
    residual_shear_cap: str = "cohesion"
    wall_strength_factor: float = 100.0
    wall_stiffness_factor: float = 10.0
    bond_gap_tolerance: float = 1.0e-8
    broken_contact_reference: str = "installed"

    def __post_init__(self):
        pos = dict(low=0.0, low_inclusive=False)
        require_range("youngs_modulus [Pa]", self.youngs_modulus, **pos)
        require_range("poisson_ratio", self.poisson_ratio, low=0.0, high=0.5, high_inclusive=False)
        require_range("tensile_strength [Pa]", self.tensile_strength, **pos)
        require_range("compressive_strength [Pa]", self.compressive_strength, **pos)
        require_range("cohesion [Pa]", self.cohesion, **pos)
        require_range("friction_angle_deg", self.friction_angle_deg, low=0.0, high=90.0, high_inclusive=False)
        unit = dict(low=0.0, high=1.0, low_inclusive=False)
        require_range("itz_stiffness_factor", self.itz_stiffness_factor, **unit)
        require_range("itz_strength_factor", self.itz_strength_factor, **unit)
        _require_choice("bond_radius", self.bond_radius, BOND_RADIUS_RULES)
        require_range("radius_multiplier", self.radius_multiplier, **pos)
        require_range("strength_cv", self.strength_cv, low=0.0, high=0.3)
        require_range("modulus_cv", self.modulus_cv, low=0.0, high=0.3)
        require_range("variation_truncation", self.variation_truncation, **pos)
        max_cv = max(float(self.strength_cv), float(self.modulus_cv))
        if max_cv > 0.0:
            require_range(
                f"variation_truncation (with max(strength_cv, modulus_cv) = {max_cv})",
                self.variation_truncation,
                low=0.0,
                high=1.0 / max_cv,
                low_inclusive=False,
                high_inclusive=False,
            )
        _require_choice("broken_contact_reference", self.broken_contact_reference, BROKEN_CONTACT_REFERENCES)
        require_range("residual_exponent", self.residual_exponent, **pos)
        require_range(
            "residual_removal_fraction",
            self.residual_removal_fraction,
            low=0.0,
            high=1.0,
            high_inclusive=False,
        )
        _require_choice("residual_shear_cap", self.residual_shear_cap, RESIDUAL_SHEAR_CAPS)
        require_range("wall_strength_factor", self.wall_strength_factor, **pos)
        require_range("wall_stiffness_factor", self.wall_stiffness_factor, **pos)
        require_range("bond_gap_tolerance [m]", self.bond_gap_tolerance, low=0.0)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_material(
        cls,
        material: Material,
        tensile_strength: float,
        compressive_strength: float,
        cohesion: float,
        **options,
    ) -> BondModel:
        """A bond model taking E and nu from a mortar ``material``; strengths in [Pa]; options as fields."""
        if not isinstance(material, Material):
            raise ValidationError(f"material = {material!r} is not a warpdem Material")
        return cls(
            material.youngs_modulus,
            material.poisson_ratio,
            tensile_strength,
            compressive_strength,
            cohesion,
            **options,
        )

    # ------------------------------------------------------------------ geometry
    @property
    def contact_offset_weight(self) -> float:
        """1.0 for ``broken_contact_reference == "installed"``, 0.0 for ``"touching"`` (kernel switch)."""
        return 1.0 if self.broken_contact_reference == "installed" else 0.0

    @property
    def tan_friction(self) -> float:
        """tan φ of the bond friction angle (Eq. 36)."""
        return math.tan(math.radians(self.friction_angle_deg))

    def radius(self, ra, rb):
        """Bond radius R̄ [m] of balls of radii ``ra``, ``rb`` [m] (Eq. 1 and the options), times λ̄.

        "geometric": sqrt(R_A R_B) (Eq. 1); "arithmetic": (R_A + R_B) / 2 (the paper's Eq. 26-27);
        "min": min(R_A, R_B).
        """
        a = _positive_array("ra [m]", ra)
        b = _positive_array("rb [m]", rb)
        if self.bond_radius == "geometric":
            r = np.sqrt(a * b)
        elif self.bond_radius == "arithmetic":
            r = 0.5 * (a + b)
        else:
            r = np.minimum(a, b)
        return _scalar_or_array(r * self.radius_multiplier)

    def geometry(self, ra, rb) -> BondGeometry:
        """R̄, Ā = pi R̄^2, Ī = pi R̄^4 / 4, J̄ = 2 Ī (Eq. 26-28) and L = R_A + R_B (Eq. 12), SI units."""
        r = np.asarray(self.radius(ra, rb))
        length = np.asarray(ra, dtype=np.float64) + np.asarray(rb, dtype=np.float64)
        area = math.pi * r**2
        inertia = 0.25 * math.pi * r**4
        return BondGeometry(*(_scalar_or_array(x) for x in (r, area, inertia, 2.0 * inertia, length)))

    def gap_is_bonded(self, distance, ra, rb):
        """True where a pair at centre ``distance`` [m] is bonded: gap = distance - R_A - R_B <= tolerance."""
        gap = np.asarray(distance, dtype=np.float64) - np.asarray(ra, dtype=np.float64) - np.asarray(rb)
        res = gap <= self.bond_gap_tolerance
        return bool(res) if np.ndim(res) == 0 else res

    # ------------------------------------------------------------------ stiffness and strength
    def _stiffness_factor(self, contact_class) -> np.ndarray:
        table = np.array([1.0, self.itz_stiffness_factor, self.wall_stiffness_factor])
        return table[_class_array(contact_class)]

    def _strength_factor(self, contact_class) -> np.ndarray:
        table = np.array([1.0, self.itz_strength_factor, self.wall_strength_factor])
        return table[_class_array(contact_class)]

    def stiffness(self, ra, rb, contact_class=ContactClass.MORTAR) -> BondStiffness:
        """Bond stiffnesses (k̄_n, k̄_s) [Pa/m] (Eq. 20-21).

        k̄_n = E / L, k̄_s = E / (2 (1 + nu) L), L = R_A + R_B; ITZ contacts x ξ (with the mortar's
        E, nu: docs/spec.md §3 [choice]); WALL contacts x ``wall_stiffness_factor``. Broadcast over
        ``ra``, ``rb`` [m] and ``contact_class`` (ints or :class:`ContactClass`).
        """
        length = _positive_array("ra [m]", ra) + _positive_array("rb [m]", rb)
        f = self._stiffness_factor(contact_class)
        kn = f * self.youngs_modulus / length
        ks = kn / (2.0 * (1.0 + self.poisson_ratio))
        return BondStiffness(_scalar_or_array(kn), _scalar_or_array(ks))

    def strengths(self, contact_class=ContactClass.MORTAR) -> BondStrengths:
        """Bond strengths (σ̄_t, σ̄_c, c) [Pa] (Table 4): ITZ x λ, WALL x ``wall_strength_factor``."""
        f = self._strength_factor(contact_class)
        return BondStrengths(
            *(
                _scalar_or_array(f * s)
                for s in (self.tensile_strength, self.compressive_strength, self.cohesion)
            )
        )

    def shear_strength(self, mean_normal_stress, cohesion=None):
        """τ̄ = c + σ̄ tan φ >= 0 [Pa] (Eq. 36), σ̄ [Pa] compression positive; c defaults to the mortar's."""
        c = self.cohesion if cohesion is None else cohesion
        return mohr_coulomb_strength(c, mean_normal_stress, self.tan_friction)

    @property
    def residual_removal_ratio(self) -> float:
        """δ_max / δ_p at which a residual bond is removed: fraction^(-1/ð) (inf if the fraction is 0)."""
        if self.residual_removal_fraction == 0.0:
            return math.inf
        return self.residual_removal_fraction ** (-1.0 / self.residual_exponent)

    # ------------------------------------------------------------------ random variation
    def random_factors(self, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Per-bond (strength_factor, modulus_factor), each of shape (count,) (docs/spec.md §3).

        Independent normal factors 1 + cv z, z ~ N(0, 1) truncated at |z| <= ``variation_truncation``
        by resampling (not clipping); cv = ``strength_cv`` resp. ``modulus_cv``. The strength factor
        multiplies all three strengths of a bond, the modulus factor its E (so k̄_n and k̄_s).
        The truncation lowers the actual CV slightly: by 1.3 % at ±3 σ (0.0296 for cv = 0.03).
        The strength factors are drawn first, then the modulus factors, from ``rng`` (seeded by
        the caller), so a fixed seed gives the same factors.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValidationError(f"rng = {rng!r} is not a numpy.random.Generator (numpy.random.default_rng)")
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
            raise ValidationError(f"count = {count!r} is not an integer")
        require_range("count", count, low=0)
        n = int(count)
        strength = 1.0 + self.strength_cv * _truncated_standard_normal(rng, n, self.variation_truncation)
        modulus = 1.0 + self.modulus_cv * _truncated_standard_normal(rng, n, self.variation_truncation)
        return strength, modulus


def _truncated_standard_normal(rng: np.random.Generator, count: int, truncation: float) -> np.ndarray:
    """``count`` standard normal values with |z| <= truncation, values outside resampled."""
    z = rng.standard_normal(count)
    bad = np.flatnonzero(np.abs(z) > truncation)
    while bad.size:
        z[bad] = rng.standard_normal(bad.size)
        bad = bad[np.abs(z[bad]) > truncation]
    return z


# ---------------------------------------------------------------------- presets (docs/spec.md §7, Table 5)
#: Group CA mortar bond: E 20.4 GPa, nu 0.2, σ_t 3.02 MPa, σ_c 31.3 MPa, c 9.73 MPa, φ 35°.
BOND_CA = BondModel.from_material(MORTAR_CA, 3.02e6, 31.3e6, 9.73e6)
#: Group CB mortar bond: E 25.9 GPa, nu 0.2, σ_t 4.17 MPa, σ_c 52.2 MPa, c 16.7 MPa, φ 35°.
BOND_CB = BondModel.from_material(MORTAR_CB, 4.17e6, 52.2e6, 16.7e6)
#: Bond radius multiplier λ̄ that the specimens of :func:`warpdem.specimen.build.build_specimen` use
#: by default, per group. **Calibrated, a deviation from Eq. 1 (λ̄ = 1).** With the paper's R̄ the
#: full-scale CA cylinder is about three times too weak and too compliant in compression (7.77 MPa
#: against 24.54 MPa; docs/validation.md). λ̄ is fitted once, to the CA compression peak: the
#: full-scale cylinder gives 26.7 MPa at 40 x and 25.8 MPa at 10 x the paper's rate with λ̄ = 1.6
#: (2-core CPU), about 23.8 MPa (-3 %) projected to the paper's rate (to be confirmed by a paper-rate
#: run on the GPU). The same value serves both tests and both groups, so the tension test,
#: the CA stiffness and peak strain, and all of Group CB stay predictions. ``BOND_CA``/``BOND_CB``
#: keep λ̄ = 1 (the paper's law, docs/spec.md §10 worked numbers); pass ``bond_radius_multiplier=1``
#: to ``build_specimen`` (``--bond-radius-multiplier 1``) for the paper-literal specimen.
CALIBRATED_RADIUS_MULTIPLIER: dict[str, float] = {"CA": 1.6, "CB": 1.6}
#: Per group: (mortar Material, aggregate Material, BondModel).
GROUP_PRESETS: dict[str, tuple[Material, Material, BondModel]] = {
    "CA": (MORTAR_CA, AGGREGATE_BASALT, BOND_CA),
    "CB": (MORTAR_CB, AGGREGATE_BASALT, BOND_CB),
}


def empirical_compression_curve(strain, f_p, eps_p, chi=2.0, beta=0.8):
    """Empirical uniaxial compression curve (Eq. 37, docs/spec.md §9) [same unit as ``f_p``].

    With x = ε / ε_p:  σ = f_p (χ x - x^2) / (1 + (χ - 2) x) for x < 1,
    σ = f_p x / (β (x - 1)^2 + x) for x >= 1. Both branches give f_p at x = 1; the initial slope
    is χ f_p / ε_p.

    Args:
        strain: ε, compressive strain *magnitude* (>= 0), scalar or array.
        f_p: peak stress (> 0). eps_p: peak strain (> 0). chi: χ (> 0). beta: β (> 0).
    """
    require_range("f_p", f_p, low=0.0, low_inclusive=False)
    require_range("eps_p", eps_p, low=0.0, low_inclusive=False)
    require_range("chi", chi, low=0.0, low_inclusive=False)
    require_range("beta", beta, low=0.0, low_inclusive=False)
    eps = np.asarray(strain, dtype=np.float64)
    require_finite("strain", eps)
    if np.any(eps < 0.0):
        raise ValidationError(f"strain = {strain!r} is out of range; allowed: [0.0, inf) (a magnitude)")
    x = eps / eps_p
    xa = np.minimum(x, 1.0)  # each branch is evaluated on its own side of x = 1 only,
    xb = np.maximum(x, 1.0)  # so neither can divide by zero on the other's side
    pre = f_p * (chi * xa - xa**2) / (1.0 + (chi - 2.0) * xa)
    post = f_p * xb / (beta * (xb - 1.0) ** 2 + xb)
    return _scalar_or_array(np.where(x < 1.0, pre, post))


@dataclass(frozen=True)
class CompressionExperiment:
    """Measured uniaxial compression parameters of a group and their Eq. 37 curve (docs/spec.md §9)."""

    name: str
    peak_stress: float  #: f_p [Pa]
    peak_strain: float  #: ε_p [-]
    chi: float = 2.0  #: χ of Eq. 37
    beta: float = 0.8  #: β of Eq. 37

    def __post_init__(self):
        for field, value in (
            ("peak_stress [Pa]", self.peak_stress),
            ("peak_strain", self.peak_strain),
            ("chi", self.chi),
            ("beta", self.beta),
        ):
            require_range(f"experiment '{self.name}': {field}", value, low=0.0, low_inclusive=False)

    def curve(self, strain):
        """σ(ε) [Pa] of Eq. 37 for compressive strain magnitudes ``strain``."""
        return empirical_compression_curve(strain, self.peak_stress, self.peak_strain, self.chi, self.beta)


#: Group CA experiment: f_p = 24.54 MPa, ε_p = 1.54e-3, χ = 2.0, β = 0.8.
EXPERIMENT_CA = CompressionExperiment("CA", 24.54e6, 1.54e-3, 2.0, 0.8)


# ---------------------------------------------------------------------- closed forms
def two_ball_closed_forms(
    bond: BondModel,
    ra: float,
    rb: float,
    contact_class: ContactClass = ContactClass.MORTAR,
    material_a: Material | None = None,
    material_b: Material | None = None,
) -> dict:
    """Closed-form numbers of one bond between two balls of radii ``ra``, ``rb`` [m] (docs/spec.md §10).

    No random variation. Keys (SI units):

    * ``radius``, ``area``, ``inertia``, ``polar``, ``length`` — R̄, Ā, Ī, J̄, L (Eq. 1, 12, 26-28);
      ``kn``, ``ks`` — k̄_n, k̄_s [Pa/m] (Eq. 20-21); ``tensile_strength``, ``compressive_strength``,
      ``cohesion`` [Pa] (Table 4); ``tan_friction``.
    * ``kn_area``, ``ks_area`` — k̄_n Ā, k̄_s Ā [N/m]; ``kn_inertia``, ``ks_polar`` — k̄_n Ī, k̄_s J̄ [N m/rad].
    * ``tensile_opening`` δ* = σ̄_t / k̄_n [m], ``tensile_force`` σ̄_t Ā [N].
    * ``compressive_closing`` σ̄_c / k̄_n [m], ``compressive_force`` σ̄_c Ā [N].
    * ``bending_rotation`` θ* = σ̄_t / (k̄_n R̄) [rad], ``bending_moment`` M* = σ̄_t Ī / R̄ [N m]
      (pure bending, tension side σ_max = |M_b| R̄ / Ī reaches σ̄_t).
    * ``twist_rotation`` = M_t* / (k̄_s J̄) [rad], ``twist_moment`` M_t* = c J̄ / R̄ [N m]
      (pure twist, σ̄ = 0, τ_max = |M_t| R̄ / J̄ reaches c).
    * ``shear_sliding`` c / k̄_s [m], ``shear_force`` c Ā [N] (pure shear, σ̄ = 0).
    * ``residual_force_2`` and ``residual_force_10`` — Ā σ̄_t (δ/δ_p)^(-ð) at δ = 2 δ_p, 10 δ_p [N]
      (Eq. 8); ``has_residual_state`` — True only for MORTAR bonds (docs/spec.md §4.2).
    * ``contact_kn``, ``contact_ks`` — post-break linear contact k_n^i, k_s^i [N/m]: entity
      k_n = 4 E R, k_s = 2 E R / (1 + nu) (Eq. 18-19) in series (Eq. 4-5). Each ball's E, nu come
      from ``material_a`` / ``material_b`` if given, else the bond's mortar E, nu.
    * Only when both balls have a density (``material_a`` and ``material_b`` given): ``mass_a``,
      ``mass_b`` [kg], ``moment_of_inertia_a``, ``moment_of_inertia_b`` (2/5 m R^2) [kg m^2] and
      ``chain_wave_speed`` = L sqrt(k̄_n Ā / m̄) [m/s], m̄ the mean of the two masses (the long-wave
      speed of a bonded chain of equal balls).
    """
    cls = ContactClass(int(contact_class))
    ra_f = float(_positive_array("ra [m]", ra))
    rb_f = float(_positive_array("rb [m]", rb))
    g = bond.geometry(ra_f, rb_f)
    kn, ks = bond.stiffness(ra_f, rb_f, cls)
    st, sc, c = bond.strengths(cls)
    r, area, inertia, polar = g.radius, g.area, g.inertia, g.polar
    out = dict(
        radius=r,
        area=area,
        inertia=inertia,
        polar=polar,
        length=g.length,
        kn=kn,
        ks=ks,
        tensile_strength=st,
        compressive_strength=sc,
        cohesion=c,
        tan_friction=bond.tan_friction,
        kn_area=kn * area,
        ks_area=ks * area,
        kn_inertia=kn * inertia,
        ks_polar=ks * polar,
        tensile_opening=st / kn,
        tensile_force=st * area,
        compressive_closing=sc / kn,
        compressive_force=sc * area,
        bending_rotation=st / (kn * r),
        bending_moment=st * inertia / r,
    )
    out["twist_moment"] = c * polar / r
    out["twist_rotation"] = out["twist_moment"] / (ks * polar)
    out["shear_sliding"] = c / ks
    out["shear_force"] = c * area
    out["residual_force_2"] = residual_normal_force(2.0, 1.0, area, st, bond.residual_exponent)
    out["residual_force_10"] = residual_normal_force(10.0, 1.0, area, st, bond.residual_exponent)
    out["has_residual_state"] = cls == ContactClass.MORTAR

    def entity(mat: Material | None, radius: float) -> tuple[float, float]:
        e = bond.youngs_modulus if mat is None else mat.youngs_modulus
        nu = bond.poisson_ratio if mat is None else mat.poisson_ratio
        return 4.0 * e * radius, 2.0 * e * radius / (1.0 + nu)

    kna, ksa = entity(material_a, ra_f)
    knb, ksb = entity(material_b, rb_f)
    out["contact_kn"] = kna * knb / (kna + knb)
    out["contact_ks"] = ksa * ksb / (ksa + ksb)

    if material_a is not None and material_b is not None:
        ma = material_a.density * 4.0 / 3.0 * math.pi * ra_f**3
        mb = material_b.density * 4.0 / 3.0 * math.pi * rb_f**3
        out.update(
            mass_a=ma,
            mass_b=mb,
            moment_of_inertia_a=0.4 * ma * ra_f**2,
            moment_of_inertia_b=0.4 * mb * rb_f**2,
            chain_wave_speed=g.length * math.sqrt(out["kn_area"] / (0.5 * (ma + mb))),
        )
    return out


__all__ = [
    "BOND_CA",
    "BOND_CB",
    "BOND_RADIUS_RULES",
    "EXPERIMENT_CA",
    "GROUP_PRESETS",
    "CALIBRATED_RADIUS_MULTIPLIER",
    "RESIDUAL_SHEAR_CAPS",
    "BondGeometry",
    "BondModel",
    "BondStiffness",
    "BondStrengths",
    "CompressionExperiment",
    "ContactClass",
    "empirical_compression_curve",
    "mohr_coulomb_strength",
    "residual_normal_force",
    "two_ball_closed_forms",
]
