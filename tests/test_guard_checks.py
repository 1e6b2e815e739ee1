"""Operator checks (issue 26, class 3): checks that let wrong answers through.

* ``f_to_k``'s check read every second grid point only: a coefficient with structure at the
  other points got a kernel 190-390 % off with no warning, and ``policy="fallback"`` handed
  back the same kernel. Plants with structure between the subgrid's points are now checked on
  the whole grid.
* ``f_to_k`` with ``g = 50`` raised from its internal coarse grid even under
  ``policy="fallback"``; now the solver answers (and the other policies say why not).
* A correcting network's answer worse than its own coarse guess: the guess is returned.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import nobackstep_tutorial as nb
from nobackstep_tutorial import resources
from nobackstep_tutorial.learning.pide_operator import BETWEEN_POINTS_SHARE, between_points
from nobackstep_tutorial.validation import UnderResolvedWarning

pytestmark = pytest.mark.skipif(
    resources.checkout_data_dir() is None, reason="needs the checkout's data/"
)
X = np.linspace(0, 1, 101)
_operator: list = []


def f_to_k():
    if not _operator:
        _operator.append(nb.load_pretrained("f_to_k"))
    return _operator[0]


def call(*args, **kwargs):
    """The answer and the warnings of one call."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        answer = f_to_k()(*args, **kwargs)
    return answer, [w for w in caught if issubclass(w.category, nb.UntrustedKernelWarning)]


def exact(f, g=None):
    return nb.solve_pide_kernel(f, X, g=g, estimate=False)


@pytest.mark.parametrize("rows_only", [False, True])
def test_structure_between_the_check_points_is_caught(rows_only: bool) -> None:
    f = np.tril(8 * np.outer(np.cos(3 * X), np.ones(101)))
    if rows_only:
        f[1::2] += 4.0
    else:
        f[1::2, 1::2] += 12.0
    f = np.tril(f)
    answer, flagged = call(f)
    assert nb.triangle_relative_l2(answer, exact(f)) > 0.3  # the network cannot see it
    assert flagged
    fallback, _ = call(f, policy="fallback")
    assert nb.triangle_relative_l2(fallback, exact(f)) < 1e-12


def test_a_plant_the_network_cannot_guess_gets_the_solvers_kernel() -> None:
    f, g = np.zeros((101, 101)), np.full(101, 50.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", nb.OutOfDistributionWarning)
        warnings.simplefilter("ignore", UnderResolvedWarning)
        answer, flagged = call(f, g, policy="fallback")
        assert flagged and "the solver can" in str(flagged[0].message)
        assert np.array_equal(answer, exact(f, g))
        with pytest.raises(ValueError, match="policy='fallback'"):
            f_to_k()(f, g)


def test_the_coarse_guess_is_returned_where_the_correction_is_worse(monkeypatch) -> None:
    network = f_to_k().network
    samples = nb.pide_ball_functions(X, 3, seed=5)
    honest, _ = call(samples.f, samples.g)
    real_decode = network.decode

    def spoiled(coefficients: torch.Tensor) -> torch.Tensor:
        out = real_decode(coefficients)
        out[1] = out[1] + 0.5  # the second plant's correction is wrecked
        return out

    monkeypatch.setattr(network, "decode", spoiled)
    answer, _ = call(samples.f, samples.g)
    guess = network.guess_parts(
        torch.as_tensor(samples.f[1:2], dtype=torch.float32),
        torch.as_tensor(samples.g[1:2], dtype=torch.float32),
    )[1]
    np.testing.assert_array_equal(answer[1], np.tril(guess[0].numpy()))
    np.testing.assert_array_equal(answer[[0, 2]], honest[[0, 2]])
    reference = exact(samples.f[1], samples.g[1])
    assert nb.triangle_relative_l2(answer[1], reference) < 0.05


def test_the_held_out_families_are_checked_on_the_subgrid() -> None:
    from nobackstep_tutorial.pide.ball import PIDE_HELD_OUT_FAMILIES

    for family in PIDE_HELD_OUT_FAMILIES:
        samples = nb.pide_held_out_functions(X, family, 16, seed=0)
        assert np.all(between_points(samples.f, samples.g, 2) < BETWEEN_POINTS_SHARE), family
    ball = nb.pide_ball_functions(X, 64, seed=0)
    # a few of the ball's plants get the whole-grid check (its cost, not a false alarm)
    assert np.mean(between_points(ball.f, ball.g, 2) > BETWEEN_POINTS_SHARE) < 0.1


@settings(max_examples=10, deadline=None)
@given(
    amplitude=st.floats(1.0, 12.0),
    offset=st.sampled_from([(1, 1), (1, 0), (0, 1)]),
    smooth=st.floats(0.0, 8.0),
)
def test_grid_scale_structure_is_flagged_or_right(amplitude, offset, smooth) -> None:
    f = np.tril(smooth * np.outer(np.cos(2 * X), np.cos(X)))
    f[offset[0] :: 2, offset[1] :: 2] += amplitude
    f = np.tril(f)
    answer, flagged = call(f)
    error = nb.triangle_relative_l2(answer, exact(f))
    assert flagged or error <= 3 * f_to_k().residual_tolerance, error


# --- lambda_to_k: an error estimate beside the certificate --------------------------------------


def rd_check(kernels, lam, policy="warn"):
    from nobackstep_tutorial.learning.lambda_to_k import check_rd_kernels

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        answer = check_rd_kernels("op", lam, kernels, X, policy)
    return answer, [w for w in caught if issubclass(w.category, nb.UntrustedKernelWarning)]


@pytest.mark.parametrize(("scale", "flag"), [(1.06, True), (0.94, True), (1.005, False)])
def test_the_rd_check_estimates_the_error(scale: float, flag: bool) -> None:
    lam = np.stack([np.full(101, 14.0), 14 + 6 * np.cos(4 * np.pi * X)])
    exact_kernels = nb.solve_rd_kernel(lam, X)
    _, flagged = rd_check(scale * exact_kernels, lam)
    assert bool(flagged) == flag
    if flag:
        assert "estimated relative L2 error 0.06" in str(flagged[0].message)
        fallback, _ = rd_check(scale * exact_kernels, lam, "fallback")
        np.testing.assert_array_equal(fallback, exact_kernels)


def test_lambda_to_k_falls_back_where_its_guess_cannot_be_solved() -> None:
    operator = nb.load_pretrained("lambda_to_k")
    lam = np.full(101, 1e4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        answer = operator(lam, policy="fallback")
        np.testing.assert_array_equal(answer, nb.solve_rd_kernel(lam, X))
        with pytest.raises(ValueError, match="policy='fallback' returns the solver's kernel"):
            operator(lam)


def test_lambda_to_k_has_no_false_alarm_on_its_families() -> None:
    operator = nb.load_pretrained("lambda_to_k")
    for family in ("training", "fourier", "bump", "ramp", "held-out"):
        lam = nb.rd_lambda_samples(X, 30, 16, family=family)[0]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            operator(lam)
        assert not caught, family
