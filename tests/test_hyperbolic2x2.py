"""The 2x2 hyperbolic plant: kernels (order, residual, closed form), simulator, loops, guards."""

from __future__ import annotations

import functools
import importlib.util
import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

import nobackstep_tutorial as nb
from nobackstep_tutorial.hyperbolic2x2 import march as march2x2
from nobackstep_tutorial.hyperbolic2x2.kernels import check_coefficients
from nobackstep_tutorial.hyperbolic2x2.march import solve_goursat as solve_system
from nobackstep_tutorial.hyperbolic2x2.observer import observer_system


def grid(n: int) -> np.ndarray:
    return np.linspace(0.0, 1.0, n)


@functools.cache
def example_kernels(n: int) -> tuple[np.ndarray, np.ndarray]:
    x = grid(n)
    return nb.solve_2x2_kernels(**nb.chapter_example(x), x=x, estimate=False)


def order(coarse: float, fine: float) -> float:
    return float(np.log2(coarse / fine))


# --- kernels -------------------------------------------------------------------------------


def transported_kernel(n: int) -> np.ndarray:
    """``q = 0``, ``c1 = 0``: ``K_vv = 0`` and ``lam(xi) K_vu`` is constant on characteristics,
    ``phi(x) + psi(xi) = const`` with ``phi' = 1/mu``, ``psi' = 1/lam``."""
    x = grid(n)
    phi = lambda s: -2 * np.log1p(-s / 4)  # noqa: E731 - mu = 2 - s/2
    psi = lambda s: 2 * np.log1p(s / 2)  # noqa: E731 - lam = 1 + s/2
    exact = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            level = phi(x[i]) + psi(x[j])
            x0 = x[i] if i == j else brentq(lambda s, c=level: phi(s) + psi(s) - c, x[j], x[i])
            lam0, mu0 = 1 + x0 / 2, 2 - x0 / 2
            exact[i, j] = -lam0 * (1 + np.sin(3 * x0)) / (lam0 + mu0) / (1 + x[j] / 2)
    return exact


@pytest.mark.parametrize("method", ["characteristics", "successive"])
def test_a_transported_kernel_converges_at_second_order_to_its_closed_form(method: str) -> None:
    errors = []
    for n in (11, 21, 41):
        x = grid(n)
        K, L = nb.solve_2x2_kernels(
            1 + x / 2, 2 - x / 2, 0 * x, 1 + np.sin(3 * x), 0.0, x, method, estimate=False
        )
        assert np.abs(L).max() == 0.0
        errors.append(np.abs(K - transported_kernel(n)).max())
    assert errors[-1] < 1e-4
    assert min(order(errors[0], errors[1]), order(errors[1], errors[2])) >= 1.8, errors


def test_the_example_kernels_converge_at_second_order_under_refinement() -> None:
    pairs = [example_kernels(n) for n in (21, 41, 81)]
    changes = []
    for (K, L), (K2, L2) in itertools.pairwise(pairs):
        changes.append(max(np.abs(K - K2[::2, ::2]).max(), np.abs(L - L2[::2, ::2]).max()))
    assert order(*changes) >= 1.8, changes


def test_the_residual_vanishes_at_second_order_and_the_boundary_conditions_hold() -> None:
    residuals = []
    for n in (41, 81):
        x = grid(n)
        check = nb.kernel_residual_2x2(*example_kernels(n), **nb.chapter_example(x), x=x)
        assert float(check.diagonal) < 1e-12 and float(check.side) < 1e-12
        residuals.append(float(check.relative))
    assert residuals[1] < 2e-3
    assert order(*residuals) >= 1.8, residuals


def test_the_residual_sees_a_wrong_kernel() -> None:
    x = grid(41)
    K, L = example_kernels(41)
    check = nb.kernel_residual_2x2(1.01 * K, L, **nb.chapter_example(x), x=x)
    assert float(check.relative) > 5 * float(
        nb.kernel_residual_2x2(K, L, **nb.chapter_example(x), x=x).relative
    )


def test_successive_approximations_reach_the_same_discrete_kernels() -> None:
    x = grid(15)
    coefficients = nb.chapter_example(x)
    K, L = nb.solve_2x2_kernels(**coefficients, x=x, estimate=False)
    K2, L2 = nb.solve_2x2_kernels(**coefficients, x=x, method="successive", estimate=False)
    assert np.abs(K2 - K).max() < 1e-11 and np.abs(L2 - L).max() < 1e-11


def test_a_batch_is_solved_as_its_members_and_gains_are_the_last_rows() -> None:
    x = grid(21)
    c = nb.chapter_example(x)
    lam = np.stack([c["lam"], 1.2 * c["lam"]])
    q = np.array([1.2, -0.5])
    K, L = nb.solve_2x2_kernels(lam, c["mu"], c["c1"], c["c2"], q, x, estimate=False)
    assert K.shape == (2, 21, 21)
    for b in range(2):
        Kb, Lb = nb.solve_2x2_kernels(lam[b], c["mu"], c["c1"], c["c2"], q[b], x, estimate=False)
        assert np.allclose(K[b], Kb, rtol=0, atol=1e-13) and np.allclose(L[b], Lb, atol=1e-13)
    gains = nb.solve_2x2_kernels(lam, c["mu"], c["c1"], c["c2"], q, x, gains_only=True)
    assert np.array_equal(gains[0], K[:, -1]) and np.array_equal(gains[1], L[:, -1])
    assert np.all(np.triu(K[0], 1) == 0)


def test_no_coupling_into_v_means_no_kernels() -> None:
    x = grid(21)
    K, L = nb.solve_2x2_kernels(1 + x, 1 + x, 3 + x, 0 * x, 2.0, x)
    assert np.abs(K).max() == 0 and np.abs(L).max() == 0


# --- the simulator and the loops -----------------------------------------------------------


def bump(s: np.ndarray) -> np.ndarray:
    return np.exp(-((s - 0.5) ** 2) / 0.01)


def test_the_simulator_is_second_order_on_a_translation() -> None:
    errors = []
    t_end = 0.3
    for n in (51, 101, 201):
        x = grid(n)
        zero = 0 * x
        run = nb.simulate_2x2(
            1 + x / 2, 1.5 + zero, zero, zero, 0.0, x, bump(x), bump(x), t_end, dt=1 / (3 * (n - 1))
        )
        arc = 2 * np.log1p(x / 2) - t_end  # lam = 1 + x/2: Phi(x) = 2 log(1 + x/2)
        exact_u = np.where(arc >= 0, bump(2 * np.expm1(np.maximum(arc, 0) / 2)), 0.0)
        exact_v = np.where(x + 1.5 * t_end <= 1, bump(x + 1.5 * t_end), 0.0)
        errors.append(max(np.abs(run.u[-1] - exact_u).max(), np.abs(run.v[-1] - exact_v).max()))
    assert errors[-1] < 1e-3
    assert min(order(errors[0], errors[1]), order(errors[1], errors[2])) >= 1.8, errors


def test_the_closed_loop_reaches_zero_in_finite_time_while_the_open_loop_grows() -> None:
    n = 101
    x = grid(n)
    c = nb.chapter_example(x)
    t_final = nb.finite_time(c["lam"], c["mu"], x)
    u0, v0 = np.sin(np.pi * x) + x + 1.2, np.cos(2 * x)  # u0(0) = q v0(0)
    kernels = example_kernels(n)
    closed = nb.simulate_2x2(**c, x=x, u0=u0, v0=v0, t_end=t_final + 0.5, kernels=kernels)
    opened = nb.simulate_2x2(**c, x=x, u0=u0, v0=v0, t_end=t_final + 0.5)
    assert closed.norm[-1] <= 1e-3 * closed.norm[0]
    assert opened.norm[-1] >= 5 * opened.norm[0]
    before = np.searchsorted(closed.t, 0.75 * t_final)
    assert closed.norm[before] > 1e-2 * closed.norm[0]  # not before: the time is finite, not less


def test_the_observer_error_vanishes_in_finite_time_and_output_feedback_stabilizes() -> None:
    n = 101
    x = grid(n)
    c = nb.chapter_example(x)
    t_final = nb.finite_time(c["lam"], c["mu"], x)
    run = nb.simulate_2x2_output_feedback(
        **c,
        x=x,
        u0=np.sin(np.pi * x) + x + 1.2,
        v0=np.cos(2 * x),
        t_end=2 * t_final + 0.5,
        kernels=example_kernels(n),
        observer_kernels=nb.solve_2x2_observer_kernels(**c, x=x),
    )
    error, state = run.norm("error"), run.norm("state")
    after = np.searchsorted(run.t, t_final + 0.5)
    assert error[after] <= 1e-3 * error[0]
    assert state[-1] <= 1e-3 * state[0]
    p_u, p_v = nb.observer_gains_2x2(*nb.solve_2x2_observer_kernels(**c, x=x), c["lam"][-1])
    assert p_u.shape == p_v.shape == (n,)


def test_the_arz_model_is_congested_and_stabilized() -> None:
    x = grid(81)
    arz = nb.arz_coefficients(x)
    assert arz["q"] < 0 and np.all(arz["c2"] < 0)
    t_final = nb.finite_time(arz["lam"], arz["mu"], x)
    run = nb.simulate_2x2(
        **arz,
        x=x,
        u0=0.5 * np.sin(np.pi * x),
        v0=0.3 * np.cos(np.pi * x),
        t_end=1.2 * t_final,
        kernels=nb.solve_2x2_kernels(**arz, x=x),
    )
    assert run.norm[-1] <= 1e-3 * run.norm[0]
    with pytest.raises(ValueError, match="not congested"):
        nb.arz_coefficients(x, nb.ArzParameters(rho_star=0.02))


# --- guards --------------------------------------------------------------------------------

X21 = grid(21)
NAMES = ("lam", "mu", "c1", "c2")


def arguments() -> dict[str, object]:
    return {**nb.chapter_example(X21), "x": X21}


@settings(max_examples=30, deadline=None)
@given(name=st.sampled_from(NAMES), bad=st.sampled_from([np.nan, np.inf, -np.inf]))
def test_non_finite_coefficients_are_refused_by_name(name: str, bad: float) -> None:
    args = arguments()
    values = np.array(args[name], dtype=float)
    values[7] = bad
    args[name] = values
    with pytest.raises(ValueError, match=name):
        nb.solve_2x2_kernels(**args)


@settings(max_examples=30, deadline=None)
@given(name=st.sampled_from(("lam", "mu")), low=st.floats(-5.0, 0.0))
def test_speeds_that_are_not_positive_are_refused(name: str, low: float) -> None:
    args = arguments()
    values = np.array(args[name], dtype=float)
    values[3] = low
    args[name] = values
    with pytest.raises(ValueError, match=f"{name} must be positive"):
        nb.solve_2x2_kernels(**args)
    with pytest.raises(ValueError, match=f"{name} must be positive"):
        nb.simulate_2x2(**args, u0=X21, v0=X21, t_end=1.0)


@settings(max_examples=30, deadline=None)
@given(name=st.sampled_from(NAMES), length=st.integers(1, 40).filter(lambda m: m != 21))
def test_coefficients_off_the_grid_are_refused_by_name(name: str, length: int) -> None:
    args = arguments()
    args[name] = np.ones(length)
    with pytest.raises(ValueError, match=f"{name} must have the grid's length 21"):
        nb.solve_2x2_kernels(**args)


@settings(max_examples=20, deadline=None)
@given(q=st.sampled_from([np.nan, np.inf, "one", None, 1j]))
def test_a_bad_boundary_coupling_is_refused(q: object) -> None:
    args = arguments()
    args["q"] = q
    with pytest.raises(ValueError, match="q"):
        nb.solve_2x2_kernels(**args)


def test_bad_grids_methods_steps_and_sizes_are_refused() -> None:
    args = arguments()
    with pytest.raises(ValueError, match="grid x must be uniform"):
        nb.solve_2x2_kernels(**{**args, "x": X21**2})
    with pytest.raises(ValueError, match="unknown method"):
        nb.solve_2x2_kernels(**args, method="euler")
    with pytest.raises(ValueError, match="too coarse"):
        nb.solve_2x2_kernels(**{**args, "c2": 100 * args["c2"]})
    with pytest.raises(ValueError, match="dt = "):
        nb.simulate_2x2(**args, u0=X21, v0=X21, t_end=1.0, dt=0.5)
    with pytest.raises(ValueError, match="would need"):
        nb.solve_2x2_kernels(np.broadcast_to(1.0, (5_000_000, 21)), 1 + X21, X21, X21, 1.0, X21)
    with pytest.raises(ValueError, match="K_vu must be square"):
        nb.gain_2x2(np.ones((3, 4)), np.ones((3, 4)))


@settings(max_examples=40, deadline=None)
@given(
    scales=st.lists(st.floats(0.0, 4.0, allow_nan=False), min_size=1, max_size=4),
    slow=st.floats(0.2, 1.0),
)
@example(scales=[1.0, 3.0], slow=0.5)  # each alone is marched; the pair was once refused
def test_a_batch_is_refused_exactly_when_one_of_its_plants_is(scales, slow) -> None:
    """The implicit step's bound holds plant by plant: a batch mixing a slow plant and a
    strongly coupled one is marched if each of them alone is."""
    args = arguments()
    count = len(scales)
    mu = np.stack([np.asarray(args["mu"]) * (slow if k == 0 else 1.0) for k in range(count)])
    c2 = np.stack([np.asarray(args["c2"]) * s for s in scales])
    batch = {**args, "mu": mu, "c2": c2, "q": np.full(count, args["q"])}

    def refused(**plant) -> bool:
        try:
            nb.solve_2x2_kernels(**plant, gains_only=True, estimate=False)
        except ValueError as error:
            assert "too coarse" in str(error)
            return True
        return False

    alone = [refused(**{**batch, "mu": mu[k], "c2": c2[k], "q": args["q"]})
             for k in range(count)]
    assert refused(**batch) == any(alone)
    if not any(alone):
        together = nb.solve_2x2_kernels(**batch, gains_only=True, estimate=False)[0]
        first = nb.solve_2x2_kernels(**{**batch, "mu": mu[0], "c2": c2[0], "q": args["q"]},
                                     gains_only=True, estimate=False)[0]
        np.testing.assert_allclose(together[0], first, rtol=1e-12, atol=1e-14)


# --- the march against the reference march it replaced ---------------------------------------


def reference_march():
    """The row-by-row march of commit 0db02c1, kept in ``benchmarks/`` as the reference."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "kernels2x2_0db02c1.py"
    spec = importlib.util.spec_from_file_location("kernels2x2_0db02c1", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def smooth_batch(x: np.ndarray, count: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)

    def smooth(low: float, high: float) -> np.ndarray:
        a = rng.uniform(-1, 1, (count, 3))
        shape = np.tanh(a[:, :1] + a[:, 1:2] * np.sin(np.pi * x) + a[:, 2:] * np.cos(3 * x))
        return low + (high - low) * (0.5 + 0.5 * shape)

    return {
        "lam": smooth(0.5, 2.0),
        "mu": smooth(0.5, 2.0),
        "c1": smooth(-2.0, 2.0),
        "c2": smooth(-2.0, 2.0),
        "q": rng.uniform(-1.5, 1.5, count),
    }


def relative_gap(new: tuple, old: tuple) -> float:
    scale = max(np.abs(old[0]).max(), np.abs(old[1]).max())
    return max(np.abs(a - b).max() for a, b in zip(new, old, strict=True)) / scale


@pytest.mark.parametrize(
    ("case", "n"), [("chapter", 101), ("random batch", 41), ("arz", 81), ("observer", 61)]
)
def test_the_march_gives_the_reference_marchs_kernels_to_rounding(case: str, n: int) -> None:
    reference = reference_march()
    x = grid(n)
    if case == "observer":
        c = nb.chapter_example(x)
        g, h = reference.check_grid(x)
        system = observer_system(check_coefficients(*(c[k] for k in NAMES), c["q"], g), g)
        old = reference._solve_system(system, g, h, "characteristics")
        new = solve_system(system, g, h, "characteristics")
    else:
        c = {
            "chapter": nb.chapter_example,
            "random batch": lambda s: smooth_batch(s, 7, seed=3),
            "arz": nb.arz_coefficients,
        }[case](x)
        old = reference.solve_2x2_kernels_0db02c1(**c, x=x)
        new = nb.solve_2x2_kernels(**c, x=x, estimate=False)
    assert relative_gap(new, old) < 1e-12


def test_the_successive_approximations_give_the_reference_kernels_in_a_batch() -> None:
    reference = reference_march()
    x = grid(21)
    c = smooth_batch(x, 3, seed=5)
    old = reference.solve_2x2_kernels_0db02c1(**c, x=x, method="successive")
    new = nb.solve_2x2_kernels(**c, x=x, method="successive", estimate=False)
    march = nb.solve_2x2_kernels(**c, x=x, estimate=False)
    assert relative_gap(new, old) < 1e-12 and relative_gap(march, new) < 1e-11


def test_a_batch_in_blocks_of_rows_is_solved_as_its_members(monkeypatch) -> None:
    x = grid(31)
    c = smooth_batch(x, 4, seed=9)
    whole = nb.solve_2x2_kernels(**c, x=x, estimate=False)
    monkeypatch.setattr(march2x2, "PLAN_BLOCK", 1)  # one row per plan
    monkeypatch.setattr(march2x2, "PLAN_BYTES", 1)  # successive: one plant per chunk
    for b in (0, 3):
        member = {k: v[b] for k, v in c.items()}
        for method in ("characteristics", "successive"):
            one = nb.solve_2x2_kernels(**member, x=x, method=method, estimate=False)
            assert relative_gap(one, (whole[0][b], whole[1][b])) < 1e-11, method
