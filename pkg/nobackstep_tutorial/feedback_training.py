"""Chapter 5's experiments: named data sets, the learners, and the shipped feedback laws.

Every data set here is drawn from a fixed seed, on the grid of ``GRID_POINTS = 101`` points
of the published code, so the comparison of :func:`train_and_evaluate` and the shipped
operator of :func:`train_feedback_law` (``python -m nobackstep_tutorial.train
feedback_law``) are reproducible. All training sets have 50,000 pairs and share their
plants when they have the same number of them: only the states differ.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .feedback_data import FeedbackDataset, make_dataset, relative_l2
from .feedback_networks import (
    KernelQuadratureFeedback,
    PaperFeedbackNet,
    TrainingConfig,
    count_parameters,
    fit,
    predict,
)
from .pretrained import LearnedOperator, load_pretrained, save_pretrained

GRID_POINTS = 101
TRAIN_SEED = 1
# name -> (recipe, plants, states per plant); 50,000 pairs each
DATA_SETS: dict[str, tuple[str, int, int]] = {
    "paper": ("paper", 100, 500),
    "smooth": ("smooth", 100, 500),
    "smooth, 500 plants": ("smooth", 500, 100),
    "closed-loop, 500 plants": ("closed-loop", 500, 100),
}
# name -> (recipe, seed); 20 held-out plants x 200 states each
TEST_SETS: dict[str, tuple[str, int]] = {
    "smooth": ("smooth", 2),
    "trajectories": ("trajectories", 3),
    "white noise": ("paper", 4),
}
# the paper's network; the composition trained on the controls; the composition trained on
# the kernels of the same plants
LEARNERS: tuple[str, ...] = ("paper-net", "composition-U", "composition-k")
# The same budget for every learner (20 epochs of batches of 100: 10,000 Adam steps with a
# one-cycle schedule); each at the better of the peak learning rates 1e-3 and 3e-3.
CONFIGS: dict[str, TrainingConfig] = {
    "paper-net": TrainingConfig(epochs=20, batch_size=100, learning_rate=1e-3),
    "composition-U": TrainingConfig(epochs=20, batch_size=100, learning_rate=3e-3),
    "composition-k": TrainingConfig(
        epochs=20, batch_size=100, learning_rate=3e-3, supervision="kernel"
    ),
}
# the most robust (learner, data set) of the comparison: smallest worst error over the tests
MOST_ROBUST = ("composition-k", "closed-loop, 500 plants")
# the shipped feedback law composes this kernel operator (Chapter 3) with the quadrature
KERNEL_OPERATOR = "beta_to_k"


def grid() -> np.ndarray:
    """The chapter's grid, ``np.linspace(0, 1, 101)``."""
    return np.linspace(0.0, 1.0, GRID_POINTS)


def training_set(name: str) -> FeedbackDataset:
    """One of ``DATA_SETS``, drawn from the fixed seed ``TRAIN_SEED``."""
    if name not in DATA_SETS:
        raise ValueError(f"unknown data set {name!r}; choose one of {', '.join(DATA_SETS)}")
    recipe, plants, states = DATA_SETS[name]
    rng = np.random.default_rng(TRAIN_SEED)
    return make_dataset(recipe, grid(), plants, rng, states_per_plant=states)


def test_set(name: str) -> FeedbackDataset:
    """One of ``TEST_SETS``: 20 plants never trained on, 200 states each."""
    if name not in TEST_SETS:
        raise ValueError(f"unknown test set {name!r}; choose one of {', '.join(TEST_SETS)}")
    recipe, seed = TEST_SETS[name]
    return make_dataset(recipe, grid(), 20, np.random.default_rng(seed), states_per_plant=200)


def build_learner(name: str, n: int = GRID_POINTS) -> nn.Module:
    """A fresh network for one of ``LEARNERS``."""
    if name == "paper-net":
        return PaperFeedbackNet(n=n)
    if name in ("composition-U", "composition-k"):
        return KernelQuadratureFeedback(n=n)
    raise ValueError(f"unknown learner {name!r}; choose one of {', '.join(LEARNERS)}")


def evaluate(network: nn.Module, data: FeedbackDataset) -> dict[str, float]:
    """Relative L2 error of ``U`` on a data set, and its largest absolute error."""
    predicted = predict(network, *data.pairs())
    return {
        "rel_l2": relative_l2(predicted, data.U),
        "max_abs": float(np.max(np.abs(predicted - data.U))),
    }


def train_and_evaluate(
    learner: str, data_name: str, config: TrainingConfig | None = None
) -> tuple[nn.Module, dict]:
    """Train ``learner`` on the data set ``data_name`` and evaluate it on every test set.

    ``config`` defaults to the learner's entry of ``CONFIGS``.

    Returns
    -------
    network : torch.nn.Module
        The trained network, in evaluation mode.
    record : dict
        ``learner``, ``data``, ``parameters``, ``train_seconds``, ``loadavg`` (before and
        after), ``train`` and ``test`` errors (see :func:`evaluate`), ``state_bound``.
    """
    data = training_set(data_name)
    config = CONFIGS[learner] if config is None else config
    torch.manual_seed(config.seed)
    network = build_learner(learner)
    history = fit(network, data, config)
    record = {
        "learner": learner,
        "data": data_name,
        "parameters": count_parameters(network),
        "train_seconds": history["seconds"],
        "loadavg": history["loadavg"],
        "final_loss": history["loss"][-1],
        "train": evaluate(network, data),
        "test": evaluate_on_test_sets(network),
        "state_bound": data.state_bound,
    }
    return network, record


def evaluate_on_test_sets(network: nn.Module) -> dict[str, dict[str, float]]:
    """:func:`evaluate` on every one of ``TEST_SETS``, plus the kernel error.

    For a network with a ``kernel(beta)`` method (the composition) the entry ``"kernel"``
    holds the mean and largest relative L2 error of ``k_hat`` over the smooth test set's
    plants.
    """
    results = {name: evaluate(network, test_set(name)) for name in TEST_SETS}
    if hasattr(network, "kernel"):
        data = test_set("smooth")
        with torch.no_grad():
            beta = torch.as_tensor(data.beta, dtype=torch.float32)
            kernel = network.kernel(beta).double().numpy()
        errors = np.linalg.norm(kernel - data.kernel, axis=1) / np.linalg.norm(data.kernel, axis=1)
        results["kernel"] = {"mean_rel_l2": float(errors.mean()), "max_rel_l2": float(errors.max())}
    return results


def train_and_save(name: str, learner: str, data_name: str, data_dir: Path | None = None) -> Path:
    """Train ``learner`` on ``data_name`` and write it as the feedback operator ``name``.

    Returns
    -------
    Path
        The metadata file written (``NAME.json`` beside ``NAME.pt``).
    """
    network, record = train_and_evaluate(learner, data_name)
    training = CONFIGS[learner]
    config = {
        "learner": learner,
        "data": data_name,
        "recipe": list(DATA_SETS[data_name]),
        "epochs": training.epochs,
        "batch_size": training.batch_size,
        "learning_rate": training.learning_rate,
        "normalize": training.normalize,
        "supervision": training.supervision,
        "grid_points": GRID_POINTS,
        "gamma_range": [2.0, 6.0],
        "amplitude": 6.0,
    }
    metadata = {
        "train_seconds": record["train_seconds"],
        "parameters": record["parameters"],
        "train_rel_l2": record["train"]["rel_l2"],
        "test_rel_l2": record["test"]["smooth"]["rel_l2"],
        "test": record["test"],
        "config": config,
        "seed": training.seed,
        "torch_version": torch.__version__,
        "device": f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)",
        "loadavg": record["loadavg"],
        "state_bound": record["state_bound"],
    }
    return save_pretrained(
        name, network, kind="feedback", x=grid(), bound=6.0, metadata=metadata, data_dir=data_dir
    )


def train_feedback_law(data_dir: Path | None = None) -> Path:
    """The shipped ``feedback_law``: Chapter 3's kernel operator followed by the quadrature.

    Nothing is trained here: the kernel network of ``beta_to_k`` (read from ``data_dir``)
    is wrapped by :func:`compose_with`, evaluated on the test sets and saved. The law is
    linear in ``u``, so no state bound is recorded (states of any size are in range); the
    plant bound is the kernel operator's.

    Raises
    ------
    ValueError
        If ``beta_to_k`` is missing (train it first with
        ``python -m nobackstep_tutorial.train beta_to_k``).
    """
    kernel_operator = load_pretrained(KERNEL_OPERATOR, data_dir)
    start = time.perf_counter()
    network = compose_with(kernel_operator)
    tests = evaluate_on_test_sets(network)
    seconds = time.perf_counter() - start
    source = kernel_operator.metadata
    metadata = {
        "train_seconds": source["train_seconds"],
        "compose_seconds": seconds,
        "parameters": count_parameters(network),
        "train_rel_l2": None,
        "test_rel_l2": tests["smooth"]["rel_l2"],
        "test": tests,
        "config": {
            "learner": "composition with a kernel operator",
            "kernel_operator": KERNEL_OPERATOR,
            "kernel_operator_sha256": source["weights_sha256"],
            "kernel_operator_test_rel_l2": source["test_rel_l2"],
            "kernel_grid_points": int(kernel_operator.x.size),
            "grid_points": GRID_POINTS,
            "quadrature": "trapezoid",
            "interpolation": "cubic spline to the kernel grid, subsampling back",
        },
        "seed": source["seed"],
        "torch_version": torch.__version__,
        "device": f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)",
        "loadavg": [os.getloadavg()[0]],
        "state_bound": None,
        "state_bound_note": "linear in u: no state is out of range",
    }
    return save_pretrained(
        "feedback_law",
        network,
        kind="feedback",
        x=grid(),
        bound=kernel_operator.bound,
        metadata=metadata,
        data_dir=data_dir,
    )


def train_paper_recipe(data_dir: Path | None = None) -> Path:
    """``feedback_law_paper``: the paper's network on the paper's data (its Figure 4)."""
    return train_and_save("feedback_law_paper", "paper-net", "paper", data_dir=data_dir)


def train_paper_net_closed_loop(data_dir: Path | None = None) -> Path:
    """``feedback_law_paper_net``: the paper's network on the smooth and closed-loop states."""
    return train_and_save(
        "feedback_law_paper_net", "paper-net", "closed-loop, 500 plants", data_dir=data_dir
    )


def compose_with(kernel_operator: LearnedOperator, n: int = GRID_POINTS) -> nn.Module:
    """The composition with an already trained kernel operator, e.g. ``beta_to_k``.

    Parameters
    ----------
    kernel_operator : LearnedOperator
        A ``"kernel"`` operator (``op(beta) -> k_hat`` on its own grid ``op.x``).
    n : int
        The feedback law's grid; ``beta`` is interpolated to the kernel operator's grid and
        ``k_hat`` back (see
        :class:`~nobackstep_tutorial.feedback_networks.KernelQuadratureFeedback`).

    Returns
    -------
    KernelQuadratureFeedback
        Wrapping a copy of the operator's network, in evaluation mode.

    Raises
    ------
    ValueError
        If the operator is not a kernel operator.
    """
    if kernel_operator.kind != "kernel":
        raise ValueError(f"a kernel operator is needed, got kind {kernel_operator.kind!r}")
    inner = kernel_operator.network
    network = KernelQuadratureFeedback(
        n=n,
        kernel_architecture=inner.architecture,
        kernel_kwargs=inner.init_kwargs,
        kernel_points=kernel_operator.x.size,
    )
    network.kernel_net.load_state_dict(inner.state_dict())
    return network.to(next(inner.parameters()).dtype).eval()
