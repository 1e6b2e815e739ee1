"""Hostile and careless input: a clear ValueError (or a warning with a right answer), fast.

Each case of issue 16 is reproduced here: kernels the grid cannot resolve, the series that
never ended, complex input, huge kernel errors in the certificates, requests too large to
allocate, NaN arguments, and the closed loop whose certificate claimed a decay rate while the
PDE blows up (``beta = 20 T_8`` at ``n = 1001``).
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest

import nobackstep_tutorial as nb
from nobackstep_tutorial import grids, validation
from nobackstep_tutorial.progress import wants_progress
from nobackstep_tutorial.transport import bounds, kernels, laplace, spectrum
from nobackstep_tutorial.transport.feedback import adversarial_lipschitz, feedback_gradients
from nobackstep_tutorial.transport.simulate import upwind_interpolation
from nobackstep_tutorial.validation import RoundoffWarning, UnderResolvedWarning

X101 = np.linspace(0, 1, 101)
X1001 = np.linspace(0, 1, 1001)


def discrete_constant_kernel(b: float, n: int) -> np.ndarray:
    """The trapezoid kernel of ``beta = b`` in closed form: ``-b r^i``."""
    h = 1.0 / (n - 1)
    return -b * kernels.amplification(h * b, "trapezoid") ** np.arange(n)


# --- case 1: h |beta| large ------------------------------------------------------------------


def test_an_unresolved_kernel_warns_and_is_still_the_exact_discrete_answer() -> None:
    with pytest.warns(UnderResolvedWarning, match=r"n >= 16,776 points"):
        k = nb.solve_kernel(np.full(101, 150.0), X101)
    # the answer returned is the trapezoid kernel itself, to rounding (it was 1e10 off)
    assert np.allclose(k, discrete_constant_kernel(150.0, 101), rtol=1e-12, atol=0)


def test_the_predicted_error_is_the_error_of_a_constant_beta() -> None:
    exact = -30.0 * np.exp(30.0)
    with pytest.warns(UnderResolvedWarning, match=r"off by about 2\d\.\d% of its size"):
        k = nb.solve_kernel(np.full(101, 30.0), X101)
    assert abs(k[-1] / exact - 1) == pytest.approx(
        kernels.predicted_relative_error(30.0, 101), rel=1e-6
    )
    n = kernels.points_needed(30.0)
    grid = np.linspace(0, 1, n)
    assert abs(nb.solve_kernel(np.full(n, 30.0), grid)[-1] / exact - 1) < 1e-3
    assert kernels.predicted_relative_error(30.0, n - 1) > 1e-3


def test_a_singular_recurrence_is_refused() -> None:
    with pytest.raises(ValueError, match="the trapezoid equations are singular"):
        nb.solve_kernel(np.full(101, 200.0), X101)  # beta(0) = 2 / h
    with pytest.raises(ValueError, match="the trapezoid equations are singular"):
        nb.solve_kernel(np.full(101, 400.0), X101, "richardson")  # singular on the fine grid


@pytest.mark.parametrize("b", [400.0, -400.0])
def test_a_sign_flipping_kernel_warns_and_the_series_refuses(b: float) -> None:
    with pytest.warns(UnderResolvedWarning, match="does not resolve this kernel"):
        nb.solve_kernel(np.full(101, b), X101)
    with pytest.raises(ValueError, match="the series diverges"):
        nb.solve_kernel(np.full(101, b), X101, "series")


def test_beta_zero_at_two_over_h_is_refused_not_nan() -> None:
    beta = 200.0 * (1 - X101) ** 2  # beta(0) = 2 / h, small elsewhere
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy divide-by-zero warning either
        with pytest.raises(ValueError, match="the trapezoid equations are singular"):
            nb.solve_kernel(beta, X101)


def test_a_kernel_beyond_float64_is_refused() -> None:
    with pytest.raises(ValueError, match="float64 range"):
        nb.solve_kernel(np.full(101, 199.9), X101)


def test_a_fast_growing_kernel_keeps_its_small_values_accurate() -> None:
    # worst-case growth e^30 > 1e8: solved by forward substitution, every entry to rounding
    k = nb.solve_kernel(np.full(1001, 30.0), X1001)
    relative = np.abs(k / discrete_constant_kernel(30.0, 1001) - 1)
    assert relative.max() < 1e-12  # the FFT solve was off by 2e-3 near x = 0


@pytest.mark.parametrize("x", [X101, X1001])
def test_the_paper_family_is_resolved_silently(x: np.ndarray) -> None:
    betas = nb.chebyshev_beta(x, np.array([2.0, 7.35, 10.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for method in kernels.METHODS:
            nb.solve_kernel(betas, x, method)


# --- case 2: the series ---------------------------------------------------------------------


def test_a_series_beyond_float64_is_refused_at_once() -> None:
    start = time.perf_counter()
    with pytest.raises(ValueError, match="cannot be summed in float64"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnderResolvedWarning)
            nb.solve_kernel(np.full(1001, 710.0), X1001, "series")
    assert time.perf_counter() - start < 5


def test_series_cancellation_is_reported() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnderResolvedWarning)
        with pytest.warns(RoundoffWarning, match="lost accuracy to rounding"):
            nb.solve_kernel(np.full(1001, -30.0), X1001, "series")


def test_a_well_conditioned_series_is_silent_and_equals_its_limit() -> None:
    beta = 3.0 * np.exp(-X1001)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        series = nb.solve_kernel(beta, X1001, "series")
    assert np.allclose(series, nb.solve_kernel(beta, X1001), rtol=1e-12, atol=1e-12)


# --- case 3: complex input ------------------------------------------------------------------


@pytest.mark.parametrize(
    "call",
    [
        lambda z: nb.solve_kernel(z, X101),
        lambda z: nb.simulate(z.real, X101, z, 0.1),
        lambda z: nb.certify(z.real, z, X101),
        lambda z: nb.small_gain_abscissa(z),
        lambda z: nb.stability_margin(z, X101),
        lambda z: nb.backstepping_control(z.real, z, X101),
    ],
)
def test_complex_input_is_refused(call) -> None:
    with pytest.raises(ValueError, match="must be real"):
        call(np.full(101, 2.0 + 1.0j))


# --- case 4: huge kernel errors in the certificates -----------------------------------------


@pytest.mark.parametrize("error", [1e5, 1e12, 1e200])
def test_certificates_answer_for_huge_kernel_errors(error: float) -> None:
    beta = nb.chebyshev_beta(X101, 7.35)
    kernel_hat = nb.solve_kernel(beta, X101) + error
    assert nb.certify(beta, kernel_hat, X101) is None
    feedback = nb.certified_feedback(beta, X101, lambda b: nb.solve_kernel(b, X101) + error)
    assert feedback.source == "solver"
    sigma_up = nb.small_gain_abscissa(nb.kernel_residual(beta, kernel_hat, X101))
    assert math.isfinite(sigma_up) and sigma_up > 0.9 * error
    with pytest.warns(UnderResolvedWarning, match="does not resolve this closed loop"):
        rate = nb.closed_loop_growth_rate(beta, kernel_hat, X101)
    assert rate == pytest.approx(sigma_up, rel=1e-6)  # delta >= 0: the bound is the rate


def test_a_spectrum_that_cannot_be_verified_says_so() -> None:
    beta = nb.chebyshev_beta(X101, 7.35)
    kernel_hat = nb.solve_kernel(beta, X101) - 1e5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnderResolvedWarning)
        with pytest.raises(ValueError, match=r"cannot be verified.*sigma_up"):
            nb.closed_loop_growth_rate(beta, kernel_hat, X101)


def test_small_gain_abscissa_is_finite_for_tiny_and_huge_residuals() -> None:
    for scale in (1e-300, 1e-5, 1e5, 1e300):
        sigma = nb.small_gain_abscissa(np.full(101, scale))
        assert math.isfinite(sigma)
        assert spectrum.log_weighted_abs_integral(np.full(101, scale), sigma) == pytest.approx(
            0.0, abs=1e-9
        )


# --- case 6: huge requests ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: nb.simulate(np.ones(101), X101, np.ones(101), 2.0, dt=1e-9), "GiB"),
        (lambda: nb.simulate(np.ones(101), X101, np.ones(101), 1e7), "GiB"),
        (lambda: nb.simulate_pide(np.zeros((101, 101)), X101, np.ones(101), 1e7), "GiB"),
        (lambda: nb.series_terms(np.ones(1001), X1001, 1e7), "GiB"),
        (lambda: nb.random_smooth_functions(X1001, 1e7, 1.0, 0), "GiB"),
        (lambda: nb.stability_margin(np.ones(101), X101, omega_step=1e-7), "GiB"),
        (lambda: nb.OutletObserver(np.ones(101), X101, np.ones(101), dt=1e-6), "GiB"),
        (lambda: bounds.trapezoid_factorial_powers(X1001, 1e7), "GiB"),
    ],
)
def test_huge_requests_are_refused_before_allocating(call, match: str) -> None:
    start = time.perf_counter()
    with pytest.raises(ValueError, match=match):
        call()
    assert time.perf_counter() - start < 2


def test_many_cheap_steps_are_refused_too() -> None:
    with pytest.raises(ValueError, match="more than the 100,000 allowed"):
        nb.series_terms(np.ones(3), np.linspace(0, 1, 3), 1e6)
    with pytest.raises(ValueError, match="time steps, more than"):
        nb.simulate(np.ones(3), np.linspace(0, 1, 3), np.ones(3), 2e7)


# --- NaN and other bad arguments ------------------------------------------------------------


def test_nan_arguments_are_refused() -> None:
    kernel = nb.solve_pide_kernel(np.zeros((5, 5)), np.linspace(0, 1, 5))
    with pytest.raises(ValueError, match="fine contains non-finite"):
        nb.richardson_pide_kernel(kernel, np.full((9, 9), np.nan))
    with pytest.raises(ValueError, match="x must hold finite points"):
        nb.kernel_sup_bound(2.0, np.nan)
    beta, kernel_hat = np.ones(101), nb.solve_kernel(np.ones(101), X101) + 0.1
    with pytest.raises(ValueError, match="zero_tolerance"):
        nb.closed_loop_growth_rate(beta, kernel_hat, X101, zero_tolerance=np.nan)
    with pytest.raises(ValueError, match="min_rate"):
        nb.certify(beta, kernel_hat, X101, min_rate=np.nan)
    with pytest.raises(ValueError, match="min_rate"):
        nb.certified_feedback(beta, X101, lambda b: kernel_hat, min_rate=np.nan)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: nb.closed_loop_spectrum(np.ones(11), companion_size=0), "companion_size"),
        (lambda: nb.closed_loop_spectrum(np.ones(11), tolerance=-1.0), "tolerance"),
        (lambda: grids.trapezoid_weights(0, 0.1), "n must be at least 2"),
        (lambda: nb.richardson_pide_kernel(5.0, np.ones((9, 9))), "coarse must be a kernel"),
        (lambda: adversarial_lipschitz(X101, 2.0, 1.0, None), "rng must be"),
        (lambda: nb.lyapunov_decay_rate(np.ones((2, 101)), X101, 2.0), "delta must have shape"),
        (lambda: nb.simulate(np.ones(101), X101, np.ones(101), None), "t_end"),
        (lambda: nb.solve_kernel({"beta": 1}, X101), "beta must be an array of real numbers"),
        (lambda: nb.series_terms(np.ones(101), X101, 2.5), "n_terms must be a whole number"),
        (lambda: nb.random_smooth_functions(X101, True, 1.0, 0), "n_samples"),
        (lambda: nb.random_smooth_functions(X101, 3, 1.0, 0, n_modes=500), "n_modes"),
        (lambda: feedback_gradients(np.ones(101), np.ones(101), X101, step=0.0), "step"),
        (lambda: nb.compatible_state(np.ones((2, 101)), np.ones(101), X101), "one state"),
        (lambda: bounds.series_remainder_bound(2.0, {"n": 3}), "n_terms"),
        (lambda: bounds.decay_rate(0.0, 1.0, c=1e300), "beyond the float64 range"),
        (lambda: nb.chebyshev_beta(X101, 3.0, amplitude=None), "amplitude"),
    ],
)
def test_bad_arguments_raise_value_errors_that_name_them(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda a, b: nb.backstepping_control(a, b, X101), "kernel .* u .* do not broadcast"),
        (lambda a, b: nb.kernel_residual(a, b, X101), "beta .* kernel_hat .* do not broadcast"),
        (lambda a, b: nb.feedback_law(a, b, X101), "beta .* u .* do not broadcast"),
        (lambda a, b: nb.inverse_kernel(a, b, X101), "do not broadcast"),
        (lambda a, b: nb.zero_frequency_margin(a, X101), "one beta of shape"),
        (
            lambda a, b: nb.solve_pide_kernel(np.zeros((2, 101, 101)), X101, g=b),
            "does not fit the batch of f",
        ),
    ],
)
def test_mismatched_batches_name_the_arguments(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call(np.ones((2, 101)), np.ones((3, 101)))


def test_a_controller_must_return_one_number() -> None:
    with pytest.raises(ValueError, match=r"controller.*must return one real number"):
        nb.simulate(np.ones(101), X101, np.ones(101), 0.1, controller=lambda t, u: u)
    one = nb.simulate(np.ones(101), X101, np.ones(101), 0.1, controller=lambda t, u: u[:1])
    assert one.U[1] == one.u[1, 0]


HOSTILE = [None, "abc", [], np.zeros(0), np.nan, np.inf, -1, 0, True, {}, 1 + 1j, np.ones(7)]


@pytest.mark.parametrize(
    "call",
    [
        lambda v: nb.solve_kernel(v, np.linspace(0, 1, 21)),
        lambda v: nb.solve_kernel(np.ones(21), v),
        lambda v: nb.series_terms(np.ones(21), np.linspace(0, 1, 21), v),
        lambda v: nb.simulate(np.ones(21), np.linspace(0, 1, 21), np.ones(21), v),
        lambda v: nb.simulate(np.ones(21), np.linspace(0, 1, 21), np.ones(21), 0.5, dt=v),
        lambda v: nb.random_smooth_functions(np.linspace(0, 1, 21), v, 1.0, 0),
        lambda v: nb.random_smooth_functions(np.linspace(0, 1, 21), 2, 1.0, v),
        lambda v: nb.closed_loop_spectrum(v),
        lambda v: nb.closed_loop_spectrum(np.ones(21), companion_size=v),
        lambda v: nb.stability_margin(np.ones(21), np.linspace(0, 1, 21), omega_step=v),
        lambda v: nb.kernel_sup_bound(v, 0.5),
        lambda v: bounds.series_terms_needed(2.0, v),
        lambda v: bounds.trapezoid_factorial_powers(np.linspace(0, 1, 21), v),
        lambda v: nb.lyapunov_functional(np.ones(21), np.linspace(0, 1, 21), v),
        lambda v: nb.OutletObserver(np.ones(21), np.linspace(0, 1, 21), np.ones(21), dt=v),
        lambda v: nb.pide_f(np.linspace(0, 1, 21), v, v),
        lambda v: nb.richardson_pide_kernel(v, np.ones((41, 41))),
        lambda v: grids.trapezoid_weights(5, v),
    ],
)
def test_no_raw_numpy_error_escapes(call) -> None:
    for value in HOSTILE:
        try:
            call(value)
        except ValueError:
            pass


# --- case 7: a loop the grid cannot resolve -------------------------------------------------


def test_the_certificate_no_longer_certifies_a_loop_the_pde_does_not_have() -> None:
    beta = nb.chebyshev_beta(X1001, 8.0, amplitude=20.0)
    kernel = nb.solve_kernel(beta, X1001)  # exact for the discrete equation, |k| ~ 2e8
    result = nb.certificate(beta, kernel, X1001)
    assert result.method == "unresolved" and result.resolution_error > 100
    assert nb.certify(beta, kernel, X1001) is None  # it used to report decay rate 16
    with pytest.warns(UnderResolvedWarning, match="does not resolve this closed loop"):
        nb.closed_loop_growth_rate(beta, kernel, X1001)
    with pytest.warns(UnderResolvedWarning, match="does not resolve this closed loop"):
        nb.simulate(beta, X1001, np.ones(1001), 0.01, kernel=kernel)


def test_the_pde_under_that_feedback_does_blow_up() -> None:
    # The same sampled feedback applied to the plant on a twice finer grid: the response
    # converges under refinement to growth, not to the certified decay.
    beta = nb.chebyshev_beta(X1001, 8.0, amplitude=20.0)
    gains = grids.trapezoid_weights(1001, X1001[1]) * nb.solve_kernel(beta, X1001)[::-1]
    fine = np.linspace(0, 1, 2001)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnderResolvedWarning)
        run = nb.simulate(
            nb.chebyshev_beta(fine, 8.0, amplitude=20.0),
            fine,
            np.ones_like(fine),
            2.0,
            controller=lambda t, u: float(gains @ u[::2]),
        )
    assert run.l2()[-1] > 1e10 * run.l2()[0]


def test_the_paper_family_is_still_certified() -> None:
    beta = nb.chebyshev_beta(X1001, 7.35)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = nb.certificate(beta, nb.solve_kernel(beta, X1001), X1001)
        nb.simulate(beta, X1001, np.ones(1001), 0.01, kernel=nb.solve_kernel(beta, X1001))
    assert result.method == "small gain" and result.decay_rate > 10
    assert result.resolution_error < 1e-3


# --- progress and the moves of issue 13 -----------------------------------------------------


def test_progress_is_quiet_under_pytest_unless_asked(
    capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert not wants_progress(None, 1e12, 1.0)
    assert wants_progress(True, 0.0, 1.0) and not wants_progress(False, 1e12, 1.0)
    monkeypatch.delenv("PYTEST_CURRENT_TEST")
    assert wants_progress(None, 1e12, 1.0) and not wants_progress(None, 0.5, 1.0)
    nb.simulate(np.ones(21), np.linspace(0, 1, 21), np.ones(21), 0.5, progress=True)
    assert "simulate" in capsys.readouterr().err


def test_moved_names_are_importable_from_their_old_and_new_homes() -> None:
    from nobackstep_tutorial.transport.feedback import quadrature_weights as old_home

    assert old_home is grids.quadrature_weights
    assert bounds.closed_loop_growth_rate is spectrum.closed_loop_growth_rate
    assert nb.closed_loop_growth_rate is spectrum.closed_loop_growth_rate
    starts, weights = upwind_interpolation(5, 1.0)
    assert np.allclose(weights.sum(axis=1), 1.0) and starts.shape == (4,)
    z = np.array([1e-3, 0.5 + 2j, 40.0])
    assert np.allclose(laplace.hat_right(z), np.exp(-z) * laplace.hat_left(-z))
    assert np.allclose(laplace.hat_center(z), laplace.hat_left(z) + laplace.hat_left(-z))
    assert validation.MAX_ARRAY_BYTES >= 2**20
