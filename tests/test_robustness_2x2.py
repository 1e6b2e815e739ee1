"""The small-gain margin of learned 2x2 gains: the window gain, and the guarantee on runs."""

from __future__ import annotations

import numpy as np
import pytest

import nobackstep_tutorial as nb
from nobackstep_tutorial.grids import trapezoid_weights
from nobackstep_tutorial.hyperbolic2x2.robustness import window_operator_2x2


def _setup(n: int):
    x = np.linspace(0, 1, n)
    plant = nb.chapter_example(x)
    return x, plant, nb.solve_2x2_kernels(**plant, x=x)


def test_the_window_gain_converges_with_the_grid() -> None:
    gains = [nb.window_gain_2x2(**p, x=x, kernels=k) for x, p, k in map(_setup, (41, 81))]
    assert abs(gains[0] - gains[1]) <= 1e-2 * gains[1]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_margin_holds_in_the_direction_the_loop_excites_most(sign: float) -> None:
    """Gains off by 0.9 of the margin along the state the boundary inputs excite most (the
    worst case of the Cauchy-Schwarz step): the largest norm falls by at least 0.9 per
    interval of length t_F, as the theorem says."""
    x, plant, kernels = _setup(41)
    operator = window_operator_2x2(**plant, x=x, kernels=kernels)
    weights = np.sqrt(np.tile(trapezoid_weights(x.size, x[1]), 2))
    direction = np.linalg.svd(operator)[0][:, 0] / weights
    margin = nb.gain_margin_2x2(**plant, x=x, kernels=kernels)
    zero = (0 * x, 0 * x)
    delta = direction.reshape(2, -1)
    delta = sign * 0.9 * margin * delta / nb.gain_error_norm(tuple(delta), zero, x)
    gains = nb.gain_2x2(*kernels)
    t_final = nb.finite_time(plant["lam"], plant["mu"], x)
    run = nb.simulate_2x2(
        **plant, x=x, u0=np.sin(np.pi * x) + x + 1.2, v0=np.cos(2 * x), t_end=6 * t_final,
        controller=lambda u, v: nb.control_2x2(gains[0] + delta[0], gains[1] + delta[1],
                                               u, v, x))
    first = run.norm[run.t <= t_final].max()
    sixth = run.norm[run.t >= 5 * t_final].max()
    assert sixth <= 1.05 * 0.9**5 * first


def test_the_error_norm_and_bad_input() -> None:
    x, plant, kernels = _setup(21)
    gains = nb.gain_2x2(*kernels)
    assert nb.gain_error_norm(gains, gains, x) == 0
    shifted = (gains[0] + 0.3, gains[1] - 0.4)
    assert np.isclose(nb.gain_error_norm(shifted, gains, x), 0.5)
    with pytest.raises(ValueError, match="one pair on the grid"):
        nb.window_gain_2x2(**plant, x=x, kernels=(np.ones((5, 5)), np.ones((5, 5))))
    with pytest.raises(ValueError, match="mu"):
        nb.window_gain_2x2(**{**plant, "mu": -plant["mu"]}, x=x, kernels=kernels)
