"""The feedback law (beta, u) -> U: closed forms, Lemma 4, smooth states and data sets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import (
    chebyshev_beta,
    feedback_law,
    feedback_lipschitz_constant,
    random_smooth_functions,
    simulate,
)
from nobackstep_tutorial.transport.feedback import (
    adversarial_lipschitz,
    control_errors,
    exact_controller,
    feedback_gradients,
    lipschitz_ratios,
    local_lipschitz,
    quadrature_weights,
)

X = np.linspace(0, 1, 101)


def test_feedback_law_matches_the_closed_form_for_constant_beta() -> None:
    # beta = b: k = -b e^{bx}, so U(b, 1) = -integral_0^1 b e^{b(1-y)} dy = 1 - e^b
    for n in (101, 1001):
        x = np.linspace(0, 1, n)
        for b in (1.0, 4.0, -3.0):
            exact = 1.0 - np.exp(b)
            error = abs(feedback_law(np.full(n, b), np.ones(n), x) - exact) / abs(exact)
            assert error < (2e-4 if n == 101 else 2e-6)
            simpson = feedback_law(np.full(n, b), np.ones(n), x, rule="simpson")
            assert abs(simpson - exact) / abs(exact) < (1e-6 if n == 101 else 1e-10)


@pytest.mark.parametrize(("rule", "order"), [("trapezoid", 2), ("simpson", 4)])
def test_feedback_law_converges_at_the_rule_order(rule, order) -> None:
    # beta = b, u = e^{ay}: U = -b e^b integral_0^1 e^{(a-b)y} dy
    a, b = 2.0, 3.0
    exact = -b * np.exp(b) * (np.exp(a - b) - 1) / (a - b)
    sizes = [21, 41, 81, 161]
    errors = []
    for n in sizes:
        x = np.linspace(0, 1, n)
        errors.append(abs(feedback_law(np.full(n, b), np.exp(a * x), x, rule=rule) - exact))
    slopes = np.diff(np.log(errors)) / np.diff(np.log(np.array(sizes) - 1))
    assert np.all(np.abs(slopes + order) < 0.2)


def test_quadrature_rules() -> None:
    assert np.allclose(quadrature_weights(np.linspace(0, 1, 5)), [0.125, 0.25, 0.25, 0.25, 0.125])
    weights = quadrature_weights(np.linspace(0, 1, 5), "simpson")
    assert np.allclose(weights, np.array([1, 4, 2, 4, 1]) / 12)
    with pytest.raises(ValueError, match="odd number"):
        quadrature_weights(np.linspace(0, 1, 10), "simpson")
    with pytest.raises(ValueError, match="unknown rule"):
        quadrature_weights(np.linspace(0, 1, 5), "gauss")


@settings(max_examples=25, deadline=None)
@given(st.floats(2, 6), st.floats(-3, 3), st.floats(-3, 3), st.integers(0, 2**32 - 1))
def test_feedback_law_is_linear_in_the_state(gamma, a, b, seed) -> None:
    rng = np.random.default_rng(seed)
    beta = chebyshev_beta(X, gamma)
    u1, u2 = random_smooth_functions(X, 2, 5.0, rng)
    combined = feedback_law(beta, a * u1 + b * u2, X)
    separate = a * feedback_law(beta, u1, X) + b * feedback_law(beta, u2, X)
    assert combined == pytest.approx(separate, rel=1e-10, abs=1e-9)


def test_feedback_law_batches_and_rejects_bad_input() -> None:
    beta = chebyshev_beta(X, np.array([2.0, 3.0, 5.0]))
    u = random_smooth_functions(X, 3, 1.0, np.random.default_rng(0))
    batch = feedback_law(beta, u, X)
    assert batch.shape == (3,)
    assert batch[1] == pytest.approx(feedback_law(beta[1], u[1], X))
    with pytest.raises(ValueError, match="length"):
        feedback_law(beta, u[:, :50], X)
    with pytest.raises(ValueError, match="non-finite"):
        feedback_law(beta, np.full_like(u, np.nan), X)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.5, 6.0), st.floats(0.5, 15.0))
def test_random_pairs_respect_lemma_4(seed, B_beta, B_u) -> None:
    rng = np.random.default_rng(seed)
    beta1 = np.clip(
        rng.uniform(-1, 1) * B_beta + rng.normal(0, 0.3 * B_beta, X.size), -B_beta, B_beta
    )
    beta2 = np.clip(beta1 + rng.normal(0, 0.1 * B_beta, X.size), -B_beta, B_beta)
    u1, u2 = random_smooth_functions(X, 2, B_u * rng.uniform(0.1, 1, 2), rng)
    ratio = lipschitz_ratios(beta1[None], u1[None], beta2[None], u2[None], X)
    assert ratio[0] <= feedback_lipschitz_constant(B_beta, B_u)


def test_local_lipschitz_constant_for_constant_inputs() -> None:
    # beta = B, u = B_u: dU/du sums to e^B - 1, and a uniform change of beta moves U by
    # B_u integral_0^1 (1 + B x) e^{B x} dx = B_u e^B; all gradient entries share a sign.
    B, B_u = 2.0, 1.5
    x = np.linspace(0, 1, 401)
    grad_beta, grad_u = feedback_gradients(np.full(x.size, B), np.full(x.size, B_u), x)
    assert np.all(grad_beta <= 0) and np.all(grad_u <= 0)
    expected = (np.exp(B) - 1) + B_u * np.exp(B)
    assert local_lipschitz(np.full(x.size, B), np.full(x.size, B_u), x) == pytest.approx(
        expected, rel=1e-4
    )


def test_adversarial_search_stays_below_the_lemma_and_pairs_agree() -> None:
    x = np.linspace(0, 1, 51)
    result = adversarial_lipschitz(x, 3.0, 5.0, np.random.default_rng(0), n_steps=10)
    assert result.local <= feedback_lipschitz_constant(3.0, 5.0)
    assert result.pair_ratio == pytest.approx(result.local, rel=1e-2)
    assert np.all(np.diff(result.history) >= 0)
    assert np.max(np.abs(result.beta)) <= 3.0 and np.max(np.abs(result.u)) <= 5.0


def test_lipschitz_ratio_rejects_identical_pairs() -> None:
    beta, u = np.ones((1, X.size)), np.ones((1, X.size))
    with pytest.raises(ValueError, match="identical"):
        lipschitz_ratios(beta, u, beta, u, X)


def test_lemma_4_constant() -> None:
    assert feedback_lipschitz_constant(1.0, 2.0) == pytest.approx(np.e + 2 * np.exp(3.0))
    assert feedback_lipschitz_constant(0.0, 5.0) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="B_u"):
        feedback_lipschitz_constant(1.0, -1.0)


@settings(max_examples=30, deadline=None)
@given(
    st.integers(1, 12),
    st.floats(0.0, 2.0),
    st.floats(0.01, 20.0),
    st.integers(0, 2**32 - 1),
)
def test_smooth_functions_have_their_norm_and_markov_lipschitz_bound(modes, decay, norm, seed):
    x = np.linspace(0, 1, 2001)
    f = random_smooth_functions(
        x, 4, norm, np.random.default_rng(seed), n_modes=modes, smoothness=decay
    )
    assert f.shape == (4, x.size)
    assert np.allclose(np.max(np.abs(f), axis=1), norm)
    slopes = np.max(np.abs(np.diff(f, axis=1)), axis=1) / (x[1] - x[0])
    degree = modes - 1
    # Markov on the grid: the grid maximum may sit slightly below the true maximum
    assert np.all(slopes <= 2 * degree**2 * norm * 1.01 + 1e-9)


def test_smooth_functions_reproducible_and_validated() -> None:
    a = random_smooth_functions(X, 3, [1.0, 2.0, 0.0], np.random.default_rng(5))
    b = random_smooth_functions(X, 3, [1.0, 2.0, 0.0], np.random.default_rng(5))
    assert np.array_equal(a, b)
    assert np.all(a[2] == 0)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="n_samples"):
        random_smooth_functions(X, 0, 1.0, rng)
    with pytest.raises(ValueError, match="sup_norm"):
        random_smooth_functions(X, 2, [1.0, 2.0, 3.0], rng)
    with pytest.raises(ValueError, match="sup_norm"):
        random_smooth_functions(X, 2, -1.0, rng)
    with pytest.raises(ValueError, match="n_modes"):
        random_smooth_functions(X, 2, 1.0, rng, n_modes=0)
    with pytest.raises(ValueError, match="uniform"):
        random_smooth_functions(X**2, 2, 1.0, rng)


def test_control_errors_recover_an_offset_of_the_law() -> None:
    beta = chebyshev_beta(X, 3.0)
    exact = exact_controller(beta, X)
    run = simulate(beta, X, np.sin(np.pi * X), 1.5, controller=lambda t, u: exact(t, u) + 0.1)
    assert np.allclose(control_errors(run, beta), 0.1, atol=1e-9)
    plain = simulate(beta, X, np.sin(np.pi * X), 1.5, controller=exact)
    assert np.max(np.abs(control_errors(plain, beta))) < 1e-9
