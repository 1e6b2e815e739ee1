"""Held-out evaluation of the PIDE kernel operators ``(g, f) -> k`` on the ball (issue 17).

For every held-out family of :func:`nobackstep_tutorial.pide_held_out_functions`, for smooth
random ``f`` (the mixture's smooth component at sup norm up to 8, from a seed it was not
trained on) and for the paper's family (``f = 16 C_gamma1(x) C_gamma2(y)``, the published
data's distribution), with labels whose own error is measured by grid refinement, it reports
mean and worst relative L2 error and seconds per kernel (batches of the whole test set) of:

* the solver (trapezoid rule on the operators' 101 points);
* the coarse guess alone (Romberg extrapolation of trapezoid solves on 26 and 51 points,
  interpolated: :func:`nobackstep_tutorial.pide.coarse.coarse_pide_kernel`), no learning,
  and the cheaper guess without the extrapolation (the trapezoid solve on 26 points,
  interpolated);
* ``f_to_k_paper``, trained on the paper's family only (``g = 0``; families with ``g != 0``
  are outside what it accepts);
* the two designs trained on the ball mixture
  (:data:`nobackstep_tutorial.learning.f_to_k_ball.DESIGNS`): the shipped ``f_to_k`` (the
  coarse correction, loaded) and the plain POD network on the same inputs, trained here with
  the same data, recipe and time budget.

For the learned operators it also reports how many answers the run-time check of
:class:`~nobackstep_tutorial.learning.pide_operator.PideKernelOperator` flags (relative
residual above its tolerance), how many bad answers it misses, its false alarms (flagged
while the error is below half the tolerance) and the checked call's cost. Writes
``results/pide_ball.json``. Timings depend on the machine's load, which is recorded.

    python benchmarks/compare_pide_ball.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np
import torch
from timing import median_seconds, print_table, write_results

from nobackstep_tutorial import (
    UntrustedKernelWarning,
    load_pretrained,
    pide_f,
    pide_held_out_functions,
    pide_relative_residual,
    solve_pide_kernel,
    triangle_relative_l2,
)
from nobackstep_tutorial.learning import f_to_k_ball
from nobackstep_tutorial.learning.pide_operator import PideKernelOperator
from nobackstep_tutorial.pide.ball import (
    PIDE_BALL_BOUND,
    PIDE_G_BOUND,
    PIDE_HELD_OUT_FAMILIES,
    PidePlantSample,
    pide_ball_functions,
    pide_kernel_labels,
    pide_label_refinement_error,
)
from nobackstep_tutorial.pide.coarse import coarse_pide_kernel

SEED = 2026
PAPER_SEED = 7
SMOOTH_SEED = 31
SMOOTH_BOUND = 8.0
FAMILIES = ("paper", *PIDE_HELD_OUT_FAMILIES, "smooth")
# Fields of the operators' rows only (``None`` in the other rows).
CHECK_FIELDS = (
    "checked_seconds",
    "check_stride",
    "flagged",
    "missed",
    "false_alarms",
    "residual_over_error",
)


def paper_family(grid: np.ndarray, count: int, rows: np.ndarray) -> PidePlantSample:
    """The paper's family, amplitude 4 per factor, ``gamma ~ U(3, 6)`` (seeded)."""
    gamma = np.random.default_rng(PAPER_SEED).uniform(3.0, 6.0, size=(2, count))[:, rows]
    f = pide_f(grid, gamma[0], gamma[1], 4.0)
    return PidePlantSample(
        f=f,
        g=np.zeros((rows.size, grid.size)),
        family=np.full(rows.size, "paper"),
        f_sup=np.full(rows.size, 16.0),
        g_sup=np.zeros(rows.size),
    )


def plants_of(family: str, count: int):
    """``plants(grid, rows)`` of one test set."""
    if family == "paper":
        return lambda grid, rows: paper_family(grid, count, rows)
    if family == "smooth":
        return lambda grid, rows: pide_ball_functions(
            grid,
            count,
            bound=SMOOTH_BOUND,
            amplitude=1.0,
            seed=SMOOTH_SEED,
            components={"smooth": 1.0},
            g_zero=1.0,
            subset=rows,
        )
    return lambda grid, rows: pide_held_out_functions(grid, family, count, seed=SEED, subset=rows)


def train_plain(quick: bool, x: np.ndarray) -> PideKernelOperator:
    """The comparison design, trained here on the shipped operator's data and budget."""
    if quick:
        data = f_to_k_ball.make_ball_dataset(count=140, n=x.size)  # 120 POD modes
        train, test = data.split(130)
        settings = {"adam_steps": 20, "max_seconds": 30.0}
    else:
        data = f_to_k_ball.make_ball_dataset(n=x.size)
        train, test = data.split(f_to_k_ball.N_TRAIN)
        settings = {}
    network, record = f_to_k_ball.run_ball_design("plain POD", train, test, **settings)
    print(f"plain POD: trained in {record['train_seconds']:.0f} s, test {record['test']}")
    return PideKernelOperator(
        name="plain POD",
        kind="kernel2d",
        network=network,
        x=x,
        bound=PIDE_BALL_BOUND,
        metadata={"g_bound": PIDE_G_BOUND, "train_seconds": record["train_seconds"]},
    )


def operator_row(operator, label: str, trained_on: str, f, g, k, quick: bool) -> dict:
    """Errors, cost and the run-time check's record of one operator on one test set."""
    x = operator.x
    inputs = (f, g) if operator.accepts_g else (f,)

    def call(check: bool = False) -> np.ndarray:
        return operator(*inputs, check=check)

    k_hat = call()
    errors = triangle_relative_l2(k_hat, k)
    step = operator.check_stride  # the operator's own check: on every step-th point
    residual = pide_relative_residual(
        k_hat[:, ::step, ::step], f[:, ::step, ::step], x[::step], g[:, ::step]
    )
    repeats = 1 if quick else 3
    seconds = median_seconds(call, repeats) / f.shape[0]
    checked = median_seconds(lambda: call(check=True), repeats) / f.shape[0]
    tolerance = operator.residual_tolerance
    flagged = residual > tolerance
    return {
        "method": label,
        "trained_on": trained_on,
        "error_mean": float(errors.mean()),
        "error_max": float(errors.max()),
        "seconds": seconds,
        "checked_seconds": checked,
        "check_stride": step,
        "flagged": float(flagged.mean()),
        "missed": float(np.mean(~flagged & (errors > tolerance))),
        "false_alarms": float(np.mean(flagged & (errors < tolerance / 2))),
        "residual_over_error": [float(np.min(residual / errors)), float(np.max(residual / errors))],
    }


def main(quick: bool) -> None:
    torch.set_num_threads(1)
    warnings.simplefilter("ignore", UntrustedKernelWarning)  # counted in the table instead
    paper_fit = load_pretrained("f_to_k_paper")
    shipped = load_pretrained("f_to_k")
    x = shipped.x
    plain = train_plain(quick, x)
    mixture = f"ball mixture ({shipped.metadata['data']['n_train']} kernels, g != 0 in part)"
    count = 4 if quick else 50
    refine_count = 2 if quick else 3
    levels = 2 if quick else 3
    rows = []
    for family in FAMILIES:
        plants = plants_of(family, count)
        sample = plants(x, np.arange(count))
        start = time.perf_counter()
        labels = pide_kernel_labels(plants, x, count, levels=levels)
        label_seconds = time.perf_counter() - start
        refinement = pide_label_refinement_error(plants, x, refine_count, levels=levels)
        keep = np.linalg.norm(labels.reshape(count, -1), axis=1) > 0
        f, g, k = sample.f[keep], sample.g[keep], labels[keep]
        common = {
            "family": family,
            "samples": int(keep.sum()),
            "label_error_max": float(refinement.max()),
            "label_seconds": label_seconds,
            "load": os.getloadavg()[0],
        }
        repeats = 1 if quick else 3
        for method, solve in (
            ("solver (trapezoid, 101 points)", lambda f=f, g=g: solve_pide_kernel(f, x, g=g)),
            ("coarse guess (Romberg 26/51 points)", lambda f=f, g=g: coarse_pide_kernel(f, x, g)),
            (
                "coarse guess (trapezoid 26 points)",
                lambda f=f, g=g: coarse_pide_kernel(f, x, g, levels=1),
            ),
        ):
            errors = triangle_relative_l2(solve(), k)
            rows.append(
                {
                    **common,
                    "method": method,
                    "trained_on": "-",
                    "error_mean": float(errors.mean()),
                    "error_max": float(errors.max()),
                    "seconds": median_seconds(solve, repeats) / f.shape[0],
                    **dict.fromkeys(CHECK_FIELDS),
                }
            )
        learned = [
            (shipped, "f_to_k (coarse correction)", mixture),
            (plain, "plain POD (same inputs)", mixture),
        ]
        if not np.any(g != 0):
            learned.insert(0, (paper_fit, "f_to_k_paper", "paper family (900 kernels, g = 0)"))
        for operator, label, trained_on in learned:
            rows.append({**common, **operator_row(operator, label, trained_on, f, g, k, quick)})
    print_table(rows)
    print("written to", write_results("pide_ball", rows, quick))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a few samples, fourth-order labels")
    main(parser.parse_args().quick)
