"""Elastic stiffness of a bonded packing from its bond network: the affine (Voigt) estimate.

Under a uniform (affine) strain ε with the particles not rotating, bond b (branch vector l = x_j - x_i,
length L, unit normal n, normal and shear stiffnesses K_n = k̄_n Ā and K_s = k̄_s Ā [N/m], docs/spec.md §3)
stretches by n·ε·l and slides by (I - n n)·ε·l; bending and twisting are not engaged. The stored energy
is W = ½ Σ_b [K_n (n·ε·l)² + K_s |(I - n n) ε l|²], so the stiffness tensor is

    C_ijkl = (1/V) Σ_b L² [K_n n_i n_j n_k n_l + K_s (δ_ik n_j n_l - n_i n_j n_k n_l)]   (symmetrised),

V the specimen volume. From C: the constrained modulus ``M_zz`` = C_zzzz (uniaxial strain) and the
Young's modulus ``E_z`` = 1 / S_zzzz (uniaxial stress, S = C⁻¹). For an isotropic fabric with
A = Σ K_n L² / V and B = Σ K_s L² / V: λ = (A - B)/15, μ = (2A + 3B)/30.

**Bounds.** The affine field minimises nothing, so it over-estimates the stiffness: the true
(relaxed, non-affine) response of the network is softer. A specimen loaded between platens that fix
its ends laterally (glued tension platens, or friction) lies between the uniaxial-stress and the
uniaxial-strain responses, so its measured small-strain modulus is at most ``M_zz`` (rigorous for a
quasi-static network: the uniaxial-strain affine field is admissible under those end conditions).

Only numpy.
"""

from __future__ import annotations

import numpy as np

from ..bond_params import ContactClass
from ..model import Phase

__all__ = ["affine_stiffness", "isotropic_affine_moduli"]

_VOIGT = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def affine_stiffness(model, state, volume: float | None = None) -> dict:
    """The affine stiffness of the intact non-platen bonds of ``model`` at ``state``.

    Args:
        volume: specimen volume [m^3]; ``None``: the bounding box of the non-platen particles.

    Returns:
        dict with ``C`` (6x6 Voigt matrix [Pa], order xx, yy, zz, yz, xz, xy with engineering shear
        strains), ``E_z`` = 1/S_zz [Pa], ``M_zz`` = C_zz [Pa], ``nu_zx`` = -S_xz/S_zz, ``A``, ``B``
        (Σ K_n L² / V, Σ K_s L² / V [Pa]), ``bonds`` (count used), ``volume`` [m^3].
    """
    bonds = model.bonds
    i, j = bonds.i.numpy(), bonds.j.numpy()
    keep = bonds.contact_class.numpy() != int(ContactClass.WALL)
    if hasattr(state, "bond_status"):
        keep &= state.bond_status.numpy() == 0  # intact bonds only
    i, j = i[keep], j[keep]
    radius = bonds.radius.numpy()[keep]
    area = np.pi * radius**2
    kn = bonds.kn.numpy()[keep] * area
    ks = bonds.ks.numpy()[keep] * area
    x = state.particle_x.numpy()
    l_vec = x[j] - x[i]
    length = np.linalg.norm(l_vec, axis=1)
    n = l_vec / length[:, None]
    if volume is None:
        phase = model.particle_phase.numpy()
        r = model.particle_radius.numpy()
        sel = phase != Phase.PLATEN
        lo = (x[sel] - r[sel, None]).min(axis=0)
        hi = (x[sel] + r[sel, None]).max(axis=0)
        volume = float(np.prod(hi - lo))
    w = length**2 / volume
    nnnn = np.einsum("b,bi,bj,bk,bl->ijkl", w * (kn - ks), n, n, n, n)
    nn = np.einsum("b,bj,bl->jl", w * ks, n, n)
    eye = np.eye(3)
    c4 = nnnn + np.einsum("ik,jl->ijkl", eye, nn)
    # Minor symmetry: the strain is symmetric, so only the symmetric part of the (ij) and (kl) pairs acts.
    c4 = 0.25 * (c4 + c4.transpose(1, 0, 2, 3) + c4.transpose(0, 1, 3, 2) + c4.transpose(1, 0, 3, 2))
    c = np.array([[c4[p[0], p[1], q[0], q[1]] for q in _VOIGT] for p in _VOIGT])
    s = np.linalg.inv(c)
    return {
        "C": c,
        "E_z": float(1.0 / s[2, 2]),
        "M_zz": float(c[2, 2]),
        "nu_zx": float(-s[0, 2] / s[2, 2]),
        "A": float(np.sum(kn * w)),
        "B": float(np.sum(ks * w)),
        "bonds": int(keep.sum()),
        "volume": float(volume),
    }


def isotropic_affine_moduli(a: float, b: float) -> dict:
    """Lamé λ, μ, Young's E, Poisson ν and constrained modulus M of the isotropic affine network with
    A = Σ K_n L² / V and B = Σ K_s L² / V [Pa] (module docstring)."""
    lam = (a - b) / 15.0
    mu = (2.0 * a + 3.0 * b) / 30.0
    e = mu * (3.0 * lam + 2.0 * mu) / (lam + mu)
    return {"lambda": lam, "mu": mu, "E": e, "nu": lam / (2.0 * (lam + mu)), "M": lam + 2.0 * mu}
