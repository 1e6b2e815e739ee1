"""Train and compare the ``lam -> k`` designs of Chapter 8 on the same data, on this CPU.

Builds the shipped operator's data sets (2000 training kernels, 200 test kernels of the
training mixture, 200 of the held-out families; fourth-order labels, fixed seeds), trains
every design of ``nobackstep_tutorial.learning.lambda_to_k.DESIGNS`` one after the other on
one thread, and records the mean and worst relative L2 errors on the three sets, the
parameter counts and the training time with the machine's load. Writes
``results/rd_operator_designs.json``, which Chapter 8 displays.

    python benchmarks/compare_rd_operators.py [--quick]
"""

from __future__ import annotations

import argparse

import torch
from timing import print_table, write_results

from nobackstep_tutorial.learning import lambda_to_k as lk


def main(quick: bool) -> None:
    torch.set_num_threads(1)
    if quick:
        data = lk.make_lambda_data(n_train=60, n_test=10, n_held_out=10, n=41)
    else:
        data = lk.make_lambda_data()
    rows = []
    for name, design in lk.DESIGNS.items():
        if quick:
            network = {**design["network"], "output_modes": 6, "hidden": [16]}
            lk.DESIGNS[name] = {**design, "network": network, "training": {"adam_steps": 20}}
        _, record = lk.run_design(name, data)
        rows.append(
            {
                "design": name,
                "parameters": record["parameters"],
                "seconds": record["train_seconds"],
                "train": record["train"]["mean"],
                "test": record["test"]["mean"],
                "held_out": record["held_out"]["mean"],
                "held_out_max": record["held_out"]["max"],
                "held_out_families": record["held_out"]["families"],
                "base_held_out": record["base_held_out"]["mean"],
                "base_held_out_max": record["base_held_out"]["max"],
                "load": record["load"][0],
                "config": lk.DESIGNS[name],
            }
        )
    skip = ("config", "held_out_families")
    print_table([{k: v for k, v in row.items() if k not in skip} for row in rows])
    print("written to", write_results("rd_operator_designs", rows, quick))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="tiny data and budgets")
    main(parser.parse_args().quick)
