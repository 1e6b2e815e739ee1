"""pide_check and PideKernelOperator: the run-time check of learned PIDE kernels."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from nobackstep_tutorial import (
    PideKernelOperator,
    UntrustedKernelWarning,
    load_pretrained,
    pide_f,
    pide_held_out_functions,
    pide_kernel_residual,
    pide_relative_residual,
    richardson_pide_kernel,
    solve_pide_kernel,
    triangle_relative_l2,
)

X = np.linspace(0, 1, 101)


def _accurate(f: np.ndarray, g: np.ndarray, x: np.ndarray = X) -> np.ndarray:
    """Fourth-order kernels of f and g given as functions of the grid."""
    fine = np.linspace(0, 1, 2 * x.size - 1)
    return richardson_pide_kernel(
        solve_pide_kernel(f(x), x, g=g(x)), solve_pide_kernel(f(fine), fine, g=g(fine))
    )


@pytest.fixture(scope="module")
def held_out():
    """Bumps with a non-zero g: f, g and accurate kernels on X."""

    def plants(grid):
        return pide_held_out_functions(grid, "bumps_with_g", 6, seed=4)

    sample = plants(X)
    kernel = _accurate(lambda grid: plants(grid).f, lambda grid: plants(grid).g)
    return sample.f, sample.g, kernel


def test_residual_vanishes_at_the_kernel_and_estimates_the_error(held_out) -> None:
    f, g, kernel = held_out
    assert np.all(pide_relative_residual(kernel, f, X, g) < 3e-5)
    trapezoid = solve_pide_kernel(f, X, g=g)
    error = triangle_relative_l2(trapezoid, kernel)
    estimate = pide_relative_residual(trapezoid, f, X, g)
    assert np.all(error > 1e-5) and np.all((estimate > 0.3 * error) & (estimate < 2 * error))
    residual = pide_kernel_residual(trapezoid, f, X, g)
    assert residual.shape == f.shape and np.all(np.triu(residual, 1) == 0)


def test_residual_converges_at_fourth_order() -> None:
    errors = []
    for n in (41, 81, 161):
        x = np.linspace(0, 1, n)
        f = pide_f(x, 5.0, 4.0)
        g = 2 * np.sin(3 * x)
        kernel = _accurate(
            lambda grid: pide_f(grid, 5.0, 4.0), lambda grid: 2 * np.sin(3 * grid), x
        )
        errors.append(pide_relative_residual(kernel, f, x, g))
    slopes = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(slopes > 3.5), slopes


def test_residual_of_zero_plant_and_zero_kernel() -> None:
    zero = np.zeros((101, 101))
    assert pide_relative_residual(zero, zero, X) == 0.0
    assert pide_relative_residual(zero, pide_f(X, 4.0, 4.0), X) == np.inf


def test_residual_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="kernel"):
        pide_relative_residual(np.zeros((100, 100)), np.zeros((101, 101)), X)
    with pytest.raises(ValueError, match=r"non-finite|NaN"):
        pide_relative_residual(np.full((101, 101), np.nan), np.zeros((101, 101)), X)


@pytest.fixture(scope="module")
def operator() -> PideKernelOperator:
    op = load_pretrained("f_to_k_paper")
    assert isinstance(op, PideKernelOperator)
    return op


def _silent(call):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return call()


def test_accurate_answer_is_silent_and_g_none_is_g_zero(operator) -> None:
    f = pide_f(X, np.array([3.5, 5.0]), np.array([4.0, 5.5]))
    k_hat = _silent(lambda: operator(f))
    assert np.array_equal(k_hat, _silent(lambda: operator(f, g=np.zeros((2, 101)))))
    assert triangle_relative_l2(_silent(lambda: operator(f[1], None)), k_hat[1]) < 1e-6
    assert np.all(np.triu(k_hat, 1) == 0)


def test_wrong_answer_warns_check_false_skips_and_fallback_solves(operator) -> None:
    # A signed product: the paper's f_to_k never saw a negative amplitude.
    f = -pide_f(X, 4.0, 5.0, 3.0)
    with pytest.warns(UntrustedKernelWarning, match=r"relative residual up to \d"):
        wrong = operator(f)
    assert triangle_relative_l2(wrong, solve_pide_kernel(f, X)) > 0.1
    assert np.array_equal(_silent(lambda: operator(f, check=False)), wrong)
    with pytest.warns(UntrustedKernelWarning, match="returned the solver's kernel"):
        fallback = operator(np.stack([f, pide_f(X, 4.0, 5.0)]), policy="fallback")
    assert np.array_equal(fallback[0], solve_pide_kernel(f, X))
    assert triangle_relative_l2(fallback[1], operator(pide_f(X, 4.0, 5.0))) < 1e-6


def test_network_without_g_refuses_non_zero_g_and_bad_options(operator) -> None:
    f = pide_f(X, 4.0, 5.0)
    with pytest.raises(ValueError, match="g = 0 only"):
        operator(f, np.ones(101))
    with pytest.raises(ValueError, match="g must have shape"):
        operator(f, np.zeros(100))
    with pytest.raises(ValueError, match="policy"):
        operator(f, policy="ignore")
    with pytest.raises(ValueError, match="fail the kernel-equation check"):
        operator(-pide_f(X, 4.0, 5.0, 3.0), policy="raise")
    with pytest.raises(ValueError, match="check"):
        operator(f, check="no")


def test_the_check_runs_on_a_subgrid_or_the_whole_grid(operator) -> None:
    f = np.stack([-pide_f(X, 4.0, 5.0, 3.0), pide_f(X, 4.0, 5.0)])
    assert operator.check_stride == 2
    whole = dataclasses.replace(operator, check_stride=1)
    for op in (operator, whole):
        with pytest.warns(UntrustedKernelWarning, match="1 of 2 kernels fail"):
            op(f)
