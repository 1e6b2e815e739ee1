"""The reaction-diffusion simulator, the flux observer and the approximate-kernel certificate."""

from __future__ import annotations

import numpy as np
import pytest

from nobackstep_tutorial import (
    RdCollocatedObserver,
    RdObserver,
    rd_certificate,
    rd_certify,
    rd_closed_loop_rate,
    rd_epsilon_star,
    rd_inverse_transform,
    rd_kernel_controller,
    rd_observer_gain,
    rd_observer_kernel,
    rd_transform,
    simulate_rd,
    solve_rd_kernel,
)
from nobackstep_tutorial.reaction_diffusion.stability import TARGET_RATE, rd_guaranteed_rate

PI2 = np.pi**2


def target_solution(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Three modes of w_t = w_xx, w(0) = w(1) = 0."""
    modes = {1: 1.0, 2: -0.2, 3: 0.5}
    return sum(
        c * np.exp(-((m * np.pi) ** 2) * t)[:, None] * np.sin(m * np.pi * x)[None, :]
        for m, c in modes.items()
    )


def test_open_loop_mode_grows_at_lambda_minus_pi_squared_at_second_order() -> None:
    errors = []
    for n in (41, 81, 161):
        x = np.linspace(0, 1, n)
        run = simulate_rd(np.full(n, 14.0), x, np.sin(np.pi * x), 0.5)
        exact = np.exp((14.0 - PI2) * run.t)[:, None] * np.sin(np.pi * x)
        errors.append(np.abs(run.u - exact).max() / np.abs(exact).max())
    assert np.all(np.array(errors[:-1]) / np.array(errors[1:]) > 3.8)
    assert errors[-1] < 2e-4  # the three-point Laplacian's eigenvalue error, pi^4 h^2 / 12


def test_closed_loop_with_the_exact_kernel_follows_the_target_system() -> None:
    errors = []
    for n in (51, 101, 201):
        x = np.linspace(0, 1, n)
        lam = 20.0 * np.cos(3.0 * np.arccos(x)) + 5.0
        kernel = solve_rd_kernel(lam, x, "richardson")
        u0 = rd_inverse_transform(kernel, target_solution(x, np.zeros(1))[0], x)
        run = simulate_rd(lam, x, u0, 0.5, kernel=kernel)
        w = rd_transform(kernel, run.u, x)
        difference = w - target_solution(x, run.t)
        errors.append(np.sqrt(np.sum(difference**2, axis=1) * x[1]).max())
    assert np.all(np.array(errors[:-1]) / np.array(errors[1:]) > 3.5)
    assert errors[-1] < 2e-4


def test_lambda_14_closed_loop_decays_and_open_loop_grows() -> None:
    x = np.linspace(0, 1, 101)
    lam = np.full(101, 14.0)
    u0 = np.sin(np.pi * x) + x  # u0(1) = 1: incompatible with U = 0 and with the feedback
    open_loop = simulate_rd(lam, x, u0, 1.0)
    closed = simulate_rd(lam, x, u0, 1.0, kernel=solve_rd_kernel(lam, x))
    assert open_loop.l2()[-1] > 50 * open_loop.l2()[0]
    assert closed.l2()[-1] < 1e-3 * closed.l2()[0]
    assert np.allclose(closed.U, closed.u[:, -1]) and np.all(open_loop.U[1:] == 0.0)


def test_a_callable_controller_reproduces_the_implicit_feedback() -> None:
    x = np.linspace(0, 1, 101)
    lam = np.full(101, 14.0)
    kernel = solve_rd_kernel(lam, x)
    u0 = np.sin(np.pi * x) ** 2
    implicit = simulate_rd(lam, x, u0, 1.0, kernel=kernel)
    called = simulate_rd(lam, x, u0, 1.0, controller=rd_kernel_controller(kernel, x))
    late = implicit.t > 0.1
    assert np.abs(implicit.u[late] - called.u[late]).max() < 0.05 * np.abs(u0).max()
    assert called.l2()[-1] < 1e-3 * called.l2()[0]


def test_startup_damps_what_plain_crank_nicolson_leaves() -> None:
    x = np.linspace(0, 1, 101)
    lam = np.full(101, 14.0)
    u0 = np.where(x > 0.5, 1.0, 0.0)  # a jump
    damped = simulate_rd(lam, x, u0, 0.05, dt=0.01)
    plain = simulate_rd(lam, x, u0, 0.05, dt=0.01, startup=0)
    wiggles = [np.abs(np.diff(run.u[-1], 2)).max() for run in (damped, plain)]
    assert wiggles[1] > 100 * wiggles[0]


def test_observer_error_decays_at_the_target_rate_and_the_loop_is_stable() -> None:
    x = np.linspace(0, 1, 101)
    lam = 15.0 * np.cos(3.0 * np.arccos(x)) + 8.0
    kernel = solve_rd_kernel(lam, x)
    observer = RdObserver(lam, x, kernel)
    u0 = 10.0 * x * np.sin(2 * np.pi * x)
    run = simulate_rd(lam, x, u0, 1.5, controller=observer)
    error = np.sqrt(np.sum((run.u - observer.estimates) ** 2, axis=1) * x[1])
    window = (run.t > 0.3) & (run.t < 1.0)
    rate = -np.polyfit(run.t[window], np.log(error[window]), 1)[0]
    assert abs(rate - PI2) < 0.01 * PI2
    assert run.l2()[-1] < 1e-3 * run.l2()[0] and observer.estimates.shape == run.u.shape


def test_observer_kernel_is_the_reflected_controller_kernel() -> None:
    x = np.linspace(0, 1, 61)
    lam = np.full(61, 14.0)
    controller, observer = solve_rd_kernel(lam, x), rd_observer_kernel(lam, x)
    rows, cols = np.tril_indices(61)
    assert np.allclose(observer[rows, cols], controller[60 - cols, 60 - rows])
    assert np.all(observer[-1] == 0.0)  # p(1, y) = 0
    gain = rd_observer_gain(lam, x)
    assert np.isclose(gain[0], 7.0) and gain[-1] == 0.0  # p1(0) = 1/2 int lam


def _collocated_error(n: int) -> tuple[RdCollocatedObserver, float, float]:
    x = np.linspace(0, 1, n)
    lam = 15.0 * np.cos(3.0 * np.arccos(x)) + 8.0
    kernel = solve_rd_kernel(lam, x)
    observer = RdCollocatedObserver(lam, x, kernel)
    run = simulate_rd(lam, x, 10.0 * x * np.sin(2 * np.pi * x), 1.5, controller=observer)
    error = np.sqrt(np.sum((run.u - observer.estimates) ** 2, axis=1) * x[1])
    window = (run.t > 0.3) & (run.t < 1.0)
    rate = -np.polyfit(run.t[window], np.log(error[window]), 1)[0]
    return observer, rate, run.l2()[-1] / run.l2()[0]


def test_collocated_observer_uses_the_kernel_s_last_row_and_converges() -> None:
    rates = {}
    for n in (51, 101, 201):
        observer, rates[n], decay = _collocated_error(n)
        assert decay < 1e-3
    x = np.linspace(0, 1, 201)
    kernel = solve_rd_kernel(15.0 * np.cos(3.0 * np.arccos(x)) + 8.0, x)
    assert np.array_equal(observer.gain, kernel[-1])  # p1(x) = k(1, x)
    # the error's rate tends to pi^2 at second order in h
    gaps = np.array([PI2 - rates[n] for n in (51, 101, 201)])
    assert np.all(gaps > 0) and np.all(gaps[:-1] / gaps[1:] > 3.5)
    assert gaps[-1] < 0.01 * PI2


def test_collocated_observer_needs_a_reading_and_ordered_calls() -> None:
    x = np.linspace(0, 1, 41)
    lam = np.full(41, 5.0)
    observer = RdCollocatedObserver(lam, x, solve_rd_kernel(lam, x))
    with pytest.raises(ValueError, match="no measurement"):
        observer(observer.dt, np.zeros(41))
    with pytest.raises(ValueError, match="reads the state at t = 0"):
        observer.observe(observer.dt, np.zeros(41))
    observer.observe(0.0, np.zeros(41))
    with pytest.raises(ValueError, match="expects the next step"):
        observer(2 * observer.dt, np.zeros(41))


def test_observer_refuses_steps_out_of_order() -> None:
    x = np.linspace(0, 1, 41)
    observer = RdObserver(np.full(41, 5.0), x, solve_rd_kernel(np.full(41, 5.0), x))
    with pytest.raises(ValueError, match="expects the next step"):
        observer(3 * observer.dt, np.zeros(41))


@pytest.mark.parametrize("n", [51, 101, 201])
def test_certificate_bounds_the_semi_discrete_loop(n: int) -> None:
    x = np.linspace(0, 1, n)
    lam = np.full(n, 14.0)
    kernel = solve_rd_kernel(lam, x)
    certified, actual = [], []
    for shrink in (0.0, 0.1, 0.3, 0.5, 0.8, 0.95, 1.0):
        candidate = (1.0 - shrink) * kernel
        certified.append(rd_certificate(lam, candidate, x).decay_rate)
        actual.append(-rd_closed_loop_rate(lam, candidate, x))
    certified, actual = np.array(certified), np.array(actual)
    assert np.all(certified <= actual)  # a bound for the simulated loop: no slack
    assert certified[0] > actual[0] - 50.0 * x[1] ** 4  # and a close one for the exact kernel
    assert np.all(np.isfinite(certified[:5])) and np.all(certified[5:] == -np.inf)
    assert np.isclose(actual[-1], PI2 - 14.0, atol=0.01)  # open loop: growth lam - pi^2


def test_certified_bound_holds_along_a_simulation() -> None:
    x = np.linspace(0, 1, 81)
    lam = 14.0 * np.cos(2.0 * np.arccos(x)) + 4.0
    kernel = 0.6 * solve_rd_kernel(lam, x)
    certificate = rd_certificate(lam, kernel, x)
    assert certificate.certified
    run = simulate_rd(lam, x, np.sin(np.pi * x) + x**2, 1.0, kernel=kernel, dt=x[1] / 8)
    interior = np.linalg.norm(run.u[:, 1:-1], axis=1)
    bound = certificate.overshoot * np.exp(-certificate.decay_rate * run.t) * interior[0]
    assert np.all(interior <= bound * (1 + 1e-9))


def test_a_kernel_within_the_required_accuracy_is_certified() -> None:
    x = np.linspace(0, 1, 81)
    lam = 14.0 * np.cos(2.0 * np.arccos(x))
    kernel = solve_rd_kernel(lam, x)
    xs, ys = np.meshgrid(x, x, indexing="ij")
    shape = np.tril(ys * np.cos(3.0 * xs))  # zero at y = 0; norm of the three terms below
    h = x[1]
    second = (
        np.roll(shape, -1, 0) + np.roll(shape, 1, 0) - np.roll(shape, -1, 1) - np.roll(shape, 1, 1)
    )[2:-2, 2:-2] / h**2
    diagonal = 2.0 * np.gradient(np.diag(shape), h)
    size = max(np.abs(shape).max(), np.abs(diagonal).max(), np.abs(np.tril(second, -1)).max())
    eps = 0.9 * rd_epsilon_star(14.0)
    result = rd_certificate(lam, kernel + (eps / size) * shape, x)
    assert result.certified
    assert result.perturbation_bound <= TARGET_RATE - rd_guaranteed_rate(eps, 14.0) + 0.01
    assert rd_epsilon_star(25.0) < rd_epsilon_star(14.0) < rd_epsilon_star(5.0)


def test_batched_check_takes_the_certificate_s_decision() -> None:
    x = np.linspace(0, 1, 41)
    lam = np.stack([np.full(41, 14.0), 14.0 * np.cos(2.0 * np.arccos(x)), np.full(41, 20.0)])
    kernel = solve_rd_kernel(lam, x)
    # kernels scaled from exact to far off, and one with a wrong boundary column
    factors = (1.0, 0.9, 0.8, 0.6, 0.4, 0.3, 0.2, 0.1, 0.0, 1.0)
    cases = [(lam[i % 3], f * kernel[i % 3]) for i, f in enumerate(factors)]
    cases[-1][1][:, 0] = 1e-3
    lams = np.stack([c[0] for c in cases])
    kernels = np.stack([c[1] for c in cases])
    check = rd_certify(lams, kernels, x)
    singles = [rd_certificate(a, k, x) for a, k in cases]
    assert np.array_equal(check.certified, [c.certified for c in singles])
    assert check.certified[0] and not check.certified.all()
    exact_values = np.array([c.perturbation for c in singles])
    assert np.all(check.perturbation >= exact_values - 1e-9)
    assert np.allclose(check.perturbation[check.exact], exact_values[check.exact], atol=1e-9)
    assert check.exact.any() and not check.exact.all()  # the factorization decides some
    single = rd_certify(lam[0], kernel[0], x)
    assert single.certified.shape == (1,) and single.certified[0]
    with pytest.raises(ValueError, match="must match"):
        rd_certify(lam[:2], kernel, x)
    with pytest.raises(ValueError, match="at most 1001"):
        big = np.linspace(0, 1, 1003)
        rd_certify(np.zeros(1003), np.zeros((1003, 1003)), big)


def test_certificate_needs_a_zero_boundary_column() -> None:
    x = np.linspace(0, 1, 41)
    lam = np.full(41, 5.0)
    kernel = solve_rd_kernel(lam, x)
    kernel[:, 0] = 1e-3
    assert not rd_certificate(lam, kernel, x).certified


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.1}, "too large"),
        ({"dt": -1.0}, "positive"),
        ({"startup": -1}, "startup"),
        ({"kernel": np.zeros((41, 41)), "controller": lambda t, u: 0.0}, "either kernel"),
        ({"controller": lambda t, u: float("nan")}, "returned nan"),
        ({"controller": 3.0}, "callable"),
        ({"dt": 1e-9}, "more than the 1,000,000 allowed"),
    ],
)
def test_simulator_refuses_bad_arguments(kwargs, message: str) -> None:
    x = np.linspace(0, 1, 41)
    with pytest.raises(ValueError, match=message):
        simulate_rd(np.full(41, 14.0), x, np.sin(np.pi * x), 1.0, **kwargs)


def test_simulator_refuses_bad_arrays() -> None:
    x = np.linspace(0, 1, 41)
    with pytest.raises(ValueError, match="t_end"):
        simulate_rd(np.ones(41), x, np.ones(41), 0.0)
    with pytest.raises(ValueError, match="u0"):
        simulate_rd(np.ones(41), x, np.ones(40), 1.0)
    with pytest.raises(ValueError, match="one lam"):
        simulate_rd(np.ones((2, 41)), x, np.ones(41), 1.0)
