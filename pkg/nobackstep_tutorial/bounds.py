"""The constants and bounds of the paper's lemmas and theorems.

Every function here is a formula of the paper, evaluated elementwise on NumPy arrays (or
scalars), so that a chapter can plot a bound against ``B`` and assert it against a measured
quantity. The names follow the paper: ``B`` (or ``B_beta``) bounds ``||beta||_inf``,
``beta_bar`` is the sup norm of one particular ``beta``, ``eps`` the sup-norm error of an
approximate kernel (or feedback law), ``c > 0`` the weight of the Lyapunov functional
``V = integral_0^1 e^{c x} w^2 dx``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .grids import FloatArray, check_grid, check_values
from .kernels import series_terms
from .spectrum import growth_rate_of_residual
from .stability import kernel_residual

__all__ = [
    "attraction_radius",
    "closed_loop_growth_rate",
    "decay_rate",
    "epsilon_star",
    "feedback_epsilon_star",
    "inverse_kernel_bound",
    "kernel_sup_bound",
    "lipschitz_constant",
    "overshoot",
    "residual_bound",
    "series_terms",
    "sharp_epsilon",
]


def _nonnegative(value: ArrayLike, name: str) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(f"{name} must be finite and non-negative, got {value!r}")
    return array


def _positive(value: ArrayLike, name: str) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(array)) or np.any(array <= 0):
        raise ValueError(f"{name} must be finite and positive, got {value!r}")
    return array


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
    return bbar * np.exp(bbar * np.asarray(x, dtype=np.float64))


def lipschitz_constant(B: ArrayLike) -> FloatArray:
    """Lipschitz constant ``e^{3B}`` of the kernel operator on ``||beta|| <= B`` (Lemma 1)."""
    return np.exp(3.0 * _nonnegative(B, "B"))


def epsilon_star(B: ArrayLike, c: ArrayLike = 2.0) -> FloatArray:
    """Kernel accuracy that guarantees stability, ``c e^{-c/2} / (1 + B)`` (Lemma 2).

    It is largest at ``c = 2``, where it equals ``2 / (e (1 + B))``.
    """
    weight = _positive(c, "c")
    return weight * np.exp(-weight / 2) / (1.0 + _nonnegative(B, "B"))


def decay_rate(eps: ArrayLike, B: ArrayLike, c: ArrayLike = 2.0) -> FloatArray:
    """Decay rate ``c* = c - e^c / c * eps^2 (1 + B)^2`` of ``V`` (Lemma 2).

    Positive exactly when ``eps < epsilon_star(B, c)``; the state norm then decays like
    ``e^{-c* t / 2}`` (Theorem 1).
    """
    weight = _positive(c, "c")
    error = _nonnegative(eps, "eps")
    return weight - np.exp(weight) / weight * error**2 * (1.0 + _nonnegative(B, "B")) ** 2


def overshoot(eps: ArrayLike, beta_bar: ArrayLike, c: ArrayLike = 2.0) -> FloatArray:
    """Overshoot coefficient ``M`` of Theorem 1, ``||u(t)|| <= M e^{-c* t/2} ||u(0)||``.

    ``M = (1 + (bbar + (1 + bbar) eps) e^{(1 + bbar) eps}) (1 + bbar e^{bbar}) e^{c/2}``:
    the first factor bounds the inverse approximate kernel (Lemma 3), the second the kernel.
    """
    weight = _positive(c, "c")
    error = _nonnegative(eps, "eps")
    bbar = _nonnegative(beta_bar, "beta_bar")
    delta_bar = (1.0 + bbar) * error
    inverse = (bbar + delta_bar) * np.exp(delta_bar)
    return (1.0 + inverse) * (1.0 + bbar * np.exp(bbar)) * np.exp(weight / 2)


def feedback_epsilon_star(B_beta: ArrayLike, B_u: ArrayLike, c: ArrayLike) -> FloatArray:
    """Feedback-law accuracy needed in Theorem 2: ``sqrt(c) B_u / (e^{c/2} (1 + B_beta))``."""
    weight = _positive(c, "c")
    return (
        np.sqrt(weight)
        * _nonnegative(B_u, "B_u")
        / (np.exp(weight / 2) * (1.0 + _nonnegative(B_beta, "B_beta")))
    )


def attraction_radius(
    eps: ArrayLike,
    B_beta: ArrayLike,
    B_u: ArrayLike,
    c: ArrayLike,
) -> FloatArray:
    """Radius ``B_u^0`` of the initial conditions covered by Theorem 2.

    ``B_u^0 = (B_u / (e^{c/2} (1 + B_beta)) - eps / sqrt(c)) / (1 + B_beta e^{B_beta})``;
    positive exactly when ``eps < feedback_epsilon_star(B_beta, B_u, c)``.
    """
    weight = _positive(c, "c")
    b_beta = _nonnegative(B_beta, "B_beta")
    margin = _nonnegative(B_u, "B_u") / (np.exp(weight / 2) * (1.0 + b_beta))
    margin = margin - _nonnegative(eps, "eps") / np.sqrt(weight)
    return margin / (1.0 + b_beta * np.exp(b_beta))


def residual_bound(eps: ArrayLike, B_beta: ArrayLike, c: ArrayLike) -> FloatArray:
    """Ultimate bound ``limsup ||u(t)|| <= (1 + B_beta) e^{c/2} eps / sqrt(c)`` of Theorem 2."""
    weight = _positive(c, "c")
    gain = (1.0 + _nonnegative(B_beta, "B_beta")) * np.exp(weight / 2) / np.sqrt(weight)
    return gain * _nonnegative(eps, "eps")


def inverse_kernel_bound(beta_bar: ArrayLike, eps: ArrayLike, x: ArrayLike) -> FloatArray:
    """Lemma 3: ``|l_hat(x)| <= (bbar + dbar) e^{dbar x}`` with ``dbar = (1 + bbar) eps``."""
    bbar = _nonnegative(beta_bar, "beta_bar")
    delta_bar = (1.0 + bbar) * _nonnegative(eps, "eps")
    return (bbar + delta_bar) * np.exp(delta_bar * np.asarray(x, dtype=np.float64))


def sharp_epsilon(B: ArrayLike) -> FloatArray:
    """``2 / (2 + B)``: the exact sup-norm kernel accuracy that guarantees stability.

    Every ``k_hat`` with ``||k - k_hat||_inf < 2 / (2 + B)`` stabilizes every plant with
    ``||beta||_inf <= B``: then ``||delta||_L1 <= eps (1 + B / 2) < 1`` and the small-gain
    test of :mod:`nobackstep_tutorial.stability` passes. No larger bound holds: for
    ``beta = -B`` and ``k_hat = k + eps`` the residual is ``delta = eps (1 + B x) >= 0`` and
    the closed loop has a root at ``lambda = 0`` for ``eps = 2 / (2 + B)``. It exceeds
    :func:`epsilon_star` by the factor ``e (1 + B) / (2 + B)``, between ``e / 2`` and ``e``.
    """
    return 2.0 / (2.0 + _nonnegative(B, "B"))


def closed_loop_growth_rate(
    beta: ArrayLike,
    kernel_hat: ArrayLike,
    x: ArrayLike,
    *,
    zero_tolerance: float | None = None,
    **options,
) -> float:
    """Exact exponential growth rate of the plant under the feedback ``U = (k_hat * u)(1)``.

    The largest real part of a root of ``1 = integral_0^1 delta(s) e^{-lambda s} ds``, with
    ``delta`` the kernel-equation residual (:func:`~nobackstep_tutorial.stability.
    kernel_residual`); negative means exponentially stable with that rate. The roots are
    found and certified as described in :mod:`nobackstep_tutorial.spectrum`.

    Parameters
    ----------
    beta : array_like, shape (n,)
        Recirculation coefficient.
    kernel_hat : array_like, shape (n,)
        The feedback kernel.
    x : array_like, shape (n,)
        Uniform grid.
    zero_tolerance : float, optional
        A residual with ``max |delta|`` at or below it counts as zero; default
        ``1e-10 (1 + max |beta|) (1 + max |k_hat|)``, above the rounding error of the
        residual. Pass 0 to analyse even a rounding-level residual.
    **options
        Passed to :func:`~nobackstep_tutorial.spectrum.closed_loop_spectrum`.

    Returns
    -------
    float
        The spectral abscissa; ``-inf`` when ``delta`` is zero (the exact kernel of the
        discrete equation: the loop then reaches zero in finite time, ``t = 1``). A kernel
        exact only to ``O(h^2)`` gives a large negative finite rate instead.

    Raises
    ------
    ValueError
        For a bad grid or mismatched, non-finite or batched inputs.
    """
    grid, _ = check_grid(x)
    b = check_values(beta, grid, "beta")
    k_hat = check_values(kernel_hat, grid, "kernel_hat")
    if b.ndim != 1 or k_hat.ndim != 1:
        raise ValueError("closed_loop_growth_rate takes one beta and one kernel of shape (n,)")
    delta = kernel_residual(b, k_hat, grid)
    if zero_tolerance is None:
        zero_tolerance = 1e-10 * (1 + np.max(np.abs(b))) * (1 + np.max(np.abs(k_hat)))
    if np.max(np.abs(delta)) <= zero_tolerance:
        return -np.inf
    return growth_rate_of_residual(delta, **options)
