"""Random smooth functions on the triangle ``0 <= y <= x <= 1`` with guaranteed sup bounds.

The building blocks of :mod:`nobackstep_tutorial.pide.ball`. Every function of two variables
here is a finite sum of products ``f(x, y) = sum_r a_r(x) b_r(y)`` (:class:`Separable`), so it
costs a few matrix products on any grid. Its sup norm over the triangle ``T`` is bounded from
above on a reference grid of 513 points per axis (spacing ``H``) plus the worst case between
the points: linear interpolation on the grid's right triangles is off by at most
``H^2 / 4 (|f_xx| + |f_xy| + |f_yy|)`` (the squared radius of their circumcircle is
``H^2 / 2``, and ``|f_xx| + |f_xy| + |f_yy|`` bounds the Hessian's spectral norm), with the
second derivatives bounded analytically from the coefficients. Scaling by that bound makes
the nominal sup norm an upper bound on every grid. One-dimensional series are bounded the same
way, ``h^2 / 8 |g''|`` on 4097 points.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..grids import FloatArray

#: The mix of sizes, as fractions of the bound. A share is exactly zero, a share tiny
#: (log-uniform in ``[1e-4, 1e-1]``), a share large (uniform in ``[0.75, 1]``), the rest
#: uniform in ``[0, 1]``.
AMPLITUDE_MIX: dict[str, float] = {"zero": 0.02, "tiny": 0.08, "large": 0.4}
REFERENCE_1D = np.linspace(0.0, 1.0, 4097)
REFERENCE_2D = np.linspace(0.0, 1.0, 513)
REFERENCE_CHUNK = 8
TRIG_MODES = 24  # cos(p pi x), p < 24, and sin(p pi x), 0 < p < 24
LENGTH_SCALES: tuple[float, float] = (0.05, 1.5)
DEGREE = 12  # Chebyshev T_j(2x - 1), j <= 12


# ------------------------------------------------------------------- random draws


def size_fractions(rng: np.random.Generator, count: int) -> FloatArray:
    """Sizes as fractions of a bound, drawn from :data:`AMPLITUDE_MIX`."""
    kind = rng.uniform(size=count)
    uniform = rng.uniform(size=count)
    tiny = 10.0 ** rng.uniform(-4.0, -1.0, size=count)
    large = rng.uniform(0.75, 1.0, size=count)
    zero_end = AMPLITUDE_MIX["zero"]
    tiny_end = zero_end + AMPLITUDE_MIX["tiny"]
    fraction = np.where(kind < tiny_end + AMPLITUDE_MIX["large"], large, uniform)
    fraction = np.where(kind < tiny_end, tiny, fraction)
    return np.where(kind < zero_end, 0.0, fraction)


def random_signs(rng: np.random.Generator, count: int) -> FloatArray:
    """``+1`` or ``-1``, equally likely."""
    return np.where(rng.uniform(size=count) < 0.5, -1.0, 1.0)


FREQUENCIES = np.pi * np.concatenate([np.arange(TRIG_MODES), np.arange(1, TRIG_MODES)])
TRIG = FREQUENCIES.size
DEGREES = np.arange(DEGREE + 1)
#: Bounds on ``|phi|``, ``|phi'|``, ``|phi''|`` over ``[0, 1]`` of every series basis function.
#: The cosines and sines come first, then ``T_j(2x - 1)`` (by Markov's inequality,
#: ``|T_j'| <= j^2`` and ``|T_j''| <= j^2 (j^2 - 1) / 3`` on ``[-1, 1]``).
BASIS_BOUNDS = np.array(
    [
        np.ones(TRIG + DEGREES.size),
        np.concatenate([FREQUENCIES, 2.0 * DEGREES**2]),
        np.concatenate([FREQUENCIES**2, 4.0 * DEGREES**2 * (DEGREES**2 - 1) / 3]),
    ]
)


def series_basis(grid: FloatArray) -> FloatArray:
    """The series basis on a grid: cosines, sines, Chebyshev polynomials (functions, n)."""
    cosines = np.cos(FREQUENCIES[:TRIG_MODES, None] * grid)
    sines = np.sin(FREQUENCIES[TRIG_MODES:, None] * grid)
    chebyshev = np.polynomial.chebyshev.chebvander(2.0 * grid - 1.0, DEGREE).T
    return np.vstack([cosines, sines, chebyshev])


def se_spectrum(rng: np.random.Generator, count: int) -> FloatArray:
    """Square root of a squared-exponential spectrum, length log-uniform in ``[0.05, 1.5]``."""
    length = np.exp(rng.uniform(*np.log(LENGTH_SCALES), size=count))
    return np.exp(-((FREQUENCIES[None, :] * length[:, None]) ** 2) / 4)


def random_series(rng: np.random.Generator, count: int) -> FloatArray:
    """Coefficients (count, basis) of random 1-D functions, half trigonometric, half polynomial.

    Trigonometric: a Gaussian-process-like series, ``N(0, 1)`` coefficients times the
    square root of a squared-exponential spectrum. Polynomial: ``sum_{j <= d} c_j T_j(2x-1)``
    with ``d`` uniform in 1..12 and ``c_j ~ N(0, (1 + j)^-2r)``, ``r ~ U(0.5, 2.5)``.
    """
    trig = rng.uniform(size=count) < 0.5
    coefficients = np.zeros((count, TRIG + DEGREES.size))
    coefficients[:, :TRIG] = rng.standard_normal((count, TRIG)) * se_spectrum(rng, count)
    degree = rng.integers(1, DEGREE + 1, size=count)
    decay = rng.uniform(0.5, 2.5, size=count)
    polynomial = rng.standard_normal((count, DEGREES.size)) * (1.0 + DEGREES) ** -decay[:, None]
    coefficients[:, TRIG:] = np.where(DEGREES[None, :] <= degree[:, None], polynomial, 0.0)
    coefficients[trig, TRIG:] = 0.0
    coefficients[~trig, :TRIG] = 0.0
    return coefficients


def normalized(coefficients: FloatArray) -> FloatArray:
    """Rows scaled so that the bound ``sum |c_j|`` on the sup norm is one (zero rows kept)."""
    total = np.abs(coefficients).sum(axis=-1, keepdims=True)
    return np.divide(coefficients, total, out=np.zeros_like(coefficients), where=total > 0)


# ---------------------------------------------------------- separable functions on T


@dataclass(frozen=True)
class Separable:
    """``f(x, y) = sum_r a_r(x) b_r(y)`` for a batch, with a bound on its second derivatives.

    ``factors(grid, rows)`` returns the values ``a, b`` of shape (rows, terms, n);
    ``hessian[s]`` bounds ``|f_xx| + |f_xy| + |f_yy|`` of sample ``s`` on the unit square.
    """

    factors: Callable[[FloatArray, NDArray], tuple[FloatArray, FloatArray]]
    hessian: FloatArray


def series_product(left: FloatArray, right: FloatArray) -> Separable:
    """``sum_r (left_r . phi)(x) (right_r . phi)(y)`` for coefficients (count, terms, basis)."""
    s0, s1, s2 = (np.abs(left) @ b for b in BASIS_BOUNDS)
    t0, t1, t2 = (np.abs(right) @ b for b in BASIS_BOUNDS)
    hessian = np.sum(s2 * t0 + s1 * t1 + s0 * t2, axis=-1)

    def factors(grid: FloatArray, rows: NDArray) -> tuple[FloatArray, FloatArray]:
        basis = series_basis(grid)
        return left[rows] @ basis, right[rows] @ basis

    return Separable(factors, hessian)


def on_triangle(separable: Separable, grid: FloatArray, rows: NDArray) -> FloatArray:
    a, b = separable.factors(grid, rows)
    return np.tril(np.einsum("sri,srj->sij", a, b))


def triangle_sup_bound(separable: Separable, rows: NDArray) -> FloatArray:
    """Upper bound on ``sup_T |f|`` per sample: the reference grid plus its worst case."""
    spacing = REFERENCE_2D[1] - REFERENCE_2D[0]
    peak = np.empty(rows.size)
    for start in range(0, rows.size, REFERENCE_CHUNK):
        part = rows[start : start + REFERENCE_CHUNK]
        peak[start : start + part.size] = np.abs(on_triangle(separable, REFERENCE_2D, part)).max(
            axis=(1, 2), initial=0.0
        )
    return peak + spacing**2 / 4 * separable.hessian[rows]


def scaled_on_triangle(
    separable: Separable, grid: FloatArray, rows: NDArray, sup: FloatArray
) -> FloatArray:
    """``f`` on the grid, scaled so that ``sup_T |f| <= sup[rows]`` (reached to about 1 %)."""
    upper = triangle_sup_bound(separable, rows)
    target = sup[rows]
    scale = np.divide(target, upper, out=np.zeros_like(upper), where=upper > 0)
    return on_triangle(separable, grid, rows) * scale[:, None, None]


def scaled_series(
    coefficients: FloatArray, grid: FloatArray, rows: NDArray, sup: FloatArray
) -> FloatArray:
    """1-D series ``g`` scaled so that ``sup |g| <= sup[rows]`` over [0, 1]."""
    spacing = REFERENCE_1D[1] - REFERENCE_1D[0]
    chosen = coefficients[rows]
    upper = np.abs(chosen @ series_basis(REFERENCE_1D)).max(axis=1, initial=0.0)
    upper += spacing**2 / 8 * (np.abs(chosen) @ BASIS_BOUNDS[2])
    scale = np.divide(sup[rows], upper, out=np.zeros_like(upper), where=upper > 0)
    return (chosen @ series_basis(grid)) * scale[:, None]


def chebyshev_shape(grid: FloatArray, gamma: FloatArray) -> FloatArray:
    """``cos(gamma arccos x)`` for a batch of frequencies (count, n)."""
    return np.cos(gamma[..., None] * np.arccos(grid))


# ------------------------------------------------------- shapes of the held-out families


def legendre_product(rng: np.random.Generator, count: int) -> Separable:
    """Random bivariate Legendre series ``sum_{p + q <= d} c_pq P_p(2x - 1) P_q(2y - 1)``."""
    top = 8
    p = np.arange(top + 1)
    degree = rng.integers(2, top + 1, size=count)
    decay = rng.uniform(0.5, 2.0, size=count)
    total = p[:, None] + p[None, :]
    coefficients = rng.standard_normal((count, top + 1, top + 1))
    coefficients *= (1.0 + total[None]) ** -decay[:, None, None]
    coefficients[total[None] > degree[:, None, None]] = 0.0
    # on [-1, 1]: |P_p| <= 1, |P_p'| <= p (p + 1) / 2, |P_p''| <= (p - 1) p (p + 1) (p + 2) / 8
    bounds = [np.ones(p.size), p * (p + 1.0), (p - 1.0) * p * (p + 1) * (p + 2) / 2]
    a = np.abs(coefficients)
    hessian = (
        np.einsum("spq,p,q->s", a, bounds[2], bounds[0])
        + np.einsum("spq,p,q->s", a, bounds[1], bounds[1])
        + np.einsum("spq,p,q->s", a, bounds[0], bounds[2])
    )

    def factors(grid: FloatArray, rows: NDArray) -> tuple[FloatArray, FloatArray]:
        basis = np.polynomial.legendre.legvander(2.0 * grid - 1.0, top).T  # (p, n)
        left = np.broadcast_to(basis, (rows.size, *basis.shape))
        return left, np.einsum("spq,qn->spn", coefficients[rows], basis)

    return Separable(factors, hessian)


def gaussian_bumps(rng: np.random.Generator, count: int) -> Separable:
    """One to three signed Gaussian bumps with centres in ``T``, widths in ``[0.05, 0.3]``."""
    active = np.arange(3)[None, :] < rng.integers(1, 4, size=count)[:, None]
    weight = rng.standard_normal((count, 3)) * active
    centre = np.sort(rng.uniform(size=(count, 3, 2)), axis=-1)[..., ::-1]  # (x, y), y <= x
    width = np.exp(rng.uniform(np.log(0.05), np.log(0.3), size=(count, 3, 2)))
    # |d^2/du^2 e^{-u^2/2}| <= 1 and |d/du e^{-u^2/2}| <= e^{-1/2}, with u = (x - m) / w
    a = np.abs(weight)
    hessian = np.sum(
        a * (1 / width[..., 0] ** 2 + 1 / width[..., 1] ** 2 + np.exp(-1.0) / width.prod(-1)),
        axis=1,
    )

    def factors(grid: FloatArray, rows: NDArray) -> tuple[FloatArray, FloatArray]:
        u = (grid - centre[rows][..., None]) / width[rows][..., None]  # (rows, 3, 2, n)
        shape = np.exp(-(u**2) / 2)
        return weight[rows][..., None] * shape[:, :, 0], shape[:, :, 1]

    return Separable(factors, hessian)


def smoothed_steps(rng: np.random.Generator, count: int, grid: FloatArray, bound: float):
    """Smoothed steps ``s (tanh((x - m) / w) + r)``, sup norm ``~ U(0, bound)``, either sign."""
    centre = rng.uniform(0.1, 0.9, size=count)
    width = np.exp(rng.uniform(np.log(0.02), np.log(0.2), size=count))
    offset = rng.uniform(-1.0, 1.0, size=count)
    sup = rng.uniform(0.0, bound, size=count)
    sign = random_signs(rng, count)

    def step(points: FloatArray) -> FloatArray:
        return np.tanh((points[None, :] - centre[:, None]) / width[:, None]) + offset[:, None]

    ends = np.max(np.abs(step(np.array([0.0, 1.0]))), axis=1)  # monotone: sup at an end
    return step(grid) * (sign * sup / ends)[:, None], sup
