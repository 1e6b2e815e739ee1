"""The coarse first answer of Chapter 9's learned operators: the spline matrices, the
polynomial prolongation of the kernels, and the coarse solve's grid."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import legendre
from scipy.interpolate import CubicSpline

import nobackstep_tutorial as nb
from nobackstep_tutorial.grids import spline_values
from nobackstep_tutorial.hyperbolic2x2.ball import ball_2x2, held_out_2x2, label_2x2
from nobackstep_tutorial.hyperbolic2x2.coarse import (
    GUESS_POINTS,
    KERNEL_DEGREE,
    coarse_guess,
    prolong_kernels,
)
from nobackstep_tutorial.learning.coeffs_to_k2x2 import pair_errors


@settings(max_examples=30, deadline=None)
@given(m=st.integers(4, 60), n=st.integers(2, 120), nu=st.integers(0, 2),
       seed=st.integers(0, 2**16))
def test_spline_values_are_scipys_spline(m, n, nu, seed) -> None:
    values = np.random.default_rng(seed).normal(size=(3, m))
    expected = CubicSpline(np.linspace(0, 1, m), values, axis=-1)(np.linspace(0, 1, n), nu)
    np.testing.assert_allclose(spline_values(values, n, nu), expected, rtol=1e-9,
                               atol=1e-9 * np.abs(expected).max())


def _polynomial(coefficients: np.ndarray, n: int) -> np.ndarray:
    """``sum c_ab P_a(2x - 1) P_b(2 xi - 1)`` on the triangle of ``n`` points."""
    grid = 2 * np.linspace(0, 1, n) - 1
    rows, cols = np.meshgrid(grid, grid, indexing="ij")
    square = legendre.legval2d(rows, cols, coefficients)
    return np.tril(square)


@settings(max_examples=25, deadline=None)
@given(degree=st.integers(0, KERNEL_DEGREE), m=st.sampled_from([16, 21, 41]),
       n=st.sampled_from([5, 33, 101]), seed=st.integers(0, 2**16))
def test_the_kernels_prolongation_is_exact_for_polynomials_of_its_degree(degree, m, n, seed):
    rng = np.random.default_rng(seed)
    coefficients = np.zeros((KERNEL_DEGREE + 1, KERNEL_DEGREE + 1))
    for a in range(degree + 1):
        coefficients[a, : degree + 1 - a] = rng.normal(size=degree + 1 - a)
    coarse = np.stack([_polynomial(coefficients, m), _polynomial(-coefficients, m)])[None]
    fine = prolong_kernels(coarse, n)
    exact = _polynomial(coefficients, n)
    scale = np.abs(exact).max()
    assert fine.shape == (1, 2, n, n)
    np.testing.assert_allclose(fine[0, 0], exact, atol=1e-9 * scale)
    np.testing.assert_allclose(fine[0, 1], -exact, atol=1e-9 * scale)


def test_the_prolongations_converge_at_their_order_on_a_smooth_kernel() -> None:
    """A smooth function of the triangle, not a polynomial: the fit's error falls at least
    a hundredfold from 11 to 41 coarse points, and the gains' spline is fourth order."""
    def kernel(n):
        g = np.linspace(0, 1, n)
        return np.tril(np.exp(g[:, None] - 2 * g[None, :]) * np.cos(3 * g[None, :]))

    errors = [np.abs(prolong_kernels(np.stack([kernel(m)] * 2)[None], 101)[0, 0]
                     - kernel(101)).max() for m in (11, 41)]
    assert errors[1] <= 1e-2 * errors[0]
    gains = [np.abs(spline_values(kernel(m)[-1], 201) - kernel(201)[-1]).max()
             for m in (21, 41)]
    assert np.log2(gains[0] / gains[1]) >= 3.5


def test_the_guess_is_the_solver_on_its_grids_and_refines_where_the_step_bound_asks() -> None:
    x = np.linspace(0, 1, 101)
    plants = ball_2x2(x, 3, 4)
    args = (plants.lam, plants.mu, plants.c1, plants.c2, plants.q)
    guess = coarse_guess(*args)
    assert guess.points == GUESS_POINTS and guess.gains.shape == (3, 2, GUESS_POINTS)
    (group,) = guess.groups
    for points, step, values in ((21, 5, group.kernels[:, 0, -1]),
                                 (11, 10, group.coarse_gains[:, 0])):
        grid = np.linspace(0, 1, points)
        exact = nb.solve_2x2_kernels(*(a[:, ::step] for a in args[:4]), plants.q, grid,
                                     estimate=False, gains_only=True)
        np.testing.assert_allclose(values, exact[0], rtol=1e-12, atol=1e-14)
    # one strongly coupled plant: 11 points break its bound; it alone takes finer grids
    strong = [a.copy() for a in args]
    strong[2][1] *= 8
    strong[3][1] *= 8
    with pytest.raises(ValueError, match="too coarse"):
        nb.solve_2x2_kernels(*(a[1, ::10] for a in strong[:4]), plants.q[1],
                             np.linspace(0, 1, 11))
    refined = coarse_guess(*strong)
    sizes = {int(g.rows[0]) if g.rows.size == 1 else -1: g.kernels.shape[-1]
             for g in refined.groups}
    assert sizes[1] > GUESS_POINTS and (sizes[1] - 1) % (GUESS_POINTS - 1) == 0
    assert sizes[-1] == GUESS_POINTS
    np.testing.assert_allclose(refined.gains[[0, 2]], guess.gains[[0, 2]], rtol=1e-12, atol=1e-14)
    # no coupling of u into v: no kernels, and the scales say so
    none = coarse_guess(args[0], args[1], args[2], 0 * args[3], args[4])
    assert np.all(none.scale == 0) and np.all(none.error_scale == 0)
    assert np.all(none.prolonged_kernels(31) == 0)


def test_the_extrapolated_gains_and_their_error_estimate() -> None:
    """On smooth held-out plants the extrapolation is several times more accurate than the
    finer solve, and its estimated error (that of the finer solve) is not below its own but
    for the last spline's, which it leaves out (of order h^4, below 1e-5 here)."""
    for family in ("constant", "chebyshev"):
        labels = label_2x2(held_out_2x2(np.linspace(0, 1, 201), family, 8, 3))
        p = labels.plants
        guess = coarse_guess(p.lam, p.mu, p.c1, p.c2, p.q)
        extrapolated, estimate = guess.extrapolated_gains(101)
        error = pair_errors(extrapolated, labels.gains)
        finer = pair_errors(guess.prolonged_gains(101), labels.gains)
        assert np.median(error / finer) <= 0.5, family
        assert np.all(estimate + 1e-5 >= error), family
