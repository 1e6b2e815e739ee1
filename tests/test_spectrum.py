"""The closed-loop spectrum: known roots, the argument principle, and agreement with simulation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.special import lambertw

from nobackstep_tutorial import (
    chebyshev_beta,
    closed_loop_growth_rate,
    closed_loop_spectrum,
    simulate,
    small_gain_abscissa,
    solve_kernel,
)
from nobackstep_tutorial.transport.spectrum import CharacteristicFunction, count_roots

X = np.linspace(0, 1, 401)


def constant_delta_roots(d: float, branches: int = 4) -> np.ndarray:
    """Roots of ``1 = d (1 - e^{-lambda}) / lambda``: ``lambda = d + W_k(-d e^{-d})``.

    ``lambda = 0`` solves the multiplied-out equation for every ``d`` but the original one
    only for ``d = 1``.
    """
    roots = np.array([d + lambertw(-d * np.exp(-d), k) for k in range(-branches, branches + 1)])
    roots = roots[np.abs(roots) > 1e-6]
    return np.append(roots, 0.0) if d == 1.0 else roots


def test_laplace_transform_is_exact_for_the_interpolant() -> None:
    delta = np.cos(7 * X) + X**2
    char = CharacteristicFunction(delta)
    for lam in (0.3 + 2j, -4 + 40j, 2.5 - 300j):

        def part(s, lam=lam, f=np.real):
            return f(np.interp(s, X, delta) * np.exp(-lam * s))

        reference = sum(
            quad(part, X[i], X[i + 1], args=(lam, f))[0] * w
            for i in range(X.size - 1)
            for f, w in ((np.real, 1), (np.imag, 1j))
        )
        assert abs(char.laplace(lam) - reference) < 1e-10 * (1 + abs(reference))


def test_fft_line_evaluation_matches_direct_evaluation() -> None:
    char = CharacteristicFunction(np.sin(3 * X) + 0.1 * np.cos(90 * X))
    omegas, values = char.on_vertical_line(-2.0, -30.0, 150.7, 0.05)
    assert omegas[-1] == 150.7 and np.all(np.diff(omegas) <= 0.05 + 1e-12)
    assert np.max(np.abs(values - char(-2.0 + 1j * omegas))) < 1e-12


@pytest.mark.parametrize("d", [3.0, 1.0, 0.4, -0.5, -4.0, -12.0])
def test_constant_delta_has_the_lambert_w_roots(d: float) -> None:
    spectrum = closed_loop_spectrum(np.full_like(X, d))
    expected = constant_delta_roots(d)
    rightmost = expected[np.argmax(expected.real)]
    assert spectrum.abscissa == pytest.approx(rightmost.real, abs=1e-8)
    for root in spectrum.roots[:4]:
        assert np.min(np.abs(expected - root)) < 1e-7 * (1 + abs(root))


def test_real_root_of_positive_delta_equals_small_gain_bound() -> None:
    for delta in (np.full_like(X, 2.0), 0.3 + X**2, np.exp(-3 * X)):
        spectrum = closed_loop_spectrum(delta)
        assert spectrum.abscissa == pytest.approx(small_gain_abscissa(delta), abs=1e-9)
        assert spectrum.roots[0].imag == 0.0


def test_exponential_delta_shifts_the_constant_case() -> None:
    # delta = d e^{a s}: D(lambda) = d (1 - e^{-(lambda - a)}) / (lambda - a).
    d, a = -3.0, 1.5
    x = np.linspace(0, 1, 2001)
    expected = a + constant_delta_roots(d)
    rate = closed_loop_spectrum(d * np.exp(a * x)).abscissa
    assert rate == pytest.approx(np.max(expected.real), abs=1e-5)


def test_delay_like_delta_concentrated_near_one() -> None:
    # delta = m / eta on [1 - eta, 1] is close to y(t) = m y(t - 1): rate log m.
    x = np.linspace(0, 1, 2001)
    for mass in (0.5, 2.0):
        eta = 0.02
        delta = np.where(x >= 1 - eta, mass / eta, 0.0)
        exact = CharacteristicFunction(delta)
        rate = closed_loop_spectrum(delta).abscissa
        assert rate == pytest.approx(np.log(mass), abs=0.05)
        assert abs(exact(rate + 0j)) < 1e-8 or rate < np.log(mass) + 0.05


def test_argument_principle_counts_known_roots() -> None:
    char = CharacteristicFunction(np.full_like(X, -4.0))
    roots = constant_delta_roots(-4.0, branches=6)
    box = (-3.0, 5.0, -20.0, 20.0)
    expected = np.sum((roots.real > box[0]) & (roots.real < box[1]) & (np.abs(roots.imag) < box[3]))
    assert expected >= 2
    assert count_roots(char, *box) == expected


def test_missed_seeds_are_recovered_by_the_argument_principle() -> None:
    delta = -6.0 * np.cos(2 * X) + 1.0
    reference = closed_loop_spectrum(delta).abscissa
    poor = closed_loop_spectrum(delta, companion_size=2).abscissa
    assert poor == pytest.approx(reference, abs=1e-8)


def test_zero_residual_gives_minus_infinity() -> None:
    beta = chebyshev_beta(X, 3.0)
    assert closed_loop_spectrum(np.zeros_like(X)).abscissa == -np.inf
    assert closed_loop_growth_rate(beta, solve_kernel(beta, X), X) == -np.inf
    # A kernel exact only to O(h^2) leaves a tiny residual: very negative, finite.
    rate = closed_loop_growth_rate(beta, solve_kernel(beta, X, "richardson"), X)
    assert -40 < rate < -8


def windowed_growth(trajectory, last: float = 5.0) -> float:
    """Slope of log of the root-mean-square norm over unit windows, on the final stretch."""
    steps = round(1 / (trajectory.t[1] - trajectory.t[0]))
    energy = np.convolve(trajectory.l2() ** 2, np.ones(steps) / steps, mode="valid")
    times = trajectory.t[steps - 1 :]
    late = times > times[-1] - last
    return float(np.polyfit(times[late], 0.5 * np.log(energy[late]), 1)[0])


@pytest.mark.parametrize(
    ("gamma", "shape", "eps"),
    [(3.0, "constant", 0.6), (3.0, "ramp", 0.6), (7.35, "constant", 0.2), (7.35, "ramp", 1.0)],
)
def test_growth_rate_matches_simulation(gamma: float, shape: str, eps: float) -> None:
    x = np.linspace(0, 1, 801)
    beta = chebyshev_beta(x, gamma)
    error = np.ones_like(x) if shape == "constant" else x
    kernel_hat = solve_kernel(beta, x, "richardson") + eps * error
    predicted = closed_loop_growth_rate(beta, kernel_hat, x)
    run = simulate(beta, x, np.sin(np.pi * x) ** 3 + x, 10.0, kernel=kernel_hat)
    assert windowed_growth(run) == pytest.approx(predicted, abs=0.01)


@settings(max_examples=15, deadline=None)
@given(
    coefficients=st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
    frequency=st.floats(0.0, 12.0),
)
def test_rightmost_root_is_a_root_left_of_the_small_gain_bound(coefficients, frequency) -> None:
    x = np.linspace(0, 1, 201)
    a, b, c = coefficients
    delta = a + b * x + c * np.cos(frequency * x)
    if not np.any(np.abs(delta) > 1e-6):
        return
    spectrum = closed_loop_spectrum(delta)
    char = CharacteristicFunction(delta)
    assert abs(char(spectrum.roots[0])) < 1e-8
    assert spectrum.abscissa <= spectrum.upper_bound + 1e-9


def test_bad_delta_raises() -> None:
    with pytest.raises(ValueError, match="one-dimensional"):
        closed_loop_spectrum(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="non-finite"):
        closed_loop_spectrum(np.array([0.0, np.nan, 1.0]))
    beta = chebyshev_beta(X, 3.0)
    with pytest.raises(ValueError, match="one beta"):
        closed_loop_growth_rate(np.stack([beta, beta]), np.stack([beta, beta]), X)
