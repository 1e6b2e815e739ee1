"""pide_ball: the (g, f) training mixture, the held-out families and the labels' accuracy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import (
    PidePlantSample,
    pide_ball_functions,
    pide_f,
    pide_held_out_functions,
    solve_kernel,
)
from nobackstep_tutorial.pide.ball import (
    PIDE_BALL_BOUND,
    PIDE_BALL_COMPONENTS,
    PIDE_G_BOUND,
    PIDE_HELD_OUT_FAMILIES,
    pide_kernel_labels,
    pide_label_refinement_error,
)

X = np.linspace(0, 1, 101)
FINE = np.linspace(0, 1, 201)  # contains every point of X
LOWER = np.tril(np.ones((FINE.size, FINE.size), dtype=bool))


def _sup(sample: PidePlantSample) -> tuple[np.ndarray, np.ndarray]:
    return np.abs(sample.f).max(axis=(1, 2), initial=0.0), np.abs(sample.g).max(axis=1, initial=0)


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    bound=st.floats(0.5, 40.0),
    g_bound=st.floats(0.0, 10.0),
    n=st.integers(5, 120),
)
def test_mixture_stays_in_the_ball_on_any_grid(
    seed: int, bound: float, g_bound: float, n: int
) -> None:
    amplitude = min(4.0, np.sqrt(bound))
    sample = pide_ball_functions(
        np.linspace(0, 1, n), 16, bound=bound, g_bound=g_bound, amplitude=amplitude, seed=seed
    )
    assert sample.f.shape == (16, n, n) and sample.g.shape == (16, n) and len(sample) == 16
    assert np.all(np.triu(sample.f, 1) == 0)
    f_sup, g_sup = _sup(sample)
    assert np.all(f_sup <= sample.f_sup * (1 + 1e-12)) and np.all(sample.f_sup <= bound * 1.0001)
    assert np.all(g_sup <= sample.g_sup * (1 + 1e-12) + 1e-300)
    assert np.all(sample.g_sup <= g_bound * (1 + 1e-12))


def test_mixture_reaches_its_nominal_sizes_and_covers_the_ball() -> None:
    sample = pide_ball_functions(FINE, 200, seed=3)
    f_sup, g_sup = _sup(sample)
    assert np.all(f_sup <= sample.f_sup * (1 + 1e-12)) and np.all(g_sup <= sample.g_sup * 1.0)
    sized = sample.f_sup > 0
    assert np.all(f_sup[sized] >= 0.97 * sample.f_sup[sized])  # the bound is nearly attained
    with_g = sample.g_sup > 0
    assert np.all(g_sup[with_g] >= 0.999 * sample.g_sup[with_g])
    counts = {name: np.mean(sample.family == name) for name in PIDE_BALL_COMPONENTS}
    for name, weight in PIDE_BALL_COMPONENTS.items():
        assert abs(counts[name] - weight) < 0.08, counts
    generic = sample.family != "paper"
    assert np.all(sample.g[~generic] == 0)  # the paper's setting: g = 0
    assert 0.35 < np.mean(sample.g_sup[generic] == 0) < 0.65  # g = 0 half of the time
    assert np.sum(sample.f_sup[generic] == 0) >= 1 and np.all(sample.f[sample.f_sup == 0] == 0)
    fraction = sample.f_sup[generic] / PIDE_BALL_BOUND
    assert np.sum((fraction > 0) & (fraction < 0.1)) > 5  # tiny plants
    assert np.mean(fraction > 0.75) > 0.4  # weight on the large ones
    assert sample.g_sup.max() > 0.95 * PIDE_G_BOUND
    peak = sample.f.reshape(200, -1)[np.arange(200), np.abs(sample.f.reshape(200, -1)).argmax(1)]
    assert 0.35 < np.mean(peak[sample.f_sup > 0] > 0) < 0.65  # both signs


def test_paper_component_is_the_published_family_with_both_signs() -> None:
    sample = pide_ball_functions(X, 60, seed=5, components={"paper": 1.0})
    assert np.all(sample.family == "paper") and np.all(sample.f_sup == 16.0)
    corner = sample.f[:, -1, -1]
    assert np.allclose(np.abs(corner), 16.0) and 0.3 < np.mean(corner > 0) < 0.7
    # unsigned, f is pide_f(gamma1, gamma2): gamma2 from the edge x = 1 (where the first
    # factor is 1), then gamma1 by a search on a subgrid, and the whole triangle must match
    gammas = np.linspace(3.0, 6.0, 3001)
    unsigned = sample.f * np.sign(corner)[:, None, None]
    edge = np.cos(gammas[:, None] * np.arccos(X))
    gamma2 = gammas[np.argmin(np.abs(unsigned[:, None, -1, :] / 16 - edge[None]).max(-1), 1)]
    coarse = X[::5]
    gamma1 = np.empty(60)
    for s in range(60):
        trial = np.tril(
            16
            * np.cos(gammas[::5, None] * np.arccos(coarse))[:, :, None]
            * np.cos(gamma2[s] * np.arccos(coarse))[None, None, :]
        )
        gamma1[s] = gammas[::5][np.argmin(np.abs(trial - unsigned[s, ::5, ::5]).max((1, 2)))]
    assert np.abs(unsigned - pide_f(X, gamma1, gamma2)).max() < 0.2
    assert np.all((gamma1 >= 3) & (gamma1 <= 6) & (gamma2 >= 3) & (gamma2 <= 6))


def test_amplitude_is_a_parameter_and_must_fit_the_bound() -> None:
    sample = pide_ball_functions(
        X, 10, seed=1, components={"paper": 1.0}, amplitude=6.0, bound=36.0
    )
    assert np.allclose(np.abs(sample.f[:, -1, -1]), 36.0) and np.all(sample.f_sup == 36.0)
    with pytest.raises(ValueError, match="exceeds the bound"):
        pide_ball_functions(X, 10, amplitude=6.0)


def test_seeds_subsets_and_grids_reproduce() -> None:
    first = pide_ball_functions(X, 40, seed=7)
    again = pide_ball_functions(X, 40, seed=np.random.default_rng(7))
    assert np.array_equal(first.f, again.f) and np.array_equal(first.g, again.g)
    assert not np.allclose(first.f, pide_ball_functions(X, 40, seed=8).f)
    part = pide_ball_functions(X, 40, seed=7, subset=[3, 17, 39])
    # a subset is the same rows of the whole set (to rounding: BLAS sums in other orders)
    assert np.allclose(part.f, first.f[[3, 17, 39]], rtol=0, atol=1e-12)
    assert np.allclose(part.g, first.g[[3, 17, 39]], rtol=0, atol=1e-12)
    assert np.array_equal(part.family, first.family[[3, 17, 39]])
    fine = pide_ball_functions(FINE, 40, seed=7, subset=slice(0, 12))
    assert np.allclose(fine.f[:, ::2, ::2], first.f[:12], rtol=0, atol=1e-12)
    assert np.allclose(fine.g[:, ::2], first.g[:12], rtol=0, atol=1e-12)
    for family in PIDE_HELD_OUT_FAMILIES:
        coarse = pide_held_out_functions(X, family, 20, seed=4)
        assert np.array_equal(coarse.f, pide_held_out_functions(X, family, 20, seed=4).f)
        other = pide_held_out_functions(X, family, 20, seed=5)
        assert not (np.allclose(coarse.f, other.f) and np.allclose(coarse.g, other.g)), family
        refined = pide_held_out_functions(FINE, family, 20, seed=4, subset=slice(5, 10))
        assert np.allclose(refined.f[:, ::2, ::2], coarse.f[5:10], rtol=0, atol=1e-12), family
        assert np.allclose(refined.g[:, ::2], coarse.g[5:10], rtol=0, atol=1e-12), family


@pytest.mark.parametrize("family", list(PIDE_HELD_OUT_FAMILIES))
def test_held_out_families_respect_and_fill_their_bounds(family: str) -> None:
    sample = pide_held_out_functions(FINE, family, 60, seed=1)
    assert sample.f.shape == (60, FINE.size, FINE.size) and np.all(sample.family == family)
    f_bound, g_bound = PIDE_HELD_OUT_FAMILIES[family]
    f_sup, g_sup = _sup(sample)
    assert np.all(f_sup <= sample.f_sup * (1 + 1e-12)) and np.all(sample.f_sup <= f_bound)
    assert np.all(g_sup <= sample.g_sup * (1 + 1e-12)) and np.all(sample.g_sup <= g_bound)
    if f_bound:
        assert f_sup.max() > 0.8 * f_bound and f_sup.min() < 0.2 * f_bound
        if family != "sums_of_products":  # there the bound is reached when the signs agree
            assert np.all(f_sup >= 0.98 * sample.f_sup)
        values = sample.f[:, LOWER]
        peak = values[np.arange(60), np.abs(values).argmax(1)]
        assert 0.25 < np.mean(peak > 0) < 0.75, family  # both signs
    if g_bound:
        assert g_sup.max() > 0.8 * g_bound and np.all(g_sup >= 0.999 * sample.g_sup)
    else:
        assert np.all(sample.g == 0)


def test_g_only_kernels_are_the_one_dimensional_kernels() -> None:
    sample = pide_held_out_functions(X, "g_only", 4, seed=2)
    assert np.all(sample.f == 0)
    labels = pide_kernel_labels(
        lambda grid, rows: pide_held_out_functions(grid, "g_only", 4, seed=2, subset=rows), X, 4
    )
    one_d = solve_kernel(sample.g, X, "richardson")  # k(x, y) = k_1D(x - y)
    rows, cols = np.tril_indices(X.size)
    assert np.abs(labels[:, rows, cols] - one_d[:, rows - cols]).max() < 1e-8 * np.abs(one_d).max()


def test_bumps_with_g_adds_a_g_to_the_bumps() -> None:
    plain = pide_held_out_functions(X, "bumps", 10, seed=6)
    with_g = pide_held_out_functions(X, "bumps_with_g", 10, seed=6)
    assert np.array_equal(plain.f, with_g.f) and np.all(with_g.g_sup > 0)


def test_empty_and_tiny_requests() -> None:
    assert pide_ball_functions(X, 0).f.shape == (0, 101, 101)
    assert pide_held_out_functions(X, "bumps", 0).g.shape == (0, 101)
    small = pide_ball_functions(np.linspace(0, 1, 5), 3, seed=1)
    assert small.f.shape == (3, 5, 5)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"count": -1}, "count"),
        ({"count": 2.5}, "count"),
        ({"count": True}, "count"),
        ({"bound": 0.0}, "bound"),
        ({"bound": np.inf}, "bound"),
        ({"g_bound": -1.0}, "g_bound"),
        ({"amplitude": np.nan}, "amplitude"),
        ({"seed": -3}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"g_zero": 1.5}, "g_zero"),
        ({"components": {"chebyshev": 1.0}}, "unknown component"),
        ({"components": {"paper": -1.0, "smooth": 2.0}}, "non-negative"),
        ({"components": {"paper": 0.0}}, "not all zero"),
        ({"subset": [0, 7]}, "subset"),
        ({"subset": [[0]]}, "subset"),
    ],
)
def test_mixture_rejects_bad_input(kwargs: dict, message: str) -> None:
    arguments = {"count": 5, **kwargs}
    count = arguments.pop("count")
    with pytest.raises(ValueError, match=message):
        pide_ball_functions(X, count, **arguments)


def test_huge_requests_are_refused_before_allocating() -> None:
    with pytest.raises(ValueError, match="GiB"):
        pide_ball_functions(X, 40_000)
    with pytest.raises(ValueError, match="exceeds 50,000"):
        pide_ball_functions(X, 10**6, subset=slice(0, 2))
    with pytest.raises(ValueError, match="GiB"):
        pide_held_out_functions(X, "bumps", 10**6)
    assert len(pide_ball_functions(X, 5000, subset=slice(0, 2))) == 2  # a subset is fine
    assert len(pide_held_out_functions(X, "bumps", 10**6, subset=slice(0, 2))) == 2


def test_held_out_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="unknown family"):
        pide_held_out_functions(X, "chebyshev", 5)
    with pytest.raises(ValueError, match="count"):
        pide_held_out_functions(X, "bumps", -2)
    with pytest.raises(ValueError, match="seed"):
        pide_held_out_functions(X, "bumps", 2, seed=-1)
    with pytest.raises(ValueError, match="uniform"):
        pide_held_out_functions(np.array([0.0, 0.2, 0.3, 0.5, 1.0]), "polynomial", 2)
    with pytest.raises(ValueError, match="at least 5"):
        pide_ball_functions(np.linspace(0, 1, 4), 2)


def test_labels_are_far_more_accurate_than_the_networks_targets() -> None:
    # Romberg labels on 26 points (26 / 51 / 101), measured against the same on 51 points:
    # sixth order is orders of magnitude below the trapezoid solver (targets: 2e-2 held out,
    # 2e-3 on the paper's family)
    grid = np.linspace(0, 1, 26)

    def mixture(points: np.ndarray, rows: np.ndarray) -> PidePlantSample:
        return pide_ball_functions(
            points,
            40,
            seed=12,
            subset=rows,
            components={"paper": 0.25, "product": 0.25, "sum": 0.25, "smooth": 0.25},
        )

    romberg = pide_label_refinement_error(mixture, grid, 6, levels=3)
    trapezoid = pide_label_refinement_error(mixture, grid, 6, levels=1)
    assert np.all(romberg < 1e-2 * trapezoid + 1e-14)
    assert 1e-4 < trapezoid.max() < 0.1 and romberg.max() < 1e-4
    for family in ("signed_products", "bumps_with_g"):
        errors = pide_label_refinement_error(
            lambda points, rows, family=family: pide_held_out_functions(
                points, family, 3, seed=1, subset=rows
            ),
            grid,
            3,
        )
        assert errors.max() < 1e-5, family


def test_labels_reject_plants_that_change_with_the_grid() -> None:
    rng = np.random.default_rng(0)

    def noisy(points: np.ndarray, rows: np.ndarray) -> PidePlantSample:
        sample = pide_held_out_functions(points, "bumps", 2, seed=1, subset=rows)
        return PidePlantSample(
            sample.f + rng.uniform(size=sample.f.shape) * 1e-3,
            sample.g,
            sample.family,
            sample.f_sup,
            sample.g_sup,
        )

    with pytest.raises(ValueError, match="different plants"):
        pide_kernel_labels(noisy, np.linspace(0, 1, 11), 2)
    with pytest.raises(ValueError, match="shape"):
        pide_kernel_labels(
            lambda points, rows: pide_held_out_functions(X, "bumps", 2, subset=rows),
            np.linspace(0, 1, 11),
            2,
        )
    with pytest.raises(ValueError, match="levels"):
        pide_kernel_labels(lambda p, r: None, X, 2, levels=0)

    def zero_plants(points: np.ndarray, rows: np.ndarray) -> PidePlantSample:
        zeros = np.zeros(rows.size)
        return PidePlantSample(
            np.zeros((rows.size, points.size, points.size)),
            np.zeros((rows.size, points.size)),
            np.full(rows.size, "zero"),
            zeros,
            zeros,
        )

    zero = pide_label_refinement_error(zero_plants, np.linspace(0, 1, 11), 2)
    assert np.array_equal(zero, np.zeros(2))  # a zero plant has a zero kernel, no 0 / 0
