"""Uniform grids on [0, 1]: validation, quadrature weights and discrete convolution.

Every solver of the package works on ``x = np.linspace(0, 1, n)``. The helpers here check
that promise once, in one place, and provide the discrete operations that the kernel
equations are made of: the trapezoid rule (and Simpson's rule for comparison) and the
trapezoid-rule convolution ``(a * b)(x) = integral_0^x a(x - y) b(y) dy``.
"""

from __future__ import annotations

import functools
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from .validation import FloatArray, as_real_array, check_allocation, real_number, whole_number

QuadratureRule = Literal["trapezoid", "simpson"]


def check_grid(x: ArrayLike, *, min_points: int = 3) -> tuple[FloatArray, float]:
    """Validate a uniform grid on [0, 1] and return it with its spacing.

    Parameters
    ----------
    x : array_like, shape (n,)
        Grid points; must be ``np.linspace(0, 1, n)`` up to rounding.
    min_points : int
        Smallest admissible ``n``.

    Returns
    -------
    x : ndarray, shape (n,)
        The grid as float64.
    h : float
        The spacing ``1 / (n - 1)``.

    Raises
    ------
    ValueError
        If ``x`` is not one-dimensional, too short, not finite, or not uniform on [0, 1].
    """
    grid = as_real_array(x, "grid x")
    if grid.ndim != 1:
        raise ValueError(f"grid x must be one-dimensional, got shape {grid.shape}")
    if grid.size < min_points:
        raise ValueError(f"grid x needs at least {min_points} points, got {grid.size}")
    if not np.all(np.isfinite(grid)):
        raise ValueError("grid x contains non-finite values")
    h = 1.0 / (grid.size - 1)
    expected = np.linspace(0.0, 1.0, grid.size)
    deviation = float(np.max(np.abs(grid - expected)))
    if deviation > 1e-9 * max(1.0, h):
        raise ValueError(
            "grid x must be uniform on [0, 1] (np.linspace(0, 1, n)); "
            f"it deviates from that by up to {deviation:.3g}"
        )
    return expected, h


def check_values(values: ArrayLike, x: FloatArray, name: str) -> FloatArray:
    """Validate samples of a function on the grid ``x``.

    Parameters
    ----------
    values : array_like, shape (..., n)
        Function values; the last axis runs over the grid.
    x : ndarray, shape (n,)
        A grid already checked by :func:`check_grid`.
    name : str
        The argument's name, used in error messages.

    Returns
    -------
    ndarray, shape (..., n)
        The values as float64.

    Raises
    ------
    ValueError
        If the values are complex or not numbers, the last axis does not match ``x``, or a
        value is not finite.
    """
    array = as_real_array(values, name)
    if array.ndim == 0 or array.shape[-1] != x.size:
        raise ValueError(
            f"{name} must have the grid's length {x.size} on its last axis, got shape {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    return array


def check_broadcast(**arrays: FloatArray) -> tuple[int, ...]:
    """The common leading shape of arrays given by name; ``ValueError`` naming them if none.

    Functions of the package broadcast the leading (batch) axes of their array arguments; the
    last axis (or two) is the grid's. Called with the arrays' leading shapes' owners, for
    example ``check_broadcast(beta=b, u=state)``.

    Raises
    ------
    ValueError
        If the leading shapes do not broadcast.
    """
    try:
        return np.broadcast_shapes(*(a.shape for a in arrays.values()))
    except ValueError as error:
        shapes = ", ".join(f"{name} {a.shape}" for name, a in arrays.items())
        raise ValueError(
            f"the shapes of {shapes} do not broadcast: their leading (batch) axes must be equal "
            "or 1"
        ) from error


def trapezoid_weights(n: int, h: float) -> FloatArray:
    """Weights ``w`` with ``sum(w * f) ~ integral_0^1 f`` by the trapezoid rule.

    Parameters
    ----------
    n : int
        Number of grid points.
    h : float
        Grid spacing.

    Returns
    -------
    ndarray, shape (n,)
        ``h`` inside, ``h / 2`` at both ends.

    Raises
    ------
    ValueError
        For fewer than two points or a spacing that is not positive and finite.
    """
    n = whole_number(n, "n", minimum=2)
    h = real_number(h, "h", positive=True)
    check_allocation((n,), "trapezoid weights", "use fewer points")
    weights = np.full(n, h)
    weights[[0, -1]] = h / 2
    return weights


def quadrature_weights(x: ArrayLike, rule: QuadratureRule = "trapezoid") -> FloatArray:
    """Weights ``q`` with ``sum(q * f) ~ integral_0^1 f`` on the grid ``x``.

    The feedback ``(k * u)(1)`` is ``sum_j q_j k_{n-1-j} u_j`` with these weights.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    rule : {"trapezoid", "simpson"}
        ``"trapezoid"`` (second order; the rule of
        :func:`~nobackstep_tutorial.transport.simulate.simulate`'s
        exact feedback, and the one the closed loop needs, see Chapter 5) or ``"simpson"``
        (fourth order, ``h/3 * (1, 4, 2, ..., 4, 1)``; needs an odd number of points).

    Returns
    -------
    ndarray, shape (n,)
        Positive weights.

    Raises
    ------
    ValueError
        For a bad grid, an unknown rule, or Simpson's rule on an even number of points.
    """
    grid, h = check_grid(x)
    if rule == "trapezoid":
        return trapezoid_weights(grid.size, h)
    if rule != "simpson":
        raise ValueError(f"unknown rule {rule!r}; choose 'trapezoid' or 'simpson'")
    if grid.size % 2 == 0:
        raise ValueError(
            f"Simpson's rule needs an odd number of grid points (an even number of "
            f"intervals), got {grid.size}"
        )
    weights = np.full(grid.size, 2.0 * h / 3.0)
    weights[1::2] = 4.0 * h / 3.0
    weights[[0, -1]] = h / 3.0
    return weights


def integrate(values: FloatArray, h: float) -> FloatArray:
    """Trapezoid rule over the last axis of ``values``.

    Parameters
    ----------
    values : ndarray, shape (..., n)
        Function values on a uniform grid.
    h : float
        Grid spacing.

    Returns
    -------
    ndarray, shape (...)
        The integrals over [0, 1].
    """
    return values @ trapezoid_weights(values.shape[-1], h)


def causal_product(a: FloatArray, b: FloatArray) -> FloatArray:
    """Truncated discrete convolution ``c_i = sum_{j <= i} a_{i-j} b_j`` over the last axis.

    This is the product of the power series ``sum a_i z^i`` and ``sum b_i z^i`` modulo
    ``z^n``, computed with real FFTs so that it costs O(n log n) per row and broadcasts
    over leading axes.

    Parameters
    ----------
    a, b : ndarray, shape (..., n)
        Coefficient sequences (broadcastable leading shapes).

    Returns
    -------
    ndarray, shape (..., n)
        The first ``n`` coefficients of the product.
    """
    n = a.shape[-1]
    size = 1 << (2 * n - 1).bit_length()
    product = np.fft.irfft(np.fft.rfft(a, size) * np.fft.rfft(b, size), size)
    return product[..., :n]


def convolve(a: FloatArray, b: FloatArray, h: float) -> FloatArray:
    """Trapezoid-rule convolution ``(a * b)(x_i) = integral_0^{x_i} a(x_i - y) b(y) dy``.

    Parameters
    ----------
    a, b : ndarray, shape (..., n)
        Samples on a uniform grid of spacing ``h`` (broadcastable leading shapes).
    h : float
        Grid spacing.

    Returns
    -------
    ndarray, shape (..., n)
        The convolution at every grid point (zero at ``x = 0``), second-order accurate
        for smooth ``a`` and ``b``.

    Notes
    -----
    The trapezoid rule on ``[0, x_i]`` weighs the two end points ``j = 0`` and ``j = i`` by
    one half, so the result is the full discrete convolution minus half of the two end terms:
    ``h * (sum_{j<=i} a_{i-j} b_j - (a_i b_0 + a_0 b_i) / 2)``.
    """
    full = causal_product(a, b)
    ends = 0.5 * (a * b[..., :1] + a[..., :1] * b)
    return h * (full - ends)


#: Largest grid for which :func:`spline_values` keeps its matrices.
SPLINE_MATRIX_POINTS = 1001


@functools.lru_cache(maxsize=16)
def _spline_matrix(m: int, n: int, nu: int) -> FloatArray:
    values = CubicSpline(np.linspace(0.0, 1.0, m), np.eye(m), axis=0)(np.linspace(0.0, 1.0, n), nu)
    values.flags.writeable = False
    return values


def spline_values(values: FloatArray, n: int, nu: int = 0) -> FloatArray:
    """The not-a-knot cubic spline through ``values (..., m)`` on ``linspace(0, 1, m)``, or
    its derivative of order ``nu``, at ``linspace(0, 1, n)``: shape ``(..., n)``.

    The spline is linear in the values: for grids of at most :data:`SPLINE_MATRIX_POINTS`
    points it is applied as a kept ``(n, m)`` matrix (one product, not a spline built per
    call), the same numbers as SciPy's ``CubicSpline`` up to rounding.
    """
    m = values.shape[-1]
    if m <= SPLINE_MATRIX_POINTS and n <= SPLINE_MATRIX_POINTS:
        return values @ _spline_matrix(m, n, nu).T
    spline = CubicSpline(np.linspace(0.0, 1.0, m), values, axis=-1)
    return spline(np.linspace(0.0, 1.0, n), nu)
