"""Lemma 1, line by line: property-based checks of every bound over random smooth beta.

Each inequality of the proof is checked in the form that holds *exactly* on the grid: the
trapezoid twin ``P_m`` of ``x^m / m!`` (``bounds.trapezoid_factorial_powers``) replaces the
powers, because the proof's induction goes through verbatim with the trapezoid rule's
positive weights. Separate tests tie the twins to the continuous bounds (``O(h^2)``).
"""

from __future__ import annotations

from math import factorial

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import random_smooth_functions, series_terms, solve_kernel
from nobackstep_tutorial.transport import bounds
from nobackstep_tutorial.transport.lipschitz import (
    difference_terms,
    kernel_ratio,
    random_pair_ratios,
    worst_case_lipschitz,
)

X = np.linspace(0, 1, 201)
H = 1 / 200
# FFT convolutions carry rounding errors of about 1e-16 of the largest values involved. Every
# inequality is asserted up to ROUNDING times the size of the sum it bounds (the kernel, or
# k1 - k2): terms below that level are rounding noise and invisible in the sum.
ROUNDING = 1e-13

seeds = st.integers(0, 2**32 - 1)
norms = st.floats(0.05, 8.0)
kinds = st.sampled_from(["chebyshev", "fourier"])


def sum_scale(twin: np.ndarray) -> float:
    """The bound on the sum of the terms that the rows of ``twin`` bound."""
    return float(np.max(twin.sum(axis=0)))


def draw(seed: int, bound: float, kind: str, count: int = 3) -> np.ndarray:
    """``count`` random smooth functions with sup norms in ``[bound / 10, bound]``."""
    rng = np.random.default_rng(seed)
    return random_smooth_functions(X, count, rng.uniform(bound / 10, bound, count), rng, kind=kind)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, bound=norms, kind=kinds)
def test_series_terms_obey_their_bound_term_by_term(seed: int, bound: float, kind: str) -> None:
    for beta in draw(seed, bound, kind):
        bbar = np.max(np.abs(beta))
        terms = series_terms(beta, X, 40)
        twin = bounds.series_terms_bound(bbar, X, 40, on_grid=True)
        assert np.all(np.abs(terms) <= twin + ROUNDING * sum_scale(twin))
        continuous = bounds.series_terms_bound(bbar, X, 40)
        slack = bbar ** np.arange(1.0, 41.0)[:, None] * H**2 / 12 * 1.01
        assert np.all(np.abs(terms) <= continuous + slack + ROUNDING * sum_scale(twin))


@settings(max_examples=40, deadline=None)
@given(seed=seeds, bound=norms, kind=kinds)
def test_kernel_obeys_the_sup_bound(seed: int, bound: float, kind: str) -> None:
    betas = draw(seed, bound, kind)
    kernels = solve_kernel(betas, X)
    for beta, kernel in zip(betas, kernels, strict=True):
        bbar = np.max(np.abs(beta))
        assert np.all(np.abs(kernel) <= bounds.kernel_sup_bound_on_grid(bbar, X) * (1 + 1e-12))


@settings(max_examples=40, deadline=None)
@given(bbar=st.one_of(st.just(0.0), st.floats(1e-3, 10.0)))
def test_kernel_bound_twin_exceeds_the_continuous_bound_by_order_h2(bbar: float) -> None:
    ratio = bounds.kernel_sup_bound_on_grid(bbar, X) / np.maximum(
        bounds.kernel_sup_bound(bbar, X), 1e-300
    )
    excess = np.expm1(X * bbar**3 * H**2 / 12 * (1 + (H * bbar) ** 2))
    if bbar > 0:
        assert np.all(ratio >= 1 - 1e-12)
        assert np.all(ratio - 1 <= excess + 1e-12)


def test_constant_beta_attains_the_twin_bounds() -> None:
    beta = np.full_like(X, 4.0)
    twin = bounds.series_terms_bound(4.0, X, 30, on_grid=True)
    gap = np.abs(np.abs(series_terms(beta, X, 30)) - twin)
    assert np.all(gap <= ROUNDING * sum_scale(twin))
    assert np.allclose(
        np.abs(solve_kernel(beta, X)), bounds.kernel_sup_bound_on_grid(4.0, X), rtol=1e-12
    )


@pytest.mark.parametrize("n", [51, 201, 801])
def test_trapezoid_powers_exceed_factorial_powers_by_at_most_h2_over_12(n: int) -> None:
    x = np.linspace(0, 1, n)
    h = 1 / (n - 1)
    powers = bounds.trapezoid_factorial_powers(x, 40)
    exact = np.array([x**m / factorial(m) for m in range(40)])
    assert np.allclose(powers[:3], exact[:3], rtol=0, atol=1e-13)
    excess = powers - exact
    assert excess.min() >= -1e-13
    assert excess.max() <= h**2 / 12 * 1.01
    assert excess.max() >= h**2 / 12 * 0.99  # attained at m = 3, 4 and x = 1


@settings(max_examples=30, deadline=None)
@given(seed=seeds, bound=norms, kind=kinds)
def test_difference_iteration_sums_to_k1_minus_k2_within_its_bound(
    seed: int, bound: float, kind: str
) -> None:
    beta1, beta2, _ = draw(seed, bound, kind)
    terms = difference_terms(beta1, beta2, X, 60)
    exact = solve_kernel(beta1, X) - solve_kernel(beta2, X)
    scale = np.max(np.abs(exact))
    assert np.max(np.abs(terms.sum(axis=0) - exact)) <= 1e-11 * max(scale, 1.0)
    b1, b2 = np.max(np.abs(beta1)), np.max(np.abs(beta2))
    delta = np.max(np.abs(beta1 - beta2))
    twin = bounds.difference_terms_bound(b1, b2, delta, X, 60, on_grid=True)
    assert np.all(np.abs(terms) <= twin + ROUNDING * sum_scale(twin))


@settings(max_examples=30, deadline=None)
@given(seed=seeds, bound=norms, kind=kinds)
def test_difference_terms_obey_the_sharp_bound(seed: int, bound: float, kind: str) -> None:
    beta1, beta2, _ = draw(seed, bound, kind)
    terms = difference_terms(beta1, beta2, X, 60)
    b1, b2 = np.max(np.abs(beta1)), np.max(np.abs(beta2))
    delta = np.max(np.abs(beta1 - beta2))
    twin = bounds.difference_terms_bound(b1, b2, delta, X, 60, on_grid=True, sharp=True)
    assert np.all(np.abs(terms) <= twin + ROUNDING * sum_scale(twin))
    sharp = bounds.difference_terms_bound(b1, b2, delta, X, 60, sharp=True)
    proof = bounds.difference_terms_bound(b1, b2, delta, X, 60)
    assert np.all(sharp <= proof * (1 + 1e-12))


@pytest.mark.parametrize("B", [0.0, 0.7, 6.0])
def test_sharp_difference_bounds_sum_to_the_lipschitz_profile(B: float) -> None:
    for on_grid in (False, True):
        terms = bounds.difference_terms_bound(B, B, 1.0, X, 80, on_grid=on_grid, sharp=True)
        profile = bounds.kernel_difference_bound(B, X, on_grid=on_grid)
        assert np.allclose(terms.sum(axis=0), profile, rtol=1e-12, atol=0)


@settings(max_examples=30, deadline=None)
@given(seed=seeds, bound=norms, kind=kinds, close=st.booleans())
def test_pair_ratio_is_below_the_sharp_constant(
    seed: int, bound: float, kind: str, close: bool
) -> None:
    beta1, beta2, _ = draw(seed, bound, kind)
    if close:
        beta2 = np.clip(beta1 + 1e-3 * beta2, -bound, bound)
    big = max(np.max(np.abs(beta1)), np.max(np.abs(beta2)))
    delta = np.max(np.abs(beta1 - beta2))
    gap = np.abs(solve_kernel(beta1, X) - solve_kernel(beta2, X))
    profile = bounds.kernel_difference_bound(big, X, on_grid=True)
    assert np.all(gap <= delta * profile * (1 + 1e-10))
    ratio = kernel_ratio(beta1, beta2, X)
    assert ratio <= profile[-1] * (1 + 1e-10)
    # d/db (b r^N) = r^N (1 + b + b^3 h^2 / 4 + ...) and r^N = e^{b + b^3 h^2 / 12 + ...}
    excess = big**3 * H**2 / 3 * (1 + (H * big) ** 2)
    assert profile[-1] <= bounds.lipschitz_constant_sharp(big) * np.exp(excess) * (1 + 1e-10)


@settings(max_examples=50, deadline=None)
@given(B=st.floats(0.0, 20.0))
def test_constants_are_ordered(B: float) -> None:
    sharp = bounds.lipschitz_constant_sharp(B)
    proof = bounds.lipschitz_constant_proof(B)
    paper = bounds.lipschitz_constant(B)
    assert 1.0 <= sharp <= proof * (1 + 1e-15) and proof <= paper * (1 + 1e-15)


@pytest.mark.parametrize("B", [0.5, 2.0, 6.0])
def test_constant_pairs_attain_the_sharp_constant(B: float) -> None:
    delta = 1e-6 * B
    ratio = kernel_ratio(np.full_like(X, B), np.full_like(X, B - delta), X)
    grid_constant = bounds.kernel_difference_bound(B, X, on_grid=True)[-1]
    assert ratio == pytest.approx(grid_constant, rel=1e-5)
    assert grid_constant == pytest.approx(bounds.lipschitz_constant_sharp(B), rel=1e-3)
    # and in the continuum: d/db (b e^b) = (1 + b) e^b, the closed form
    assert bounds.kernel_difference_bound(B, 1.0) == pytest.approx((1 + B) * np.exp(B))


def test_series_terms_needed_is_the_smallest_sufficient_count() -> None:
    bbar = np.array([0.0, 0.3, 1.0, 3.0, 6.0, 10.0])
    for tol in (1e-3, 1e-8, 1e-14):
        needed = bounds.series_terms_needed(bbar, tol)
        scale = bbar * np.exp(bbar)
        assert np.all(bounds.series_remainder_bound(bbar, needed) <= tol * scale)
        positive = bbar > 0
        before = bounds.series_remainder_bound(bbar[positive], needed[positive] - 1)
        assert np.all((needed[positive] == 1) | (before > tol * scale[positive]))
    assert bounds.series_terms_needed(6.0, 1e-10) > bounds.series_terms_needed(1.0, 1e-10)


def test_series_remainder_bound_matches_the_direct_sum() -> None:
    bbar, M = 2.5, 7
    direct = bbar * sum(bbar**m / factorial(m) for m in range(M, 80))
    assert bounds.series_remainder_bound(bbar, M) == pytest.approx(direct, rel=1e-12)


@settings(max_examples=15, deadline=None)
@given(seed=seeds, bound=st.floats(0.1, 6.0))
def test_partial_sums_meet_the_remainder_bound(seed: int, bound: float) -> None:
    beta = draw(seed, bound, "chebyshev", 1)[0]
    bbar = np.max(np.abs(beta))
    terms = series_terms(beta, X, 60)
    kernel = solve_kernel(beta, X)
    twin_tail = np.cumsum(bounds.series_terms_bound(bbar, X, 60, on_grid=True)[::-1, -1])[::-1]
    for M in (1, 5, 10, 20):
        error = np.max(np.abs(kernel - terms[:M].sum(axis=0)))
        assert error <= twin_tail[M] + 10 * ROUNDING * twin_tail[0]


def test_worst_case_search_finds_the_constant_pair() -> None:
    x = np.linspace(0, 1, 51)
    result = worst_case_lipschitz(2.0, x, restarts=4, steps=60, seed=1)
    grid_constant = bounds.kernel_difference_bound(2.0, x, on_grid=True)[-1]
    assert 0.99 * grid_constant <= result.ratio <= grid_constant * (1 + 1e-10)
    assert result.history.shape == (61, 4)
    assert np.max(np.abs(result.beta1)) <= 2.0 and np.max(np.abs(result.beta2)) <= 2.0
    assert kernel_ratio(result.beta1, result.beta2, x) == pytest.approx(result.ratio, rel=1e-9)


def test_random_pairs_stay_below_the_worst_case() -> None:
    ratios = random_pair_ratios(3.0, X, 200, 0)
    close = random_pair_ratios(3.0, X, 200, 0, separation=1e-3)
    grid_constant = bounds.kernel_difference_bound(3.0, X, on_grid=True)[-1]
    assert ratios.shape == close.shape == (200,)
    assert np.all(ratios <= grid_constant) and np.all(close <= grid_constant)
    assert np.all(ratios > 0)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: kernel_ratio(X, X, X), "must differ"),
        (lambda: kernel_ratio(X, X[:-1], np.linspace(0, 1, 200)), "grid's length"),
        (lambda: difference_terms(X, 2 * X, X, 0), "n_terms"),
        (lambda: random_pair_ratios(-1.0, X, 3, 0), "B must be positive"),
        (lambda: random_pair_ratios(1.0, X, 3, 0, separation=0.0), "separation"),
        (lambda: worst_case_lipschitz(1.0, X, separation=3.0), "separation"),
        (lambda: worst_case_lipschitz(0.0, X), "B must be positive"),
        (lambda: worst_case_lipschitz(1.0, X, restarts=0), "restarts"),
        (lambda: bounds.kernel_sup_bound_on_grid(500.0, X), "h \\* beta_bar < 2"),
        (lambda: bounds.series_terms_needed(1.0, 0.0), "rel_tol"),
        (lambda: bounds.series_remainder_bound(1.0, 0), "n_terms"),
        (lambda: bounds.series_terms_bound(1.0, X, 0), "n_terms"),
        (lambda: bounds.lipschitz_constant_proof(-1.0), "must be finite"),
        (lambda: bounds.lipschitz_constant_sharp(np.inf), "must be finite"),
    ],
)
def test_bad_input_raises(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()
