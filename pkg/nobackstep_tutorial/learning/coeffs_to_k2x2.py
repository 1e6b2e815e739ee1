"""The learned maps of Chapter 9: coefficients to the 2x2 kernels, and to the gains only.

Wang, Diagne and Krstic (arXiv 2312.16762) learn the map from the five coefficients
``(lam, mu, c1, c2, q)`` of a 2x2 hyperbolic plant to its two kernels ``(K_vu, K_vv)`` on
the triangle; Vazquez and Krstic (arXiv 2403.19344) learn only the gains
``(K_vu(1, .), K_vv(1, .))``, functions of one variable. Both are here, with one data set:

* data: plants of the ball of :mod:`~nobackstep_tutorial.hyperbolic2x2.ball` (normalized:
  the kernels do not depend on the unit of time) and its four held-out families, labelled
  by :func:`~nobackstep_tutorial.hyperbolic2x2.ball.label_2x2` (Richardson extrapolation of
  the second-order solver on 201 and 101 points, estimated error below a tenth of the
  operators' target);
* network: :class:`~nobackstep_tutorial.learning.coeffs2x2_networks.Coeffs2x2DeepONet`,
  two DeepONets whose trunks read the location, so both operators answer on any grid;
* recipe: :func:`train_2x2_operator`, the package's one loop
  (:func:`~nobackstep_tutorial.learning.fit.train_cosine_lbfgs`), on the mean squared
  relative L2 error of the pair, one thread, fixed seeds;
* checked operators, in :mod:`~nobackstep_tutorial.learning.operators_2x2`:
  :class:`~nobackstep_tutorial.learning.operators_2x2.Kernel2x2Operator`
  (``kind="kernel2x2"``, checked by the kernel
  equations' residual) and
  :class:`~nobackstep_tutorial.learning.operators_2x2.Gain2x2Operator` (``kind="gain2x2"``,
  checked against a
  coarse extrapolated solve), both falling back to the solver.

:func:`train_coeffs_to_k2x2` and :func:`train_coeffs_to_gain2x2` are ``python -m
nobackstep_tutorial.train coeffs_to_k2x2`` and ``... coeffs_to_gain2x2``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..hyperbolic2x2.ball import (
    BALL_2X2,
    HELD_OUT_2X2,
    LABEL_POINTS,
    Labels2x2,
    ball_2x2,
    held_out_2x2,
    label_2x2,
)
from ..hyperbolic2x2.check import kernel_residual_2x2
from ..hyperbolic2x2.coarse import GUESS_POINTS, CoarseGuess, coarse_guess
from .coeffs2x2_networks import Coeffs2x2DeepONet
from .fit import TrainingHistory, train_cosine_lbfgs
from .storage import count_parameters, save_pretrained, training_facts

#: How much larger than the residual of the coarse solve it corrects a learned kernel
#: pair's residual may be before the run-time check reports it
#: (:class:`~nobackstep_tutorial.learning.operators_2x2.Kernel2x2Operator`).
RESIDUAL_GROWTH = 2.0
#: Relative residual below which a learned kernel pair is never reported (a coarse solve
#: of nearly exact kernels leaves almost no residual to compare with).
RESIDUAL_FLOOR = 1e-3

N_TRAIN, N_TEST, N_HELD_OUT = 4000, 400, 100
TRAIN_SEED, TEST_SEED, HELD_OUT_SEED = 91, 92, 93
#: Grid sizes of the labels (gains on every second label point, kernels on every fourth).
GAIN_POINTS = (LABEL_POINTS + 1) // 2
KERNEL_POINTS = (LABEL_POINTS + 3) // 4

RECIPES: dict[str, dict[str, Any]] = {
    "coeffs_to_gain2x2": {
        "network": {"sensors": 21, "dimension": 1, "branch": [256, 256, 256],
                    "trunk": [128, 128], "latent": 96, "frequencies": 6,
                    "guess_points": GUESS_POINTS},
        "training": {"steps": 30000, "batch_size": 64, "lr": 1e-3},
    },
    "coeffs_to_k2x2": {
        "network": {"sensors": 21, "dimension": 2, "branch": [256, 256, 256],
                    "trunk": [128, 128], "latent": 96, "frequencies": 4,
                    "guess_points": GUESS_POINTS},
        "training": {"steps": 8000, "batch_size": 32, "lr": 1e-3},
    },
}


@dataclass(frozen=True)
class Data2x2:
    """Labelled plants: training, test (same ball) and the held-out families.

    ``seconds``: wall time of all labels.
    """

    train: Labels2x2
    test: Labels2x2
    held_out: dict[str, Labels2x2]
    seconds: float

    @property
    def label_error(self) -> float:
        """The largest estimated relative L2 error of the labels of all sets."""
        sets = [self.train, self.test, *self.held_out.values()]
        return float(max(s.error.max() for s in sets))


def make_2x2_data(
    n_train: int = N_TRAIN, n_test: int = N_TEST, n_held_out: int = N_HELD_OUT
) -> Data2x2:
    """The operators' data sets from fixed seeds (labels of
    :func:`~nobackstep_tutorial.hyperbolic2x2.ball.label_2x2`)."""
    x = np.linspace(0.0, 1.0, LABEL_POINTS)
    start = time.perf_counter()
    train = label_2x2(ball_2x2(x, n_train, TRAIN_SEED))
    test = label_2x2(ball_2x2(x, n_test, TEST_SEED))
    held_out = {
        family: label_2x2(held_out_2x2(x, family, n_held_out, HELD_OUT_SEED + k))
        for k, family in enumerate(HELD_OUT_2X2)
    }
    return Data2x2(train, test, held_out, time.perf_counter() - start)


def locations(dimension: int, n: int) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The output locations on ``linspace(0, 1, n)``: ``xi`` (gains) or the triangle's
    ``(x, xi)``, ``j <= i`` (kernels), shape ``(q, dimension)``; and the triangle's indices."""
    grid = np.linspace(0.0, 1.0, n)
    if dimension == 1:
        return grid[:, None], (np.arange(n),)
    rows, cols = np.tril_indices(n)
    return np.stack([grid[rows], grid[cols]], axis=1), (rows, cols)


def targets(labels: Labels2x2, dimension: int) -> np.ndarray:
    """The labels at the training locations, ``(count, 2, q)``."""
    if dimension == 1:
        return labels.gains
    rows, cols = np.tril_indices(KERNEL_POINTS)
    return labels.kernels[..., rows, cols].astype(float)


def guess_of(labels: Labels2x2) -> CoarseGuess:
    """The coarse solves of ``labels``' plants, which the correction networks start from
    (:func:`~nobackstep_tutorial.hyperbolic2x2.coarse.coarse_guess`)."""
    p = labels.plants
    return coarse_guess(p.lam, p.mu, p.c1, p.c2, p.q)


def branch_inputs(
    network: Coeffs2x2DeepONet, labels: Labels2x2, guess: CoarseGuess | None = None
) -> torch.Tensor:
    p = labels.plants
    return network.branch_input(p.lam, p.mu, p.c1, p.c2, p.q, guess)


def first_answer(network: Coeffs2x2DeepONet, guess: CoarseGuess) -> np.ndarray:
    """The prolonged finer coarse solve at the training locations, ``(count, 2, q)``: what
    a correction network's output is added to."""
    if network.dimension == 1:
        return guess.prolonged_gains(GAIN_POINTS)
    rows, cols = np.tril_indices(KERNEL_POINTS)
    return guess.prolonged_kernels(KERNEL_POINTS)[..., rows, cols]


def train_2x2_operator(
    network: Coeffs2x2DeepONet,
    train: Labels2x2,
    *,
    steps: int,
    batch_size: int,
    lr: float,
    seed: int = 0,
    progress: bool | None = None,
) -> TrainingHistory:
    """Adam on the mean squared relative L2 error of the pair ``(K_vu, K_vv)``.

    The rate decays by a cosine to a hundredth; one thread
    (:func:`~nobackstep_tutorial.learning.fit.train_cosine_lbfgs`).
    """
    n = GAIN_POINTS if network.dimension == 1 else KERNEL_POINTS
    where, _ = locations(network.dimension, n)
    dtype = network.vu.bias.dtype
    points = torch.as_tensor(where, dtype=dtype)
    labels = torch.as_tensor(targets(train, network.dimension), dtype=dtype)
    norms = labels.flatten(1).norm(dim=1)
    norms = norms.clamp_min(1e-3 * float(norms.mean()))  # no plant of vanishing kernels rules
    guess = guess_of(train) if network.guess_points else None
    if guess is None:
        first = torch.zeros_like(labels)
        scale = torch.ones(len(labels), dtype=dtype)
    else:
        first = torch.as_tensor(first_answer(network, guess), dtype=dtype)
        scale = torch.as_tensor(guess.error_scale, dtype=dtype)

    def loss(model: nn.Module, a: torch.Tensor, k: torch.Tensor, size: torch.Tensor,
             start: torch.Tensor, s: torch.Tensor):
        answer = start + s[:, None, None] * model(a, points)
        error = (answer - k).flatten(1).norm(dim=1) / size
        return (error**2).mean()

    return train_cosine_lbfgs(
        network,
        loss,
        (branch_inputs(network, train, guess), labels, norms, first, scale),
        steps=steps,
        batch_size=batch_size,
        lr=lr,
        final_lr_fraction=1e-2,
        seed=seed,
        lbfgs_steps=0,
        progress=progress,
        description="coefficients -> 2x2 " + ("gains" if network.dimension == 1 else "kernels"),
        threads=1,
    )


def predict_labels(network: Coeffs2x2DeepONet, labels: Labels2x2, batch: int = 200) -> np.ndarray:
    """The network at the training locations of ``labels``' plants, ``(count, 2, q)``."""
    n = GAIN_POINTS if network.dimension == 1 else KERNEL_POINTS
    where, _ = locations(network.dimension, n)
    network.eval()
    guess = guess_of(labels) if network.guess_points else None
    inputs = branch_inputs(network, labels, guess)
    with torch.no_grad():
        basis = network.basis(torch.as_tensor(where, dtype=inputs.dtype))
        parts = [network(inputs[s : s + batch], basis=basis).double().numpy()
                 for s in range(0, len(inputs), batch)]
    output = np.concatenate(parts)
    if guess is None:
        return output
    return first_answer(network, guess) + guess.error_scale[:, None, None] * output


def pair_errors(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Relative L2 error of each pair ``(batch, 2, q)``, the two kernels together: zero where
    both vanish, infinite where only the reference does."""
    a, b = estimate.reshape(len(estimate), -1), reference.reshape(len(reference), -1)
    distance, size = np.linalg.norm(a - b, axis=1), np.linalg.norm(b, axis=1)
    vanishing = np.where(distance == 0, 0.0, np.inf)
    return np.divide(distance, size, out=vanishing, where=size > 0)


def operator_errors(network: Coeffs2x2DeepONet, data: Data2x2) -> dict[str, Any]:
    """Mean and largest relative L2 errors on the training, test and held-out sets."""
    result: dict[str, Any] = {}
    sets = {"train": data.train, "test": data.test, **data.held_out}
    for name, labels in sets.items():
        errors = pair_errors(predict_labels(network, labels), targets(labels, network.dimension))
        result[name] = {"mean": float(errors.mean()), "max": float(errors.max())}
    return result


def run_recipe(name: str, data: Data2x2, seed: int = 0) -> tuple[Coeffs2x2DeepONet, dict]:
    """Train one operator's recipe; its network, errors and cost (process CPU seconds)."""
    recipe = RECIPES[name]
    torch.manual_seed(seed)
    network = Coeffs2x2DeepONet(**recipe["network"])
    wall, cpu = time.perf_counter(), time.process_time()
    history = train_2x2_operator(network, data.train, seed=seed, **recipe["training"])
    return network, {
        "train_seconds": time.perf_counter() - wall,
        "train_cpu_seconds": time.process_time() - cpu,
        "parameters": count_parameters(network),
        "errors": operator_errors(network, data),
        "final_loss": float(history.epoch_loss[-1]) if history.epoch_loss else None,
        "load": list(os.getloadavg()),
    }


# ------------------------------------------------------------------ the checked operators

# ------------------------------------------------------------------------ the trainers


def kernel_residuals(
    network: Coeffs2x2DeepONet, labels: Labels2x2
) -> tuple[np.ndarray, np.ndarray]:
    """The relative residuals of the network's kernels of ``labels``' plants and of the
    prolonged coarse solve they correct, on the kernels' training grid
    (:func:`~nobackstep_tutorial.hyperbolic2x2.check.kernel_residual_2x2`)."""
    step = (LABEL_POINTS - 1) // (KERNEL_POINTS - 1)
    p = labels.plants
    rows, cols = np.tril_indices(KERNEL_POINTS)
    coefficients = (p.lam[:, ::step], p.mu[:, ::step], p.c1[:, ::step], p.c2[:, ::step], p.q)
    grid = p.x[::step]
    result = []
    for values in (predict_labels(network, labels), first_answer(network, guess_of(labels))):
        kernels = np.zeros((len(values), 2, KERNEL_POINTS, KERNEL_POINTS))
        kernels[..., rows, cols] = values
        result.append(kernel_residual_2x2(kernels[:, 0], kernels[:, 1], *coefficients,
                                          grid).relative)
    return result[0], result[1]


def _train(name: str, kind: str, data_dir: Path | None, data: Data2x2 | None = None) -> Path:
    torch.set_num_threads(1)
    data = make_2x2_data() if data is None else data
    network, record = run_recipe(name, data)
    errors = record["errors"]
    metadata: dict[str, Any] = {
        "train_seconds": record["train_seconds"],
        "train_cpu_seconds": record["train_cpu_seconds"],
        "data_seconds": data.seconds,
        "parameters": record["parameters"],
        "train_rel_l2": errors["train"]["mean"],
        "test_rel_l2": errors["test"]["mean"],
        "test_max_rel_l2": errors["test"]["max"],
        "held_out_families": {f: errors[f] for f in HELD_OUT_2X2},
        "held_out_max_rel_l2": max(errors[f]["max"] for f in HELD_OUT_2X2),
        "label_error": data.label_error,
        "held_out_label_error": {f: float(data.held_out[f].error.max()) for f in HELD_OUT_2X2},
        "final_loss": record["final_loss"],
        "config": RECIPES[name],
        "ball": dict(BALL_2X2),
        "data": {
            "generator": "ball_2x2, held_out_2x2, label_2x2",
            "label_points": LABEL_POINTS,
            "seeds": {"train": TRAIN_SEED, "test": TEST_SEED, "held_out": HELD_OUT_SEED},
            "sizes": {"train": N_TRAIN, "test": N_TEST, "held_out_per_family": N_HELD_OUT},
            "held_out_families": list(HELD_OUT_2X2),
        },
        **training_facts(record["load"]),
    }
    grid_points = GAIN_POINTS
    if kind == "kernel2x2":
        grid_points = KERNEL_POINTS
        # per set, the ratio of each answer's residual to its coarse solve's (the run-time
        # check reports ratios above RESIDUAL_GROWTH): the largest, and the share reported
        check = {}
        for set_name, labels in (("test", data.test), *data.held_out.items()):
            answer, start = kernel_residuals(network, labels)
            ratio = answer / np.maximum(RESIDUAL_GROWTH * start, RESIDUAL_FLOOR)
            check[set_name] = {"largest_ratio": float(ratio.max() * RESIDUAL_GROWTH),
                               "reported_share": float(np.mean(ratio > 1))}
        metadata["residual_check"] = check
    return save_pretrained(
        name,
        network,
        kind=kind,  # type: ignore[arg-type]
        x=np.linspace(0.0, 1.0, grid_points),
        bound=BALL_2X2["coupling"],
        metadata=metadata,
        data_dir=data_dir,
    )


def train_coeffs_to_gain2x2(data_dir: Path | None = None, data: Data2x2 | None = None) -> Path:
    """``python -m nobackstep_tutorial.train coeffs_to_gain2x2``: data, training, its files."""
    return _train("coeffs_to_gain2x2", "gain2x2", data_dir, data)


def train_coeffs_to_k2x2(data_dir: Path | None = None, data: Data2x2 | None = None) -> Path:
    """``python -m nobackstep_tutorial.train coeffs_to_k2x2``: data, training, its files."""
    return _train("coeffs_to_k2x2", "kernel2x2", data_dir, data)
