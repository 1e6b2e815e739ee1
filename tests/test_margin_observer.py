"""The stability margin search, the sharp uniform bound, and the outlet observer of Remark 1."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import (
    OutletObserver,
    chebyshev_beta,
    closed_loop_growth_rate,
    simulate,
    solve_kernel,
    stability_margin,
    zero_frequency_margin,
)
from nobackstep_tutorial.transport import bounds

X = np.linspace(0, 1, 401)


@pytest.mark.parametrize("B", [1.0, 4.0])
def test_margin_of_negative_constant_beta_is_the_sharp_bound(B: float) -> None:
    margin = stability_margin(np.full_like(X, -B), X)
    assert margin.epsilon == pytest.approx(bounds.sharp_epsilon(B), rel=1e-9)
    assert margin.omega == 0.0


def test_margin_without_recirculation_is_one() -> None:
    assert stability_margin(np.zeros_like(X), X).epsilon == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("gamma", [3.0, 7.35])
def test_worst_error_is_exactly_critical(gamma: float) -> None:
    beta = chebyshev_beta(X, gamma)
    margin = stability_margin(beta, X)
    assert margin.tail_bound < 1 / margin.epsilon  # the scan covered every candidate
    assert np.max(np.abs(margin.kernel_error)) == pytest.approx(margin.epsilon)
    exact = solve_kernel(beta, X)
    rates = [
        closed_loop_growth_rate(beta, exact - s * margin.kernel_error, X) for s in (0.98, 1.02)
    ]
    assert rates[0] < 0 < rates[1]
    assert margin.epsilon >= bounds.sharp_epsilon(np.max(np.abs(beta))) - 1e-12
    if margin.omega == 0.0:
        assert margin.epsilon == pytest.approx(zero_frequency_margin(beta, X), rel=1e-6)


@settings(max_examples=8, deadline=None)
@given(frequency=st.floats(0.0, 15.0), phase=st.floats(0.0, 6.3))
def test_errors_below_the_margin_are_stabilizing(frequency: float, phase: float) -> None:
    beta = chebyshev_beta(X, 3.0)
    margin = stability_margin(beta, X).epsilon
    shape = np.cos(frequency * X + phase)
    shape /= np.max(np.abs(shape))
    kernel_hat = solve_kernel(beta, X) - 0.97 * margin * shape
    assert closed_loop_growth_rate(beta, kernel_hat, X) < 0


def test_sharp_epsilon_against_epsilon_star() -> None:
    B = np.array([0.0, 1.0, 6.0, 100.0, 1e6])
    ratio = bounds.sharp_epsilon(B) / bounds.epsilon_star(B)
    assert ratio == pytest.approx(np.e * (1 + B) / (2 + B))
    assert np.all((ratio >= np.e / 2 - 1e-12) & (ratio < np.e))
    assert bounds.sharp_epsilon(0.0) == 1.0
    with pytest.raises(ValueError, match="must be finite"):
        bounds.sharp_epsilon(-1.0)


def test_sharp_epsilon_is_attained_by_constant_error() -> None:
    for B in (2.0, 6.0):
        beta = np.full_like(X, -B)
        eps = bounds.sharp_epsilon(B)
        exact = solve_kernel(beta, X)
        assert abs(closed_loop_growth_rate(beta, exact + eps, X)) < 1e-9
        assert closed_loop_growth_rate(beta, exact + 0.99 * eps, X) < 0


def test_paper_constants_limits() -> None:
    assert bounds.decay_rate(0.0, 6.0, 1.5) == 1.5
    assert bounds.overshoot(0.0, 0.0, 2.0) == pytest.approx(np.e)
    # eps = 0: M = (1 + bbar) (1 + bbar e^bbar) e^{c/2}
    assert bounds.overshoot(0.0, 6.0, 2.0) == pytest.approx(7 * (1 + 6 * np.exp(6)) * np.e)
    x = np.linspace(0, 1, 5)
    assert np.allclose(bounds.inverse_kernel_bound(6.0, 0.0, x), 6.0)
    assert bounds.inverse_kernel_bound(2.0, 0.1, 1.0) == pytest.approx(2.3 * np.exp(0.3))


def run_observer(n: int, t_end: float, courant: int = 1, **options):
    x = np.linspace(0, 1, n)
    beta = chebyshev_beta(x, 7.35)
    kernel = solve_kernel(beta, x)
    dt = x[1] / courant
    observer = OutletObserver(beta, x, kernel, dt=dt, **options)
    run = simulate(beta, x, np.sin(np.pi * x) ** 3, t_end, controller=observer, dt=dt)
    return x, observer, run


def test_observer_is_exact_from_t_equal_one() -> None:
    _, observer, run = run_observer(401, 1.3)
    assert np.max(np.abs(observer.estimate() - run.u[-1])) < 1e-12
    early = observer.estimate(0.5)
    assert np.max(np.abs(early - run.u[run.t.searchsorted(0.5)])) > 1e-2  # unknown u0


def test_observer_based_control_reaches_zero_by_t_equal_two() -> None:
    _, _, run = run_observer(801, 3.0)
    norms = run.l2()
    assert norms[run.t >= 2.02].max() < 1e-3 * norms.max()


def test_observer_uses_only_the_outlet() -> None:
    x = np.linspace(0, 1, 201)
    beta = chebyshev_beta(x, 3.0)
    kernel = solve_kernel(beta, x)
    plain = OutletObserver(beta, x, kernel)
    blind = OutletObserver(beta, x, kernel)
    rng = np.random.default_rng(0)
    for step in range(1, 400):
        u = rng.normal(size=x.size)
        garbage = np.full_like(u, np.nan)
        garbage[0] = u[0]
        assert plain(step * x[1], u) == blind(step * x[1], garbage)


def test_observer_is_second_order_for_smaller_steps() -> None:
    errors = []
    for n in (101, 201, 401):
        _, observer, run = run_observer(n, 1.5, courant=2, initial_outlet=0.0)
        errors.append(np.max(np.abs(observer.estimate()[::2] - run.u[-1])))
    slopes = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(slopes > 1.8), errors


def test_observer_bad_use_raises() -> None:
    x = np.linspace(0, 1, 101)
    beta = chebyshev_beta(x, 3.0)
    with pytest.raises(ValueError, match="integer"):
        OutletObserver(beta, x, beta, dt=0.3)
    observer = OutletObserver(beta, x, beta)
    observer(x[1], np.zeros_like(x))
    with pytest.raises(ValueError, match="next step"):
        observer(5 * x[1], np.zeros_like(x))
    with pytest.raises(ValueError, match="no observer state"):
        observer.estimate(1.0)
    observer.reset()
    assert observer.time == 0.0
