"""The learned operators against their numerical counterparts, batch 1 and batch 1000.

Run ``python benchmarks/bench_operators.py`` (``--quick`` for a smoke test). For every
operator shipped in ``data/`` it times the network and the numerical solver on the same
inputs (median of repeats after a warm-up), reports each one's error against an accurate
reference on those inputs, and the training time and test error from the metadata. On a
machine with a CUDA GPU the network is also timed there, with ``torch.cuda.synchronize()``
before the clock is read. Results go to ``benchmarks/results/operators.json``.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import torch
from timing import median_seconds, print_table, write_results

from nobackstep_tutorial import backstepping_control, chebyshev_beta, load_pretrained, solve_kernel
from nobackstep_tutorial.pretrained import default_data_dir


def relative_l2(estimate: np.ndarray, reference: np.ndarray) -> float:
    """Mean over the batch of ``||estimate - reference|| / ||reference||``.

    For scalar outputs (controls, shape ``(batch,)``) the norm runs over the batch instead.
    """
    if reference.ndim == 1:
        return float(np.linalg.norm(estimate - reference) / np.linalg.norm(reference))
    axes = tuple(range(1, reference.ndim))
    difference = np.sqrt(np.sum((estimate - reference) ** 2, axis=axes))
    return float(np.mean(difference / np.sqrt(np.sum(reference**2, axis=axes))))


def network_timings(operator, inputs: list[np.ndarray], repeats: int) -> dict[str, float]:
    """Seconds per call on the CPU, and on the GPU when there is one."""
    timings = {"cpu": median_seconds(lambda: operator(*inputs), repeats)}
    if torch.cuda.is_available():
        network = operator.network.to("cuda")
        tensors = [torch.as_tensor(a, dtype=operator.dtype, device="cuda") for a in inputs]

        def on_gpu() -> None:
            with torch.no_grad():
                network(*tensors)
            torch.cuda.synchronize()

        timings["gpu"] = median_seconds(on_gpu, repeats, warmup=3)
        operator.network.to("cpu")
    return timings


def kernel_inputs(name: str, x: np.ndarray, batch: int, rng: np.random.Generator):
    """Inputs from each operator's training distribution and their accurate outputs."""
    if name == "beta_to_k":
        beta = chebyshev_beta(x, rng.uniform(2, 10, batch))
        return [beta], solve_kernel(beta, x, "richardson"), lambda: solve_kernel(beta, x)
    if name == "feedback_law":
        beta = chebyshev_beta(x, rng.uniform(2, 6, batch))
        phase = rng.uniform(0, 2 * np.pi, (batch, 1))
        state = rng.uniform(-1, 1, (batch, 1)) * np.sin(
            np.pi * rng.integers(1, 5, (batch, 1)) * x + phase
        )
        exact = backstepping_control(solve_kernel(beta, x, "richardson"), state, x)
        return [beta, state], exact, lambda: backstepping_control(solve_kernel(beta, x), state, x)
    from nobackstep_tutorial import pide_f, solve_pide_kernel

    gamma1, gamma2 = rng.uniform(3, 6, batch), rng.uniform(3, 6, batch)
    f = pide_f(x, gamma1, gamma2)
    fine = np.linspace(0, 1, 2 * x.size - 1)
    reference = solve_pide_kernel(pide_f(fine, gamma1, gamma2), fine)[..., ::2, ::2]
    return [f], reference, lambda: solve_pide_kernel(f, x)


def _batched(values) -> np.ndarray:
    return np.atleast_1d(np.asarray(values, dtype=np.float64))


def operator_rows(quick: bool) -> list[dict]:
    rows = []
    for name in ("beta_to_k", "feedback_law", "f_to_k"):
        if not (default_data_dir() / f"{name}.json").exists():
            continue
        operator = load_pretrained(name)
        for batch in (1, 1000 if not quick else 20):
            rng = np.random.default_rng(2024)
            inputs, reference, numerical = kernel_inputs(name, operator.x, batch, rng)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                learned = operator(*inputs)
                timings = network_timings(operator, inputs, 3 if quick else 11)
            solver_seconds = median_seconds(numerical, 3 if quick else 11)
            rows.append(
                {
                    "operator": name,
                    "batch": batch,
                    "n": operator.x.size,
                    "network_cpu_s": timings["cpu"],
                    "network_gpu_s": timings.get("gpu"),
                    "solver_s": solver_seconds,
                    "speedup_cpu": solver_seconds / timings["cpu"],
                    "network_error": relative_l2(_batched(learned), _batched(reference)),
                    "solver_error": relative_l2(_batched(numerical()), _batched(reference)),
                    "train_seconds": operator.metadata["train_seconds"],
                    "test_rel_l2": operator.metadata["test_rel_l2"],
                    "parameters": operator.metadata["parameters"],
                }
            )
    return rows


def main(quick: bool) -> None:
    rows = operator_rows(quick)
    if rows:
        print_table(rows)
    print("written to", write_results("operators", rows, quick))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a few repeats, small batches")
    main(parser.parse_args().quick)
