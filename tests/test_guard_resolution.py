"""Solver resolution (issue 26, class 1): the PIDE and reaction-diffusion solvers know their error.

``solve_rd_kernel`` answered under-resolved problems silently (``lam = 500`` on 21 points:
50 % off; ``lam = 2000`` on 41 points: 175 %), and ``solve_pide_kernel(f=0, g=30)`` at
``n = 101`` was 25 % off without a word, while ``solve_kernel`` warns for the same kernel.
Both now estimate their discretization error from the same solve on every second point (or,
where that grid is too coarse, from the worst constant coefficient's closed form) and warn
with ``UnderResolvedWarning``. The property: a warning whenever the answer is more than a few
per cent off, and none when it is well inside one per cent.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nobackstep_tutorial as nb
from nobackstep_tutorial.reaction_diffusion.kernels import rd_kernel_constant
from nobackstep_tutorial.validation import UnderResolvedWarning


def solve_quietly(solve, *args, **kwargs):
    """The answer and the UnderResolvedWarning messages of one call."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        answer = solve(*args, **kwargs)
    messages = [str(w.message) for w in caught if issubclass(w.category, UnderResolvedWarning)]
    return answer, messages


def relative(kernel: np.ndarray, exact: np.ndarray) -> float:
    size = float(np.max(np.abs(exact)))
    error = float(np.max(np.abs(kernel - exact)))
    return error / size if size > 0 else error


def rd_error(lam: float, n: int, method: str = "box") -> tuple[float, list[str]]:
    x = np.linspace(0, 1, n)
    kernel, messages = solve_quietly(nb.solve_rd_kernel, np.full(n, lam), x, method)
    return relative(kernel, rd_kernel_constant(lam, x)), messages


def pide_error(g: float, n: int) -> tuple[float, list[str]]:
    x = np.linspace(0, 1, n)
    kernel, messages = solve_quietly(nb.solve_pide_kernel, np.zeros((n, n)), x, g=np.full(n, g))
    xs, ys = np.meshgrid(x, x, indexing="ij")
    exact = np.tril(-g * np.exp(g * (xs - ys)))  # the 1-D kernel of beta = g
    return relative(kernel, exact), messages


@pytest.mark.parametrize(("lam", "n"), [(500.0, 21), (2000.0, 41)])
def test_the_issues_reaction_diffusion_cases_warn(lam: float, n: int) -> None:
    error, messages = rd_error(lam, n)
    assert error > 0.4
    assert len(messages) == 1 and "does not resolve this reaction-diffusion kernel" in messages[0]


def test_the_issues_pide_case_warns_with_its_size() -> None:
    error, messages = pide_error(30.0, 101)
    assert error == pytest.approx(0.25, abs=0.05)
    assert len(messages) == 1 and "does not resolve this PIDE kernel" in messages[0]
    stated = float(re.search(r"about (\d+\.\d)%", messages[0]).group(1)) / 100
    assert error / 2 < stated < 2 * error
    with pytest.warns(UnderResolvedWarning):  # as the 1-D solver does for the same kernel
        nb.solve_kernel(np.full(101, 30.0), np.linspace(0, 1, 101))


def test_the_books_plants_are_solved_silently() -> None:
    x = np.linspace(0, 1, 101)
    lam = nb.rd_lambda_samples(x, 8, 0)[0]
    lams = [np.full(101, 14.0), 14 + 6 * np.cos(4 * np.pi * x)]
    lams.extend(lam)
    for values in lams:
        for method in ("box", "richardson"):
            assert solve_quietly(nb.solve_rd_kernel, values, x, method)[1] == []
    samples = nb.pide_ball_functions(x, 6, seed=0)
    for f, g in zip(samples.f, samples.g, strict=True):
        assert solve_quietly(nb.solve_pide_kernel, f, x, g=g)[1] == []


def test_the_estimate_can_be_skipped_for_intermediate_solves() -> None:
    x = np.linspace(0, 1, 21)
    assert solve_quietly(nb.solve_rd_kernel, np.full(21, 500.0), x, estimate=False)[1] == []


def test_a_batch_names_how_many_kernels_are_unresolved() -> None:
    x = np.linspace(0, 1, 41)
    lam = np.stack([np.full(41, 5.0), np.full(41, 1500.0), np.full(41, 10.0)])
    _, messages = solve_quietly(nb.solve_rd_kernel, lam, x)
    assert len(messages) == 1 and "(1 of 3 kernels)" in messages[0]


@settings(max_examples=20, deadline=None)
@given(lam=st.floats(-300.0, 2500.0), n=st.sampled_from([21, 41, 81, 101]))
def test_rd_warns_exactly_when_it_is_off(lam: float, n: int) -> None:
    if np.linspace(0, 1, n)[1] ** 2 * abs(lam) / 16 > 0.25:
        with pytest.raises(ValueError, match="too coarse"):
            nb.solve_rd_kernel(np.full(n, lam), np.linspace(0, 1, n))
        return
    error, messages = rd_error(lam, n)
    if error > 0.03:
        assert messages, (lam, n, error)
    if error < 0.003:
        assert not messages, (lam, n, error, messages)


@settings(max_examples=15, deadline=None)
@given(g=st.floats(-20.0, 45.0), n=st.sampled_from([21, 41, 101]))
def test_pide_warns_exactly_when_it_is_off(g: float, n: int) -> None:
    if abs(1 - 0.5 * g / (n - 1)) < 1e-9 or abs(1 - g / (n - 1)) < 1e-9:
        return  # singular trapezoid equations
    error, messages = pide_error(g, n)
    if error > 0.03:
        assert messages, (g, n, error)
    if error < 0.003:
        assert not messages, (g, n, error, messages)
