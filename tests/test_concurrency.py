"""Concurrency (issue 26, class 5): library calls in threads share no mutable global state.

Two ``simulate_adaptive`` runs in threads used to leave the process's warning filters broken
(``warnings.catch_warnings`` inside library code replaces them for every thread), so that
later warnings, ``UntrustedKernelWarning`` included, were swallowed; concurrent calls of a
composed feedback law raised ``KeyError`` from its verdict cache.
"""

from __future__ import annotations

import threading
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nobackstep_tutorial as nb
from nobackstep_tutorial import resources, validation
from nobackstep_tutorial.learning import feedback_check

X = np.linspace(0, 1, 41)
BETA = nb.chebyshev_beta(X, 3.0, amplitude=2.0)
HAVE_DATA = resources.checkout_data_dir() is not None


def counting_map(label: str, every: int):
    """A kernel map that emits a package warning at every ``every``-th call."""
    calls = []

    def kernel_map(beta_hat: np.ndarray) -> np.ndarray:
        calls.append(1)
        if len(calls) % every == 0:
            validation.warn(f"map {label} is unsure", nb.UntrustedKernelWarning)
        return nb.solve_kernel(beta_hat, X)

    return kernel_map, calls


def test_adaptive_runs_in_threads_keep_their_own_warnings_and_the_filters() -> None:
    filters = list(warnings.filters)
    maps = {label: counting_map(label, every) for label, every in (("a", 2), ("b", 3), ("c", 5))}
    barrier = threading.Barrier(len(maps))

    def run(label: str) -> nb.AdaptiveTrajectory:
        barrier.wait()  # (no catch_warnings here: it is what broke the filters)
        return nb.simulate_adaptive(BETA, X, np.ones_like(X), 0.5, kernel_map=maps[label][0])

    with ThreadPoolExecutor(len(maps)) as pool:
        runs = dict(zip(maps, pool.map(run, maps), strict=True))
    for label, trajectory in runs.items():
        calls = len(maps[label][1])
        every = {"a": 2, "b": 3, "c": 5}[label]
        assert trajectory.kernel_warnings == (
            ("UntrustedKernelWarning", f"map {label} is unsure", calls // every),
        )
    assert warnings.filters == filters
    with pytest.warns(nb.UntrustedKernelWarning):  # later warnings still reach the user
        validation.warn("shown", nb.UntrustedKernelWarning)


def test_a_recorder_is_private_to_its_thread() -> None:
    seen: list[int] = []

    def other() -> None:
        with pytest.warns(UserWarning, match="from the other thread"):
            validation.warn("from the other thread", UserWarning)
        seen.append(1)

    with validation.recording_warnings() as record:
        worker = threading.Thread(target=other)
        worker.start()
        worker.join()
        validation.warn("recorded", UserWarning)
    assert seen == [1]
    assert record == [(UserWarning, "recorded")]


@pytest.mark.skipif(not HAVE_DATA, reason="needs the checkout's data/")
def test_concurrent_feedback_law_calls_agree_with_serial_calls(monkeypatch) -> None:
    monkeypatch.setattr(feedback_check, "CACHE_SIZE", 4)  # evictions at every call
    law = nb.load_pretrained("feedback_law")
    n = law.x.size
    rng = np.random.default_rng(0)
    plants = [nb.chebyshev_beta(law.x, g, amplitude=3.0) for g in rng.uniform(2, 8, 24)]
    u = np.sin(np.pi * law.x)
    serial = [law(p, u, check=False) for p in plants]
    assert n == u.size

    def call(i: int) -> float:
        return law(plants[i], u)

    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(call, list(range(len(plants))) * 3))
    assert np.allclose(parallel, serial * 3, rtol=1e-12, atol=0)


@settings(max_examples=8, deadline=None)
@given(
    threads=st.integers(2, 4),
    emits=st.lists(st.integers(0, 4), min_size=2, max_size=4),
)
def test_recorded_counts_are_exact_under_threads(threads: int, emits: list[int]) -> None:
    filters = list(warnings.filters)
    barrier = threading.Barrier(threads)

    def work(k: int) -> list:
        barrier.wait()
        with validation.recording_warnings() as record:
            for _ in range(emits[k % len(emits)]):
                validation.warn(f"w{k}", UserWarning)
        return record

    with ThreadPoolExecutor(threads) as pool:
        records = list(pool.map(work, range(threads)))
    for k, record in enumerate(records):
        assert record == [(UserWarning, f"w{k}")] * emits[k % len(emits)]
    assert warnings.filters == filters
