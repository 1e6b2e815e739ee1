"""The differentiable torch solver: agreement with solve_kernel, gradients, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import chebyshev_beta, random_smooth_functions, solve_kernel
from nobackstep_tutorial.transport.torch_kernels import (
    TORCH_METHODS,
    solve_kernel_torch,
    toeplitz_lower,
    trapezoid_kernel_system,
)


@pytest.mark.parametrize("method", TORCH_METHODS)
@pytest.mark.parametrize("n", [3, 4, 17, 201, 401])
def test_matches_numpy_trapezoid_solver(method: str, n: int) -> None:
    x = np.linspace(0, 1, n)
    beta = chebyshev_beta(x, np.array([0.5, 3.0, 7.35]))
    expected = solve_kernel(beta, x)
    got = solve_kernel_torch(torch.tensor(beta), 1 / (n - 1), method).numpy()
    assert got.shape == beta.shape
    assert np.max(np.abs(got - expected)) <= 1e-12 * np.max(np.abs(expected))


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    bound=st.floats(0.1, 8.0),
    kind=st.sampled_from(["chebyshev", "fourier"]),
    method=st.sampled_from(TORCH_METHODS),
)
def test_matches_numpy_on_random_smooth_beta(seed: int, bound: float, kind: str, method: str):
    x = np.linspace(0, 1, 201)
    beta = random_smooth_functions(x, 4, bound, seed, kind=kind)
    expected = solve_kernel(beta, x)
    got = solve_kernel_torch(torch.tensor(beta), 1 / 200, method).numpy()
    assert np.max(np.abs(got - expected)) <= 1e-12 * np.max(np.abs(expected))


def test_single_function_and_leading_axes() -> None:
    x = np.linspace(0, 1, 33)
    beta = chebyshev_beta(x, np.array([2.0, 5.0]))
    batch = solve_kernel_torch(torch.tensor(beta), 1 / 32)
    single = solve_kernel_torch(torch.tensor(beta[1]), 1 / 32)
    stacked = solve_kernel_torch(torch.tensor(np.stack([beta, beta])), 1 / 32)
    assert single.shape == (33,) and stacked.shape == (2, 2, 33)
    assert torch.allclose(batch[1], single, rtol=0, atol=1e-12)
    assert torch.allclose(stacked[1], batch, rtol=0, atol=1e-12)


def test_constant_beta_gives_the_crank_nicolson_exponential() -> None:
    # For beta = b the trapezoid equations give k_i = -b r^i with r = (1 + hb/2) / (1 - hb/2).
    n, b = 51, 3.0
    h = 1 / (n - 1)
    k = solve_kernel_torch(torch.full((n,), b, dtype=torch.float64), h).numpy()
    r = (1 + h * b / 2) / (1 - h * b / 2)
    assert np.allclose(k, -b * r ** np.arange(n), rtol=1e-13, atol=0)


def test_toeplitz_and_system() -> None:
    values = torch.arange(1.0, 5.0, dtype=torch.float64)
    expected = torch.tensor(
        [[1, 0, 0, 0], [2, 1, 0, 0], [3, 2, 1, 0], [4, 3, 2, 1]], dtype=torch.float64
    )
    assert torch.equal(toeplitz_lower(values), expected)
    matrix, rhs = trapezoid_kernel_system(values, 0.5)
    assert torch.allclose(torch.diagonal(matrix), torch.full((4,), 1 - 0.25, dtype=torch.float64))
    assert torch.allclose(rhs, -(1 - 0.25) * values)


@pytest.mark.parametrize("method", TORCH_METHODS)
def test_gradcheck(method: str) -> None:
    x = np.linspace(0, 1, 9)
    beta = torch.tensor(chebyshev_beta(x, np.array([2.5, 4.0])), requires_grad=True)
    assert torch.autograd.gradcheck(lambda b: solve_kernel_torch(b, 1 / 8, method), (beta,))


@pytest.mark.parametrize("method", TORCH_METHODS)
def test_gradient_matches_finite_differences_of_numpy_solver(method: str) -> None:
    n = 201
    x = np.linspace(0, 1, n)
    beta = random_smooth_functions(x, 1, 5.0, 7)[0]
    weights = np.random.default_rng(3).standard_normal(n)
    beta_t = torch.tensor(beta, requires_grad=True)
    loss = solve_kernel_torch(beta_t, 1 / (n - 1), method) @ torch.tensor(weights)
    loss.backward()
    gradient = beta_t.grad.numpy()
    direction = random_smooth_functions(x, 1, 1.0, 11)[0]
    step = 1e-5
    plus = solve_kernel(beta + step * direction, x) @ weights
    minus = solve_kernel(beta - step * direction, x) @ weights
    finite = (plus - minus) / (2 * step)
    assert gradient @ direction == pytest.approx(finite, rel=1e-7)


@pytest.mark.parametrize(
    ("beta", "h", "method", "message"),
    [
        (np.ones(5), 0.25, "fft", "float64 torch.Tensor"),
        (torch.ones(5, dtype=torch.float32), 0.25, "fft", "float64"),
        (torch.ones(1, dtype=torch.float64), 0.25, "fft", "at least 2"),
        (torch.tensor([1.0, np.nan, 1.0], dtype=torch.float64), 0.5, "fft", "non-finite"),
        (torch.ones(5, dtype=torch.float64), 0.0, "fft", "h must be positive"),
        (torch.full((5,), 8.0, dtype=torch.float64), 0.25, "fft", "singular"),
        (torch.ones(5, dtype=torch.float64), 0.25, "lu", "unknown method"),
    ],
)
def test_bad_input(beta, h, method, message) -> None:
    with pytest.raises(ValueError, match=message):
        solve_kernel_torch(beta, h, method)
