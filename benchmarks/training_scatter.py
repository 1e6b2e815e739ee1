"""How far one seeded training moves between CPUs: the live rows of Chapter 3.

A seeded, single-threaded training gives the same weights bit for bit on one machine with one
software stack. On another CPU, torch's vectorized kernels round differently in the last bit,
and a training run amplifies those differences. This script trains the two ablation rows
that Chapter 3 repeats live (the book's recipe and the same without Fourier features, at the
chapter's short budget), each in a fresh process, once with torch's kernels for this CPU and
once with its portable ones (``ATEN_CPU_CAPABILITY=default``), which round like a different
CPU. It writes the test errors of each run to ``results/training_scatter.json``; Chapter 3
compares its live run with these records within the scatter they show.

    python training_scatter.py            # both rows, both kernel sets (a few minutes)
    python training_scatter.py --quick    # a tiny budget, written to training_scatter.quick.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from timing import print_table, write_results

# Chapter 3's live rows: labels of benchmarks/results/deeponet_ablation.json, and its budget.
LIVE_ROWS = ("+ full-batch L-BFGS finish: the shipped recipe", "variant: no Fourier features")
LIVE_EPOCHS = 50
CAPABILITIES = ("native", "default")


def train_rows(epochs: int, lbfgs_rounds: int | None) -> list[dict]:
    """Train the live rows in this process; their test errors and training seconds."""
    import torch

    from nobackstep_tutorial import fit_kernel_operator, kernel_errors
    from nobackstep_tutorial.learning.beta_to_k import PAPER_FAMILY_DATA, paper_family_data
    from nobackstep_tutorial.resources import benchmark_results

    rows = {row["change"]: row for row in benchmark_results("deeponet_ablation")["rows"]}
    train, test = paper_family_data().split(PAPER_FAMILY_DATA["train"])
    results = []
    for label in LIVE_ROWS:
        training = {**rows[label]["training"], "epochs": epochs}
        if lbfgs_rounds is not None:
            training["lbfgs_rounds"] = lbfgs_rounds
        model, history = fit_kernel_operator(
            train, test, network=rows[label]["network"], eval_every=10, progress=False, **training
        )
        results.append({
            "change": label,
            "training": training,
            "test_rel_l2": float(kernel_errors(model, test).mean()),
            "train_seconds": history.seconds,
            "capability": torch.backends.cpu.get_cpu_capability(),
        })
    return results


def run_in_child(capability: str, epochs: int, lbfgs_rounds: int | None) -> list[dict]:
    """``train_rows`` in a fresh interpreter whose torch uses ``capability``'s kernels."""
    env = dict(os.environ)
    env.pop("ATEN_CPU_CAPABILITY", None)
    if capability != "native":
        env["ATEN_CPU_CAPABILITY"] = capability
    arguments = [sys.executable, __file__, "--child", "--epochs", str(epochs)]
    if lbfgs_rounds is not None:
        arguments += ["--lbfgs-rounds", str(lbfgs_rounds)]
    result = subprocess.run(arguments, env=env, capture_output=True, text=True, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def main(quick: bool) -> None:
    epochs, lbfgs_rounds = (1, 0) if quick else (LIVE_EPOCHS, None)
    rows = [row for cap in CAPABILITIES for row in run_in_child(cap, epochs, lbfgs_rounds)]
    for label in LIVE_ROWS:
        errors = [row["test_rel_l2"] for row in rows if row["change"] == label]
        spread = (max(errors) - min(errors)) / min(errors)
        for row in rows:
            if row["change"] == label:
                row["relative_spread"] = spread
    print_table([
        {"change": r["change"], "kernels": r["capability"], "test rel. L2": r["test_rel_l2"],
         "spread": r["relative_spread"], "train s": r["train_seconds"]}
        for r in rows
    ])
    print(f"wrote {write_results('training_scatter', rows, quick)}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny budget, for the smoke test")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--epochs", type=int, default=LIVE_EPOCHS, help=argparse.SUPPRESS)
    parser.add_argument("--lbfgs-rounds", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(train_rows(args.epochs, args.lbfgs_rounds)))
    else:
        main(args.quick)
