"""The contact law: the one place that says what force a touching pair of entities exerts (docs/spec.md
§4.1, Eq. 2-7 and 18-19). Particle-particle contacts and particle-wall contacts (kernels/contacts.py),
the timestep estimate's stiffness sums and a failed or residual bond's compressive contact
(kernels/bonds.py) all call these functions, so a new contact law is written here once.

The law today is linear: normal force F_n = k_n U_n, incremental shear force with Coulomb slip
(laws.linear_contact_shear), contact stiffnesses of the two entities in series, friction the smaller of
the two coefficients. What differs between pairs and walls is only where the entities' stiffnesses and
friction come from (:func:`pair_stiffnesses`, :func:`wall_stiffnesses`) and which body is B.
"""

import warp as wp

from .arrays import ParticleArrays, WallArrays
from .laws import FOUR, HALF, ONE, TWO, ZERO, linear_contact_shear, series_stiffness


@wp.func
def pair_stiffnesses(particles: ParticleArrays, i: int, j: int):
    """(k_n, k_s) [N/m] of a contact between particles i and j: their entity stiffnesses in series
    (Eq. 4-5; k_n = 4 E R, k_s = 2 E R / (1 + nu) per particle, Eq. 18-19)."""
    kn = series_stiffness(particles.kn[i], particles.kn[j])
    ks = series_stiffness(particles.ks[i], particles.ks[j])
    return kn, ks


@wp.func
def wall_stiffnesses(walls: WallArrays, w: int, particles: ParticleArrays, p: int):
    """(k_n, k_s) [N/m] of particle p against wall w: the particle in series with a wall entity of the
    wall's material and the particle's radius (Eq. 4-5, 18-19), so a wall of the particle's material
    acts like a like particle."""
    e_wall = walls.youngs_modulus[w]
    r = particles.radius[p]
    kn = series_stiffness(particles.kn[p], FOUR * e_wall * r)
    ks = series_stiffness(particles.ks[p], TWO * e_wall * r / (ONE + walls.poisson_ratio[w]))
    return kn, ks


@wp.func
def contact_friction(mu_a: wp.float64, mu_b: wp.float64) -> wp.float64:
    """Friction coefficient of a contact: the smaller of the two entities' (docs/spec.md §4.1)."""
    return wp.min(mu_a, mu_b)


@wp.func
def contact_normal_force(kn: wp.float64, overlap: wp.float64) -> wp.float64:
    """Compressive normal force F_n = k_n U_n [N] at overlap U_n > 0 [m] (Eq. 2)."""
    return kn * overlap


@wp.func
def contact_law(
    overlap: wp.float64,
    normal: wp.vec3d,
    relative_velocity: wp.vec3d,
    kn: wp.float64,
    ks: wp.float64,
    friction: wp.float64,
    shear: wp.vec3d,
    dt: wp.float64,
):
    """Force of a touching contact on its body B (the caller has checked overlap > 0).

    Args:
        overlap: U_n > 0 [m]; normal: unit normal from A to B; relative_velocity: velocity of B relative
        to A at the contact point [m/s]; kn, ks: contact stiffnesses [N/m]; friction: mu; shear: the
        contact's shear force of the previous step [N, global frame]; dt: time step [s].

    Returns:
        (force on B [N], normal force F_n [N], new shear force [N]): the shear force is the contact's
        history for the next step, F_n and shear feed :func:`contact_energy`.
    """
    normal_force = contact_normal_force(kn, overlap)
    shear_new = linear_contact_shear(shear, normal, relative_velocity, ks, normal_force, friction, dt)
    return normal_force * normal + shear_new, normal_force, shear_new


@wp.func
def contact_energy(normal_force: wp.float64, overlap: wp.float64, shear: wp.vec3d, ks: wp.float64):
    """Energy stored in a contact [J]: 1/2 F_n U_n + 1/2 |F_s|^2 / k_s (linear springs)."""
    energy = HALF * normal_force * overlap
    if ks > ZERO:
        energy = energy + HALF * wp.dot(shear, shear) / ks
    return energy


@wp.func
def contact_tangent_stiffness(kn: wp.float64, ks: wp.float64, overlap: wp.float64):
    """(dF_n/dU_n, shear stiffness) [N/m] at overlap [m], for the timestep estimate (docs/spec.md §6):
    k_n and k_s themselves for the linear law."""
    return kn, ks
