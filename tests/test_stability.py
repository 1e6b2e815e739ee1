"""Chapter 4 tools: the residual delta, Lemma 3, the Lyapunov functional and the certificates."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import (
    Certificate,
    best_lyapunov_weight,
    certificate,
    certified_feedback,
    certify,
    chebyshev_beta,
    closed_loop_growth_rate,
    compatible_state,
    delta_from_error,
    inverse_kernel,
    kernel_residual,
    lyapunov_decay_rate,
    lyapunov_functional,
    simulate,
    solve_kernel,
    target_state,
)
from nobackstep_tutorial.grids import convolve
from nobackstep_tutorial.transport import bounds

X = np.linspace(0, 1, 401)
BETA = chebyshev_beta(X, 3.0)


def test_residual_is_delta_of_the_kernel_error() -> None:
    exact = solve_kernel(BETA, X)  # solves the discrete equation: zero residual
    error = 0.1 * np.cos(5 * X) + 0.05
    by_error = delta_from_error(BETA, error, X)
    assert np.max(np.abs(kernel_residual(BETA, exact - error, X) - by_error)) < 1e-12
    # Against the fourth-order kernel the identity holds to the O(h^2) of the quadrature.
    fine = solve_kernel(BETA, X, "richardson")
    assert np.max(np.abs(kernel_residual(BETA, fine - error, X) - by_error)) < 1e-3


def test_residual_is_batched_and_zero_for_the_exact_kernel() -> None:
    betas = chebyshev_beta(X, np.array([2.0, 5.0, 9.0]))
    assert kernel_residual(betas, solve_kernel(betas, X), X).shape == (3, X.size)
    assert np.max(np.abs(kernel_residual(betas, solve_kernel(betas, X), X))) < 1e-11


def test_delta_obeys_the_paper_bound() -> None:
    error = 0.2 * np.sin(11 * X)
    delta = delta_from_error(BETA, error, X)
    assert np.max(np.abs(delta)) <= (1 + np.max(np.abs(BETA))) * np.max(np.abs(error))


def test_inverse_kernel_of_the_exact_kernel_is_minus_beta() -> None:
    exact = solve_kernel(BETA, X, "richardson")
    assert np.max(np.abs(inverse_kernel(BETA, exact, X) + BETA)) < 1e-3


def test_inverse_kernel_solves_lemma_3_and_obeys_its_bound() -> None:
    exact = solve_kernel(BETA, X, "richardson")
    eps = 0.05
    kernel_hat = exact + eps * np.cos(4 * X)
    l_hat = inverse_kernel(BETA, kernel_hat, X)
    delta = kernel_residual(BETA, kernel_hat, X)
    h = X[1]
    lemma_3 = -BETA + delta + convolve(delta, l_hat, h)
    assert np.max(np.abs(lemma_3 - l_hat)) < 1e-3
    bound = bounds.inverse_kernel_bound(np.max(np.abs(BETA)), eps, X)
    assert np.all(np.abs(l_hat) <= bound)
    # u = w + l * w inverts w = u - k * u (to the quadrature's second order).
    u = np.sin(np.pi * X) + X
    w = u - convolve(kernel_hat, u, h)
    assert np.max(np.abs(w + convolve(l_hat, w, h) - u)) < 1e-3


def test_lyapunov_functional_closed_form_and_bad_weight() -> None:
    c = 2.0
    assert lyapunov_functional(np.ones_like(X), X, c) == pytest.approx(np.expm1(c) / c, rel=1e-5)
    with pytest.raises(ValueError, match="positive"):
        lyapunov_functional(np.ones_like(X), X, 0.0)


def test_lyapunov_rate_matches_paper_rate_for_constant_delta() -> None:
    # |delta| = dbar everywhere: c - dbar^2 (e^c - 1) / c, just above the paper's c*.
    dbar, c = 0.3, 2.0
    rate = lyapunov_decay_rate(np.full_like(X, dbar), X, c)
    assert rate == pytest.approx(c - dbar**2 * np.expm1(c) / c, rel=1e-5)
    eps, B = dbar / 7.0, 6.0
    assert rate >= bounds.decay_rate(eps, B, c)


def test_best_weight_maximizes_the_lyapunov_rate() -> None:
    delta = 0.4 * np.cos(3 * X)
    c, rate = best_lyapunov_weight(delta, X)
    for other in (0.5 * c, 0.9 * c, 1.1 * c, 2 * c):
        assert lyapunov_decay_rate(delta, X, other) <= rate + 1e-12


def test_lyapunov_decay_along_a_simulation() -> None:
    x = np.linspace(0, 1, 801)
    beta = chebyshev_beta(x, 7.35)
    kernel_hat = solve_kernel(beta, x, "richardson") + 0.05 * np.cos(3 * x)
    u0 = compatible_state(np.sin(np.pi * x) ** 3 + x, kernel_hat, x)
    w0 = target_state(simulate(beta, x, u0, x[1], kernel=kernel_hat), kernel_hat)[0]
    assert abs(w0[-1]) < 1e-12
    run = simulate(beta, x, u0, 3.0, kernel=kernel_hat)
    delta = kernel_residual(beta, kernel_hat, x)
    c, rate = best_lyapunov_weight(delta, x)
    V = lyapunov_functional(target_state(run, kernel_hat), x, c)
    assert rate > 0
    assert np.all(V <= V[0] * np.exp(-rate * run.t))


def test_certificate_accepts_a_stable_kernel_and_never_overstates_the_rate() -> None:
    x = np.linspace(0, 1, 801)
    beta = chebyshev_beta(x, 7.35)
    kernel_hat = solve_kernel(beta, x, "richardson") + 0.2
    result = certificate(beta, kernel_hat, x)
    assert isinstance(result, Certificate) and result.certified
    assert result.delta_l1 < 1
    true_rate = -closed_loop_growth_rate(beta, kernel_hat, x)
    assert 0 < result.decay_rate <= true_rate
    assert certify(beta, kernel_hat, x) == result.decay_rate


def test_certificate_rejects_an_unstable_kernel() -> None:
    beta = BETA
    kernel_hat = solve_kernel(beta, X, "richardson") + 0.6
    assert closed_loop_growth_rate(beta, kernel_hat, X) > 0
    assert certify(beta, kernel_hat, X) is None
    assert certificate(beta, kernel_hat, X).method == "none"


def test_certificate_can_be_inconclusive_for_a_stable_kernel() -> None:
    # Negative delta with ||delta||_1 > 1 can still be stable: the test is only sufficient.
    beta = np.zeros_like(X)
    kernel_hat = -3.0 * np.ones_like(X)  # beta = 0, so delta = k_hat = -3
    assert closed_loop_growth_rate(beta, kernel_hat, X) < 0
    assert certify(beta, kernel_hat, X) is None


def test_exact_kernel_is_certified_with_a_large_rate() -> None:
    rate = certify(BETA, solve_kernel(BETA, X, "richardson"), X)
    assert rate is not None and rate > 5


@settings(max_examples=25, deadline=None)
@given(
    amplitude=st.floats(0.01, 1.5),
    frequency=st.floats(0.0, 20.0),
    offset=st.floats(-1.0, 1.0),
)
def test_lyapunov_certificate_implies_small_gain(amplitude, frequency, offset) -> None:
    x = np.linspace(0, 1, 201)
    delta = amplitude * (np.cos(frequency * x) + offset)
    _, rate = best_lyapunov_weight(delta, x)
    l1 = np.sum(np.abs(delta)) * x[1]
    if rate > 0:
        assert l1 < 1 + 1e-3
    result = certificate(np.zeros_like(x), delta, x)  # beta = 0: delta = k_hat
    if result.certified:
        assert result.decay_rate <= -closed_loop_growth_rate(np.zeros_like(x), delta, x) + 1e-6


class Corrupted:
    """A stand-in learned operator: the exact kernel plus a fixed error."""

    def __init__(self, x, error):
        self.x, self.error = x, error

    def __call__(self, beta):
        return solve_kernel(beta, self.x, "richardson") + self.error


def test_certified_feedback_falls_back_to_the_solver() -> None:
    good = certified_feedback(BETA, X, Corrupted(X, 0.01 * np.ones_like(X)))
    bad = certified_feedback(BETA, X, Corrupted(X, 0.6 * np.ones_like(X)))
    assert good.source == "learned" and good.certified_rate is not None
    assert bad.source == "solver" and bad.certified_rate is None
    run = simulate(BETA, X, np.sin(np.pi * X) ** 3 + X, 2.0, controller=bad)
    assert run.l2()[run.t >= 1.02].max() < 1e-3 * run.l2()[0]
    assert bad(0.0, np.ones_like(X)) == pytest.approx(np.trapezoid(solve_kernel(BETA, X), X))


def test_certified_feedback_treats_a_broken_network_as_uncertified() -> None:
    broken = certified_feedback(BETA, X, lambda beta: np.full_like(beta, np.inf))
    assert broken.source == "solver"
    with pytest.raises(ValueError, match="shape"):
        certified_feedback(BETA, X, lambda beta: beta[:-1])


def test_bad_inputs_raise() -> None:
    with pytest.raises(ValueError, match="kernel_hat"):
        kernel_residual(BETA, np.ones(5), X)
    with pytest.raises(ValueError, match="non-finite"):
        certify(BETA, np.full_like(X, np.nan), X)
    with pytest.raises(ValueError, match="one beta"):
        certificate(np.stack([BETA, BETA]), np.stack([BETA, BETA]), X)
