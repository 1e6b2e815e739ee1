"""ball: the training mixture, the held-out families and the label check by refinement."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import PlantSample, ball_functions, held_out_functions, solve_kernel
from nobackstep_tutorial.transport.ball import (
    BALL_COMPONENTS,
    HELD_OUT_FAMILIES,
    label_refinement_error,
)

X = np.linspace(0, 1, 1001)
FINE = np.linspace(0, 1, 8001)  # contains every point of X


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), bound=st.floats(0.1, 20.0), n=st.integers(3, 400))
def test_mixture_stays_in_the_ball(seed: int, bound: float, n: int) -> None:
    sample = ball_functions(np.linspace(0, 1, n), 40, bound=bound, seed=seed)
    assert sample.beta.shape == (40, n) and len(sample) == 40
    assert np.all(np.max(np.abs(sample.beta), axis=1) <= sample.sup_norm * (1 + 1e-12))
    assert np.all(sample.sup_norm <= bound * (1 + 1e-15))


def test_mixture_reaches_its_nominal_sizes_and_covers_the_ball() -> None:
    sample = ball_functions(FINE, 3000, seed=3)
    sup = np.max(np.abs(sample.beta), axis=1)
    assert np.all(sup <= sample.sup_norm * (1 + 1e-12))
    assert np.all(sup >= sample.sup_norm * (1 - 1e-3))
    counts = {name: int(np.sum(sample.family == name)) for name in BALL_COMPONENTS}
    for name, weight in BALL_COMPONENTS.items():
        assert abs(counts[name] / 3000 - weight) < 0.04, counts
    fraction = sample.sup_norm / 6.0
    generic = sample.family != "paper"
    assert np.sum(fraction[generic] == 0) > 10  # exactly zero plants
    assert np.all(sample.beta[sample.sup_norm == 0] == 0)
    assert np.sum((fraction[generic] > 0) & (fraction[generic] < 1e-2)) > 30  # tiny ones
    assert np.sum(fraction[generic] > 0.75) > 0.4 * generic.sum()  # weight on large ones
    assert np.histogram(fraction[generic], bins=10, range=(0, 1))[0].min() > 20
    # both signs: the value of largest modulus is positive for about half of the plants
    peak = sample.beta[np.arange(3000), np.argmax(np.abs(sample.beta), axis=1)]
    assert 0.4 < np.mean(peak[sup > 0] > 0) < 0.6


def _distance_to_chebyshev(rows: np.ndarray, amplitude: float) -> np.ndarray:
    """Sup distance of each row to the nearest amplitude cos(gamma arccos x), gamma in [2, 10]."""
    gammas = np.linspace(2, 10, 16001)
    family = amplitude * np.cos(gammas[:, None] * np.arccos(X[::25]))
    return np.array([np.min(np.abs(family - row[::25]).max(axis=1)) for row in rows])


def test_paper_component_is_the_papers_family_with_both_signs() -> None:
    sample = ball_functions(X, 300, seed=5, components={"paper": 1.0})
    assert np.all(sample.family == "paper") and np.all(sample.sup_norm == 6.0)
    at_one = sample.beta[:, -1]  # cos(gamma arccos 1) = 1: beta(1) = +-6
    assert np.allclose(np.abs(at_one), 6.0)
    assert 0.4 < np.mean(at_one > 0) < 0.6
    signed = sample.beta[:40] * np.sign(at_one[:40, None])
    assert _distance_to_chebyshev(signed, 6.0).max() < 2e-2
    # a Chebyshev shape of another amplitude is far from all of them
    assert _distance_to_chebyshev(signed * 5 / 6, 6.0).min() > 0.5


def test_chebyshev_shapes_appear_only_at_the_full_amplitude() -> None:
    # held out genuinely: outside the "paper" component no sample is a Chebyshev shape
    # A cos(gamma arccos x); the nearest one is a few percent away (low-degree polynomials
    # come closest to T_2 and T_3), and hardly any sample lies within 10 %
    sample = ball_functions(X, 2000, seed=9)
    gammas = np.linspace(2, 10, 801)
    shapes = np.cos(gammas[:, None] * np.arccos(X))
    generic = sample.beta[(sample.family != "paper") & (sample.sup_norm > 0.6)]
    unit = generic / np.linalg.norm(generic, axis=1, keepdims=True)
    basis = shapes / np.linalg.norm(shapes, axis=1, keepdims=True)
    cosine = np.max(np.abs(unit @ basis.T), axis=1)  # to the nearest shape, either sign
    distance = np.sqrt(2 * (1 - cosine))  # relative L2 distance of the unit vectors
    assert distance.min() > 0.02
    assert np.mean(distance < 0.1) < 0.01


def test_seeds_reproduce_and_draws_do_not_depend_on_the_grid() -> None:
    first = ball_functions(X, 200, seed=7)
    again = ball_functions(X, 200, seed=np.random.default_rng(7))
    assert np.array_equal(first.beta, again.beta) and np.array_equal(first.family, again.family)
    assert not np.allclose(first.beta, ball_functions(X, 200, seed=8).beta)
    fine = ball_functions(FINE, 200, seed=7)
    assert np.allclose(fine.beta[:, ::8], first.beta, rtol=0, atol=1e-12)
    assert np.array_equal(fine.sup_norm, first.sup_norm)
    for family in HELD_OUT_FAMILIES:
        coarse = held_out_functions(X, family, 50, seed=4)
        assert np.array_equal(coarse.beta, held_out_functions(X, family, 50, seed=4).beta)
        assert not np.allclose(coarse.beta, held_out_functions(X, family, 50, seed=5).beta)
        refined = held_out_functions(FINE, family, 50, seed=4)
        assert np.allclose(refined.beta[:, ::8], coarse.beta, rtol=0, atol=1e-12), family


@pytest.mark.parametrize("family", list(HELD_OUT_FAMILIES))
def test_held_out_families_respect_their_bounds(family: str) -> None:
    sample = held_out_functions(FINE, family, 400, seed=1)
    assert isinstance(sample, PlantSample) and sample.beta.shape == (400, FINE.size)
    assert np.all(sample.family == family)
    sup = np.max(np.abs(sample.beta), axis=1)
    bound = HELD_OUT_FAMILIES[family]
    assert np.all(sup <= sample.sup_norm * (1 + 1e-12)) and np.all(sample.sup_norm <= bound)
    assert np.all(sup >= sample.sup_norm * (1 - 1e-3))
    assert sup.max() > 0.97 * bound  # the family fills its ball
    if family != "published":
        assert sup.min() < 0.1 * bound
        peak = sample.beta[np.arange(400), np.argmax(np.abs(sample.beta), axis=1)]
        assert 0.35 < np.mean(peak > 0) < 0.65  # both signs


def test_published_family_is_the_published_default() -> None:
    sample = held_out_functions(X, "published", 30, seed=2)
    assert np.allclose(sample.beta[:, -1], 5.0) and np.all(sample.sup_norm == 5.0)
    assert _distance_to_chebyshev(sample.beta, 5.0).max() < 2e-2


def test_closed_form_kernels_of_the_exponential_and_linear_families() -> None:
    exponential = held_out_functions(X, "exponential", 50, seed=3).beta
    a = exponential[:, 0]
    b = np.log(exponential[:, -1] / a)
    exact = -a[:, None] * np.exp((a + b)[:, None] * X)
    labels = solve_kernel(exponential, X, "richardson")
    assert np.max(np.abs(labels - exact) / np.max(np.abs(exact), axis=1, keepdims=True)) < 1e-9
    linear = held_out_functions(X, "linear", 50, seed=3).beta
    q = linear[:, -1].astype(complex)[:, None]
    exact = np.real(-np.sqrt(q) * np.sinh(np.sqrt(q) * X))
    labels = solve_kernel(linear, X, "richardson")
    assert np.max(np.abs(labels - exact)) < 1e-10


def test_empty_samples() -> None:
    assert ball_functions(X, 0).beta.shape == (0, X.size)
    assert held_out_functions(X, "bumps", 0).beta.shape == (0, X.size)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"count": -1}, "count"),
        ({"count": 2.5}, "count"),
        ({"count": True}, "count"),
        ({"bound": 0.0}, "bound"),
        ({"bound": np.inf}, "bound"),
        ({"bound": np.nan}, "bound"),
        ({"seed": -3}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"components": {"chebyshev": 1.0}}, "unknown component"),
        ({"components": {"paper": -1.0, "gp": 2.0}}, "non-negative"),
        ({"components": {"paper": 0.0}}, "not all zero"),
        ({"components": {"gp": np.nan}}, "non-negative"),
    ],
)
def test_mixture_rejects_bad_input(kwargs: dict, message: str) -> None:
    arguments = {"count": 5, **kwargs}
    count = arguments.pop("count")
    with pytest.raises(ValueError, match=message):
        ball_functions(X, count, **arguments)


def test_huge_requests_are_refused_before_allocating() -> None:
    with pytest.raises(ValueError, match="GiB"):
        ball_functions(X, 10**9)
    with pytest.raises(ValueError, match="GiB"):
        held_out_functions(X, "bumps", 10**9)


def test_held_out_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="unknown family"):
        held_out_functions(X, "chebyshev", 5)
    with pytest.raises(ValueError, match="count"):
        held_out_functions(X, "steps", -2)
    with pytest.raises(ValueError, match="seed"):
        held_out_functions(X, "steps", 2, seed=-1)
    with pytest.raises(ValueError, match="uniform"):
        held_out_functions(np.array([0.0, 0.3, 1.0]), "linear", 2)
    with pytest.raises(ValueError, match="uniform"):
        ball_functions(np.array([0.0, 0.3, 1.0]), 2)


def test_labels_are_far_more_accurate_than_the_networks_targets() -> None:
    # fourth-order labels on 1001 points: error below 1e-8 for the mixture and the families,
    # where the trapezoid rule is near 1e-4 (targets: 1e-2 held out, 5e-3 paper's family)
    def mixture(grid: np.ndarray) -> np.ndarray:
        return ball_functions(grid, 60, seed=12).beta

    richardson = label_refinement_error(mixture, X)
    trapezoid = label_refinement_error(mixture, X, method="trapezoid")
    assert richardson.max() < 1e-8 and 1e-6 < trapezoid.max() < 1e-3
    zero = label_refinement_error(lambda grid: np.zeros((2, grid.size)), X)
    assert np.array_equal(zero, np.zeros(2))  # a zero plant has a zero kernel, no 0 / 0
    for family in HELD_OUT_FAMILIES:
        errors = label_refinement_error(
            lambda grid, family=family: held_out_functions(grid, family, 20, seed=1).beta, X
        )
        assert errors.max() < 1e-8, family
    # second order: against 4x and 2x finer grids the measured errors are (1 - 1/16) e and
    # (1 - 1/4) e for the labels' error e, a ratio of 1.25
    coarse = np.linspace(0, 1, 201)
    by_four = label_refinement_error(mixture, coarse, method="trapezoid")
    by_two = label_refinement_error(mixture, coarse, method="trapezoid", refine=2)
    nonzero = by_two > 0
    assert abs(np.median(by_four[nonzero] / by_two[nonzero]) - 1.25) < 0.05


def test_label_refinement_error_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="refine"):
        label_refinement_error(lambda g: np.ones((1, g.size)), X, refine=1)
    with pytest.raises(ValueError, match="shape"):
        label_refinement_error(lambda g: np.ones((1, 5)), X)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="different plants"):
        label_refinement_error(lambda g: rng.uniform(size=(1, g.size)), X)
