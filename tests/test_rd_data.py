"""Reaction coefficients for training and the labelled kernel data sets."""

from __future__ import annotations

import numpy as np
import pytest

from nobackstep_tutorial import rd_kernel_dataset, rd_lambda_samples, solve_rd_kernel
from nobackstep_tutorial.reaction_diffusion.data import (
    HELD_OUT_FAMILIES,
    TRAINING_FAMILIES,
    rd_relative_l2,
)

FAMILIES = (*TRAINING_FAMILIES, *HELD_OUT_FAMILIES, "training", "held-out")


@pytest.mark.parametrize("family", FAMILIES)
def test_sup_bound_holds_on_every_grid(family: str) -> None:
    for n in (101, 201, 1001):
        lam, _ = rd_lambda_samples(np.linspace(0, 1, n), 300, 7, family=family, bound=25.0)
        assert lam.shape == (300, n) and np.all(np.isfinite(lam))
        assert np.abs(lam).max() <= 25.0 * (1 + 1e-9)
        assert np.abs(lam).max() > 20.0  # the draws reach out to the bound
    small, _ = rd_lambda_samples(np.linspace(0, 1, 101), 50, 1, family=family, bound=3.0)
    assert np.abs(small).max() <= 3.0


@pytest.mark.parametrize("family", FAMILIES)
def test_one_seed_gives_the_same_functions_on_every_grid(family: str) -> None:
    coarse, names = rd_lambda_samples(np.linspace(0, 1, 51), 40, 3, family=family)
    fine, fine_names = rd_lambda_samples(np.linspace(0, 1, 201), 40, 3, family=family)
    assert np.allclose(fine[:, ::4], coarse, rtol=0, atol=1e-12)
    assert np.array_equal(names, fine_names)
    other, _ = rd_lambda_samples(np.linspace(0, 1, 51), 40, 4, family=family)
    assert not np.allclose(other, coarse)


def test_mixtures_draw_their_families() -> None:
    _, names = rd_lambda_samples(np.linspace(0, 1, 51), 1000, 0, family="training")
    counts = {name: int(np.sum(names == name)) for name in TRAINING_FAMILIES}
    assert 150 < counts["constant"] < 250 and 330 < counts["smooth"] < 470
    _, held = rd_lambda_samples(np.linspace(0, 1, 51), 300, 0, family="held-out")
    assert set(held) == set(HELD_OUT_FAMILIES)


def test_families_differ_in_shape() -> None:
    x = np.linspace(0, 1, 101)
    constant, _ = rd_lambda_samples(x, 20, 0, family="constant")
    chebyshev, _ = rd_lambda_samples(x, 20, 0, family="chebyshev")
    assert np.allclose(constant.std(axis=1), 0.0) and np.all(chebyshev.std(axis=1) > 0)


def test_labels_are_fourth_order_and_their_error_is_measured() -> None:
    x = np.linspace(0, 1, 51)
    data = rd_kernel_dataset(x, 24, 5, n_checked=6, chunk=10)
    assert data.kernel.shape == (24, 51, 51) and data.lam.shape == (24, 51)
    assert data.label_error.shape == (6,) and data.label_error.max() < 1e-6
    box = solve_rd_kernel(data.lam, x)  # second order: about 1e-4 at n = 51
    errors = rd_relative_l2(box, data.kernel)
    assert 1e-6 < errors.mean() < 1e-3
    assert np.all(np.triu(data.kernel, 1) == 0) and np.all(data.kernel[:, :, 0] == 0)
    again = rd_kernel_dataset(x, 24, 5, n_checked=0, chunk=24)
    assert np.array_equal(again.kernel, data.kernel)  # chunking does not change the labels


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda x: rd_lambda_samples(x, 0, 1), "positive integer"),
        (lambda x: rd_lambda_samples(x, 5, 1, family="gaussian"), "unknown family"),
        (lambda x: rd_lambda_samples(x, 5, 1, bound=-1.0), "bound"),
        (lambda x: rd_kernel_dataset(x, 10**6, 1), "GiB"),
        (lambda x: rd_kernel_dataset(x, 5, 1, n_checked=6), "n_checked"),
    ],
)
def test_bad_arguments_are_refused(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call(np.linspace(0, 1, 101))
