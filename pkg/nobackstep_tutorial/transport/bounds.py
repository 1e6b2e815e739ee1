"""The constants and bounds of the paper's lemmas and theorems.

Every function here is a formula of the paper, evaluated elementwise on NumPy arrays (or
scalars), so that a chapter can plot a bound against ``B`` and assert it against a measured
quantity. The names follow the paper: ``B`` (or ``B_beta``) bounds ``||beta||_inf``,
``beta_bar`` is the sup norm of one particular ``beta``, ``eps`` the sup-norm error of an
approximate kernel (or feedback law), ``c > 0`` the weight of the Lyapunov functional
``V = integral_0^1 e^{c x} w^2 dx``.

Arguments are checked (real, finite, of the right sign; points ``x`` in [0, 1]); a bound too
large for float64 is returned as ``inf``, which is still a bound, and a result that would be
NaN (an infinite factor times zero) raises ``ValueError``. The growth rate
:func:`~nobackstep_tutorial.transport.spectrum.closed_loop_growth_rate`, which is not a formula,
lives in
:mod:`nobackstep_tutorial.transport.spectrum` and is re-exported here.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import cumulative_trapezoid
from scipy.special import gammainc, hyp1f1

from ..grids import FloatArray, check_grid
from ..validation import (
    MAX_ITERATIONS,
    as_real_array,
    check_allocation,
    real_number,
    whole_number,
)
from .kernels import series_terms
from .spectrum import closed_loop_growth_rate

__all__ = [
    "attraction_radius",
    "closed_loop_growth_rate",
    "decay_rate",
    "difference_terms_bound",
    "epsilon_star",
    "feedback_epsilon_star",
    "feedback_lipschitz_constant",
    "inverse_kernel_bound",
    "kernel_difference_bound",
    "kernel_sup_bound",
    "kernel_sup_bound_on_grid",
    "lipschitz_constant",
    "lipschitz_constant_proof",
    "lipschitz_constant_sharp",
    "overshoot",
    "residual_bound",
    "series_remainder_bound",
    "series_terms",
    "series_terms_bound",
    "series_terms_needed",
    "sharp_epsilon",
    "trapezoid_factorial_powers",
]


Formula = TypeVar("Formula", bound=Callable)


def _formula(function: Formula) -> Formula:
    """Evaluate ``function`` with overflow to ``inf`` allowed, refusing a NaN result."""

    @functools.wraps(function)
    def evaluate(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore"):
            result = function(*args, **kwargs)
        if np.any(np.isnan(result)):
            raise ValueError(
                f"{function.__name__}: the arguments are beyond the float64 range (an infinite "
                "factor meets a zero one); use smaller values"
            )
        return result

    return evaluate  # type: ignore[return-value]


def _points(x: ArrayLike) -> FloatArray:
    """Points where a continuous bound is evaluated: real, finite and in [0, 1]."""
    points = as_real_array(x, "x")
    if not np.all(np.isfinite(points)) or np.any(points < 0) or np.any(points > 1):
        raise ValueError(f"x must hold finite points of [0, 1], got {x!r}")
    return points


def _nonnegative(value: ArrayLike, name: str) -> FloatArray:
    array = as_real_array(value, name)
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(f"{name} must be finite and non-negative, got {value!r}")
    return array


def _positive(value: ArrayLike, name: str) -> FloatArray:
    array = as_real_array(value, name)
    if not np.all(np.isfinite(array)) or np.any(array <= 0):
        raise ValueError(f"{name} must be finite and positive, got {value!r}")
    return array


@_formula
def kernel_sup_bound(beta_bar: ArrayLike, x: ArrayLike) -> FloatArray:
    """The kernel bound ``|k(x)| <= beta_bar e^{beta_bar x}`` of the proof of Lemma 1.

    Parameters
    ----------
    beta_bar : float or array_like
        ``||beta||_inf``.
    x : float or array_like
        Where to evaluate the bound (broadcast against ``beta_bar``).

    Returns
    -------
    ndarray
        ``beta_bar * exp(beta_bar * x)``.
    """
    bbar = _nonnegative(beta_bar, "beta_bar")
    return bbar * np.exp(bbar * _points(x))


@_formula
def lipschitz_constant(B: ArrayLike) -> FloatArray:
    """Lipschitz constant ``e^{3B}`` of the kernel operator on ``||beta|| <= B`` (Lemma 1)."""
    return np.exp(3.0 * _nonnegative(B, "B"))


@_formula
def lipschitz_constant_proof(B: ArrayLike) -> FloatArray:
    """The constant ``(1 + B e^B) e^B`` that the proof of Lemma 1 reaches before its last step.

    The proof bounds ``|k1(x) - k2(x)|`` by ``(1 + B e^B) e^{B x} ||beta1 - beta2||`` and then
    enlarges ``(1 + B e^B) e^B`` to ``e^{3B}`` (valid because ``1 + B e^B <= e^{2B}``).
    """
    bound = _nonnegative(B, "B")
    return (1.0 + bound * np.exp(bound)) * np.exp(bound)


@_formula
def lipschitz_constant_sharp(B: ArrayLike) -> FloatArray:
    """The best Lipschitz constant ``(1 + B) e^B`` of the kernel operator on ``||beta|| <= B``.

    It is an upper bound (integrate the kernel bound instead of bounding the integral by its
    sup, then apply Gronwall's lemma) and it is attained in the limit by the constant
    coefficients ``beta1 = B``, ``beta2 = B - delta``, whose kernels are ``-b e^{b x}``.
    """
    bound = _nonnegative(B, "B")
    return (1.0 + bound) * np.exp(bound)


def _grid_and_ratio(beta_bar: FloatArray, x: ArrayLike) -> tuple[FloatArray, float, FloatArray]:
    grid, h = check_grid(x)
    if np.any(h * beta_bar >= 2.0):
        raise ValueError(
            f"the trapezoid bounds need h * beta_bar < 2; got h = {h:.4g} and beta_bar up to "
            f"{float(np.max(beta_bar)):.4g}: refine the grid"
        )
    ratio = (1.0 + 0.5 * h * beta_bar) / (1.0 - 0.5 * h * beta_bar)
    return grid, h, ratio


@_formula
def kernel_sup_bound_on_grid(beta_bar: ArrayLike, x: ArrayLike) -> FloatArray:
    """The trapezoid twin of :func:`kernel_sup_bound`, ``beta_bar r^i``.

    Here ``r = (1 + h beta_bar / 2) / (1 - h beta_bar / 2)``. On the grid,
    ``|k_i| <= beta_bar r^i`` holds exactly for the trapezoid kernel of every ``beta`` with
    ``||beta|| <= beta_bar``; equality holds for the constant ``beta = beta_bar``. It exceeds
    ``beta_bar e^{beta_bar x}`` by a relative ``beta_bar^3 h^2 x / 12 + O(h^4)``.

    Parameters
    ----------
    beta_bar : float or array_like, shape (...)
        ``||beta||_inf``, with ``h * beta_bar < 2``.
    x : array_like, shape (n,)
        Uniform grid on [0, 1].

    Returns
    -------
    ndarray, shape (..., n)
    """
    bbar = _nonnegative(beta_bar, "beta_bar")[..., None]
    grid, _, ratio = _grid_and_ratio(bbar, x)
    return bbar * ratio ** np.arange(grid.size)


@_formula
def kernel_difference_bound(B: ArrayLike, x: ArrayLike, *, on_grid: bool = False) -> FloatArray:
    """Pointwise Lipschitz profile: ``|k1(x) - k2(x)| <= (1 + B x) e^{B x} ||beta1 - beta2||``.

    Valid for ``||beta1||, ||beta2|| <= B``; its value at ``x = 1`` is
    :func:`lipschitz_constant_sharp`. With ``on_grid=True`` it returns the exact bound of the
    trapezoid kernels, ``r^i + B i h r^(i-1) / (1 - hB/2)^2`` (``r`` as in
    :func:`kernel_sup_bound_on_grid`): the derivative of ``b r(b)^i`` at ``b = B``.

    Parameters
    ----------
    B : float or array_like, shape (...)
        Bound on both sup norms.
    x : array_like, shape (n,)
        Points in [0, 1]; with ``on_grid=True`` a uniform grid.
    on_grid : bool
        Whether to return the trapezoid twin.

    Returns
    -------
    ndarray, shape (..., n)
    """
    bound = _nonnegative(B, "B")[..., None]
    if not on_grid:
        points = _points(x)
        return (1.0 + bound * points) * np.exp(bound * points)
    grid, h, ratio = _grid_and_ratio(bound, x)
    steps = np.arange(grid.size)
    slope = h / (1.0 - 0.5 * h * bound) ** 2
    return ratio**steps + bound * steps * ratio ** np.maximum(steps - 1, 0) * slope


def trapezoid_factorial_powers(x: ArrayLike, n_terms: int) -> FloatArray:
    """The trapezoid twins ``P_m(x_i)`` of ``x^m / m!``, ``m = 0, ..., n_terms - 1``.

    ``P_0 = 1`` and ``P_m`` is the trapezoid-rule integral of ``P_(m-1)`` from 0 to ``x_i``:
    the successive approximations of ``beta = 1``, ``P_m = -series_terms(1, x, n_terms)[m]``.
    Computed by cumulative sums of positive numbers, so that every value is non-negative and
    accurate to rounding *relative to itself*. ``P_0, P_1, P_2`` equal ``1, x, x^2/2``
    exactly; from ``m = 3`` on, ``P_m`` exceeds ``x^m / m!`` by at most ``h^2 / 12`` (the
    rule overestimates the integral of a convex function).

    Returns
    -------
    ndarray, shape (n_terms, n)
    """
    grid, h = check_grid(x)
    n_terms = whole_number(n_terms, "n_terms")
    check_allocation((n_terms, grid.size), f"{n_terms:,} factorial powers", "ask for fewer terms")
    whole_number(n_terms, "n_terms", maximum=MAX_ITERATIONS)
    powers = np.empty((n_terms, grid.size))
    powers[0] = 1.0
    for m in range(1, n_terms):
        powers[m] = cumulative_trapezoid(powers[m - 1], dx=h, initial=0.0)
    return powers


def _factorial_powers(x: ArrayLike, n_terms: int, on_grid: bool, batch: int = 1) -> FloatArray:
    n_terms = whole_number(n_terms, "n_terms")
    size = check_grid(x)[0].size if on_grid else _points(x).size
    check_allocation((n_terms, batch, size), f"{n_terms:,} bounds", "ask for fewer terms")
    whole_number(n_terms, "n_terms", maximum=MAX_ITERATIONS)
    if on_grid:
        return trapezoid_factorial_powers(x, n_terms)
    points = _points(x)
    powers = np.empty((n_terms, *points.shape))
    powers[0] = 1.0
    for m in range(1, n_terms):
        powers[m] = powers[m - 1] * points / m
    return powers


@_formula
def series_terms_bound(
    beta_bar: ArrayLike, x: ArrayLike, n_terms: int, *, on_grid: bool = False
) -> FloatArray:
    """The bounds ``|dk^m(x)| <= beta_bar^(m+1) x^m / m!`` of the successive approximations.

    Parameters
    ----------
    beta_bar : float or array_like, shape (...)
        ``||beta||_inf`` (one per function of a batch).
    x : array_like, shape (n,)
        Points in [0, 1]; with ``on_grid=True`` a uniform grid.
    n_terms : int
        Number of terms ``m = 0, ..., n_terms - 1``.
    on_grid : bool
        Replace ``x^m / m!`` by its trapezoid twin :func:`trapezoid_factorial_powers`; the
        bound then holds exactly for :func:`~nobackstep_tutorial.transport.kernels.series_terms`.

    Returns
    -------
    ndarray, shape (n_terms, ..., n)
        Laid out like ``series_terms`` of a batch of that shape.
    """
    bbar = _nonnegative(beta_bar, "beta_bar")[..., None]
    powers = _factorial_powers(x, n_terms, on_grid, bbar.size)
    exponents = np.arange(1.0, powers.shape[0] + 1.0).reshape((-1,) + (1,) * bbar.ndim)
    return bbar**exponents * powers.reshape(powers.shape[:1] + (1,) * (bbar.ndim - 1) + (-1,))


@_formula
def difference_terms_bound(
    beta_bar1: ArrayLike,
    beta_bar2: ArrayLike,
    delta_bar: ArrayLike,
    x: ArrayLike,
    n_terms: int,
    *,
    on_grid: bool = False,
    sharp: bool = False,
) -> FloatArray:
    """Bounds on the terms ``dk^m`` of the iteration for ``k1 - k2``.

    The terms are ``dk^0 = -delta_beta + delta_beta * k2``, ``dk^(m+1) = beta1 * dk^m``
    (:func:`nobackstep_tutorial.transport.lipschitz.difference_terms`). The proof of Lemma 1 bounds
    them by ``mu_2 delta_bar beta_bar1^m x^m / m!`` with ``mu_2 = 1 + beta_bar2
    e^{beta_bar2}``. Integrating the kernel bound instead (``sharp=True``) gives
    ``|dk^0(x)| <= delta_bar e^{beta_bar2 x}`` and then
    ``|dk^m(x)| <= delta_bar beta_bar1^m x^m / m! 1F1(1; m + 1; beta_bar2 x)``, where
    ``1F1(1; m + 1; z) = sum_l m! z^l / (l + m)!`` (``= e^z`` for ``m = 0``).

    With ``on_grid=True`` each bound is replaced by its trapezoid twin, which holds exactly for
    the grid iteration: ``x^m / m!`` by :func:`trapezoid_factorial_powers` and
    ``beta_bar2 e^{beta_bar2}`` by the last value of :func:`kernel_sup_bound_on_grid` (proof's
    bound), or ``g_0 = delta_bar r_2^i``, ``g_m = beta_bar1 * (trapezoid integral of
    g_(m-1))`` (sharp bound).

    Parameters
    ----------
    beta_bar1, beta_bar2 : float or array_like, shape (...)
        ``||beta1||_inf`` and ``||beta2||_inf`` (broadcast together).
    delta_bar : float or array_like, shape (...)
        ``||beta1 - beta2||_inf``.
    x : array_like, shape (n,)
        Points in [0, 1]; with ``on_grid=True`` a uniform grid.
    n_terms : int
        Number of terms.
    on_grid : bool
        Return the trapezoid twin.
    sharp : bool
        Return the sharpened bound instead of the proof's.

    Returns
    -------
    ndarray, shape (n_terms, ..., n)
    """
    bbar1, bbar2, delta = np.broadcast_arrays(
        _nonnegative(beta_bar1, "beta_bar1"),
        _nonnegative(beta_bar2, "beta_bar2"),
        _nonnegative(delta_bar, "delta_bar"),
    )
    bbar1, bbar2, delta = bbar1[..., None], bbar2[..., None], delta[..., None]
    powers = _factorial_powers(x, n_terms, on_grid, bbar1.size)
    m = np.arange(powers.shape[0]).reshape((-1,) + (1,) * bbar1.ndim)
    powers = powers.reshape(powers.shape[:1] + (1,) * (bbar1.ndim - 1) + (-1,))
    if not sharp:
        if on_grid:
            k2_bound = kernel_sup_bound_on_grid(bbar2[..., 0], x)[..., -1:]
        else:
            k2_bound = kernel_sup_bound(bbar2, 1.0)
        return (1.0 + k2_bound) * delta * bbar1**m * powers
    if not on_grid:
        points = _points(x)
        return delta * bbar1**m * powers * hyp1f1(1.0, m + 1.0, bbar2 * points)
    grid, h, ratio = _grid_and_ratio(bbar2, x)
    first = delta * ratio ** np.arange(grid.size)
    terms = np.empty((powers.shape[0], *first.shape))
    terms[0] = first
    for order in range(1, terms.shape[0]):
        terms[order] = bbar1 * cumulative_trapezoid(terms[order - 1], dx=h, initial=0.0)
    return terms


@_formula
def series_remainder_bound(beta_bar: ArrayLike, n_terms: ArrayLike) -> FloatArray:
    """Bound on ``sup_x |k(x) - sum_{m < M} dk^m(x)|``: ``beta_bar sum_{m >= M} beta_bar^m / m!``.

    Computed without cancellation as ``beta_bar e^{beta_bar} P(M, beta_bar)``, with ``P`` the
    regularized lower incomplete gamma function (``M = n_terms >= 1``).
    """
    bbar = _nonnegative(beta_bar, "beta_bar")
    terms = as_real_array(n_terms, "n_terms")
    if np.any(terms < 1) or np.any(terms != np.round(terms)):
        raise ValueError(f"n_terms must be positive integers, got {n_terms!r}")
    return bbar * np.exp(bbar) * gammainc(terms, bbar)


def series_terms_needed(beta_bar: ArrayLike, rel_tol: float) -> np.ndarray:
    """How many successive approximations guarantee a relative accuracy ``rel_tol``.

    The smallest ``M >= 1`` with ``series_remainder_bound(beta_bar, M) <= rel_tol *
    beta_bar e^{beta_bar}``, i.e. ``P(M, beta_bar) <= rel_tol``: then
    ``sup |k - sum_{m<M} dk^m| <= rel_tol * beta_bar e^{beta_bar}`` for every ``beta`` with
    ``||beta|| <= beta_bar``, whose kernel is itself bounded by ``beta_bar e^{beta_bar}``.

    Returns
    -------
    ndarray of int, shape of ``beta_bar``
    """
    bbar = _nonnegative(beta_bar, "beta_bar")
    rel_tol = real_number(rel_tol, "rel_tol", positive=True)
    if not rel_tol < 1:
        raise ValueError(f"rel_tol must lie in (0, 1), got {rel_tol!r}")
    # Chernoff: P(M, b) <= e^{-b} (e b / M)^M <= e^{-M} once M >= e^2 b, so this M is enough;
    # P(M, b) falls as M grows, so bisection finds the smallest M with P(M, b) <= rel_tol.
    with np.errstate(all="ignore"):
        return _terms_needed(bbar, rel_tol)


def _terms_needed(bbar: FloatArray, rel_tol: float) -> np.ndarray:
    low = np.zeros(bbar.shape)  # P(low, b) > rel_tol (P(0, b) = 1)
    high = np.ceil(np.e**2 * bbar - np.log(rel_tol)) + 2.0
    while np.any(high - low > np.maximum(1.0, 1e-15 * high)):  # counts beyond 2^53 round
        middle = np.floor((low + high) / 2)
        enough = gammainc(np.maximum(middle, 1.0), bbar) <= rel_tol
        high, low = np.where(enough, middle, high), np.where(enough, low, middle)
    needed = np.maximum(high, 1).astype(int)
    return needed[()] if needed.ndim == 0 else needed


@_formula
def epsilon_star(B: ArrayLike, c: ArrayLike = 2.0) -> FloatArray:
    """Kernel accuracy that guarantees stability, ``c e^{-c/2} / (1 + B)`` (Lemma 2).

    It is largest at ``c = 2``, where it equals ``2 / (e (1 + B))``.
    """
    weight = _positive(c, "c")
    return weight * np.exp(-weight / 2) / (1.0 + _nonnegative(B, "B"))


@_formula
def decay_rate(eps: ArrayLike, B: ArrayLike, c: ArrayLike = 2.0) -> FloatArray:
    """Decay rate ``c* = c - e^c / c * eps^2 (1 + B)^2`` of ``V`` (Lemma 2).

    Positive exactly when ``eps < epsilon_star(B, c)``; the state norm then decays like
    ``e^{-c* t / 2}`` (the paper's Theorem 2).
    """
    weight = _positive(c, "c")
    error = _nonnegative(eps, "eps")
    return weight - np.exp(weight) / weight * error**2 * (1.0 + _nonnegative(B, "B")) ** 2


@_formula
def overshoot(eps: ArrayLike, beta_bar: ArrayLike, c: ArrayLike = 2.0) -> FloatArray:
    """Overshoot coefficient ``M`` of the paper's Theorem 2, ``||u(t)|| <= M e^{-c* t/2} ||u(0)||``.

    ``M = (1 + (bbar + (1 + bbar) eps) e^{(1 + bbar) eps}) (1 + bbar e^{bbar}) e^{c/2}``:
    the first factor bounds the inverse approximate kernel (Lemma 3), the second the kernel.
    """
    weight = _positive(c, "c")
    error = _nonnegative(eps, "eps")
    bbar = _nonnegative(beta_bar, "beta_bar")
    delta_bar = (1.0 + bbar) * error
    inverse = (bbar + delta_bar) * np.exp(delta_bar)
    return (1.0 + inverse) * (1.0 + bbar * np.exp(bbar)) * np.exp(weight / 2)


@_formula
def feedback_epsilon_star(B_beta: ArrayLike, B_u: ArrayLike, c: ArrayLike) -> FloatArray:
    """Feedback-law accuracy of the paper's Theorem 3: ``sqrt(c) B_u / (e^{c/2} (1 + B_beta))``."""
    weight = _positive(c, "c")
    return (
        np.sqrt(weight)
        * _nonnegative(B_u, "B_u")
        / (np.exp(weight / 2) * (1.0 + _nonnegative(B_beta, "B_beta")))
    )


@_formula
def attraction_radius(
    eps: ArrayLike,
    B_beta: ArrayLike,
    B_u: ArrayLike,
    c: ArrayLike,
) -> FloatArray:
    """Radius ``B_u^0`` of the initial conditions covered by the paper's Theorem 3.

    ``B_u^0 = (B_u / (e^{c/2} (1 + B_beta)) - eps / sqrt(c)) / (1 + B_beta e^{B_beta})``;
    positive exactly when ``eps < feedback_epsilon_star(B_beta, B_u, c)``.
    """
    weight = _positive(c, "c")
    b_beta = _nonnegative(B_beta, "B_beta")
    margin = _nonnegative(B_u, "B_u") / (np.exp(weight / 2) * (1.0 + b_beta))
    margin = margin - _nonnegative(eps, "eps") / np.sqrt(weight)
    return margin / (1.0 + b_beta * np.exp(b_beta))


@_formula
def residual_bound(eps: ArrayLike, B_beta: ArrayLike, c: ArrayLike) -> FloatArray:
    """Ultimate bound ``limsup ||u(t)|| <= (1 + B_beta) e^{c/2} eps / sqrt(c)`` (Theorem 3)."""
    weight = _positive(c, "c")
    gain = (1.0 + _nonnegative(B_beta, "B_beta")) * np.exp(weight / 2) / np.sqrt(weight)
    return gain * _nonnegative(eps, "eps")


@_formula
def feedback_lipschitz_constant(B_beta: ArrayLike, B_u: ArrayLike) -> FloatArray:
    """Lipschitz constant ``B_beta e^{B_beta} + B_u e^{3 B_beta}`` of ``(beta, u) -> U`` (Lemma 4).

    It bounds ``|U(beta1, u1) - U(beta2, u2)|`` by this constant times
    ``max(||beta1 - beta2||_inf, ||u1 - u2||_inf)`` for ``||beta_i||_inf <= B_beta`` and
    ``||u_i||_inf <= B_u``: the first term is the kernel bound (the sensitivity to ``u``), the
    second the state bound times the kernel operator's Lipschitz constant (Lemma 1).
    """
    b_beta = _nonnegative(B_beta, "B_beta")
    return b_beta * np.exp(b_beta) + _nonnegative(B_u, "B_u") * np.exp(3.0 * b_beta)


@_formula
def inverse_kernel_bound(beta_bar: ArrayLike, eps: ArrayLike, x: ArrayLike) -> FloatArray:
    """Lemma 3: ``|l_hat(x)| <= (bbar + dbar) e^{dbar x}`` with ``dbar = (1 + bbar) eps``."""
    bbar = _nonnegative(beta_bar, "beta_bar")
    delta_bar = (1.0 + bbar) * _nonnegative(eps, "eps")
    return (bbar + delta_bar) * np.exp(delta_bar * _points(x))


@_formula
def sharp_epsilon(B: ArrayLike) -> FloatArray:
    """``2 / (2 + B)``: the exact sup-norm kernel accuracy that guarantees stability.

    Every ``k_hat`` with ``||k - k_hat||_inf < 2 / (2 + B)`` stabilizes every plant with
    ``||beta||_inf <= B``: then ``||delta||_L1 <= eps (1 + B / 2) < 1`` and the small-gain
    test of :mod:`nobackstep_tutorial.transport.stability` passes. No larger bound holds: for
    ``beta = -B`` and ``k_hat = k + eps`` the residual is ``delta = eps (1 + B x) >= 0`` and
    the closed loop has a root at ``lambda = 0`` for ``eps = 2 / (2 + B)``. It exceeds
    :func:`epsilon_star` by the factor ``e (1 + B) / (2 + B)``, between ``e / 2`` and ``e``.
    """
    return 2.0 / (2.0 + _nonnegative(B, "B"))
