"""Plant families and the grid helpers every solver shares."""

from __future__ import annotations

import numpy as np
import pytest

from nobackstep_tutorial import chebyshev_beta, pide_f
from nobackstep_tutorial.grids import check_grid, convolve, integrate


def test_chebyshev_beta_is_the_chebyshev_polynomial() -> None:
    x = np.linspace(0, 1, 101)
    assert np.allclose(chebyshev_beta(x, 3.0), 6.0 * (4 * x**3 - 3 * x))
    assert chebyshev_beta(x, np.array([2.0, 3.0, 4.0])).shape == (3, 101)
    assert np.max(np.abs(chebyshev_beta(x, 7.35, amplitude=5.0))) == pytest.approx(5.0)


def test_pide_f_is_a_lower_triangular_product() -> None:
    x = np.linspace(0, 1, 21)
    f = pide_f(x, 6.0, 3.0)
    b1, b2 = chebyshev_beta(x, 6.0, 4.0), chebyshev_beta(x, 3.0, 4.0)
    assert np.allclose(f, np.tril(np.outer(b1, b2)))
    assert pide_f(x, np.array([3.0, 4.0]), np.array([5.0, 6.0])).shape == (2, 21, 21)
    with pytest.raises(ValueError, match="same shape"):
        pide_f(x, np.array([3.0, 4.0]), 5.0)


def test_convolution_is_second_order() -> None:
    errors = []
    for n in (101, 201):
        x = np.linspace(0, 1, n)
        # (e^x * sin)(x) = (e^x - cos x - sin x) / 2
        exact = (np.exp(x) - np.cos(x) - np.sin(x)) / 2
        errors.append(np.max(np.abs(convolve(np.exp(x), np.sin(x), x[1]) - exact)))
    assert np.log2(errors[0] / errors[1]) == pytest.approx(2.0, abs=0.1)


def test_integrate_and_grid_checks() -> None:
    x, h = check_grid(np.linspace(0, 1, 11))
    assert h == pytest.approx(0.1)
    assert integrate(x, h) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="at least"):
        check_grid([0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite"):
        check_grid([0.0, np.nan, 1.0])
