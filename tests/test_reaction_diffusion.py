"""The reaction-diffusion kernel: closed form, orders, bound, residual, transforms, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import (
    rd_coarse_remainder,
    rd_inverse_transform,
    rd_kernel_bound,
    rd_kernel_constant,
    rd_kernel_first_term,
    rd_kernel_residual,
    rd_transform,
    solve_rd_kernel,
    triangle_relative_l2,
)
from nobackstep_tutorial.reaction_diffusion.kernels import control_gain


def oscillating(x: np.ndarray) -> np.ndarray:
    """A non-constant coefficient with sup about 25: Chebyshev oscillation plus a slope."""
    return 20.0 * np.cos(5.0 * np.arccos(x)) + 5.0 * np.sin(3.0 * x)


def relative_sup(kernel: np.ndarray, reference: np.ndarray) -> float:
    return float(np.abs(kernel - reference).max() / np.abs(reference).max())


@pytest.mark.parametrize("lam", [14.0, 25.0, -10.0, 2.0])
def test_constant_lambda_matches_the_closed_form_at_second_order(lam: float) -> None:
    sizes = (51, 101, 201)
    errors = []
    for n in sizes:
        x = np.linspace(0, 1, n)
        errors.append(relative_sup(solve_rd_kernel(np.full(n, lam), x), rd_kernel_constant(lam, x)))
    orders = -np.diff(np.log(errors)) / np.log(2)
    assert errors[-1] < 1e-5  # the target is 1e-3 at n = 201
    assert np.all(np.abs(orders - 2.0) < 0.05)


def test_richardson_is_fourth_order_against_the_closed_form() -> None:
    errors = []
    for n in (26, 51, 101):
        x = np.linspace(0, 1, n)
        kernel = solve_rd_kernel(np.full(n, 14.0), x, "richardson")
        errors.append(relative_sup(kernel, rd_kernel_constant(14.0, x)))
    orders = -np.diff(np.log(errors)) / np.log(2)
    assert np.all(np.abs(orders - 4.0) < 0.2) and errors[-1] < 1e-9


def test_orders_by_refinement_for_a_variable_coefficient() -> None:
    fine = np.linspace(0, 1, 801)
    reference = solve_rd_kernel(oscillating(fine), fine, "richardson")
    box, richardson = [], []
    for n in (26, 51, 101):
        x = np.linspace(0, 1, n)
        step = 800 // (n - 1)
        box.append(relative_sup(solve_rd_kernel(oscillating(x), x), reference[::step, ::step]))
        extrapolated = solve_rd_kernel(oscillating(x), x, "richardson")
        richardson.append(relative_sup(extrapolated, reference[::step, ::step]))
    assert np.all(np.abs(-np.diff(np.log(box)) / np.log(2) - 2.0) < 0.05)
    assert np.all(-np.diff(np.log(richardson)) / np.log(2) > 3.8)


def test_boundary_conditions_and_triangle_shape() -> None:
    x = np.linspace(0, 1, 81)
    lam = oscillating(x)
    kernel = solve_rd_kernel(lam, x)
    assert np.all(kernel[:, 0] == 0.0) and np.all(np.triu(kernel, 1) == 0.0)
    integral = np.concatenate(([0.0], np.cumsum(0.5 * x[1] * (lam[1:] + lam[:-1]))))
    assert np.allclose(np.diag(kernel), -0.5 * integral, atol=5e-3)  # trapezoid vs spline: O(h^2)
    assert np.abs(solve_rd_kernel(np.zeros(81), x)).max() == 0.0


def test_batches_of_any_leading_shape_match_single_solves() -> None:
    x = np.linspace(0, 1, 41)
    lam = np.stack([oscillating(x), np.full(41, 3.0), 10.0 * x, -7.0 * x**2, np.cos(x), 0 * x])
    batch = solve_rd_kernel(lam.reshape(2, 3, 41), x)
    assert batch.shape == (2, 3, 41, 41)
    singles = np.stack([solve_rd_kernel(row, x) for row in lam]).reshape(2, 3, 41, 41)
    assert np.array_equal(batch, singles)


def test_small_lambda_is_linear_to_first_order() -> None:
    x = np.linspace(0, 1, 51)
    shape = np.cos(3 * x)
    small, smaller = solve_rd_kernel(1e-4 * shape, x), solve_rd_kernel(1e-5 * shape, x)
    assert np.allclose(small, 10.0 * smaller, rtol=1e-4, atol=1e-14)


@settings(max_examples=20, deadline=None)
@given(
    amplitude=st.floats(-25, 25),
    frequency=st.floats(0, 6),
    offset=st.floats(-1, 1),
    n=st.integers(21, 81),
)
def test_the_kernel_of_the_constant_bound_dominates_every_kernel(amplitude, frequency, offset, n):
    x = np.linspace(0, 1, n)
    lam = amplitude * (np.cos(frequency * np.pi * x) + offset) / (1 + abs(offset))
    lam_bar = float(np.abs(lam).max())
    kernel = solve_rd_kernel(lam, x, "richardson")
    bound = rd_kernel_bound(lam_bar, x)
    assert np.all(np.abs(kernel) <= bound * (1 + 1e-7) + 1e-10)


def test_the_bound_is_attained_by_the_constant() -> None:
    x = np.linspace(0, 1, 101)
    assert np.allclose(
        np.abs(solve_rd_kernel(np.full(101, 25.0), x)),
        rd_kernel_bound(25.0, x),
        rtol=1e-4,
        atol=1e-12,
    )
    assert np.isclose(rd_kernel_bound(25.0, x)[-1, -1], 12.5)  # |k(1, 1)| = lam_bar / 2


def test_residual_is_second_order_for_the_solver_and_large_for_wrong_kernels() -> None:
    sizes = []
    for n in (51, 101, 201):
        x = np.linspace(0, 1, n)
        residual = rd_kernel_residual(solve_rd_kernel(oscillating(x), x), oscillating(x), x)
        sizes.append(float(residual.size))
        assert residual.value_sup < 20.0 * x[1] ** 2  # diagonal value and k(x, 0) to O(h^2)
    assert np.all(np.array(sizes[:-1]) / np.array(sizes[1:]) > 3.7)
    x = np.linspace(0, 1, 101)
    lam = oscillating(x)
    kernel = solve_rd_kernel(lam, x)
    good = float(rd_kernel_residual(kernel, lam, x).size)
    noise = np.random.default_rng(0).standard_normal(kernel.shape)
    wrong = {
        "scaled by 1.05": 1.05 * kernel,
        "kernel of 1.05 lam": solve_rd_kernel(1.05 * lam, x),
        "noise 1e-3 of max": kernel + 1e-3 * np.abs(kernel).max() * noise,
    }
    for name, candidate in wrong.items():
        assert float(rd_kernel_residual(candidate, lam, x).size) > 5 * good, name


def test_first_term_carries_the_boundary_conditions_and_the_linear_part() -> None:
    x = np.linspace(0, 1, 101)
    lam = np.stack([oscillating(x), np.full(101, 14.0)])
    kernel, first = solve_rd_kernel(lam, x), rd_kernel_first_term(lam, x)
    assert np.all(first[..., :, 0] == 0.0)
    assert np.allclose(
        np.diagonal(first, axis1=-2, axis2=-1),
        np.diagonal(kernel, axis1=-2, axis2=-1),
        rtol=0,
        atol=1e-12,
    )
    rest = kernel - first  # O(lam^2): a tenth of lam gives a hundredth of the rest
    small = solve_rd_kernel(0.1 * lam, x) - rd_kernel_first_term(0.1 * lam, x)
    ratio = np.abs(small).max(axis=(-2, -1)) / np.abs(rest).max(axis=(-2, -1))
    assert np.all((ratio > 0.005) & (ratio < 0.02))
    ys = np.meshgrid(x, x, indexing="ij")[1]
    # constant 14: k0 = -1/2 * 14 * ((x + y) / 2 - (x - y) / 2) = -7 y
    assert np.allclose(first[1], np.tril(-7.0 * ys), atol=1e-12)


def test_coarse_remainder_keeps_the_edges_and_converges_at_second_order() -> None:
    x = np.linspace(0, 1, 121)
    lam = np.stack([oscillating(x), np.full(121, 14.0), 20.0 * np.exp(-((x - 0.4) ** 2) / 0.02)])
    exact = solve_rd_kernel(lam, x, "richardson")
    first = rd_kernel_first_term(lam, x)
    # stride 1 is the box scheme itself, less k0
    box_rest = np.tril(solve_rd_kernel(lam, x) - first, -1)
    assert np.abs(rd_coarse_remainder(lam, x, 1) - box_rest).max() < 1e-12
    errors = []
    for stride in (3, 6, 12):
        guess = rd_coarse_remainder(lam, x, stride)
        assert np.all(guess[..., :, 0] == 0.0) and np.all(np.triu(guess) == 0.0)
        errors.append(triangle_relative_l2(first + guess, exact))
    orders = np.log2(np.array(errors[1:]) / np.array(errors[:-1]))
    assert np.all(orders > 1.7), orders  # the coarse box scheme's second order
    assert np.all(errors[0] < 2e-3)
    # batched like single calls
    assert np.allclose(rd_coarse_remainder(lam[1], x, 6), rd_coarse_remainder(lam, x, 6)[1])


def test_residual_is_batched() -> None:
    x = np.linspace(0, 1, 31)
    lam = np.stack([oscillating(x), np.full(31, 5.0)])
    residual = rd_kernel_residual(solve_rd_kernel(lam, x), lam, x)
    assert residual.interior.shape == (2, 31, 31) and residual.size.shape == (2,)
    single = rd_kernel_residual(solve_rd_kernel(lam[1], x), lam[1], x)
    assert np.isclose(residual.size[1], single.size)


def test_transform_and_its_inverse() -> None:
    x = np.linspace(0, 1, 61)
    kernel = solve_rd_kernel(oscillating(x), x)
    u = np.stack([np.sin(np.pi * x) + x, x**3])
    w = rd_transform(kernel, u, x)
    assert np.allclose(rd_inverse_transform(kernel, w, x), u, atol=1e-12)
    gain = control_gain(kernel, x)
    assert np.allclose(u[:, -1] - gain @ u.T, w[:, -1])  # w(1) = u(1) - U


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda x: solve_rd_kernel(np.ones(10), x), "last axis"),
        (lambda x: solve_rd_kernel(np.full(41, np.nan), x), "non-finite"),
        (lambda x: solve_rd_kernel(np.ones(41), x**2), "uniform"),
        (lambda x: solve_rd_kernel(np.ones(41), x, "euler"), "unknown method"),
        (lambda x: solve_rd_kernel(np.full(41, 1e5), x), "too coarse"),
        (lambda x: solve_rd_kernel(np.zeros((200_000, 41)), x), "GiB"),
        (lambda x: rd_kernel_bound(-1.0, x), "non-negative"),
        (lambda x: rd_kernel_constant(np.ones((2, 2)), x), "one-dimensional"),
        (lambda x: rd_kernel_residual(np.ones((40, 40)), np.ones(41), x), "shape"),
        (lambda x: rd_coarse_remainder(np.ones(41), x, 3), "must divide"),
        (lambda x: rd_coarse_remainder(np.ones(41), x, 20), "at least 5"),
        (lambda x: rd_coarse_remainder(np.ones(41), x, 0), "positive integer"),
        (lambda x: rd_coarse_remainder(np.full(41, 2e3), x, 10), "too coarse"),
    ],
)
def test_bad_input_is_refused_with_a_message(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call(np.linspace(0, 1, 41))
