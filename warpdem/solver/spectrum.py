"""omega_max on the device: a Lanczos iteration on M^-1/2 K M^-1/2 with a matrix-free stiffness product
(kernels/spectrum.py), warm-started from the previous estimate's mode.

:mod:`warpdem.frequency` assembles the same operator on the host and stays the reference (tests compare
the two) and the tool that describes a mode; this part is what ``SolverOptions(timestep="frequency")``
calls every ``frequency_every`` steps, so that an estimate costs a few hundred kernel launches and a few
small reads instead of a host assembly of every bond's 12 x 12 block.

The iteration keeps its whole basis (``basis_size`` vectors of 6 DOF per body) and re-orthogonalises every
new vector against it twice (classical Gram-Schmidt twice, as the host one), so its largest Ritz value
converges from below without spurious copies; when the basis is full it restarts from the current Ritz
vector. It stops when the Ritz residual |beta_m y_m| is at most ``tol`` x the Ritz value; the Ritz value is
then within tol^2 / (relative gap) of an eigenvalue, far below the 2^-20 to which the step is rounded.
Where the top of the spectrum is a cluster of nearly equal eigenvalues (a regular lattice), the Ritz
vector can take far longer than the value to converge: after ``max_products`` an estimate whose
residual is at most ``accept_tol`` is kept, raised to the top of its error bound, theta (1 + residual)
(an eigenvalue lies within residual x theta of the Ritz value theta, which approaches the largest from
below).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from warpdem.kernels import spectrum as kernels
from warpdem.kernels.enums import BodyFlag

from ..frequency import critical_step
from ..model import Model, State
from .bindings import Bindings


class NothingConnected(RuntimeError):
    """The linearised system has no stiffness at all (no contact, bond or wall touches a free body): there
    is no highest frequency to estimate."""


@dataclass(frozen=True)
class SpectrumEstimate:
    """One device estimate.

    Attributes:
        omega_max: the largest Ritz value's square root [rad/s].
        critical_dt: 2 / (sqrt(1 + damping) omega_max) [s].
        damping: the local damping gamma of ``critical_dt``.
        residual: the Ritz residual |beta_m y_m| / lambda it stopped at.
        converged: whether the residual reached ``tol`` (else it was within ``accept_tol`` after
            ``max_products``, and omega_max is the top of the Ritz value's error bound).
        products: stiffness products (Lanczos steps) it took.
        reads: device-to-host reads it took.
        warm: whether it started from the previous estimate's mode.
    """

    omega_max: float
    critical_dt: float
    damping: float
    residual: float
    converged: bool
    products: int
    reads: int
    warm: bool


class DeviceSpectrum:
    """The device estimate of omega_max for one model (buffers sized for its bodies).

    Args:
        model: the scene; its bodies' masses, inertia and flags scale the operator.
        basis_size: Lanczos vectors kept before a restart (memory: 48 bytes per body each).
        tol: relative Ritz residual at which the iteration stops.
        check_every: Lanczos steps between two reads of the tridiagonal matrix to the host.
        max_products: stiffness products at most per estimate.
        accept_tol: the largest relative residual an estimate may end with after ``max_products``
            (module docstring); above it the estimate raises: a step from it would not be safe.
    """

    def __init__(self, model: Model, basis_size: int = 40, tol: float = 1e-6, check_every: int = 8,
                 max_products: int = 600, accept_tol: float = 1e-3):  # fmt: skip
        self.model = model
        self.device = dev = model.device
        self.tol = tol
        self.accept_tol = accept_tol
        self.check_every = check_every
        self.max_products = max_products
        self.length = length = 2 * model.body_count
        flags = model.body_flags.numpy()
        #: DOF that can move: the Krylov space cannot be larger
        self.free_dof = 6 * int(np.count_nonzero((flags & int(BodyFlag.KINEMATIC)) == 0))
        self.basis_size = max(2, min(basis_size, self.free_dof + 1))
        self.chunks = max(1, -(-length // int(kernels.DOT_CHUNK)))
        self.basis = wp.zeros((self.basis_size, length), dtype=wp.vec3d, device=dev)
        self.scaled = wp.zeros(length, dtype=wp.vec3d, device=dev)  # M^-1/2 q
        self.product = wp.zeros(length, dtype=wp.vec3d, device=dev)  # K M^-1/2 q
        self.w = wp.zeros(length, dtype=wp.vec3d, device=dev)
        self.mode = wp.zeros(length, dtype=wp.vec3d, device=dev)  # the last Ritz vector (warm start)
        self.partial = wp.zeros((self.basis_size, self.chunks), dtype=wp.float64, device=dev)
        self.coefficients = wp.zeros(self.basis_size, dtype=wp.float64, device=dev)
        self.tridiagonal = wp.zeros(2 * self.basis_size, dtype=wp.float64, device=dev)
        self.has_mode = False
        #: the last :class:`SpectrumEstimate`, or None
        self.last: SpectrumEstimate | None = None

    # -- the operator ------------------------------------------------------------------------------------
    def apply(self, state: State, bound: Bindings, v: wp.array, out: wp.array) -> None:
        """out = M^-1/2 K M^-1/2 v (vectors of 2 vec3d per body, see kernels/spectrum.py)."""
        m = self.model
        dev = self.device
        statics = bound.statics
        wp.launch(kernels.mass_scale, m.body_count, [statics, state.body_rot, v, self.scaled], device=dev)
        self.product.zero_()
        args = [bound.particles, state.body_q, self.scaled, self.product]
        if bound.bonds is not None and m.bonds.count:
            wp.launch(kernels.bond_product, m.bonds.count, [bound.bonds, *args], device=dev)
        has_bonds = int(bound.bonds is not None)
        status = state.bond_status if has_bonds else wp.empty(0, dtype=wp.int32, device=dev)
        pairs = [bound.pairs, bound.particles, state.body_q, status, has_bonds, self.scaled, self.product]
        wp.launch(kernels.pair_product, state.pair_capacity, pairs, device=dev)
        if m.wall_count:
            wp.launch(kernels.wall_product, m.particle_count, [bound.walls, *args], device=dev)
        wp.launch(kernels.mass_scale, m.body_count, [statics, state.body_rot, self.product, out], device=dev)

    def _dots(self, rows: wp.array, count: int) -> None:
        """coefficients[k] = rows[k] . w for k < count, in a fixed order (kernels/spectrum.py)."""
        dev = self.device
        dots = [rows, self.w, self.length, self.partial]
        wp.launch(kernels.chunk_dots, (count, self.chunks), dots, device=dev)
        wp.launch(kernels.sum_chunks, count, [self.partial, self.chunks, self.coefficients], device=dev)

    def _project_out(self, count: int, k: int | None) -> None:
        """w -= its components along basis[:count]; with ``k``, adds the component along basis[k] to
        alpha_k."""
        dev = self.device
        self._dots(self.basis, count)
        subtract = [self.basis, self.coefficients, count, self.w]
        wp.launch(kernels.subtract_projection, self.length, subtract, device=dev)
        if k is not None:
            wp.launch(kernels.add_diagonal, 1, [self.coefficients, k, self.tridiagonal], device=dev)

    def _normalise_w_into(self, k: int) -> None:
        """basis[k] = w / |w|, and |w| is beta_k of the tridiagonal matrix (k > 0)."""
        self._dots(self.w.reshape((1, self.length)), 1)  # |w|^2
        normalise = [self.w, self.coefficients, self.basis, k, self.tridiagonal]
        wp.launch(kernels.normalise_into, self.length, normalise, device=self.device)

    # -- the estimate -------------------------------------------------------------------------------------
    def estimate(self, state: State, bound: Bindings, damping: float) -> SpectrumEstimate:
        """omega_max of the free bodies at ``state`` (the neighbour list must be current: the solver calls
        this between blocks). Raises RuntimeError if nothing is stiff or it does not converge."""
        dev = self.device
        warm = self.has_mode
        if warm:
            wp.copy(self.w, self.mode)
        else:
            wp.launch(kernels.random_start, self.length, [12345, bound.statics, self.w], device=dev)
        self._normalise_w_into(0)
        products = reads = 0
        lam = residual = 0.0
        while True:
            self.tridiagonal.zero_()
            size = 0  # vectors in the basis with a complete row of T
            converged = False
            for k in range(self.basis_size - 1):
                self.apply(state, bound, self.basis[k], self.w)
                products += 1
                for _ in range(2):  # twice is enough (Kahan)
                    self._project_out(k + 1, k)
                self._normalise_w_into(k + 1)
                size = k + 1
                last = k + 2 == self.basis_size or products >= self.max_products or size >= self.free_dof
                if size % self.check_every and not last:
                    continue
                t = self.tridiagonal.numpy()
                reads += 1
                lam, ritz, beta = _ritz(t, size)
                residual = abs(beta * ritz[-1]) / lam if lam > 0.0 else math.inf
                if lam > 0.0 and (residual <= self.tol or beta <= 1e-14 * lam or size >= self.free_dof):
                    converged = True
                    break
                if last:
                    break
            if lam <= 0.0:
                raise NothingConnected(
                    "omega_max: the stiffness has no positive eigenvalue (nothing connected)"
                )
            # the Ritz vector: the warm start of the next estimate, or of the restart
            weights = wp.array(ritz, dtype=wp.float64, device=dev)
            wp.launch(kernels.combine, self.length, [self.basis, weights, size, self.mode], device=dev)
            self.has_mode = True
            if converged:
                break
            if products >= self.max_products:
                if residual <= self.accept_tol:
                    lam *= 1.0 + residual  # the top of the Ritz value's error bound
                    break
                raise RuntimeError(
                    f"omega_max: the device Lanczos iteration did not converge in {products} products "
                    f"(relative residual {residual:.2e} > accept_tol = {self.accept_tol:g})"
                )
            wp.copy(self.w, self.mode)
            self._normalise_w_into(0)
        omega = math.sqrt(lam)
        self.last = SpectrumEstimate(
            omega_max=omega,
            critical_dt=critical_step(omega, damping),
            damping=damping,
            residual=float(residual),
            converged=converged,
            products=products,
            reads=reads,
            warm=warm,
        )
        return self.last

    def body_share(self) -> np.ndarray:
        """Per body, its share of the last mode's kinetic energy (sums to 1; zero for kinematic bodies)."""
        mode = self.mode.numpy().reshape(-1, 2, 3)
        energy = (mode * mode).sum(axis=(1, 2))
        return energy / energy.sum()


def _ritz(t: np.ndarray, size: int) -> tuple[float, np.ndarray, float]:
    """The largest eigenpair of the size x size Lanczos tridiagonal stored in ``t`` (alpha_k at 2 k, beta_k
    at 2 k - 1), and the next beta (the residual's factor)."""
    alphas = t[0 : 2 * size : 2]
    betas = t[1 : 2 * size - 1 : 2]
    values, vectors = np.linalg.eigh(np.diag(alphas) + np.diag(betas, 1) + np.diag(betas, -1))
    return float(values[-1]), vectors[:, -1], float(t[2 * size - 1])
