"""The PIDE kernel solver: the 1-D limit, convergence orders, Lemma 6, residuals, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import chebyshev_beta, pide_f, solve_kernel, solve_pide_kernel
from nobackstep_tutorial.pide.kernels import (
    goursat_residual,
    pide_kernel_bounds,
    pide_kernel_gradient,
    richardson_pide_kernel,
)
from nobackstep_tutorial.transport.published import pide_kernel_loops


def kernel_on(n: int, method: str = "trapezoid", gammas=(6.0, 5.3), zero_diagonal=False):
    x = np.linspace(0, 1, n)
    f = pide_f(x, *gammas)
    if zero_diagonal:
        f = np.tril(f, -1)
    return solve_pide_kernel(f, x, method=method)


@pytest.fixture(scope="module")
def reference() -> np.ndarray:
    """Fourth-order kernel on 201 points (Richardson of 201 and 401)."""
    return richardson_pide_kernel(kernel_on(201), kernel_on(401))


def sup_error(kernel: np.ndarray, reference: np.ndarray) -> float:
    step = (reference.shape[-1] - 1) // (kernel.shape[-1] - 1)
    return float(np.abs(kernel - reference[::step, ::step]).max() / np.abs(reference).max())


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(9, 80),
    amplitude=st.floats(-6, 6),
    frequency=st.floats(0, 8),
    offset=st.floats(-3, 3),
    method=st.sampled_from(["trapezoid", "rectangle"]),
)
def test_f_zero_gives_the_one_dimensional_kernel(n, amplitude, frequency, offset, method):
    x = np.linspace(0, 1, n)
    beta = amplitude * np.cos(frequency * x) + offset
    kernel = solve_pide_kernel(np.zeros((n, n)), x, g=beta, method=method)
    rows, cols = np.tril_indices(n)
    expected = solve_kernel(beta, x, method)
    scale = max(1.0, np.abs(expected).max())
    assert np.allclose(kernel[rows, cols], expected[rows - cols], atol=1e-12 * scale)
    assert np.all(np.triu(kernel, 1) == 0.0)


@pytest.mark.parametrize(("method", "order"), [("trapezoid", 2.0), ("rectangle", 1.0)])
def test_convergence_order_by_refinement(reference, method: str, order: float) -> None:
    errors = [sup_error(kernel_on(n, method), reference) for n in (26, 51, 101)]
    slopes = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(slopes - order) < 0.15), (errors, slopes)


def test_richardson_is_fourth_order(reference) -> None:
    errors = [
        sup_error(richardson_pide_kernel(kernel_on(n), kernel_on(2 * n - 1)), reference)
        for n in (26, 51)
    ]
    assert np.log2(errors[0] / errors[1]) > 3.7, errors


def test_three_levels_are_sixth_order() -> None:
    reference = richardson_pide_kernel(kernel_on(101), kernel_on(201), kernel_on(401))
    errors = [
        sup_error(
            richardson_pide_kernel(kernel_on(n), kernel_on(2 * n - 1), kernel_on(4 * n - 3)),
            reference,
        )
        for n in (26, 51)
    ]
    assert np.log2(errors[0] / errors[1]) > 5.5, errors
    with pytest.raises(ValueError, match="refinement by two"):
        richardson_pide_kernel(kernel_on(26), kernel_on(52))


def test_published_zero_diagonal_does_not_converge_on_the_diagonal(reference) -> None:
    # The published code zeroes f(x, x): then k(x, x) = 0 instead of -integral f(s, s) ds.
    errors = [sup_error(kernel_on(n, "rectangle", zero_diagonal=True), reference) for n in (26, 51)]
    assert min(errors) > 0.3
    assert np.all(np.diag(kernel_on(26, "rectangle", zero_diagonal=True)) == 0.0)


def test_rectangle_method_is_the_published_scheme() -> None:
    x = np.linspace(0, 1, 21)
    f = np.tril(pide_f(x, 4.2, 5.5), -1)
    assert np.allclose(solve_pide_kernel(f, x, method="rectangle"), pide_kernel_loops(f, x[1]))


def test_batch_matches_single_solves() -> None:
    x = np.linspace(0, 1, 31)
    f = pide_f(x, np.array([3.0, 4.5, 6.0]), np.array([6.0, 3.5, 5.0]))
    g = np.stack([np.cos(x), np.zeros_like(x), x])
    batch = solve_pide_kernel(f.reshape(3, 1, 31, 31), x, g=g.reshape(3, 1, 31))
    for b in range(3):
        assert np.allclose(batch[b, 0], solve_pide_kernel(f[b], x, g=g[b]), atol=1e-13)


def test_gradient_is_second_order_on_a_closed_form() -> None:
    def error(n: int) -> float:
        x = np.linspace(0, 1, n)
        X, Y = np.meshgrid(x, x, indexing="ij")
        k_x, k_y = pide_kernel_gradient(np.sin(3 * X + 1) * np.cos(2 * Y) + X * Y**2, x)
        exact_x = np.tril(3 * np.cos(3 * X + 1) * np.cos(2 * Y) + Y**2)
        exact_y = np.tril(-2 * np.sin(3 * X + 1) * np.sin(2 * Y) + 2 * X * Y)
        return max(np.abs(k_x - exact_x).max(), np.abs(k_y - exact_y).max())

    errors = [error(n) for n in (51, 101, 201)]
    slopes = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(slopes > 1.8), errors


def test_goursat_residual_converges_at_second_order() -> None:
    def residuals(n: int) -> tuple[float, float]:
        x = np.linspace(0, 1, n)
        f, g = 0.5 * pide_f(x, 5.0, 3.5), 2.0 * np.cos(3 * x)
        interior, boundary = goursat_residual(solve_pide_kernel(f, x, g=g), f, x, g=g)
        return float(np.abs(interior).max()), float(np.abs(boundary).max())

    values = [residuals(n) for n in (101, 201, 401)]
    interior = np.array([v[0] for v in values])
    assert np.all(np.log2(interior[:-1] / interior[1:]) > 1.7), interior
    assert max(v[1] for v in values) < 1e-12  # the boundary condition holds exactly


@pytest.mark.parametrize("gammas", [(3.0, 3.0), (6.0, 6.0), (4.1, 5.7)])
def test_lemma_6_bounds_hold(gammas) -> None:
    x = np.linspace(0, 1, 201)
    g = chebyshev_beta(x, 2.0, 1.0)  # |g| <= 1, |g'| <= 4
    f = pide_f(x, *gammas)
    kernel = solve_pide_kernel(f, x, g=g)
    k_x, k_y = pide_kernel_gradient(kernel, x)
    # sup |f| = 16 and sup |f_x| = 16 gamma1^2 (|beta'| <= A gamma^2, reached at x = 1)
    bounds = pide_kernel_bounds(1.0, 4.0, 16.0, 16.0 * gammas[0] ** 2)
    for value, bound in zip((kernel, k_x, k_y), bounds, strict=True):
        assert np.abs(value).max() < bound


def test_bounds_reduce_to_the_one_dimensional_bound() -> None:
    k_bar, _, _ = pide_kernel_bounds(3.0, 0.0, 0.0, 0.0)
    assert k_bar == pytest.approx(3.0 * np.exp(3.0))
    with pytest.raises(ValueError, match="f_bar"):
        pide_kernel_bounds(1.0, 1.0, -1.0, 1.0)


def test_bad_input_is_refused() -> None:
    x = np.linspace(0, 1, 11)
    f = np.zeros((11, 11))
    with pytest.raises(ValueError, match="shape"):
        solve_pide_kernel(np.zeros((11, 10)), x)
    with pytest.raises(ValueError, match="non-finite"):
        solve_pide_kernel(np.full((11, 11), np.nan), x)
    with pytest.raises(ValueError, match="unknown method"):
        solve_pide_kernel(f, x, method="simpson")
    with pytest.raises(ValueError, match="uniform"):
        solve_pide_kernel(f, x**2)
    with pytest.raises(ValueError, match="at least 5"):
        solve_pide_kernel(np.zeros((3, 3)), np.linspace(0, 1, 3))
    with pytest.raises(ValueError, match="g must have"):
        solve_pide_kernel(f, x, g=np.zeros(10))
    # values above the diagonal are ignored, even when they are not finite
    upper = np.triu(np.full((11, 11), np.inf), 1)
    assert np.array_equal(solve_pide_kernel(upper, x), solve_pide_kernel(f, x))
