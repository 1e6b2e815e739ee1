"""The PIDE simulator: finite-time convergence, open-loop growth, order, 1-D limit, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from nobackstep_tutorial import (
    chebyshev_beta,
    pide_f,
    pide_kernel_controller,
    simulate,
    simulate_pide,
    solve_pide_kernel,
)


def residual_after_one(n: int) -> tuple[float, float]:
    x = np.linspace(0, 1, n)
    f = pide_f(x, 6.0, 6.0)
    trajectory = simulate_pide(
        f, x, np.sin(np.pi * x) ** 3 + x, 2.0, kernel=solve_pide_kernel(f, x)
    )
    norms = trajectory.l2()
    return float(norms[trajectory.t >= 1.02].max() / norms[0]), float(norms.max() / norms[0])


def test_exact_kernel_reaches_zero_by_t_equals_one_at_second_order() -> None:
    residuals = np.array([residual_after_one(n)[0] for n in (101, 201, 401)])
    assert residuals[-1] < 1e-4
    assert np.all(np.log2(residuals[:-1] / residuals[1:]) > 1.8), residuals


def test_open_loop_grows() -> None:
    x = np.linspace(0, 1, 101)
    trajectory = simulate_pide(pide_f(x, 6.0, 6.0), x, np.ones_like(x), 5.0)
    norms = trajectory.l2()
    assert np.all(trajectory.U[1:] == 0.0)
    assert norms[-1] > 20 * norms[0]


def test_f_zero_is_the_one_dimensional_simulator() -> None:
    x = np.linspace(0, 1, 101)
    beta = chebyshev_beta(x, 3.0)
    u0 = np.sin(np.pi * x) ** 3
    for dt in (None, 0.4 * x[1]):
        one = simulate(beta, x, u0, 1.3, dt=dt)
        two = simulate_pide(np.zeros((101, 101)), x, u0, 1.3, g=beta, dt=dt)
        assert np.allclose(one.u, two.u, atol=1e-12)


@pytest.mark.parametrize("courant", [1.0, 0.5, 0.3])
def test_scheme_is_second_order(courant: float) -> None:
    def final_state(n: int) -> np.ndarray:
        x = np.linspace(0, 1, n)
        g = np.cos(2 * x)
        return simulate_pide(
            pide_f(x, 5.0, 4.0), x, np.sin(np.pi * x) ** 3, 1.5, g=g, dt=courant / (n - 1)
        ).u[-1]

    reference = final_state(641)
    errors = [np.abs(final_state(n) - reference[:: 640 // (n - 1)]).max() for n in (81, 161)]
    assert np.log2(errors[0] / errors[1]) > 1.8, errors


def test_controller_callable_and_kernel_agree() -> None:
    x = np.linspace(0, 1, 51)
    f = pide_f(x, 4.0, 5.0)
    kernel = solve_pide_kernel(f, x)
    u0 = 1 + x
    by_kernel = simulate_pide(f, x, u0, 1.0, kernel=kernel)
    by_callable = simulate_pide(f, x, u0, 1.0, controller=pide_kernel_controller(kernel, x))
    assert np.array_equal(by_kernel.u, by_callable.u)
    assert by_kernel.u.shape == (by_kernel.t.size, 51)
    assert np.array_equal(by_kernel.U, by_kernel.u[:, -1])


def test_feedback_solves_for_the_boundary_value() -> None:
    x = np.linspace(0, 1, 21)
    kernel = solve_pide_kernel(pide_f(x, 4.0, 5.0), x)
    control = pide_kernel_controller(kernel, x)
    u = np.cos(x)
    u_with_bc = u.copy()
    u_with_bc[-1] = control(0.0, u)
    weights = np.full(21, x[1])
    weights[[0, -1]] = x[1] / 2
    assert control(0.0, u_with_bc) == pytest.approx(float(weights @ (kernel[-1] * u_with_bc)))


def test_bad_input_is_refused() -> None:
    x = np.linspace(0, 1, 21)
    f = pide_f(x, 4.0, 5.0)
    u0 = np.ones(21)
    with pytest.raises(ValueError, match="Courant"):
        simulate_pide(f, x, u0, 1.0, dt=2 * x[1])
    with pytest.raises(ValueError, match="not both"):
        simulate_pide(f, x, u0, 1.0, kernel=f, controller=lambda t, u: 0.0)
    with pytest.raises(ValueError, match="u0"):
        simulate_pide(f, x, np.ones(20), 1.0)
    with pytest.raises(ValueError, match="shape"):
        simulate_pide(np.zeros((21, 20)), x, u0, 1.0)
    with pytest.raises(ValueError, match="t_end"):
        simulate_pide(f, x, u0, -1.0)
    with pytest.raises(ValueError, match="too large"):
        simulate_pide(np.zeros((21, 21)), x, u0, 1.0, g=np.full(21, 60.0))
