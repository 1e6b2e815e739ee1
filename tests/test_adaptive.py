"""The adaptive loop: known-beta sanity, projection, regulation, order, determinism, bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from nobackstep_tutorial import (
    chebyshev_beta,
    closed_loop_growth_rate,
    simulate,
    simulate_adaptive,
    solve_kernel,
    validation,
)
from nobackstep_tutorial.adaptive.laws import project_to_ball
from nobackstep_tutorial.adaptive.loop import MAX_STEPS
from nobackstep_tutorial.grids import integrate

DESIGNS = ("passive", "lyapunov")
# Gains that regulate the book's gamma = 3 plant from beta_hat = 0 (Chapter 7).
SETTINGS = {
    "passive": {"design": "passive", "gain": 5.0, "damping": 10.0},
    "lyapunov": {"design": "lyapunov", "gain": 0.5, "weight": 6.0},
}


def grid_and_plant(n: int = 101, gamma: float = 3.0):
    x = np.linspace(0, 1, n)
    return x, chebyshev_beta(x, gamma)


@pytest.mark.parametrize("design", DESIGNS)
def test_known_beta_and_zero_gain_reproduce_the_plain_closed_loop(design: str) -> None:
    x, beta = grid_and_plant()
    u0 = np.sin(np.pi * x) ** 3 + x
    plain = simulate(beta, x, u0, 2.5, kernel=solve_kernel(beta, x))
    adaptive = simulate_adaptive(
        beta, x, u0, 2.5, beta_hat0=beta, gain=0.0, design=design, check=True
    )
    np.testing.assert_allclose(adaptive.u, plain.u, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(adaptive.t, plain.t)
    assert np.all(adaptive.beta_hat == beta)
    assert adaptive.kernel_calls == plain.t.size  # t = 0 and every step
    assert np.max(adaptive.residual_sup) < 1e-12  # the solver solves the discrete equation


@pytest.mark.parametrize("design", DESIGNS)
def test_regulation_from_zero_estimate_on_an_unstable_plant(design: str) -> None:
    x, beta = grid_and_plant()
    assert closed_loop_growth_rate(beta, np.zeros_like(x), x) > 0.5  # open-loop unstable
    run = simulate_adaptive(beta, x, np.ones_like(x), 20.0, store_every=10, **SETTINGS[design])
    norms = run.l2()
    assert norms[-1] < 1e-6 * norms[0]
    assert np.max(np.abs(run.beta_hat)) <= 6.0
    # Regulation without identification: the estimate moved, but is still far from beta.
    error = run.estimate_error()
    assert 0.1 * error[0] < error[-1] < 0.9 * error[0]


def test_frozen_kernel_does_not_regulate() -> None:
    x, beta = grid_and_plant()
    run = simulate_adaptive(
        beta, x, np.ones_like(x), 10.0, kernel_every=None, store_every=10, **SETTINGS["passive"]
    )
    assert run.kernel_calls == 1 and np.all(run.kernel == 0.0)  # the kernel of beta_hat = 0
    assert run.l2()[-1] > 100 * run.l2()[0]
    assert np.any(run.beta_hat[-1] != 0.0)  # the estimate still learned


@pytest.mark.parametrize("design", DESIGNS)
def test_projection_keeps_the_estimate_in_the_ball(design: str) -> None:
    x, beta = grid_and_plant()
    gain = 50.0 if design == "passive" else 20.0
    run = simulate_adaptive(
        beta, x, np.ones_like(x), 4.0, design=design, gain=gain, bound=2.0, store_every=5
    )
    assert np.max(np.abs(run.beta_hat)) <= 2.0
    assert np.isclose(np.max(np.abs(run.beta_hat)), 2.0)  # the projection was active


def test_project_to_ball_is_the_pointwise_clip() -> None:
    values = np.array([-7.0, -6.0, 0.5, 6.0, 9.0])
    projected = project_to_ball(values.copy(), 6.0)
    np.testing.assert_array_equal(projected, [-6.0, -6.0, 0.5, 6.0, 6.0])


def test_identifier_lyapunov_function_never_increases() -> None:
    """``V = ||u - u_hat||^2 / 2 + ||beta - beta_hat||^2 / (2 gamma)`` is non-increasing."""
    x, beta = grid_and_plant(201)
    gain = 5.0
    u0 = np.sin(np.pi * x) ** 4  # smooth, and zero at the inlet like the control at t = 0
    run = simulate_adaptive(beta, x, u0, 6.0, design="passive", gain=gain, damping=1.0)
    h = x[1]
    value = 0.5 * integrate((run.u - run.u_hat) ** 2, h) + integrate(
        (beta - run.beta_hat) ** 2, h
    ) / (2 * gain)
    assert value[-1] < 0.5 * value[0]
    assert np.max(np.diff(value)) <= 1e-12 * value[0], np.max(np.diff(value))


@pytest.mark.parametrize("design", DESIGNS)
def test_the_loop_is_second_order(design: str) -> None:
    def final(n: int) -> tuple[np.ndarray, np.ndarray]:
        x, beta = grid_and_plant(n)
        run = simulate_adaptive(
            beta, x, np.sin(np.pi * x) ** 4, 2.0, store_every=n - 1, **SETTINGS[design]
        )
        return run.u[-1], run.beta_hat[-1]

    reference = final(801)
    errors = []
    for n in (51, 101, 201):
        state, estimate = final(n)
        every = 800 // (n - 1)
        errors.append(
            max(
                np.max(np.abs(state - reference[0][::every])),
                np.max(np.abs(estimate - reference[1][::every])),
            )
        )
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.8), (errors, orders)


def test_runs_are_deterministic_and_subsampling_stores_the_same_rows() -> None:
    x, beta = grid_and_plant()
    u0 = np.ones_like(x)
    first = simulate_adaptive(beta, x, u0, 3.0, **SETTINGS["passive"])
    second = simulate_adaptive(beta, x, u0, 3.0, **SETTINGS["passive"])
    sparse = simulate_adaptive(beta, x, u0, 3.0, store_every=6, **SETTINGS["passive"])
    for name in ("u", "beta_hat", "kernel", "u_hat", "residual"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    np.testing.assert_array_equal(sparse.u, first.u[::6])
    np.testing.assert_array_equal(sparse.beta_hat, first.beta_hat[::6])
    np.testing.assert_array_equal(sparse.t, first.t[::6])
    np.testing.assert_array_equal(first.U, first.u[:, -1])
    # k_hat(0) = 0 (beta_hat(0) = 0): the kernel error starts at the true kernel's size.
    assert first.kernel_error()[0] == np.max(np.abs(solve_kernel(beta, x)))
    assert first.estimate_error()[0] == np.sqrt(integrate(beta**2, x[1]))


def test_kernel_every_recomputes_less_often() -> None:
    x, beta = grid_and_plant()
    run = simulate_adaptive(
        beta, x, np.ones_like(x), 3.0, kernel_every=10, check=True, **SETTINGS["passive"]
    )
    steps = run.t.size - 1
    assert run.kernel_calls == 1 + steps // 10
    np.testing.assert_allclose(run.kernel_t, np.arange(run.kernel_calls) * 10 * run.dt)
    assert run.check_seconds > 0 and run.kernel_seconds > 0


def test_a_callable_kernel_map_matches_the_solver_and_its_warnings_are_counted() -> None:
    x, beta = grid_and_plant()
    u0 = np.ones_like(x)
    calls = []

    def noisy_solver(beta_hat: np.ndarray) -> np.ndarray:
        calls.append(1)
        if len(calls) % 2 == 0:  # the package's warnings (validation.warn) are counted
            validation.warn("not trustworthy here", UserWarning, stacklevel=2)
        return solve_kernel(beta_hat, x)

    reference = simulate_adaptive(beta, x, u0, 2.0, **SETTINGS["passive"])
    with pytest.warns(UserWarning, match="not trustworthy here") as record:
        run = simulate_adaptive(beta, x, u0, 2.0, kernel_map=noisy_solver, **SETTINGS["passive"])
    assert len([w for w in record if "not trustworthy" in str(w.message)]) == 1  # once
    np.testing.assert_array_equal(run.u, reference.u)
    assert run.kernel_warnings == (("UserWarning", "not trustworthy here", len(calls) // 2),)


def test_other_warnings_of_a_kernel_map_pass_through_untouched() -> None:
    x, beta = grid_and_plant()
    filters = list(warnings.filters)

    def plain(beta_hat: np.ndarray) -> np.ndarray:
        warnings.warn("plain warning", RuntimeWarning, stacklevel=2)
        return solve_kernel(beta_hat, x)

    with pytest.warns(RuntimeWarning, match="plain warning"):
        run = simulate_adaptive(beta, x, np.ones_like(x), 0.1, kernel_map=plain)
    assert run.kernel_warnings == ()
    assert warnings.filters == filters  # the library left the global filters alone


def test_the_check_is_on_for_callables_and_off_for_the_solver_by_default() -> None:
    x, beta = grid_and_plant()
    u0 = np.ones_like(x)
    solver = simulate_adaptive(beta, x, u0, 1.0)
    assert np.all(np.isnan(solver.residual)) and solver.check_seconds == 0.0
    callable_map = simulate_adaptive(beta, x, u0, 1.0, kernel_map=lambda b: solve_kernel(b, x))
    assert np.all(callable_map.residual_sup < 1e-12) and callable_map.check_seconds > 0
    off = simulate_adaptive(beta, x, u0, 1.0, kernel_map=lambda b: solve_kernel(b, x), check=False)
    assert np.all(np.isnan(off.residual_sup))
    # A wrong kernel shows in the residual: half the solver's kernel.
    wrong = simulate_adaptive(beta, x, u0, 1.0, kernel_map=lambda b: 0.5 * solve_kernel(b, x))
    assert np.max(wrong.residual_sup) > 0.1


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"gain": -1.0}, "gain must be non-negative"),
        ({"gain": np.inf}, "gain must be non-negative"),
        ({"damping": -0.5}, "damping must be non-negative"),
        ({"weight": 0.0}, "weight must be positive"),
        ({"bound": np.nan}, "bound must be positive"),
        ({"design": "swapping"}, "unknown design"),
        ({"kernel_map": "network"}, "kernel_map must be 'solver' or a callable"),
        ({"kernel_map": 3.0}, "kernel_map must be 'solver' or a callable"),
        ({"beta_hat0": np.full(101, 6.5)}, "beta_hat0 lies outside the ball"),
        ({"beta_hat0": np.zeros(100)}, "beta_hat0 must have the grid's length"),
        ({"beta_hat0": np.zeros((2, 101))}, "beta_hat0 must have shape"),
        ({"kernel_every": 0}, "kernel_every must be a positive integer"),
        ({"kernel_every": 2.5}, "kernel_every must be a positive integer"),
        ({"store_every": None}, "store_every must be a positive integer"),
        ({"store_every": 7}, "must divide"),
        ({"check": "yes"}, "check must be True, False or None"),
        ({"dt": 0.02}, "Courant number"),
        ({"t_end": -1.0}, "t_end must be positive"),
        ({"t_end": 1e9}, "more than the 20,000,000 a simulation may take"),
        ({"t_end": 6e4}, f"at most {MAX_STEPS}"),
        ({"t_end": 1e4}, "raise store_every"),
        ({"u0": np.ones(50)}, "u0 must have the grid's length"),
        ({"u0": np.full(101, np.nan)}, "u0 contains non-finite"),
        ({"x": np.linspace(0, 2, 101)}, "uniform on"),
        ({"kernel_map": lambda b: np.zeros(50)}, "kernel_map returned shape"),
        ({"kernel_map": lambda b: np.full_like(b, np.nan)}, "kernel_map returned non-finite"),
    ],
)
def test_bad_input_raises_a_clear_error(changes: dict, message: str) -> None:
    x, beta = grid_and_plant()
    arguments = {"beta": beta, "x": x, "u0": np.ones_like(x), "t_end": 1.0, **changes}
    with pytest.raises(ValueError, match=message):
        simulate_adaptive(**arguments)


def test_a_kernel_map_failing_later_is_caught_at_its_time() -> None:
    x, beta = grid_and_plant()
    calls = []

    def failing(beta_hat: np.ndarray) -> np.ndarray:
        calls.append(1)
        return solve_kernel(beta_hat, x) if len(calls) < 30 else np.full_like(beta_hat, np.inf)

    with pytest.raises(ValueError, match=r"non-finite values at t = 0\.29"):
        simulate_adaptive(beta, x, np.ones_like(x), 1.0, kernel_map=failing)


def test_a_diverging_loop_is_reported() -> None:
    x, beta = grid_and_plant(gamma=7.35)
    with pytest.raises(ValueError, match="u0 has values up to 1e"):  # refused up front
        simulate_adaptive(beta, x, np.full_like(x, 1e290), 40.0, kernel_every=None, store_every=100)
    with pytest.raises(ValueError, match="left the float64 range"), np.errstate(all="ignore"):
        simulate_adaptive(beta, x, np.full_like(x, 1e99), 400.0, kernel_every=None, store_every=100)
