"""The learned maps of Chapter 9, coefficients -> 2x2 kernels and -> gains: shipped files,
held-out errors, run-time checks, fallbacks and guards."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import load_pretrained
from nobackstep_tutorial.hyperbolic2x2.ball import (
    BALL_2X2,
    HELD_OUT_2X2,
    LABEL_POINTS,
    ball_2x2,
    held_out_2x2,
    label_2x2,
)
from nobackstep_tutorial.hyperbolic2x2.examples import arz_coefficients, chapter_example
from nobackstep_tutorial.hyperbolic2x2.kernels import solve_2x2_kernels
from nobackstep_tutorial.learning import coeffs_to_k2x2 as ck
from nobackstep_tutorial.learning.checked import OutOfDistributionWarning
from nobackstep_tutorial.transport.check import UntrustedKernelWarning

LABEL_X = np.linspace(0.0, 1.0, LABEL_POINTS)


@pytest.fixture(scope="module")
def gains_op():
    return load_pretrained("coeffs_to_gain2x2")


@pytest.fixture(scope="module")
def kernels_op():
    return load_pretrained("coeffs_to_k2x2")


@pytest.fixture(scope="module")
def held_out():
    return {f: label_2x2(held_out_2x2(LABEL_X, f, 10, 500 + k)) for k, f in
            enumerate(HELD_OUT_2X2)}


def _args(plants, step: int):
    return (plants.lam[:, ::step], plants.mu[:, ::step], plants.c1[:, ::step],
            plants.c2[:, ::step], plants.q)


def test_the_records_say_what_was_measured(gains_op, kernels_op) -> None:
    for op in (gains_op, kernels_op):
        families = op.metadata["held_out_families"]
        assert sorted(families) == sorted(HELD_OUT_2X2)
        # the labels are at least ten times more accurate than the network on every family
        labels = op.metadata["held_out_label_error"]
        assert all(labels[f] <= 0.1 * families[f]["mean"] for f in families), labels
        assert op.metadata["ball"] == BALL_2X2
        assert op.metadata["train_cpu_seconds"] <= 600
    # the kernels' run-time check reports at most one answer in fifty of any set
    check = kernels_op.metadata["residual_check"]
    assert sorted(check) == sorted(["test", *HELD_OUT_2X2])
    assert all(v["reported_share"] <= 0.02 for v in check.values()), check


@pytest.mark.parametrize("family", HELD_OUT_2X2)
def test_the_networks_improve_on_the_coarse_solve_they_correct(
    gains_op, kernels_op, held_out, family
) -> None:
    """On the median plant of every family the gains are at least a fifth more accurate
    than the coarse solve alone; the kernels within a quarter of it (they gain little)."""
    labels = held_out[family]
    p = labels.plants
    guess = ck.guess_of(labels)
    rows, cols = np.tril_indices(ck.KERNEL_POINTS)
    exact_kernels = labels.kernels[..., rows, cols].astype(float)
    coarse = (ck.pair_errors(guess.prolonged_gains(ck.GAIN_POINTS), labels.gains),
              ck.pair_errors(guess.prolonged_kernels(ck.KERNEL_POINTS)[..., rows, cols],
                             exact_kernels))
    K, L = gains_op(*_args(p, 2), check=False)
    learned_gains = ck.pair_errors(np.stack([K, L], axis=1), labels.gains)
    K, L = kernels_op(*_args(p, 4), check=False)
    learned_kernels = ck.pair_errors(np.stack([K, L], axis=1)[..., rows, cols], exact_kernels)
    assert np.median(coarse[0] / learned_gains) >= 1.2, (learned_gains, coarse[0])
    assert 0.75 <= np.median(coarse[1] / learned_kernels) <= 1.35, (learned_kernels, coarse[1])


def test_correct_answers_pass_their_checks(gains_op, kernels_op, held_out) -> None:
    """On the held-out plants the gains' check reports none, the kernels' check at most one
    answer in twenty (the record: one in a hundred on two families)."""
    reported = {"gains": 0, "kernels": 0}
    total = 0
    for labels in held_out.values():
        total += len(labels.plants)
        for name, op, step in (("gains", gains_op, 2), ("kernels", kernels_op, 4)):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                op(*_args(labels.plants, step))
            for warning in caught:
                assert issubclass(warning.category, UntrustedKernelWarning)
                reported[name] += int(str(warning.message).split(": ")[1].split(" of ")[0])
    assert reported["gains"] == 0 and reported["kernels"] <= total / 20, reported


@pytest.mark.parametrize("family", HELD_OUT_2X2)
def test_held_out_errors_of_both_operators(gains_op, kernels_op, held_out, family) -> None:
    """Fresh plants of each family: below 1e-2 on average, the largest within three times
    the recorded largest error of that family (the records hold 100 plants per family, the
    maxima of samples of 10 and of 100 scatter)."""
    labels = held_out[family]
    # the gains on the labels' grid of 101 points, the kernels on that of 51
    K, L = gains_op(*_args(labels.plants, 2), check=False)
    gains = ck.pair_errors(np.stack([K, L], axis=1), labels.gains)
    bound = 3 * gains_op.metadata["held_out_families"][family]["max"]
    assert gains.max() <= bound and gains.mean() <= 1e-2, (gains, bound)
    K, L = kernels_op(*_args(labels.plants, 4), check=False)
    rows, cols = np.tril_indices(ck.KERNEL_POINTS)
    answer = np.stack([K, L], axis=1)[..., rows, cols]
    kernels = ck.pair_errors(answer, labels.kernels[..., rows, cols].astype(float))
    bound = 3 * kernels_op.metadata["held_out_families"][family]["max"]
    assert kernels.max() <= bound and kernels.mean() <= 1e-2, (kernels, bound)


@pytest.mark.parametrize("n", [21, 101, 401])
def test_the_gain_operator_answers_on_any_grid(gains_op, n) -> None:
    x = np.linspace(0.0, 1.0, n)
    plant = arz_coefficients(x)
    K, L = gains_op(**plant, check=False)
    exact = solve_2x2_kernels(**arz_coefficients(np.linspace(0, 1, 401)),
                              x=np.linspace(0, 1, 401), gains_only=True, estimate=False)
    step = 400 // (n - 1)
    error = ck.pair_errors(np.stack([K, L])[None], np.stack(exact)[None, :, ::step])
    bound = 1.5 * gains_op.metadata["held_out_families"]["arz"]["max"]
    assert K.shape == L.shape == (n,) and error[0] <= bound


def test_the_kernels_on_another_grid_and_scale_free(kernels_op) -> None:
    x = np.linspace(0.0, 1.0, 41)
    plant = arz_coefficients(x)  # in seconds: far from unit speeds before the normalization
    K, L = kernels_op(**plant, check=False)
    exact = solve_2x2_kernels(**plant, x=x, estimate=False)
    error = ck.pair_errors(np.stack([K, L])[None], np.stack(exact)[None])
    bound = 1.5 * kernels_op.metadata["held_out_families"]["arz"]["max"]
    assert K.shape == (41, 41) and np.all(np.triu(K, 1) == 0) and error[0] <= bound
    scaled = {k: (v * 7.0 if k != "q" else v) for k, v in plant.items()}
    K7, _ = kernels_op(**scaled, check=False)
    assert np.abs(K7 - K).max() <= 1e-6 * np.abs(K).max()


def _corrupt(op, monkeypatch, factor: float) -> None:
    original = op.evaluate_with_context

    def corrupted(inputs):
        answer, context = original(inputs)
        n = answer.shape[2]
        bump = np.exp(-0.5 * ((np.linspace(0, 1, n) - 0.5) / 0.05) ** 2)
        return answer * (1 + factor * bump), context

    monkeypatch.setattr(op, "evaluate_with_context", corrupted)


@pytest.mark.parametrize("name", ["coeffs_to_gain2x2", "coeffs_to_k2x2"])
def test_a_corrupted_answer_is_flagged_and_replaced(name, monkeypatch) -> None:
    op = load_pretrained(name)
    x = np.linspace(0.0, 1.0, 51)
    plants = ball_2x2(x, 3, 7)
    args = _args(plants, 1)
    _corrupt(op, monkeypatch, 2.0)
    with pytest.warns(UntrustedKernelWarning, match="fail"):
        op(*args)
    with pytest.raises(ValueError, match="fail"):
        op(*args, policy="raise")
    with pytest.warns(UntrustedKernelWarning, match="returned the solver"):
        K, L = op(*args, policy="fallback")
    exact = solve_2x2_kernels(*args, x, gains_only=name.endswith("gain2x2"))
    np.testing.assert_allclose(K, exact[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(L, exact[1], rtol=1e-12, atol=1e-12)


def test_out_of_the_ball_warns(gains_op) -> None:
    x = np.linspace(0.0, 1.0, 51)
    plant = arz_coefficients(x)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gains_op(**plant, check=False)  # inside the ball: no warning
    with pytest.warns(OutOfDistributionWarning, match=r"\|q\|"):
        gains_op(**{**plant, "q": 4.0}, check=False)
    with pytest.warns(OutOfDistributionWarning, match="c1"):
        gains_op(**{**plant, "c1": 3 * plant["mu"]}, check=False)
    with pytest.warns(OutOfDistributionWarning, match="speeds"):
        gains_op(**{**plant, "mu": 10 * plant["mu"]}, check=False)


@pytest.mark.parametrize(
    ("change", "name"),
    [
        ({"lam": -np.ones(51)}, "lam"),
        ({"mu": np.ones(50)}, "mu"),
        ({"c1": np.full(51, np.nan)}, "c1"),
        ({"c2": np.full(51, np.inf)}, "c2"),
        ({"q": np.nan}, "q"),
        ({"lam": np.ones(3), "mu": np.ones(3), "c1": np.ones(3), "c2": np.ones(3)}, "lam"),
        ({"lam": np.ones((2, 2, 51))}, "batch"),
    ],
)
def test_bad_input_raises_naming_the_argument(gains_op, kernels_op, change, name) -> None:
    plant = {**chapter_example(np.linspace(0.0, 1.0, 51)), **change}
    for op in (gains_op, kernels_op):
        with pytest.raises(ValueError, match=name):
            op(**plant)
    with pytest.raises(ValueError, match="policy"):
        gains_op(**chapter_example(np.linspace(0, 1, 51)), policy="ignore")


@settings(max_examples=25, deadline=None)
@given(
    low=st.floats(-1e3, 0.0, allow_nan=False),
    q=st.floats(-1e6, 1e6, allow_nan=False),
    n=st.integers(0, 4),
)
def test_guards_hold_for_any_speed_that_is_not_positive(gains_op, low, q, n) -> None:
    x = np.linspace(0.0, 1.0, 21)
    plant = {**chapter_example(x), "q": q}
    plant["mu"] = plant["mu"].copy()
    plant["mu"][n] = low
    with pytest.raises(ValueError, match="mu"):
        gains_op(**plant)


def test_no_coupling_into_v_gives_zero_kernels_exactly(gains_op, kernels_op) -> None:
    """With c2 = 0 the coarse solves vanish, and so does the unit of the correction: both
    operators return exact zeros, whatever the network's output."""
    x = np.linspace(0.0, 1.0, 41)
    plant = arz_coefficients(x)
    plant["c1"] = 0.25 * (plant["lam"] + plant["mu"])  # half the mean speed
    plant["c2"] = 0 * x
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for op in (gains_op, kernels_op):
            K, L = op(**plant)
            assert np.all(K == 0) and np.all(L == 0)
