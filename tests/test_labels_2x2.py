"""The labels of Chapter 9's learned operators: their error estimate against finer labels."""

from __future__ import annotations

import numpy as np
import pytest

from nobackstep_tutorial.hyperbolic2x2.ball import HELD_OUT_2X2, held_out_2x2, label_2x2
from nobackstep_tutorial.learning.coeffs_to_k2x2 import pair_errors

#: float32 storage of the kernels: below this the comparison measures rounding.
ROUNDING = 3e-7


@pytest.mark.parametrize("family", HELD_OUT_2X2)
def test_the_labels_error_estimate_is_within_a_factor_three(family: str) -> None:
    """Labels on 201 points against the same construction on 801 (sixteen times more
    accurate where the extrapolation is fourth order): the estimated error of each label
    is within a factor three of its error, above the float32 rounding of the kernels."""
    coarse = label_2x2(held_out_2x2(np.linspace(0, 1, 201), family, 2, 40))
    fine = label_2x2(held_out_2x2(np.linspace(0, 1, 801), family, 2, 40))
    true = pair_errors(coarse.kernels.astype(float), fine.kernels[..., ::4, ::4].astype(float))
    estimate = coarse.error
    assert np.all(true <= 3 * estimate + ROUNDING), (true, estimate)
    assert np.all(estimate <= 3 * true + ROUNDING), (true, estimate)


def test_the_labels_refuse_a_grid_they_cannot_coarsen() -> None:
    with pytest.raises(ValueError, match="8 k \\+ 1"):
        label_2x2(held_out_2x2(np.linspace(0, 1, 205), "constant", 1, 0))
