"""The paper's constants: values, limits and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from nobackstep_tutorial.transport import bounds


def test_epsilon_star_is_largest_at_c_equal_two() -> None:
    c = np.linspace(0.1, 6, 600)
    values = bounds.epsilon_star(5.0, c)
    assert c[np.argmax(values)] == pytest.approx(2.0, abs=0.01)
    assert bounds.epsilon_star(5.0) == pytest.approx(2 / (6 * np.e))


def test_decay_rate_changes_sign_at_epsilon_star() -> None:
    for B in (1.0, 6.0):
        for c in (1.0, 2.0, 3.0):
            eps = bounds.epsilon_star(B, c)
            assert bounds.decay_rate(eps, B, c) == pytest.approx(
                c - c * np.exp(c) * np.exp(-c), abs=1e-12
            )
            assert bounds.decay_rate(0.99 * eps, B, c) > 0 > bounds.decay_rate(1.01 * eps, B, c)
    assert bounds.decay_rate(0.0, 6.0, 2.0) == 2.0


def test_overshoot_and_kernel_bound_limits() -> None:
    assert bounds.overshoot(0.0, 0.0, 2.0) == pytest.approx(np.e)
    assert bounds.kernel_sup_bound(6.0, 1.0) == pytest.approx(6 * np.exp(6))
    assert bounds.lipschitz_constant(2.0) == pytest.approx(np.exp(6.0))


def test_feedback_constants_of_theorem_2() -> None:
    eps_star = bounds.feedback_epsilon_star(2.0, 10.0, 1.0)
    assert bounds.attraction_radius(eps_star, 2.0, 10.0, 1.0) == pytest.approx(0.0, abs=1e-12)
    assert bounds.attraction_radius(0.5 * eps_star, 2.0, 10.0, 1.0) > 0
    assert bounds.residual_bound(0.1, 2.0, 1.0) == pytest.approx(3 * np.exp(0.5) * 0.1)


@pytest.mark.parametrize(
    "call",
    [
        lambda: bounds.epsilon_star(-1.0),
        lambda: bounds.epsilon_star(1.0, 0.0),
        lambda: bounds.decay_rate(np.nan, 1.0),
        lambda: bounds.overshoot(0.1, -2.0),
    ],
)
def test_bad_input_raises(call) -> None:
    with pytest.raises(ValueError, match="must be finite"):
        call()


def test_lipschitz_constants_of_lemma_1() -> None:
    assert bounds.lipschitz_constant_proof(0.0) == bounds.lipschitz_constant_sharp(0.0) == 1.0
    assert bounds.lipschitz_constant_proof(1.0) == pytest.approx((1 + np.e) * np.e)
    assert bounds.lipschitz_constant_sharp(2.0) == pytest.approx(3 * np.exp(2.0))
    B = np.array([0.5, 6.0])
    assert np.allclose(
        bounds.kernel_difference_bound(B, 1.0)[:, 0], bounds.lipschitz_constant_sharp(B)
    )
    assert bounds.kernel_sup_bound_on_grid(2.0, np.linspace(0, 1, 3)) == pytest.approx(
        2.0 * (1.5 / 0.5) ** np.arange(3)
    )
