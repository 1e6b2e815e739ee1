"""Stability of the reaction-diffusion loop under an approximate kernel: certificate and bounds.

With a kernel ``k_hat`` in place of ``k`` (and ``k_hat(x, 0) = 0``), the transformation
``w_hat = u - integral_0^x k_hat(x, y) u(y) dy`` and the feedback
``U = integral_0^1 k_hat(1, y) u(y) dy`` map the plant onto

    w_hat_t = w_hat_xx + delta0(x) u(x) + integral_0^x delta1(x, y) u(y) dy,
    w_hat(0) = w_hat(1) = 0,

with ``delta0 = lam(x) + 2 d/dx k_hat(x, x)`` and ``delta1 = k_hat_xx - k_hat_yy - lam(y)
k_hat``: the residual of the kernel equations at ``k_hat``, which needs no exact kernel
(:func:`~nobackstep_tutorial.reaction_diffusion.kernels.rd_kernel_residual`). Writing
``u = (I - K_hat)^{-1} w_hat`` the perturbation is a bounded operator ``Delta`` on ``L^2``, and
``V = ||w_hat||^2 / 2`` obeys ``dV/dt <= -(pi^2 - ||Delta||) 2 V`` (Poincare:
``||w_x||^2 >= pi^2 ||w||^2`` when ``w(0) = w(1) = 0``). So ``||Delta|| < pi^2`` certifies
exponential decay at the rate ``pi^2 - ||Delta||``, with the overshoot
``||(I - K_hat)^{-1}|| ||I - K_hat||``.

The grid has its own version of the argument. The simulator integrates the semi-discrete loop
``du/dt = M u`` (three-point Laplacian, the feedback eliminated; interior points). With the
discrete transformation ``w = T u`` (``T = I - K_hat W``, trapezoid weights, interior block)
the same Lyapunov function ``|w|^2 / 2`` obeys ``d/dt |w|^2 / 2 = w^T G w`` with
``G = T M T^{-1}``, so ``r = -lambda_max((G + G^T) / 2)`` is a decay rate of ``w`` and
``||u(t)|| <= ||T^{-1}|| ||T|| e^{-r t} ||u(0)||`` holds for the semi-discrete loop exactly:
``r`` never exceeds that loop's true decay rate. ``G`` depends on ``k_hat`` and ``lam``
alone; ``T M - L_h T`` (``L_h`` the Dirichlet three-point Laplacian) is the residual of the
discrete kernel equations.

:func:`rd_certificate` evaluates this rate, and the continuous residual's sizes of the
proposition; :func:`rd_certify` takes the same decision for a batch at a fraction of the
cost (a Cholesky factorization of ``T^T (-(G + G^T) / 2) T = -(P M + M^T P) / 2``,
``P = T^T T``, decides, with no solve; an eigenvalue problem only where it fails);
:func:`rd_epsilon_star` gives the a-priori accuracy that guarantees the continuous
certificate for every ``lam`` with ``|lam| <= lam_bar``;
:func:`rd_closed_loop_rate` computes the exact growth rate of the semi-discrete closed loop
for comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import eigh, solve_triangular

from ..grids import FloatArray, check_grid, trapezoid_weights
from ..pide.kernels import check_triangle
from .kernels import (
    MIN_POINTS,
    _triangle_weights,
    check_lambda,
    rd_kernel_bound,
    rd_kernel_residual,
)
from .simulate import rd_feedback_row

TARGET_RATE = float(np.pi**2)  # decay rate of w_t = w_xx, w(0) = w(1) = 0
MAX_CERTIFICATE_POINTS = 1001  # dense operator norms below
CERTIFY_CHUNK = 16  # kernels per batched step of rd_certify (about 1.3 MB each at n = 101)


@dataclass(frozen=True)
class RdCertificate:
    """What :func:`rd_certificate` proves about ``k_hat`` for a given ``lam``.

    Attributes
    ----------
    decay_rate : float
        Certified rate ``r`` of ``||u(t)|| <= overshoot e^{-r t} ||u(0)||`` for the
        semi-discrete loop: ``-lambda_max((G + G^T) / 2)`` with ``G = T M T^{-1}``; at most
        the loop's true decay rate (:func:`rd_closed_loop_rate`); ``-inf`` when nothing is
        certified.
    perturbation : float
        ``mu_h - decay_rate`` (``mu_h = 4 sin^2(pi h / 2) / h^2``, the smallest eigenvalue of
        the three-point Laplacian): what the kernel costs of the target's rate on the grid;
        negative where the loop is certified faster than the discrete heat equation.
    perturbation_bound : float
        ``(sup|delta0| + ||delta1||_{L^2}) ||(I - K_hat)^{-1}||`` from the continuous
        residual (five-point differences, trapezoid-weighted norms on the full grid): the
        grid's value of the bound on ``rho`` that the a-priori bound of
        :func:`rd_epsilon_star` controls, for the PDE.
    delta0_sup, delta1_l2 : float
        The continuous residual's two parts.
    inverse_norm, forward_norm : float
        ``||T^{-1}||`` and ``||T||`` (Euclidean, interior points): the overshoot of the
        semi-discrete bound.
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

    It is the smallest eigenvalue of the Dirichlet three-point Laplacian and lies below
    ``pi^2``: the rate of the discrete heat equation, the reference of ``perturbation``.
    """
    return float(4.0 * np.sin(0.5 * np.pi * h) ** 2 / h**2)


def _lyapunov_form(
    values: FloatArray, k_hat: FloatArray, grid: FloatArray, h: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``S = -(P M + M^T P) / 2``, ``P = T^T T`` and ``T``, interior points (batched).

    ``M`` is the semi-discrete closed loop of
    :func:`~nobackstep_tutorial.reaction_diffusion.simulate.simulate_rd` (three-point Laplacian plus
    ``lam``, the feedback row ``c`` of
    :func:`~nobackstep_tutorial.reaction_diffusion.simulate.rd_feedback_row` in the last row) and
    ``T = (I - K_hat W)`` restricted to the interior (``u_0 = 0``). With ``w = T u`` and
    ``G = T M T^{-1}``: ``u^T S u = -w^T G w``, so ``-(G + G^T) / 2 >= r I`` exactly when
    ``S >= r P``; no inverse and no solve are needed.
    """
    triangle = _triangle_weights(grid.size, h)
    transform = (np.eye(grid.size) - k_hat * triangle)[..., 1:-1, 1:-1]
    gain = k_hat[..., -1, :] * triangle[-1]  # U = sum_j gain_j u_j, u_{n-1} = U included
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        row = gain[..., 1:-1] / (1.0 - gain[..., -1:])
        gram = np.swapaxes(transform, -1, -2) @ transform
        product = gram * (-2.0 / h**2 + values[..., None, 1:-1])  # P @ M, by columns
        product[..., :, 1:] += gram[..., :, :-1] / h**2
        product[..., :, :-1] += gram[..., :, 1:] / h**2
        product += gram[..., :, -1:] * row[..., None, :] / h**2
        form = -0.5 * (product + np.swapaxes(product, -1, -2))
    return form, gram, transform


def _certified_rate(form: FloatArray, gram: FloatArray) -> float:
    """The smallest ``r`` of ``S v = r P v``: ``-lambda_max((G + G^T) / 2)``."""
    try:
        return float(eigh(form, gram, eigvals_only=True, subset_by_index=[0, 0])[0])
    except np.linalg.LinAlgError:  # P not positive definite: T singular
        return -np.inf


def _euclidean_norm(matrix: FloatArray) -> float:
    """Spectral norm, from the Gram matrix's largest eigenvalue."""
    return float(np.sqrt(max(np.linalg.eigvalsh(matrix.T @ matrix)[-1], 0.0)))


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
    threshold = _grid_decay_rate(h)
    form, gram, transform = _lyapunov_form(values, k_hat, grid, h)
    boundary = float(np.max(np.abs(k_hat[:, 0])))
    scale = max(float(np.max(np.abs(k_hat))), 1.0)
    rate = _certified_rate(form, gram) if np.all(np.isfinite(form)) else -np.inf
    if np.isfinite(rate):
        inverse_t = solve_triangular(transform, np.eye(transform.shape[0]), lower=True)
        overshoot = (_euclidean_norm(inverse_t), _euclidean_norm(transform))
    else:  # T singular: the transformation proves nothing
        rate, overshoot = -np.inf, (np.inf, np.inf)
    # The continuous residual and the bound of the proposition, for the PDE.
    residual = rd_kernel_residual(k_hat, values, grid)
    triangle = _triangle_weights(grid.size, h)
    forward = np.eye(grid.size) - k_hat * triangle
    weights = trapezoid_weights(grid.size, h)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        inverse = solve_triangular(forward, np.eye(grid.size), lower=True, check_finite=False)
    inverse_norm = (
        _weighted_norm(inverse, weights) if np.all(np.isfinite(inverse)) else float(np.inf)
    )
    bound = float(residual.diagonal_sup + residual.interior_l2) * inverse_norm
    perturbation = threshold - rate
    if rate <= 0 or boundary > boundary_tolerance * scale:
        rate = -np.inf
    return RdCertificate(
        decay_rate=float(rate),
        perturbation=float(perturbation),
        perturbation_bound=bound,
        delta0_sup=float(residual.diagonal_sup),
        delta1_l2=float(residual.interior_l2),
        inverse_norm=overshoot[0],
        forward_norm=overshoot[1],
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
        An upper bound on :attr:`RdCertificate.perturbation`: its exact value where it was
        computed (``exact``), elsewhere ``threshold``, the bound that the successful
        Cholesky factorization proves.
    exact : ndarray of bool, shape (batch,)
        Where the eigenvalue problem was solved (the factorization failed).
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


def rd_certify(
    lam: ArrayLike, kernel_hat: ArrayLike, x: ArrayLike, *, boundary_tolerance: float = 1e-10
) -> RdCheck:
    """:func:`rd_certificate`'s decision for a batch of kernels, at a fraction of its cost.

    The certificate holds when ``(G + G^T) / 2`` is negative definite and ``k_hat(x, 0)``
    vanishes. Definiteness is kept by the congruence with ``T``, so a Cholesky factorization
    of ``S = -(P M + M^T P) / 2`` (``P = T^T T``, matrix products only) decides it without
    an eigenvalue problem; only where it fails is the rate computed (a generalized
    symmetric eigenvalue problem), so the decision is :func:`rd_certificate`'s (up to
    rounding for a rate within rounding of zero). The forms and the factorizations are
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
    perturbation = np.full(values.shape[0], threshold)
    exact = np.zeros(values.shape[0], dtype=bool)
    decided = np.zeros(values.shape[0], dtype=bool)
    for first in range(0, values.shape[0], CERTIFY_CHUNK):  # chunks that stay in cache
        rows = slice(first, first + CERTIFY_CHUNK)
        negative, gram, _ = _lyapunov_form(values[rows], k_hat[rows], grid, h)
        finite = np.all(np.isfinite(negative), axis=(-2, -1))
        definite = np.zeros(negative.shape[0], dtype=bool)
        try:
            np.linalg.cholesky(negative[finite])
            definite[finite] = True
        except np.linalg.LinAlgError:  # one failed: decide one by one
            for index in np.flatnonzero(finite):
                try:
                    np.linalg.cholesky(negative[index])
                    definite[index] = True
                except np.linalg.LinAlgError:
                    pass
        refine = finite & ~definite
        chunk = np.full(negative.shape[0], threshold)
        chunk[~finite] = np.inf
        for index in np.flatnonzero(refine):
            chunk[index] = threshold - _certified_rate(negative[index], gram[index])
        perturbation[rows], exact[rows], decided[rows] = chunk, refine | ~finite, definite
    boundary = np.max(np.abs(k_hat[..., :, 0]), axis=-1)
    scale = np.maximum(np.max(np.abs(k_hat), axis=(-2, -1)), 1.0)
    certified = decided & (boundary <= boundary_tolerance * scale)
    return RdCheck(certified, perturbation, exact, boundary, threshold)


def inverse_kernel_l2_bound(lam_bar: float, n: int = 401) -> float:
    """``||k_{lam_bar}||`` in ``L^2`` of the triangle: bounds the kernels ``k`` and ``l``.

    Both the kernel and the kernel ``l`` of the inverse transformation
    ``u = w + integral l w`` are dominated pointwise by the kernel of the constant
    ``lam_bar`` (:func:`~nobackstep_tutorial.reaction_diffusion.kernels.rd_kernel_bound`), so their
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
    closed loop of :func:`~nobackstep_tutorial.reaction_diffusion.simulate.simulate_rd`); about
    ``-pi^2`` for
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
