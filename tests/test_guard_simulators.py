"""Simulators (issue 26, class 2): bounded steps, a clear stop on divergence, checked controllers.

The property of every simulator (1-D, PIDE, reaction-diffusion, adaptive): a finite
trajectory, or a ``ValueError`` that names the argument (or the controller, or the time at
which the state left the floats), within bounded time and before any large allocation.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nobackstep_tutorial as nb
from nobackstep_tutorial.pide.simulate import simulate_pide
from nobackstep_tutorial.reaction_diffusion.simulate import MAX_RD_STEPS

X = np.linspace(0, 1, 21)
U0 = np.sin(np.pi * X)
LAM = np.full(21, 30.0)  # open loop unstable (30 > pi^2)


# --- reaction-diffusion -------------------------------------------------------------------------


def test_an_unstable_open_loop_stops_with_a_clear_error() -> None:
    with pytest.raises(ValueError, match="the open loop is unstable"):
        nb.simulate_rd(LAM, X, U0, 1000.0)


def test_the_step_count_is_bounded_before_allocating() -> None:
    start = time.perf_counter()
    with pytest.raises(ValueError, match="time steps, more than the 1,000,000 allowed"):
        nb.simulate_rd(np.ones(5), np.linspace(0, 1, 5), np.ones(5), 1e6)
    assert time.perf_counter() - start < 1
    assert MAX_RD_STEPS == 1_000_000


@pytest.mark.parametrize(
    ("answer", "match"),
    [
        (lambda t, u: u, "must return one real number"),
        (lambda t, u: None, "must return one real number"),
        (lambda t, u: "1.0", "must return one real number"),
        (lambda t, u: 1j, "must return one real number"),
        (lambda t, u: float("nan"), "returned nan"),
        (lambda t, u: np.inf, "returned inf"),
    ],
)
def test_a_controller_returning_garbage_is_named(answer, match) -> None:
    for simulator in (
        lambda c: nb.simulate_rd(LAM, X, U0, 0.01, controller=c),
        lambda c: nb.simulate(np.full(21, 2.0), X, U0, 0.2, controller=c),
        lambda c: simulate_pide(np.zeros((21, 21)), X, U0, 0.2, controller=c),
    ):
        with pytest.raises(ValueError, match=match):
            simulator(answer)


def test_a_one_element_array_from_a_controller_is_a_number() -> None:
    kernel = nb.solve_rd_kernel(LAM, X)
    scalar = nb.rd_kernel_controller(kernel, X)
    run = nb.simulate_rd(LAM, X, U0, 0.05, controller=lambda t, u: np.array([scalar(t, u)]))
    reference = nb.simulate_rd(LAM, X, U0, 0.05, controller=scalar)
    np.testing.assert_array_equal(run.u, reference.u)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"t_end": None}, "t_end must be a real number"),
        ({"t_end": "1"}, "t_end must be a real number"),
        ({"startup": float("inf")}, "startup must be a finite"),
        ({"startup": 1.5}, "startup must be a whole number"),
        ({"dt": None, "t_end": float("nan")}, "t_end must be a finite"),
        ({"dt": 0.0}, "dt must be positive"),
    ],
)
def test_bad_rd_arguments_are_named(kwargs, match) -> None:
    arguments = {"t_end": 0.1, **kwargs}
    t_end = arguments.pop("t_end")
    with pytest.raises(ValueError, match=match):
        nb.simulate_rd(LAM, X, U0, t_end, **arguments)


def test_a_huge_initial_state_is_refused() -> None:
    with pytest.raises(ValueError, match="u0 has values up to"):
        nb.simulate_rd(LAM, X, 1e200 * U0, 0.1)


# --- adaptive ----------------------------------------------------------------------------------


BETA = nb.chebyshev_beta(X, 3.0, amplitude=2.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"design": "lyapunov", "weight": 800.0}, "weight = 800 is too large"),
        ({"u0": 1e155 * np.ones(21)}, "u0 has values up to 1e"),
        ({"weight": None}, "weight must be a real number"),
        ({"kernel_map": lambda b: nb.solve_kernel(b, X) + 0j}, "kernel_map's answer .* real"),
        ({"kernel_map": lambda b: None}, "kernel_map"),
    ],
)
def test_adaptive_runs_name_what_would_overflow(kwargs, match) -> None:
    arguments = {"u0": np.ones(21), **kwargs}
    u0 = arguments.pop("u0")
    with pytest.raises(ValueError, match=match):
        nb.simulate_adaptive(BETA, X, u0, 0.5, **arguments)


def test_a_diverging_estimate_is_reported_as_such_not_as_a_bad_beta() -> None:
    def exploding(beta_hat: np.ndarray) -> np.ndarray:
        return np.full_like(beta_hat, 1e300)  # finite, but the loop leaves the floats

    with pytest.raises(ValueError, match="left the float64 range") as error:
        nb.simulate_adaptive(BETA, X, np.ones(21), 0.5, kernel_map=exploding, gain=1.0)
    assert "beta contains" not in str(error.value)


# --- properties ------------------------------------------------------------------------------

awkward_numbers = st.sampled_from(
    [None, "1", -1.0, 0.0, float("nan"), float("inf"), 1e-300, 1e-3, 0.05, 1e7, True, 1j]
)


@settings(max_examples=30, deadline=None)
@given(t_end=awkward_numbers, dt=awkward_numbers, which=st.sampled_from(["rd", "1d", "pide"]))
def test_any_time_arguments_give_a_run_or_a_named_error(t_end, dt, which) -> None:
    runs = {
        "rd": lambda: nb.simulate_rd(LAM, X, U0, t_end, dt=dt),
        "1d": lambda: nb.simulate(np.full(21, 2.0), X, U0, t_end, dt=dt),
        "pide": lambda: simulate_pide(np.zeros((21, 21)), X, U0, t_end, dt=dt),
    }
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            run = runs[which]()
        except ValueError as error:
            text = str(error)
            assert any(word in text for word in ("t_end", "dt", "steps", "float64", "GiB")), text
        else:
            assert np.all(np.isfinite(run.u))
    assert time.perf_counter() - start < 20


returns = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.none(),
    st.text(max_size=3),
    st.complex_numbers(max_magnitude=10),
    st.lists(st.floats(-1, 1), max_size=3),
    st.integers(-5, 5),
)


@settings(max_examples=30, deadline=None)
@given(value=returns, which=st.sampled_from(["rd", "1d", "pide"]))
def test_any_controller_answer_gives_a_run_or_a_named_error(value, which) -> None:
    def controller(t: float, u: np.ndarray):
        return value

    runs = {
        "rd": lambda: nb.simulate_rd(LAM, X, U0, 0.01, controller=controller),
        "1d": lambda: nb.simulate(np.full(21, 2.0), X, U0, 0.2, controller=controller),
        "pide": lambda: simulate_pide(np.zeros((21, 21)), X, U0, 0.2, controller=controller),
    }
    try:
        run = runs[which]()
    except ValueError as error:
        assert "controller" in str(error) or "float64" in str(error)
    else:
        assert np.all(np.isfinite(run.u))
        # accepted: a finite real number, or a list holding exactly one
        assert not isinstance(value, str | complex | bool) and value is not None
        assert np.size(value) == 1 and np.isfinite(np.asarray(value, dtype=float)).all()


@pytest.mark.parametrize(
    ("options", "name"),
    [
        ({"initial_measurement": float("nan")}, "initial_measurement"),
        ({"initial_measurement": "1.0"}, "initial_measurement"),
        ({"startup": float("inf")}, "startup"),
        ({"startup": 2.5}, "startup"),
        ({"startup": -1}, "startup"),
    ],
)
def test_the_observers_refuse_bad_start_values_by_name(options: dict, name: str) -> None:
    kernel = nb.solve_rd_kernel(np.full(21, 5.0), X)
    for observer in (nb.RdObserver, nb.RdCollocatedObserver):
        with pytest.raises(ValueError, match=name):
            observer(np.full(21, 5.0), X, kernel, **options)


def test_the_observers_accept_a_finite_start() -> None:
    kernel = nb.solve_rd_kernel(np.full(21, 5.0), X)
    for observer in (nb.RdObserver, nb.RdCollocatedObserver):
        observer(np.full(21, 5.0), X, kernel, initial_measurement=0.5, startup=3.0)
