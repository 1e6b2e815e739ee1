"""The kernel operator on the whole ball ``||beta||_inf <= 6``: held-out families, error and time.

Rows of three kinds, written to ``results/ball.json``:

* ``"error"``: mean, 90 % quantile and worst relative L2 error of every candidate on every
  test family, against fourth-order labels on the operator's 1001-point grid, with the seconds
  of one call on the family's plants. The candidates are the shipped ``beta_to_k`` (a DeepONet
  correcting a 51-point trapezoid solve, trained on the ball mixture), a plain DeepONet with
  amplitude output scaling trained here on the same mixture for the same number of epochs
  (the second candidate of the comparison), the paper-family operator ``beta_to_k_paper``
  (trained on ``6 cos(gamma arccos x)`` only), and the numerical references: the 51-point
  trapezoid guess alone, the trapezoid rule on all 1001 points, and the fourth-order solve on
  101 points (both coarse solves prolonged by a cubic spline of ``k + beta``). The families
  are the held-out ones of :data:`nobackstep_tutorial.transport.ball.HELD_OUT_FAMILIES` (the
  published
  code's default ``5 cos(gamma arccos x)`` among them) and the paper's own.
* ``"special"``: ``beta = 0`` (sup of the answer) and ``6 cos(40 arccos x)``, beyond what the
  101 sensors resolve (its error, and whether the run-time check flags it).
* ``"cost"``: seconds of a ``beta_to_k`` call with and without its run-time check, and of
  the check alone, for batches of 1 and 1000 plants.

Timings depend on the machine's load, which every row records.

    python benchmarks/bench_ball.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np
import torch
from scipy.interpolate import CubicSpline
from timing import median_seconds, print_table, write_results

from nobackstep_tutorial import UntrustedKernelWarning, check_kernels, load_pretrained
from nobackstep_tutorial.learning.beta_to_k import (
    BALL_NETWORK,
    BALL_TRAINING,
    ball_data,
    fit_kernel_operator,
    held_out_dataset,
    kernel_dataset,
)
from nobackstep_tutorial.transport.ball import HELD_OUT_FAMILIES
from nobackstep_tutorial.transport.kernels import solve_kernel

SEED = 2027  # test plants: a seed no training or metadata used
#: The plain DeepONet of the comparison (amplitude output scaling, remainder k + beta).
PLAIN_NETWORK = {
    "sensors": 101,
    "branch_hidden": [256, 256],
    "trunk_hidden": [128],
    "trunk_features": 16,
    "latent": 128,
    "output_scaling": "amplitude",
    "learn_remainder": True,
}


def prolonged(beta: np.ndarray, stride: int, method: str) -> np.ndarray:
    """``solve_kernel`` on every ``stride``-th point, ``k + beta`` splined back to the grid."""
    x = np.linspace(0, 1, beta.shape[-1])
    coarse = beta[:, ::stride]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # coarse on purpose: its error is measured
        remainder = solve_kernel(coarse, x[::stride], method) + coarse
    return CubicSpline(x[::stride], remainder, axis=-1)(x) - beta


def relative(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(estimate - truth, axis=-1) / np.linalg.norm(truth, axis=-1)


def train_plain(quick: bool) -> tuple[object, dict]:
    """The plain DeepONet on the ball mixture (the shipped operator's data and epochs)."""
    data = ball_data(samples=300 if quick else None)
    data = data.subset(np.flatnonzero(data.sup_norm > 0))
    epochs = 1 if quick else BALL_TRAINING["epochs"]
    cpu = time.process_time()
    model, history = fit_kernel_operator(
        data,
        network=PLAIN_NETWORK,
        epochs=epochs,
        batch_size=BALL_TRAINING["batch_size"],
        lr=BALL_TRAINING["lr"],
        query_points=BALL_TRAINING["query_points"],
        seed=BALL_TRAINING["seed"],
        progress=False,
    )
    facts = {
        "epochs": epochs,
        "samples": len(data),
        "train_seconds": history.seconds,
        "train_cpu_seconds": time.process_time() - cpu,
    }
    return model, facts


def test_sets(count: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    sets = {}
    for family in HELD_OUT_FAMILIES:
        data = held_out_dataset(family, count, seed=SEED)
        sets[family] = (data.beta, data.kernel)
    paper = kernel_dataset(count, seed=SEED)
    sets["paper"] = (paper.beta, paper.kernel)
    return sets


def main(quick: bool) -> None:
    torch.set_num_threads(1)
    count = 20 if quick else 200
    repeats = 1 if quick else 3
    operator = load_pretrained("beta_to_k")
    paper_operator = load_pretrained("beta_to_k_paper")
    plain, plain_facts = train_plain(quick)
    shipped = operator.metadata
    candidates = {
        "beta_to_k (coarse correction)": (
            "ball mixture",
            lambda b: operator(b, check=False),
        ),
        "plain DeepONet": ("ball mixture", lambda b: _predict(plain, b)),
        "beta_to_k_paper (DeepONet)": (
            "paper family",
            lambda b: paper_operator(b, check=False),
        ),
        "51-point trapezoid + spline": (
            "none",
            lambda b: prolonged(b, BALL_NETWORK["stride"], "trapezoid"),
        ),
        "trapezoid, 1001 points": ("none", lambda b: solve_kernel(b, operator.x)),
        "richardson, 101 points + spline": ("none", lambda b: prolonged(b, 10, "richardson")),
    }
    rows = []
    for family, (beta, kernel) in test_sets(count).items():
        for name, (trained_on, predict) in candidates.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # out-of-distribution warnings of the paper net
                errors = relative(predict(beta), kernel)
                seconds = median_seconds(lambda p=predict, b=beta: p(b), repeats, warmup=0)
            rows.append(
                {
                    "kind": "error",
                    "candidate": name,
                    "trained_on": trained_on,
                    "family": family,
                    "plants": len(beta),
                    "mean": float(errors.mean()),
                    "p90": float(np.quantile(errors, 0.9)),
                    "max": float(errors.max()),
                    "seconds": seconds,
                    "load": os.getloadavg()[0],
                }
            )
    rows += special_rows(operator, plain)
    rows += cost_rows(operator, quick)
    rows.append(
        {
            "kind": "training",
            "candidate": "plain DeepONet",
            **plain_facts,
            "load": os.getloadavg()[0],
        }
    )
    rows.append(
        {
            "kind": "training",
            "candidate": "beta_to_k (coarse correction)",
            "epochs": BALL_TRAINING["epochs"],
            "samples": shipped["training_samples"],
            "train_seconds": shipped["train_seconds"],
            "train_cpu_seconds": shipped["train_cpu_seconds"],
            "load": shipped["loadavg_before"][0],
        }
    )
    keys = ("candidate", "family", "mean", "max", "seconds")
    print_table([{k: r[k] for k in keys} for r in rows if r["kind"] == "error"])
    for r in rows:
        if r["kind"] != "error":
            print(r)
    print("wrote", write_results("ball", rows, quick))


def _predict(model, beta: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return model(torch.as_tensor(beta, dtype=torch.float32)).double().numpy()


def special_rows(operator, plain) -> list[dict]:
    x = operator.x
    rows = []
    zero = np.zeros((1, x.size))
    for name, predict in (
        ("beta_to_k (coarse correction)", lambda b: operator(b)),
        ("plain DeepONet", lambda b: _predict(plain, b)),
    ):
        rows.append(
            {
                "kind": "special",
                "candidate": name,
                "input": "beta = 0",
                "sup_answer": float(np.max(np.abs(predict(zero)))),
                "load": os.getloadavg()[0],
            }
        )
    beta = 6 * np.cos(40 * np.arccos(x))[None]
    kernel = solve_kernel(beta, x, "richardson")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        answer = operator(beta)
    check = check_kernels(beta, answer, x, tolerance=operator.check_tolerance)
    rows.append(
        {
            "kind": "special",
            "candidate": "beta_to_k (coarse correction)",
            "input": "6 cos(40 arccos x)",
            "error": float(relative(answer, kernel)[0]),
            "residual_l1": float(check.residual_l1[0]),
            "estimated_error": float(check.estimated_error[0]),
            "warned": any(issubclass(w.category, UntrustedKernelWarning) for w in caught),
            "load": os.getloadavg()[0],
        }
    )
    return rows


def cost_rows(operator, quick: bool) -> list[dict]:
    x = operator.x
    rows = []
    for batch in (1, 20) if quick else (1, 1000):
        beta = held_out_dataset("bumps", batch, seed=SEED + 1).beta
        answer = operator(beta, check=False)
        repeats = 3 if quick else (21 if batch == 1 else 5)
        timings = {
            "call with check": median_seconds(lambda b=beta: operator(b), repeats),
            "call without check": median_seconds(lambda b=beta: operator(b, check=False), repeats),
            "check alone": median_seconds(lambda b=beta, a=answer: check_kernels(b, a, x), repeats),
            "richardson solve": median_seconds(
                lambda b=beta: solve_kernel(b, x, "richardson"), max(1, repeats // 3)
            ),
        }
        for task, seconds in timings.items():
            rows.append(
                {
                    "kind": "cost",
                    "task": task,
                    "batch": batch,
                    "seconds": seconds,
                    "load": os.getloadavg()[0],
                }
            )
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes (smoke test)")
    main(parser.parse_args().quick)
