"""plants.random_smooth_functions: shapes, norms, reproducibility, smoothness, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import random_smooth_functions

X = np.linspace(0, 1, 201)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    norm=st.floats(0.0, 50.0),
    kind=st.sampled_from(["chebyshev", "fourier"]),
    modes=st.integers(1, 20),
)
def test_sup_norm_is_exact(seed: int, norm: float, kind: str, modes: int) -> None:
    functions = random_smooth_functions(X, 5, norm, seed, kind=kind, n_modes=modes)
    assert functions.shape == (5, 201)
    assert np.allclose(np.max(np.abs(functions), axis=1), norm, rtol=1e-14, atol=0)


def test_per_sample_norms_and_reproducibility() -> None:
    norms = np.array([0.5, 1.0, 6.0])
    first = random_smooth_functions(X, 3, norms, 42)
    again = random_smooth_functions(X, 3, norms, np.random.default_rng(42))
    assert np.array_equal(first, again)
    assert np.allclose(np.max(np.abs(first), axis=1), norms)
    assert not np.allclose(first, random_smooth_functions(X, 3, norms, 43))


@pytest.mark.parametrize("kind", ["chebyshev", "fourier"])
def test_functions_are_smooth(kind: str) -> None:
    # The coefficients do not depend on the grid: halving h divides second differences by 4
    # (white noise would keep them O(1)).
    coarse = random_smooth_functions(X, 20, 1.0, 0, kind=kind)
    fine = random_smooth_functions(np.linspace(0, 1, 401), 20, 1.0, 0, kind=kind)
    assert np.allclose(coarse, fine[:, ::2], rtol=0, atol=1e-2)
    ratio = np.abs(np.diff(coarse, 2)).max() / np.abs(np.diff(fine, 2)).max()
    assert 3.5 < ratio < 4.1  # 4 up to the O(h^2) correction of a degree-11 polynomial


def test_single_mode_is_a_constant() -> None:
    functions = random_smooth_functions(X, 4, 2.0, 0, n_modes=1)
    assert np.allclose(np.abs(functions), 2.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_samples": 0}, "n_samples"),
        ({"sup_norm": -1.0}, "sup_norm"),
        ({"sup_norm": np.ones(2)}, "shape"),
        ({"kind": "legendre"}, "unknown kind"),
        ({"n_modes": 0}, "n_modes"),
        ({"smoothness": -1.0}, "smoothness"),
    ],
)
def test_bad_input_raises(kwargs, message: str) -> None:
    arguments = {"x": X, "n_samples": 3, "sup_norm": 1.0, "rng": 0} | kwargs
    with pytest.raises(ValueError, match=message):
        random_smooth_functions(**arguments)
