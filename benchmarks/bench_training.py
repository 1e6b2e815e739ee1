"""Training time to a target accuracy, for every operator shipped in ``data/``.

Run ``python benchmarks/bench_training.py`` (add ``--quick`` for a smoke test). It reruns the
shipped recipes on one torch thread from their fixed seeds and reads the clock at every
evaluation of the test error, so that the time at which the error first falls below a
target is measured, not estimated. Every target is a relative L2 error: the paper's
reported test errors in that metric (``5e-3`` for ``beta -> k``, a relative error in the
paper's notebook too; ``7.2e-3`` for the feedback law and ``2e-2`` for the PIDE kernel, the
paper's mean-squared errors ``3.3e-2`` and ``1.8e-3`` converted with the root-mean-square
size of the published labels, Chapters 5 and 6) and this book's stretch target ``1e-3``.
The cost of making the training labels is timed as well: it belongs to the price of an
operator.

Each row is one operator and one target:

* ``beta_to_k``: the shipped recipe (1000 epochs of Adam with a cosine schedule and an
  L-BFGS finish), evaluated every 5 epochs, and the same recipe with a ten times shorter
  schedule (100 epochs, no L-BFGS), which shows how much of the budget a given target needs.
* ``feedback_law``: no training of its own. It is a kernel operator followed by the
  trapezoid integral, so its time is the kernel operator's plus the composition; its error
  is measured on the smooth test states of Chapter 5. The kernel operator here is the
  paper-family recipe of the ``beta_to_k`` rows (the shipped law composes the whole-ball
  ``beta_to_k``, whose training time its metadata records).
* ``f_to_k_paper``: a one-shot fit (principal components, a polynomial branch and a POD trunk),
  so the time to any target it reaches is the fit time.

Results go to ``benchmarks/results/training.json``.
"""

from __future__ import annotations

import argparse
import os
import time

import torch
from timing import print_table, write_results

from nobackstep_tutorial import LearnedOperator, compose_with, fit_kernel_operator
from nobackstep_tutorial.learning.beta_to_k import (
    PAPER_FAMILY_DATA,
    PAPER_FAMILY_TRAINING,
    paper_family_data,
)
from nobackstep_tutorial.learning.f_to_k import N_TRAIN, SHIPPED_DESIGN, make_dataset, run_design
from nobackstep_tutorial.learning.feedback_law import evaluate_on_test_sets

STRETCH = 1e-3
# The paper's test errors as relative L2 errors: beta -> k as reported; the feedback law's and
# the PIDE kernel's mean-squared errors 3.3e-2 and 1.8e-3 converted (Chapters 5 and 6).
PAPER_TEST_ERROR = {"beta_to_k": 5e-3, "feedback_law": 7.2e-3, "f_to_k_paper": 2e-2}


def _row(
    operator: str,
    recipe: str,
    target: float,
    seconds: float | None,
    data_seconds: float,
    final_error: float,
) -> dict:
    return {
        "operator": operator,
        "recipe": recipe,
        "target": target,
        "seconds_to_target": None if seconds is None else round(seconds, 2),
        "label_seconds": round(data_seconds, 2),
        "final_test_rel_l2": final_error,
        "loadavg": round(os.getloadavg()[0], 2),
    }


def kernel_operator_rows(quick: bool) -> tuple[list[dict], dict]:
    """Rows of ``beta_to_k`` and the trained shipped-recipe network (for the feedback law)."""
    start = time.perf_counter()
    data = paper_family_data(samples=120 if quick else None)
    data_seconds = time.perf_counter() - start
    train, test = data.split(100 if quick else PAPER_FAMILY_DATA["train"])
    recipes = {
        "shipped (1000 epochs + L-BFGS)": dict(PAPER_FAMILY_TRAINING),
        "short (100 epochs, no L-BFGS)": {
            **PAPER_FAMILY_TRAINING,
            "epochs": 100,
            "lbfgs_rounds": 0,
        },
    }
    rows, shipped = [], {}
    for recipe, training in recipes.items():
        if quick:
            training = {**training, "epochs": 4, "lbfgs_rounds": min(training["lbfgs_rounds"], 1)}
        model, history = fit_kernel_operator(
            train, test, eval_every=1 if quick else 5, progress=False, **training
        )
        if not shipped:
            shipped = {
                "model": model,
                "x": train.x,
                "history": history,
                "label_seconds": data_seconds,
            }
        for target in (PAPER_TEST_ERROR["beta_to_k"], STRETCH):
            rows.append(
                _row(
                    "beta_to_k",
                    recipe,
                    target,
                    history.seconds_to_reach(target),
                    data_seconds,
                    history.eval_loss[-1],
                )
            )
        print(f"beta_to_k, {recipe}: {history.eval_loss[-1]:.2e} in {history.seconds:.1f} s")
    return rows, shipped


def feedback_law_rows(shipped: dict) -> list[dict]:
    """The composition of the freshly trained kernel operator with the quadrature."""
    operator = LearnedOperator(
        name="beta_to_k",
        kind="kernel",
        network=shipped["model"],
        x=shipped["x"],
        bound=float(PAPER_FAMILY_DATA["amplitude"]),
    )
    start = time.perf_counter()
    composed = compose_with(operator)
    compose_seconds = time.perf_counter() - start
    error = evaluate_on_test_sets(composed)["smooth"]["rel_l2"]
    # The composition is evaluated once, after the whole training run of the kernel operator
    # (composing at every evaluation would slow the training down): the time reported is
    # that run's, an upper bound on the time to the target.
    total = shipped["history"].seconds + compose_seconds
    rows = []
    for target in (PAPER_TEST_ERROR["feedback_law"], STRETCH):
        rows.append(
            _row(
                "feedback_law",
                "paper-family kernel operator + trapezoid integral",
                target,
                total if error <= target else None,
                shipped["label_seconds"],
                error,
            )
        )
    return rows


def pide_operator_rows(quick: bool) -> list[dict]:
    """The one-shot fit of ``f_to_k_paper`` on freshly made sixth-order labels."""
    start = time.perf_counter()
    data = make_dataset(n_samples=100, n=21) if quick else make_dataset()
    data_seconds = time.perf_counter() - start
    train, test = data.split(90 if quick else N_TRAIN)
    _, record = run_design(SHIPPED_DESIGN, train, test)
    error = record["test"]["k"]
    seconds = record["train_seconds"]
    print(f"f_to_k_paper: {error:.2e} in {seconds:.1f} s, labels {data_seconds:.1f} s")
    return [
        _row(
            "f_to_k_paper",
            SHIPPED_DESIGN,
            target,
            record["train_seconds"] if error <= target else None,
            data_seconds,
            error,
        )
        for target in (PAPER_TEST_ERROR["f_to_k_paper"], STRETCH)
    ]


def main(quick: bool) -> None:
    torch.set_num_threads(1)
    rows, shipped = kernel_operator_rows(quick)
    rows += feedback_law_rows(shipped)
    rows += pide_operator_rows(quick)
    print_table(rows)
    print("written to", write_results("training", rows, quick))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="tiny data sets and budgets")
    main(parser.parse_args().quick)
