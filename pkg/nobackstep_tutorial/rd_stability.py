"""Stability of the reaction-diffusion loop under an approximate kernel: certificate and bounds.

With a kernel ``k_hat`` in place of ``k`` (and ``k_hat(x, 0) = 0``), the transformation
``w_hat = u - integral_0^x k_hat(x, y) u(y) dy`` and the feedback
``U = integral_0^1 k_hat(1, y) u(y) dy`` map the plant onto

    w_hat_t = w_hat_xx + delta0(x) u(x) + integral_0^x delta1(x, y) u(y) dy,
    w_hat(0) = w_hat(1) = 0,

with ``delta0 = lam(x) + 2 d/dx k_hat(x, x)`` and ``delta1 = k_hat_xx - k_hat_yy - lam(y)
k_hat``: the residual of the kernel equations at ``k_hat``, which needs no exact kernel
(:func:`~nobackstep_tutorial.reaction_diffusion.rd_kernel_residual`). Writing
``u = (I - K_hat)^{-1} w_hat`` the perturbation is a bounded operator ``Delta`` on ``L^2``, and
``V = ||w_hat||^2 / 2`` obeys ``dV/dt <= -(pi^2 - ||Delta||) 2 V`` (Poincare:
``||w_x||^2 >= pi^2 ||w||^2`` when ``w(0) = w(1) = 0``). So ``||Delta|| < pi^2`` certifies
exponential decay at the rate ``pi^2 - ||Delta||``, with the overshoot
``||(I - K_hat)^{-1}|| ||I - K_hat||``.

:func:`rd_certificate` evaluates this on the grid (operator norms of the discretized
operators in the trapezoid-weighted inner product); :func:`rd_certify` takes the same
decision for a batch at a fraction of the cost (a Frobenius bound first, the exact norm only
where the bound does not suffice); :func:`rd_epsilon_star` gives the a-priori
accuracy that guarantees it for every ``lam`` with ``|lam| <= lam_bar``;
:func:`rd_closed_loop_rate` computes the exact growth rate of the discretized closed loop for
comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular

from .grids import FloatArray, check_grid, trapezoid_weights
from .pide import check_triangle
from .rd_simulate import rd_feedback_row
from .reaction_diffusion import (
    MIN_POINTS,
    RdResidual,
    _triangle_weights,
    check_lambda,
    rd_kernel_bound,
    rd_kernel_residual,
)

TARGET_RATE = float(np.pi**2)  # decay rate of w_t = w_xx, w(0) = w(1) = 0
MAX_CERTIFICATE_POINTS = 1001  # dense operator norms below
CERTIFY_CHUNK = 16  # kernels per batched step of rd_certify (about 1.3 MB each at n = 101)


@dataclass(frozen=True)
class RdCertificate:
    """What :func:`rd_certificate` proves about ``k_hat`` for a given ``lam``.

    Attributes
    ----------
    decay_rate : float
        Certified rate ``r`` of ``||u(t)|| <= overshoot e^{-r t} ||u(0)||``:
        ``mu_h - perturbation`` with ``mu_h = 4 sin^2(pi h / 2) / h^2``, the grid's (slightly
        smaller) value of ``pi^2``; ``-inf`` when nothing is certified.
    perturbation : float
        ``||Delta||``, the operator norm of the perturbation acting on ``w_hat``.
    perturbation_bound : float
        The cruder ``(sup|delta0| + ||delta1||_{L^2}) ||(I - K_hat)^{-1}||`` (at least
        ``perturbation``), the quantity the a-priori bound of :func:`rd_epsilon_star` controls.
    delta0_sup, delta1_l2 : float
        The residual's two parts.
    inverse_norm, forward_norm : float
        ``||(I - K_hat)^{-1}||`` and ``||I - K_hat||`` on ``L^2``.
    boundary_residual : float
        ``max |k_hat(x, 0)|``; the certificate needs it to vanish (the term
        ``k_hat(x, 0) u_x(0, t)`` is not bounded on ``L^2``).
    """

    decay_rate: float
    perturbation: float
    perturbation_bound: float
    delta0_sup: float
    delta1_l2: float
    inverse_norm: float
    forward_norm: float
    boundary_residual: float

    @property
    def certified(self) -> bool:
        """Whether a positive decay rate was certified."""
        return self.decay_rate > 0

    @property
    def overshoot(self) -> float:
        """``||(I - K_hat)^{-1}|| ||I - K_hat||``."""
        return self.inverse_norm * self.forward_norm


def _weighted_norm(matrix: FloatArray, weights: FloatArray) -> float:
    """Operator norm of ``matrix`` in the inner product ``<f, g> = sum_i w_i f_i g_i``."""
    root = np.sqrt(weights)
    scaled = root[:, None] * matrix / root[None, :]
    # The largest eigenvalue of the Gram matrix: cheaper than an SVD, and accurate for the top.
    return float(np.sqrt(max(np.linalg.eigvalsh(scaled.T @ scaled)[-1], 0.0)))


def _certificate_inputs(
    function: str, lam: ArrayLike, kernel_hat: ArrayLike, x: ArrayLike
) -> tuple[FloatArray, float, FloatArray, FloatArray]:
    """The checked grid, step, ``lam`` and ``kernel_hat`` of a certificate (any batch shape).

    Raises
    ------
    ValueError
        For a bad grid, more than ``MAX_CERTIFICATE_POINTS`` points (the certificate uses
        dense matrices), or a ``lam`` or kernel that does not fit the grid or is not finite.
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    if grid.size > MAX_CERTIFICATE_POINTS:
        raise ValueError(
            f"{function} uses dense operator norms: at most {MAX_CERTIFICATE_POINTS} grid "
            f"points, got {grid.size}"
        )
    return grid, h, check_lambda(lam, grid), check_triangle(kernel_hat, grid, "kernel_hat")


def _grid_decay_rate(h: float) -> float:
    """The target system's decay rate on the grid: Wirtinger's constant ``4 sin^2(pi h/2)/h^2``.

    It is the smallest eigenvalue of the three-point Laplacian and lies below ``pi^2``, so a
    certificate that compares with it is conservative for the discretized loop as well as
    for the PDE.
    """
    return float(4.0 * np.sin(0.5 * np.pi * h) ** 2 / h**2)


def rd_certificate(
    lam: ArrayLike, kernel_hat: ArrayLike, x: ArrayLike, *, boundary_tolerance: float = 1e-10
) -> RdCertificate:
    """The residual-based stability certificate of a candidate kernel (no exact kernel needed).

    Parameters
    ----------
    lam : array_like, shape (n,)
        Reaction coefficient.
    kernel_hat : array_like, shape (n, n)
        Candidate kernel on the triangle (for example a neural operator's output).
    x : array_like, shape (n,)
        Uniform grid, 5 to 1001 points.
    boundary_tolerance : float
        Largest ``|k_hat(x, 0)|`` accepted, relative to ``max |k_hat|``.

    Returns
    -------
    RdCertificate

    Raises
    ------
    ValueError
        For a bad grid, mismatched or non-finite arrays, or more than 1001 points.
    """
    grid, h, values, k_hat = _certificate_inputs("rd_certificate", lam, kernel_hat, x)
    if values.ndim != 1 or k_hat.ndim != 2:
        raise ValueError("rd_certificate takes one lam (n,) and one kernel (n, n)")
    residual = rd_kernel_residual(k_hat, values, grid)
    perturbation_matrix, forward, weights = _weighted_perturbation(residual, k_hat, grid, h)
    # Lower triangular with diagonal 1 - h k(x, x) / 2: one triangular solve.
    inverse = solve_triangular(forward, np.eye(grid.size), lower=True)
    perturbation = _weighted_norm(perturbation_matrix, weights)
    inverse_norm = _weighted_norm(inverse, weights)
    bound = float(residual.diagonal_sup + residual.interior_l2) * inverse_norm
    boundary = float(np.max(np.abs(k_hat[:, 0])))
    scale = max(float(np.max(np.abs(k_hat))), 1.0)
    rate = _grid_decay_rate(h) - perturbation
    if rate <= 0 or boundary > boundary_tolerance * scale:
        rate = -np.inf
    return RdCertificate(
        decay_rate=float(rate),
        perturbation=perturbation,
        perturbation_bound=bound,
        delta0_sup=float(residual.diagonal_sup),
        delta1_l2=float(residual.interior_l2),
        inverse_norm=inverse_norm,
        forward_norm=_weighted_norm(forward, weights),
        boundary_residual=boundary,
    )


@dataclass(frozen=True)
class RdCheck:
    """What :func:`rd_certify` decides for a batch of candidate kernels.

    Attributes
    ----------
    certified : ndarray of bool, shape (batch,)
        The decision of :func:`rd_certificate` for each kernel (certified decay rate > 0).
    perturbation : ndarray, shape (batch,)
        An upper bound on ``||Delta||``: the weighted Frobenius norm where that already lies
        below the grid's ``pi^2``, the exact operator norm elsewhere.
    exact : ndarray of bool, shape (batch,)
        Where the exact operator norm was computed (the Frobenius bound did not suffice).
    boundary_residual : ndarray, shape (batch,)
        ``max |k_hat(x, 0)|``.
    threshold : float
        The grid's ``pi^2``, ``4 sin^2(pi h / 2) / h^2``.
    """

    certified: np.ndarray
    perturbation: FloatArray
    exact: np.ndarray
    boundary_residual: FloatArray
    threshold: float


def _weighted_perturbation(
    residual: RdResidual, k_hat: FloatArray, grid: FloatArray, h: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``Delta``, ``(I - K_hat)^{-1}`` and ``I - K_hat`` as matrices (batched), with weights.

    ``Delta = (diag(delta0) + delta1 * W) (I - K_hat W)^{-1}``, obtained by one triangular
    solve with ``Delta`` as unknown, ``(I - K_hat W)^T Delta^T = M^T`` (no inverse formed).
    """
    triangle = _triangle_weights(grid.size, h)
    forward = np.eye(grid.size) - k_hat * triangle
    source = residual.diagonal[..., :, None] * np.eye(grid.size) + residual.interior * triangle
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        transposed = solve_triangular(
            np.swapaxes(forward, -1, -2),
            np.swapaxes(source, -1, -2),
            lower=False,
            check_finite=False,
        )
    return np.swapaxes(transposed, -1, -2), forward, trapezoid_weights(grid.size, h)


def rd_certify(
    lam: ArrayLike, kernel_hat: ArrayLike, x: ArrayLike, *, boundary_tolerance: float = 1e-10
) -> RdCheck:
    """:func:`rd_certificate`'s decision for a batch of kernels, at a fraction of its cost.

    The certificate holds when ``||Delta|| < pi^2`` (the grid's value) and ``k_hat(x, 0)``
    vanishes. The weighted Frobenius norm of ``Delta`` bounds its operator norm from above
    and costs no eigenvalue problem; only for the kernels where that bound is not below
    ``pi^2`` is the exact norm computed (a dense symmetric eigenvalue problem each), so the
    decision is exactly :func:`rd_certificate`'s. The residual and the triangular solves are
    batched.

    Parameters
    ----------
    lam : array_like, shape (batch, n) or (n,)
    kernel_hat : array_like, shape (batch, n, n) or (n, n)
    x : array_like, shape (n,)
        Uniform grid, 5 to 1001 points.
    boundary_tolerance : float
        As in :func:`rd_certificate`.

    Returns
    -------
    RdCheck

    Raises
    ------
    ValueError
        For a bad grid, mismatched or non-finite arrays, or more than 1001 points.
    """
    grid, h, values, k_hat = _certificate_inputs("rd_certify", lam, kernel_hat, x)
    values = np.atleast_2d(values)
    k_hat = k_hat[None] if k_hat.ndim == 2 else k_hat
    if values.ndim != 2 or k_hat.ndim != 3 or values.shape[0] != k_hat.shape[0]:
        raise ValueError(
            f"lam (batch, n) and kernel_hat (batch, n, n) must match, got {values.shape} "
            f"and {k_hat.shape}"
        )
    threshold = _grid_decay_rate(h)
    root = np.sqrt(trapezoid_weights(grid.size, h))
    perturbation = np.empty(values.shape[0])
    exact = np.zeros(values.shape[0], dtype=bool)
    for first in range(0, values.shape[0], CERTIFY_CHUNK):  # chunks that stay in cache
        rows = slice(first, first + CERTIFY_CHUNK)
        residual = rd_kernel_residual(k_hat[rows], values[rows], grid)
        delta = _weighted_perturbation(residual, k_hat[rows], grid, h)[0]
        scaled = root[:, None] * delta / root[None, :]
        with np.errstate(over="ignore", invalid="ignore"):
            bound = np.sqrt(np.sum(scaled**2, axis=(-2, -1)))
        bound[~np.isfinite(bound)] = np.inf  # overflowed: certainly not certified
        refine = (bound >= threshold) & np.isfinite(bound)
        if refine.any():
            gram = np.swapaxes(scaled[refine], -1, -2) @ scaled[refine]
            try:
                top = np.linalg.eigvalsh(gram)[..., -1]
            except np.linalg.LinAlgError:  # no convergence: an ill-conditioned, huge Delta
                top = np.full(int(refine.sum()), np.inf)
            bound[refine] = np.sqrt(np.maximum(top, 0.0))
        perturbation[rows], exact[rows] = bound, refine
    boundary = np.max(np.abs(k_hat[..., :, 0]), axis=-1)
    scale = np.maximum(np.max(np.abs(k_hat), axis=(-2, -1)), 1.0)
    certified = (perturbation < threshold) & (boundary <= boundary_tolerance * scale)
    return RdCheck(certified, perturbation, exact, boundary, threshold)


def inverse_kernel_l2_bound(lam_bar: float, n: int = 401) -> float:
    """``||k_{lam_bar}||`` in ``L^2`` of the triangle: bounds the kernels ``k`` and ``l``.

    Both the kernel and the kernel ``l`` of the inverse transformation
    ``u = w + integral l w`` are dominated pointwise by the kernel of the constant
    ``lam_bar`` (:func:`~nobackstep_tutorial.reaction_diffusion.rd_kernel_bound`), so their
    Hilbert-Schmidt norms, and with them the operator norms, are at most this number.
    """
    grid = np.linspace(0.0, 1.0, n)
    bound = rd_kernel_bound(lam_bar, grid)
    weights = trapezoid_weights(n, grid[1])
    return float(np.sqrt(weights @ (bound**2) @ weights))


def rd_epsilon_star(lam_bar: float) -> float:
    """The kernel accuracy that guarantees stability for every ``|lam| <= lam_bar``.

    With ``eps = max(sup|k_tilde|, sup|2 d/dx k_tilde(x, x)|, sup|k_tilde_xx - k_tilde_yy|)``
    for ``k_tilde = k - k_hat`` (and ``k_hat(x, 0) = 0``): ``sup|delta0| <= eps``,
    ``||delta1|| <= (1 + lam_bar) eps / sqrt(2)``, ``||K_tilde|| <= eps / sqrt(2)`` and
    ``||(I - K)^{-1}|| <= L = 1 + kappa`` (``kappa`` from :func:`inverse_kernel_l2_bound`),
    so ``||Delta|| <= a eps L / (1 - L eps / sqrt(2))`` with ``a = 1 + (1 + lam_bar) /
    sqrt(2)``, which is below ``pi^2`` for

        eps < eps* = pi^2 / (L (a + pi^2 / sqrt(2))).

    Parameters
    ----------
    lam_bar : float
        Bound on ``sup |lam|``, non-negative.

    Returns
    -------
    float
    """
    if not (np.isfinite(lam_bar) and lam_bar >= 0):
        raise ValueError(f"lam_bar must be finite and non-negative, got {lam_bar!r}")
    lipschitz = 1.0 + inverse_kernel_l2_bound(lam_bar)
    a = 1.0 + (1.0 + lam_bar) / np.sqrt(2.0)
    return float(TARGET_RATE / (lipschitz * (a + TARGET_RATE / np.sqrt(2.0))))


def rd_guaranteed_rate(eps: float, lam_bar: float) -> float:
    """The decay rate ``pi^2 - a eps L / (1 - L eps / sqrt(2))`` of :func:`rd_epsilon_star`."""
    if not (np.isfinite(eps) and eps >= 0):
        raise ValueError(f"eps must be finite and non-negative, got {eps!r}")
    lipschitz = 1.0 + inverse_kernel_l2_bound(lam_bar)
    if lipschitz * eps >= np.sqrt(2.0):
        return -np.inf
    a = 1.0 + (1.0 + lam_bar) / np.sqrt(2.0)
    return float(TARGET_RATE - a * eps * lipschitz / (1.0 - lipschitz * eps / np.sqrt(2.0)))


def rd_closed_loop_rate(lam: ArrayLike, kernel_hat: ArrayLike, x: ArrayLike) -> float:
    """Growth rate of the discretized closed loop under ``U = integral k_hat(1, y) u dy``.

    The largest real part of the eigenvalues of ``A + e c^T / h^2`` (the semi-discrete
    closed loop of :func:`~nobackstep_tutorial.rd_simulate.simulate_rd`); about ``-pi^2`` for
    the exact kernel.
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    if grid.size > MAX_CERTIFICATE_POINTS:
        raise ValueError(f"at most {MAX_CERTIFICATE_POINTS} grid points, got {grid.size}")
    values = check_lambda(lam, grid)
    if values.ndim != 1:
        raise ValueError(f"one lam of shape (n,) expected, got {values.shape}")
    row = rd_feedback_row(kernel_hat, grid)
    m = grid.size - 2
    generator = (
        np.diag(-2.0 / h**2 + values[1:-1])
        + np.diag(np.full(m - 1, 1.0 / h**2), 1)
        + np.diag(np.full(m - 1, 1.0 / h**2), -1)
    )
    generator[-1] += row / h**2
    return float(np.max(np.linalg.eigvals(generator).real))
