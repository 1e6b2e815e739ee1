"""The gain-only operator of Chapter 9 against the best solver at matched accuracy.

For each test plant (the chapter's example, the linearized ARZ model, one plant of each
held-out family) and each ``n`` in 101, 201, 401, one thread, side by side in one run:

* ``network``: ``load_pretrained("coeffs_to_gain2x2")`` on the plant sampled on ``n``
  points, unchecked (``check=False``), and ``network, checked`` with its run-time check;
* ``solver at n``: ``solve_2x2_kernels(..., gains_only=True, estimate=False)`` on ``n``
  points;
* ``matched solver``: the same solver on the coarsest grid of :data:`LADDER` whose gains,
  interpolated to the ``n`` points by a cubic spline, are at least as accurate as the
  network's there (no finer grid than the accuracy asks for);
* ``matched extrapolated solver``: the solver on the coarsest pair ``m``, ``(m + 1) / 2`` of
  :data:`LADDER` whose Richardson extrapolation, interpolated the same way, is at least as
  accurate as the network's (what the network's own check computes, on its pair).

Errors are relative L2 errors of the gain pair against the Richardson extrapolation of the
solver on ``2 (n - 1) + 1`` and ``n`` points (fourth order). Times are medians of calls taken
in turn (``alternate_seconds``). Writes ``results/operators_2x2.json``.

    python benchmarks/bench_2x2_operators.py [--quick]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one thread, before NumPy and torch load
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse

import numpy as np
import torch
from scipy.interpolate import CubicSpline
from timing import alternate_seconds, print_table, write_results

from nobackstep_tutorial import load_pretrained, solve_2x2_kernels
from nobackstep_tutorial.hyperbolic2x2.ball import HELD_OUT_2X2, held_out_2x2
from nobackstep_tutorial.hyperbolic2x2.examples import (
    arz_coefficients,
    chapter_example,
)
from nobackstep_tutorial.learning.coeffs_to_k2x2 import pair_errors

SIZES = (101, 201, 401)
#: The coarse grids the matched solver may use, coarsest first.
LADDER = (5, 7, 9, 11, 13, 15, 17, 21, 26, 31, 41, 51, 61, 81, 101, 151, 201, 301, 401)


def plants(n: int) -> dict[str, dict]:
    """The test plants on ``n`` points, by name."""
    x = np.linspace(0.0, 1.0, n)
    result = {"chapter example": chapter_example(x), "ARZ traffic": arz_coefficients(x)}
    for k, family in enumerate(HELD_OUT_2X2):
        p = held_out_2x2(x, family, 1, 900 + k)
        result[f"held-out {family}"] = {
            "lam": p.lam[0], "mu": p.mu[0], "c1": p.c1[0], "c2": p.c2[0], "q": float(p.q[0])
        }
    return result


def resample(plant: dict, x: np.ndarray) -> dict:
    grid = np.linspace(0.0, 1.0, plant["lam"].size)
    return {k: (v if k == "q" else CubicSpline(grid, v)(x)) for k, v in plant.items()}


def gains(plant: dict, x: np.ndarray) -> np.ndarray:
    return np.stack(solve_2x2_kernels(**plant, x=x, gains_only=True, estimate=False))


def matched(plant: dict, points: int, x: np.ndarray) -> np.ndarray:
    """The solver on ``points`` points (the plant resampled there), interpolated to ``x``."""
    coarse = np.linspace(0.0, 1.0, points)
    return CubicSpline(coarse, gains(resample(plant, coarse), coarse), axis=-1)(x)


def extrapolated(plant: dict, points: int, x: np.ndarray) -> np.ndarray:
    """The solver on ``points`` and ``(points + 1) / 2`` points, extrapolated on the finer
    grid (the coarser's gains by a spline there), then interpolated to ``x``."""
    fine_grid = np.linspace(0.0, 1.0, points)
    fine = gains(resample(plant, fine_grid), fine_grid)
    coarse = matched(plant, (points + 1) // 2, fine_grid)
    return CubicSpline(fine_grid, fine + (fine - coarse) / 3, axis=-1)(x)


def coarsest(method, plant: dict, x: np.ndarray, reference: np.ndarray, error: float,
             ladder) -> tuple[int | None, float | None]:
    """The coarsest grid of ``ladder`` on which ``method`` is at least as accurate as
    ``error``, and its error there."""
    solver_error = None
    for candidate in ladder:
        try:
            attempt = method(plant, candidate, x)
        except ValueError:  # a grid too coarse for the couplings
            continue
        solver_error = float(pair_errors(attempt[None], reference[None])[0])
        if solver_error <= error:
            return candidate, solver_error
    return None, solver_error


def main(quick: bool) -> None:
    torch.set_num_threads(1)
    op = load_pretrained("coeffs_to_gain2x2")
    repeats = 3 if quick else 7
    rows = []
    for n in (SIZES[:1] if quick else SIZES):
        x = np.linspace(0.0, 1.0, n)
        fine = np.linspace(0.0, 1.0, 2 * n - 1)
        for name, plant in plants(n).items():
            plant_fine = plants(2 * n - 1)[name]
            reference = (4 * gains(plant_fine, fine)[:, ::2] - gains(plant, x)) / 3
            answer = np.stack(op(**plant, check=False))
            error = float(pair_errors(answer[None], reference[None])[0])
            points, solver_error = coarsest(matched, plant, x, reference, error, LADDER)
            pair_ladder = [m for m in LADDER if m % 2 == 1 and m >= 9]
            pair_points, pair_error = coarsest(extrapolated, plant, x, reference, error,
                                               pair_ladder)
            at_n = float(pair_errors(gains(plant, x)[None], reference[None])[0])
            works = {
                "network": lambda p=plant: op(**p, check=False),
                "network, checked": lambda p=plant: op(**p),
                "solver at n": lambda p=plant, x=x: gains(p, x),
            }
            if points is not None:
                works["matched solver"] = lambda p=plant, m=points, x=x: matched(p, m, x)
            if pair_points is not None:
                works["matched extrapolated solver"] = (
                    lambda p=plant, m=pair_points, x=x: extrapolated(p, m, x)
                )
            seconds = alternate_seconds(works, repeats)
            for task, value in seconds.items():
                rows.append({
                    "task": task,
                    "plant": name,
                    "n": n,
                    "points": {"matched solver": points, "solver at n": n,
                               "matched extrapolated solver": pair_points}.get(task),
                    "seconds": value,
                    "error": {"matched solver": solver_error, "solver at n": at_n,
                              "matched extrapolated solver": pair_error}.get(task, error),
                    "load": os.getloadavg()[0],
                })
            print(f"n = {n}, {name}: network error {error:.2e}, matched grid {points}, "
                  f"matched pair {pair_points}")
    print_table(rows)
    print("wrote", write_results("operators_2x2", rows, quick))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a smoke test: n = 101, 3 repeats")
    main(parser.parse_args().quick)
