"""Chapter 1's speed and accuracy figures: kernel solvers and the closed-loop simulator.

Run ``python benchmarks/bench_foundation.py`` (add ``--quick`` for a smoke test). It prints a
table and writes ``benchmarks/results/foundation.json``, which Chapter 1 displays.
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import median_seconds, print_table, write_results

from nobackstep_tutorial import chebyshev_beta, simulate, solve_kernel


def published_rectangle_loop(beta: np.ndarray, dx: float) -> np.ndarray:
    """The first-order rule in plain Python loops, as the paper's published code runs it."""
    n = beta.size
    kernel = np.zeros(n)
    for i in range(n):
        total = 0.0
        for j in range(i):
            total += beta[i - j] * kernel[j]
        kernel[i] = -beta[i] + dx * total
    return kernel


def closed_form_error(method: str, n: int) -> float:
    """Worst relative sup error over the closed forms (constant, exponential, linear)."""
    x = np.linspace(0, 1, n)
    cases = [
        (np.full_like(x, 4.0), -4.0 * np.exp(4.0 * x)),
        (3.0 * np.exp(-x), -3.0 * np.exp(2.0 * x)),
        (5.0 * x, -np.sqrt(5.0) * np.sinh(np.sqrt(5.0) * x)),
    ]
    return max(
        float(np.max(np.abs(solve_kernel(b, x, method) - k)) / np.max(np.abs(k))) for b, k in cases
    )


def main(quick: bool) -> None:
    repeats = 2 if quick else 21
    rows = []
    sizes = (101, 1001) if quick else (101, 1001, 4001)
    for n in sizes:
        x = np.linspace(0, 1, n)
        beta = chebyshev_beta(x, 7.35)
        for method in ("trapezoid", "richardson", "rectangle"):
            seconds = median_seconds(lambda b=beta, x=x, m=method: solve_kernel(b, x, m), repeats)
            rows.append(
                {
                    "task": f"kernel ({method})",
                    "n": n,
                    "batch": 1,
                    "seconds": seconds,
                    "error": closed_form_error(method, n),
                    "error_of": "closed forms",
                }
            )
    x = np.linspace(0, 1, 1001)
    betas = chebyshev_beta(x, np.linspace(2, 10, 100 if quick else 1000))
    seconds = median_seconds(lambda: solve_kernel(betas, x), 1 if quick else 5)
    rows.append(
        {
            "task": "kernel (trapezoid)",
            "n": 1001,
            "batch": betas.shape[0],
            "seconds": seconds,
            "error": closed_form_error("trapezoid", 1001),
            "error_of": "closed forms",
        }
    )
    beta = chebyshev_beta(x, 7.35)
    loop_n = 201 if quick else 1001
    xl = np.linspace(0, 1, loop_n)
    seconds = median_seconds(
        lambda: published_rectangle_loop(chebyshev_beta(xl, 7.35), xl[1]), 1 if quick else 3
    )
    rows.append(
        {
            "task": "kernel (rectangle, Python loops)",
            "n": loop_n,
            "batch": 1,
            "seconds": seconds,
            "error": closed_form_error("rectangle", loop_n),
            "error_of": "closed forms",
        }
    )
    kernel = solve_kernel(beta, x)
    u0 = np.sin(np.pi * x) ** 3 + x
    seconds = median_seconds(lambda: simulate(beta, x, u0, 2.0, kernel=kernel), repeats // 2 + 1)
    trajectory = simulate(beta, x, u0, 2.0, kernel=kernel)
    residual = float(trajectory.l2()[trajectory.t >= 1.02].max() / trajectory.l2()[0])
    rows.append(
        {
            "task": "closed loop to t = 2",
            "n": 1001,
            "batch": 1,
            "seconds": seconds,
            "error": residual,
            "error_of": "max ||u(t)||/||u0||, t >= 1.02",
        }
    )
    print_table(rows)
    print("written to", write_results("foundation", rows, quick))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a few repeats, small sizes")
    main(parser.parse_args().quick)
