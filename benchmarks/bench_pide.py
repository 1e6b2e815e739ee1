"""Speed and accuracy of the PIDE kernel solver and simulator (Chapter 6).

Times ``solve_pide_kernel`` at n = 101 and 401 (single kernels and a batch), its
first-order ``"rectangle"`` option, a transcription of the published code's nested loops,
and a closed-loop run; each row records the error against a fourth-order reference.
Writes ``results/pide.json``. Timings depend on the machine's load, which is recorded.

    python benchmarks/bench_pide.py [--quick]
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from timing import median_seconds, print_table, write_results

from nobackstep_tutorial import (
    pide_f,
    richardson_pide_kernel,
    simulate_pide,
    solve_pide_kernel,
)
from nobackstep_tutorial.transport.published import pide_kernel_loops

GAMMAS = (6.0, 6.0)


def reference_kernel(n_fine: int) -> np.ndarray:
    """Fourth-order kernel on ``n_fine`` points (Richardson of n_fine and 2 n_fine - 1)."""
    coarse = np.linspace(0, 1, n_fine)
    fine = np.linspace(0, 1, 2 * n_fine - 1)
    return richardson_pide_kernel(
        solve_pide_kernel(pide_f(coarse, *GAMMAS), coarse),
        solve_pide_kernel(pide_f(fine, *GAMMAS), fine),
    )


def relative_sup_error(kernel: np.ndarray, reference: np.ndarray) -> float:
    step = (reference.shape[-1] - 1) // (kernel.shape[-1] - 1)
    return float(np.abs(kernel - reference[::step, ::step]).max() / np.abs(reference).max())


def main(quick: bool) -> None:
    repeats = 2 if quick else 15
    reference = reference_kernel(201 if quick else 401)
    rows = []
    sizes = (101,) if quick else (101, 201, 401)
    for n in sizes:
        x = np.linspace(0, 1, n)
        f = pide_f(x, *GAMMAS)
        for method, values in (("trapezoid", f), ("rectangle", np.tril(f, -1))):
            seconds = median_seconds(
                lambda v=values, x=x, m=method: solve_pide_kernel(v, x, method=m),
                repeats if n < 401 else max(2, repeats // 3),
            )
            label = method if method == "trapezoid" else "rectangle, zero diagonal (published)"
            rows.append(
                {
                    "task": f"kernel ({label})",
                    "n": n,
                    "batch": 1,
                    "seconds": seconds,
                    "error": relative_sup_error(
                        solve_pide_kernel(values, x, method=method), reference
                    ),
                    "error_of": "rel. sup vs 4th-order reference",
                    "load": os.getloadavg()[0],
                }
            )
    x = np.linspace(0, 1, 101)
    batch = pide_f(x, np.linspace(3, 6, 100), np.linspace(6, 3, 100))
    rows.append(
        {
            "task": "kernel (trapezoid)",
            "n": 101,
            "batch": 100,
            "seconds": median_seconds(lambda: solve_pide_kernel(batch, x), 1 if quick else 3),
            "error": relative_sup_error(solve_pide_kernel(pide_f(x, *GAMMAS), x), reference),
            "error_of": "rel. sup vs 4th-order reference",
            "load": os.getloadavg()[0],
        }
    )
    loop_n = 31 if quick else 101
    xl = np.linspace(0, 1, loop_n)
    fl = np.tril(pide_f(xl, *GAMMAS), -1)
    loops = pide_kernel_loops(fl, xl[1])
    agreement = float(np.abs(loops - solve_pide_kernel(fl, xl, method="rectangle")).max())
    rows.append(
        {
            "task": "kernel (published nested loops)",
            "n": loop_n,
            "batch": 1,
            "seconds": median_seconds(lambda: pide_kernel_loops(fl, xl[1]), 1, warmup=0),
            "error": agreement,
            "error_of": "max |loops - rectangle method|",
            "load": os.getloadavg()[0],
        }
    )
    f = pide_f(x, *GAMMAS)
    kernel = solve_pide_kernel(f, x)
    u0 = np.sin(np.pi * x) ** 3 + x
    trajectory = simulate_pide(f, x, u0, 2.0, kernel=kernel)
    norms = trajectory.l2()
    rows.append(
        {
            "task": "closed loop to t = 2",
            "n": 101,
            "batch": 1,
            "seconds": median_seconds(lambda: simulate_pide(f, x, u0, 2.0, kernel=kernel), repeats),
            "error": float(norms[trajectory.t >= 1.02].max() / norms[0]),
            "error_of": "max ||u(t)||/||u0||, t >= 1.02",
            "load": os.getloadavg()[0],
        }
    )
    print_table(rows)
    print("written to", write_results("pide", rows, quick))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a few repeats, small sizes")
    main(parser.parse_args().quick)
