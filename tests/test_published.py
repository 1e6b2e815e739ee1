"""The published code's one-dimensional kernel loop and control, transcribed index for index."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nobackstep_tutorial import solve_kernel
from nobackstep_tutorial.transport.published import (
    published_control,
    published_grid,
    published_kernel,
    rectangle_kernel_loops,
)


def notebook_solve_kernel_function(theta: np.ndarray, dx: float) -> np.ndarray:
    """The notebook's ``solveKernelFunction`` as it is printed there (``nx = len(theta)``)."""
    nx = len(theta)
    kappa = np.zeros(nx)
    for i in range(0, nx):
        kernel_integral = 0
        for j in range(0, i):
            kernel_integral += (kappa[i - j] * theta[j]) * dx
        kappa[i] = kernel_integral - theta[i]
    return np.flip(kappa)


def notebook_theta(gamma: float, nx: int, amplitude: float = 5.0) -> np.ndarray:
    """The notebook's ``solveThetaFunction`` on its grid ``np.linspace(dx, 1, nx)``."""
    spatial = np.linspace(1.0 / nx, 1.0, nx)
    return np.array([amplitude * math.cos(gamma * math.acos(v)) for v in spatial])


def test_grid_is_the_notebooks() -> None:
    for nx in (100, 1000):
        dx = 1.0 / nx
        assert np.array_equal(published_grid(nx), np.linspace(dx, 1, nx))
        assert np.allclose(published_grid(nx), np.linspace(0, 1, nx + 1)[1:], rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="nx"):
        published_grid(1)


@pytest.mark.parametrize("gamma", [2.5, 7.35])
def test_loops_transcribe_the_notebook_for_beta_nonzero_at_zero(gamma: float) -> None:
    nx = 120
    theta = notebook_theta(gamma, nx)
    assert abs(theta[0]) > 0.5  # beta(dx) far from zero: the dropped terms matter
    reference = notebook_solve_kernel_function(theta, 1.0 / nx)
    assert np.array_equal(rectangle_kernel_loops(theta, 1.0 / nx), reference)
    assert np.array_equal(rectangle_kernel_loops(theta, 1.0 / nx, flip=False), reference[::-1])
    batch = np.stack([theta, notebook_theta(3.0, nx)])
    vectorized = published_kernel(batch, 1.0 / nx)
    assert np.max(np.abs(vectorized[0] - reference)) < 1e-11 * np.max(np.abs(reference))
    second = notebook_solve_kernel_function(batch[1], 1.0 / nx)
    assert np.max(np.abs(vectorized[1] - second)) < 1e-11 * np.max(np.abs(second))


def test_loop_drops_the_two_end_terms_of_the_rectangle_rule() -> None:
    nx, dx = 60, 1.0 / 60
    theta = notebook_theta(2.5, nx)
    kappa = rectangle_kernel_loops(theta, dx, flip=False)
    for i in (5, 30, 59):
        full = -theta[i] + dx * sum(theta[i - j] * kappa[j] for j in range(i + 1))
        # the left-rectangle sum over j = 0..i minus theta_i kappa_0 and theta_0 kappa_i
        dropped = dx * (theta[i] * kappa[0] + theta[0] * kappa[i])
        assert abs(kappa[i] - (full - dropped)) < 1e-12 * abs(kappa[i])
        assert abs(dropped) > 1e-3 * abs(kappa[i])


def test_loop_is_first_order_at_the_published_nodes() -> None:
    # beta = 4 (beta(0) != 0): k = -4 e^{4x}, compared at the published nodes x_i = (i + 1) dx
    errors = []
    for nx in (100, 200, 400):
        x = published_grid(nx)
        kappa = published_kernel(np.full(nx, 4.0), 1.0 / nx, flip=False)
        exact = -4.0 * np.exp(4.0 * x)
        errors.append(np.max(np.abs(kappa - exact)) / np.max(np.abs(exact)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((1.8 < ratios) & (ratios < 2.2))
    # and much less accurate than the left-rectangle rule on the book's grid at the same dx
    x_book = np.linspace(0, 1, 401)
    book = solve_kernel(np.full(401, 4.0), x_book, "rectangle")
    book_error = np.max(np.abs(book - (-4.0 * np.exp(4.0 * x_book)))) / (4.0 * np.exp(4.0))
    assert errors[-1] > 1.5 * book_error


def test_control_is_the_rectangle_rule_on_the_flipped_kernel() -> None:
    nx = 200
    x = published_grid(nx)
    theta = np.full(nx, 2.0)
    kernel = published_kernel(theta, 1.0 / nx)
    u = np.ones(nx)
    control = published_control(kernel, u, 1.0 / nx)
    assert np.isclose(control, np.sum(kernel) / nx, rtol=1e-14)
    exact = 1.0 - np.exp(2.0)  # integral of k(1 - y) = -2 e^{2(1 - y)} over [0, 1]
    assert abs(control - exact) < 0.05 * abs(exact)  # first order: a few percent at nx = 200
    assert published_control(np.stack([kernel, kernel]), np.stack([u, 2 * u]), 1 / nx).shape == (2,)
    with pytest.raises(ValueError, match="length"):
        published_control(kernel, u[:-1], 1.0 / nx)
    assert x.size == nx


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        published_kernel([1.0, np.nan], 0.5)
    with pytest.raises(ValueError, match="dx"):
        published_kernel([1.0, 2.0], 0.0)
    with pytest.raises(ValueError, match="one function"):
        rectangle_kernel_loops(np.ones((2, 3)), 0.5)
