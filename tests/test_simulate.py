"""The plant simulator: finite-time convergence, open-loop growth, order and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from nobackstep_tutorial import chebyshev_beta, simulate, solve_kernel


def closed_loop(n: int, gamma: float = 7.35):
    x = np.linspace(0, 1, n)
    beta = chebyshev_beta(x, gamma)
    kernel = solve_kernel(beta, x, "richardson")
    return simulate(beta, x, np.sin(np.pi * x) ** 3 + x, 2.0, kernel=kernel)


def residual_after_one(trajectory) -> float:
    late = trajectory.t >= 1.02
    return float(trajectory.l2()[late].max() / trajectory.l2()[0])


def test_exact_kernel_reaches_zero_by_t_equals_one() -> None:
    trajectory = closed_loop(1001)
    assert trajectory.l2().max() > 1.0  # the transient is real
    assert residual_after_one(trajectory) < 1e-4


def test_finite_time_residual_is_second_order() -> None:
    residuals = [residual_after_one(closed_loop(n)) for n in (101, 201, 401)]
    slopes = -np.diff(np.log(residuals)) / np.log(2.0)
    assert np.all(slopes > 1.8), residuals


@pytest.mark.parametrize("gamma", [3.0, 7.35])
def test_open_loop_grows(gamma: float) -> None:
    x = np.linspace(0, 1, 201)
    trajectory = simulate(chebyshev_beta(x, gamma), x, np.ones_like(x), 6.0)
    norms = trajectory.l2()
    assert np.all(trajectory.U[1:] == 0.0)
    assert norms[-1] > 2.0 * norms[0]


@pytest.mark.parametrize("courant", [1.0, 0.5, 0.3])
def test_scheme_is_second_order(courant: float) -> None:
    def final_state(n: int):
        x = np.linspace(0, 1, n)
        return simulate(
            chebyshev_beta(x, 3.0), x, np.sin(np.pi * x) ** 3, 1.5, dt=courant / (n - 1)
        ).u[-1]

    reference = final_state(1601)
    errors = [np.max(np.abs(final_state(n) - reference[:: 1600 // (n - 1)])) for n in (101, 201)]
    assert np.log2(errors[0] / errors[1]) > 1.8, errors


def test_trajectory_shapes_and_boundary_values() -> None:
    x = np.linspace(0, 1, 51)
    beta = chebyshev_beta(x, 3.0)
    trajectory = simulate(beta, x, x.copy(), 0.5, kernel=solve_kernel(beta, x))
    assert trajectory.u.shape == (trajectory.t.size, 51)
    assert trajectory.t[0] == 0.0 and trajectory.t[-1] == pytest.approx(0.5)
    assert np.array_equal(trajectory.U, trajectory.u[:, -1])
    assert trajectory.l2().shape == trajectory.t.shape


def test_controller_callable_sees_the_new_state() -> None:
    x = np.linspace(0, 1, 51)
    seen = []

    def controller(t: float, u: np.ndarray) -> float:
        seen.append((t, u.copy()))
        return 0.25

    trajectory = simulate(np.zeros(51), x, np.zeros(51), 0.1, controller=controller)
    assert len(seen) == trajectory.t.size - 1
    assert np.all(trajectory.U[1:] == 0.25)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.08}, "Courant"),
        ({"dt": -1.0}, "positive"),
        ({"kernel": np.zeros(21), "controller": lambda t, u: 0.0}, "not both"),
        ({"kernel": np.zeros(20)}, "length 21"),
    ],
)
def test_bad_arguments_raise(kwargs, message: str) -> None:
    x = np.linspace(0, 1, 21)
    with pytest.raises(ValueError, match=message):
        simulate(np.ones(21), x, np.zeros(21), 1.0, **kwargs)


def test_bad_initial_state_and_time_raise() -> None:
    x = np.linspace(0, 1, 21)
    with pytest.raises(ValueError, match="non-finite"):
        simulate(np.ones(21), x, np.full(21, np.inf), 1.0)
    with pytest.raises(ValueError, match="t_end"):
        simulate(np.ones(21), x, np.zeros(21), 0.0)
