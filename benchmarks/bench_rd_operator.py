"""The learned operator ``lambda_to_k`` against the box-scheme solver (Chapter 8, Appendix).

On the operator's grid (n = 101), for held-out reaction coefficients (families not trained
on): the time of one kernel and of a batch of 1000 by the network (one torch thread, with
and without its run-time certificate check), by the check alone (``rd_certify``), by
``solve_rd_kernel`` (box scheme, second order) and by the box scheme on coarser grids,
interpolated (``rd_coarse_remainder``: the solver at the network's accuracy), each with its
error against fourth-order labels (mean relative L2 over the batch). The speed-up is the
101-point solver's time over the row's. BLAS runs on one thread here, like torch (on a
loaded two-core machine its second thread mostly waits). Writes
``results/rd_operator.json``; timings depend on the machine's load, which is recorded.

    python benchmarks/bench_rd_operator.py [--quick]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy loads its BLAS
os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch
from timing import median_seconds, print_table, write_results

from nobackstep_tutorial import (
    load_pretrained,
    rd_certify,
    rd_coarse_remainder,
    rd_kernel_dataset,
    rd_kernel_first_term,
    solve_rd_kernel,
)
from nobackstep_tutorial.learning.metrics import triangle_relative_l2

MATCH_STRIDES = (2, 4, 5, 10)  # coarse solves of 51, 26, 21 and 11 points


def row(task: str, batch: int, seconds: float, error: float | None, speedup: float | None) -> dict:
    return {
        "task": task,
        "n": 101,
        "batch": batch,
        "seconds": seconds,
        "per_kernel_s": seconds / batch,
        "error": None if error is None else float(error),
        "error_of": "mean rel. L2 vs fourth-order labels (held-out lam)",
        "speedup_vs_solver": speedup,
        "load": os.getloadavg()[0],
    }


def main(quick: bool) -> None:
    torch.set_num_threads(1)
    operator = load_pretrained("lambda_to_k")
    x = operator.x
    batch = 50 if quick else 1000
    data = rd_kernel_dataset(x, batch, 21, family="held-out", n_checked=2)
    rows = []
    for size in (1, batch):
        # single kernels are cheap and their times noisy on a shared machine: more repeats
        repeats = 3 if quick else (51 if size == 1 else 15)
        lam, labels = data.lam[:size], data.kernel[:size]
        network_answer = operator(lam, check=False)
        network_error = triangle_relative_l2(network_answer, labels).mean()
        times = {
            "solver": median_seconds(lambda lam=lam: solve_rd_kernel(lam, x), repeats),
            "network": median_seconds(lambda lam=lam: operator(lam, check=False), repeats),
            "network + check": median_seconds(lambda lam=lam: operator(lam), repeats),
        }
        check = median_seconds(
            lambda lam=lam, answer=network_answer: rd_certify(lam, answer, x), repeats
        )
        solver_error = triangle_relative_l2(solve_rd_kernel(lam, x), labels).mean()
        rows.append(row("solver (box scheme)", size, times["solver"], solver_error, None))
        for task in ("network", "network + check"):
            speedup = times["solver"] / times[task]
            rows.append(row(task, size, times[task], network_error, speedup))
        rows.append(row("check alone (rd_certify)", size, check, None, None))
        # the solver at matched accuracy: the box scheme on a coarser grid, interpolated
        for stride in MATCH_STRIDES:

            def coarse(lam=lam, stride=stride):
                return rd_kernel_first_term(lam, x) + rd_coarse_remainder(lam, x, stride)

            error = triangle_relative_l2(coarse(), labels)
            seconds = median_seconds(coarse, repeats)
            task = f"solver on {(x.size - 1) // stride + 1} points, interpolated"
            rows.append(row(task, size, seconds, error.mean(), times["solver"] / seconds))
    print_table(rows)
    print("written to", write_results("rd_operator", rows, quick))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a few repeats, small sizes")
    main(parser.parse_args().quick)
