"""Training neural operators on the CPU: the relative L2 loss and a seeded training loop.

:func:`train_network` is generic (any model, any loss on any tuple of tensors): minibatch Adam
with a learning-rate schedule, optionally finished by full-batch L-BFGS, with a progress bar
and a recorded history. The kernel operator ``beta -> k`` of Chapter 3 is trained with
:func:`fit_kernel_operator`, and :func:`train_beta_to_k` is the command
``python -m nobackstep_tutorial.train beta_to_k`` that writes the shipped weights.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .datasets import KernelDataset, kernel_dataset, label_error
from .operators import KernelDeepONet
from .pretrained import count_parameters, save_pretrained

Schedule = Literal["constant", "cosine", "onecycle", "step"]
SCHEDULES: tuple[str, ...] = ("constant", "cosine", "onecycle", "step")


def relative_l2(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Relative L2 error of each sample, ``||prediction - target|| / ||target||``.

    The norms are taken over the last axis (on a uniform grid, the discrete L2 norm up to a
    common factor that cancels).

    Parameters
    ----------
    prediction, target : Tensor, shape (..., n)

    Returns
    -------
    Tensor, shape (...)
    """
    if prediction.shape != target.shape:
        raise ValueError(
            f"prediction and target shapes differ: {tuple(prediction.shape)} and "
            f"{tuple(target.shape)}"
        )
    return torch.linalg.vector_norm(prediction - target, dim=-1) / torch.linalg.vector_norm(
        target, dim=-1
    )


def relative_l2_loss(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean relative L2 error over the batch, the paper's training loss."""
    return relative_l2(prediction, target).mean()


@dataclass
class TrainingHistory:
    """What happened during :func:`train_network`.

    Attributes
    ----------
    epoch_loss : list of float
        Mean minibatch loss of each Adam epoch.
    learning_rate : list of float
        Learning rate at the end of each epoch.
    eval_epochs, eval_loss : list
        Epochs (counted from 1; L-BFGS rounds continue the count) and values of ``eval_fn``.
    eval_seconds : list of float
        Training time (evaluations excluded) when each evaluation was made.
    lbfgs_loss : list of float
        Full-batch loss after each round of L-BFGS iterations.
    adam_seconds, lbfgs_seconds : float
        Wall-clock time of each phase (evaluations excluded).
    """

    epoch_loss: list[float] = field(default_factory=list)
    learning_rate: list[float] = field(default_factory=list)
    eval_epochs: list[int] = field(default_factory=list)
    eval_loss: list[float] = field(default_factory=list)
    eval_seconds: list[float] = field(default_factory=list)
    lbfgs_loss: list[float] = field(default_factory=list)
    adam_seconds: float = 0.0
    lbfgs_seconds: float = 0.0

    @property
    def seconds(self) -> float:
        """Total training time."""
        return self.adam_seconds + self.lbfgs_seconds

    def seconds_to_reach(self, level: float) -> float | None:
        """Training time at the first evaluation whose value is at most ``level``.

        Parameters
        ----------
        level : float
            Target value of ``eval_fn`` (e.g. a test error).

        Returns
        -------
        float or None
            Seconds of training (evaluations excluded), or ``None`` if no evaluation reached
            ``level``. The resolution is the evaluation period.
        """
        for seconds, value in zip(self.eval_seconds, self.eval_loss, strict=True):
            if value <= level:
                return seconds
        return None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serializable copy."""
        return {**asdict(self), "seconds": self.seconds}


def _schedule(
    optimizer: torch.optim.Optimizer,
    schedule: str,
    total_steps: int,
    steps_per_epoch: int,
    step_epochs: int,
    step_factor: float,
    final_fraction: float,
) -> torch.optim.lr_scheduler.LRScheduler:
    if schedule == "constant":
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: 1.0)
    if schedule == "cosine":

        def cosine(step: int) -> float:
            progress = min(step / max(total_steps, 1), 1.0)
            return final_fraction + (1 - final_fraction) * 0.5 * (1 + math.cos(math.pi * progress))

        return torch.optim.lr_scheduler.LambdaLR(optimizer, cosine)
    if schedule == "onecycle":
        return torch.optim.lr_scheduler.OneCycleLR(
            optimizer,
            max_lr=[group["lr"] for group in optimizer.param_groups],
            total_steps=total_steps + 1,
            final_div_factor=1.0 / (25.0 * final_fraction),
        )
    if schedule == "step":
        return torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda step: step_factor ** ((step // steps_per_epoch) // step_epochs)
        )
    raise ValueError(f"unknown schedule {schedule!r}; choose one of {', '.join(SCHEDULES)}")


def train_network(
    model: nn.Module,
    loss_fn: Callable[..., torch.Tensor],
    data: Sequence[torch.Tensor],
    *,
    epochs: int,
    batch_size: int,
    lr: float = 1e-3,
    weight_decay: float = 0.0,
    schedule: Schedule = "cosine",
    final_lr_fraction: float = 1e-3,
    step_epochs: int = 50,
    step_factor: float = 0.5,
    seed: int = 0,
    lbfgs_rounds: int = 0,
    lbfgs_iterations: int = 20,
    lbfgs_loss_fn: Callable[..., torch.Tensor] | None = None,
    eval_fn: Callable[[nn.Module], float] | None = None,
    eval_every: int = 0,
    progress: bool | None = None,
    description: str = "training",
    threads: int | None = None,
) -> TrainingHistory:
    """Train ``model`` by minibatch Adam, optionally finished by full-batch L-BFGS.

    Parameters
    ----------
    model : nn.Module
        Trained in place.
    loss_fn : callable
        ``loss_fn(model, *batch) -> scalar Tensor``, where ``batch`` holds the rows of each
        tensor of ``data`` selected for one step. It may draw random numbers from torch's
        global generator (seeded here).
    data : sequence of Tensor
        Training tensors with the same first dimension (e.g. inputs and labels).
    epochs : int
        Number of passes over the data with Adam (``0`` skips Adam).
    batch_size : int
        Minibatch size; the data are reshuffled every epoch (the last, short batch is kept).
    lr, weight_decay : float
        Adam's (peak) learning rate and its decoupled weight decay (AdamW).
    schedule : {"constant", "cosine", "onecycle", "step"}
        Learning-rate schedule, updated every step: cosine decay to ``final_lr_fraction * lr``;
        one-cycle warm-up and decay to the same; or multiplication by ``step_factor`` every
        ``step_epochs`` epochs (the paper's StepLR).
    final_lr_fraction : float
        End of the cosine and one-cycle schedules, relative to ``lr``.
    step_epochs, step_factor :
        The step schedule's period and factor.
    seed : int
        Seeds torch's global generator and the shuffling.
    lbfgs_rounds, lbfgs_iterations : int
        Full-batch L-BFGS after Adam: ``lbfgs_rounds`` rounds of ``lbfgs_iterations``
        iterations (strong Wolfe line search); the loss is recorded after each round.
    lbfgs_loss_fn : callable, optional
        Loss for L-BFGS, called as ``lbfgs_loss_fn(model, *data)`` on the whole data set; it
        must be deterministic. Default ``loss_fn``.
    eval_fn : callable, optional
        ``eval_fn(model) -> float``, e.g. a test error; called without gradients in eval mode
        every ``eval_every`` epochs, after every L-BFGS round and at the end.
    eval_every : int
        Evaluation period in epochs (``0``: only at the end).
    progress : bool or None
        Show a tqdm progress bar; ``None`` shows it only on a terminal.
    description : str
        Progress-bar label.
    threads : int, optional
        Number of torch threads during training (restored afterwards); ``None`` keeps the
        current setting. On a small shared CPU, one thread is often much faster for small
        networks: the threads of a parallel matrix product wait for each other whenever
        another process holds a core.

    Returns
    -------
    TrainingHistory

    Raises
    ------
    ValueError
        For empty or mismatched data, non-positive sizes or an unknown schedule.
    """
    if not data or any(t.shape[0] != data[0].shape[0] for t in data):
        raise ValueError("data must be tensors with the same, non-zero first dimension")
    samples = int(data[0].shape[0])
    if samples == 0 or batch_size < 1 or epochs < 0 or lbfgs_rounds < 0:
        raise ValueError(
            f"need samples > 0, batch_size >= 1, epochs >= 0 and lbfgs_rounds >= 0, got "
            f"{samples}, {batch_size}, {epochs}, {lbfgs_rounds}"
        )
    if schedule not in SCHEDULES:
        raise ValueError(f"unknown schedule {schedule!r}; choose one of {', '.join(SCHEDULES)}")
    previous_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        return _train(
            model,
            loss_fn,
            data,
            epochs,
            batch_size,
            lr,
            weight_decay,
            schedule,
            final_lr_fraction,
            step_epochs,
            step_factor,
            seed,
            lbfgs_rounds,
            lbfgs_iterations,
            lbfgs_loss_fn,
            eval_fn,
            eval_every,
            progress,
            description,
        )
    finally:
        torch.set_num_threads(previous_threads)


def _train(
    model: nn.Module,
    loss_fn: Callable[..., torch.Tensor],
    data: Sequence[torch.Tensor],
    epochs: int,
    batch_size: int,
    lr: float,
    weight_decay: float,
    schedule: str,
    final_lr_fraction: float,
    step_epochs: int,
    step_factor: float,
    seed: int,
    lbfgs_rounds: int,
    lbfgs_iterations: int,
    lbfgs_loss_fn: Callable[..., torch.Tensor] | None,
    eval_fn: Callable[[nn.Module], float] | None,
    eval_every: int,
    progress: bool | None,
    description: str,
) -> TrainingHistory:
    samples = int(data[0].shape[0])
    torch.manual_seed(seed)
    shuffler = torch.Generator().manual_seed(seed)
    history = TrainingHistory()
    steps_per_epoch = math.ceil(samples / batch_size)

    def evaluate(epoch: int) -> None:
        if eval_fn is None:
            return
        model.eval()
        with torch.no_grad():
            history.eval_loss.append(float(eval_fn(model)))
        history.eval_epochs.append(epoch)
        history.eval_seconds.append(history.seconds)
        model.train()

    model.train()
    bar = tqdm(
        total=epochs + lbfgs_rounds,
        desc=description,
        disable=None if progress is None else not progress,
        mininterval=1.0,
    )
    if epochs:
        optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
        scheduler = _schedule(
            optimizer,
            schedule,
            epochs * steps_per_epoch,
            steps_per_epoch,
            step_epochs,
            step_factor,
            final_lr_fraction,
        )
        for epoch in range(1, epochs + 1):
            start = time.perf_counter()
            order = torch.randperm(samples, generator=shuffler)
            total = 0.0
            for first in range(0, samples, batch_size):
                rows = order[first : first + batch_size]
                loss = loss_fn(model, *(t[rows] for t in data))
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                scheduler.step()
                total += float(loss.detach()) * rows.numel()
            history.epoch_loss.append(total / samples)
            history.learning_rate.append(optimizer.param_groups[0]["lr"])
            history.adam_seconds += time.perf_counter() - start
            if eval_every and epoch % eval_every == 0 and epoch < epochs:
                evaluate(epoch)
            bar.update()
            bar.set_postfix(loss=f"{history.epoch_loss[-1]:.2e}", refresh=False)
    if lbfgs_rounds:
        full_loss = lbfgs_loss_fn or loss_fn
        optimizer = torch.optim.LBFGS(
            model.parameters(),
            lr=1.0,
            max_iter=lbfgs_iterations,
            history_size=50,
            tolerance_grad=0.0,
            tolerance_change=0.0,
            line_search_fn="strong_wolfe",
        )

        def closure() -> torch.Tensor:
            optimizer.zero_grad(set_to_none=True)
            loss = full_loss(model, *data)
            loss.backward()
            return loss

        for round_ in range(1, lbfgs_rounds + 1):
            start = time.perf_counter()
            optimizer.step(closure)
            with torch.no_grad():
                history.lbfgs_loss.append(float(full_loss(model, *data)))
            history.lbfgs_seconds += time.perf_counter() - start
            if round_ < lbfgs_rounds:
                evaluate(epochs + round_)
            bar.update()
            bar.set_postfix(loss=f"{history.lbfgs_loss[-1]:.2e}", refresh=False)
    bar.close()
    evaluate(epochs + lbfgs_rounds)
    model.eval()
    return history


# ---------------------------------------------------------------------------------------
# The kernel operator beta -> k (Chapter 3)

#: The data set of the shipped operator (the paper's distribution, 4th-order labels).
BETA_TO_K_DATA: dict[str, Any] = {
    "samples": 1000,
    "train": 900,
    "n": 1001,
    "gamma_range": [2.0, 10.0],
    "amplitude": 6.0,
    "seed": 0,
    "label_method": "richardson",
}
#: Keyword arguments of :class:`~nobackstep_tutorial.operators.KernelDeepONet` for the
#: shipped operator.
BETA_TO_K_NETWORK: dict[str, Any] = {
    "grid_points": 1001,
    "sensors": 101,
    "branch_hidden": [256, 256],
    "trunk": "network",
    "trunk_hidden": [128],
    "trunk_features": 16,
    "latent": 256,
    "activation": "silu",
    "trunk_final_activation": False,
    "init": "torch",
    "normalize_input": True,
    "input_scale_floor": 1.0,
    "input_components": 0,
    "output_scaling": "amplitude",
    "learn_remainder": False,
}
#: Training recipe of the shipped operator (keyword arguments of :func:`fit_kernel_operator`).
BETA_TO_K_TRAINING: dict[str, Any] = {
    "epochs": 1000,
    "batch_size": 50,
    "lr": 3e-3,
    "weight_decay": 0.0,
    "schedule": "cosine",
    "query_points": 128,
    "stratified": True,
    "lbfgs_rounds": 5,
    "lbfgs_iterations": 40,
    "seed": 0,
    "threads": 1,
}


class KernelLoss:
    """Relative L2 loss of a kernel network, on a random subset of grid points per call.

    Parameters
    ----------
    query_points : int or None
        About how many grid points to evaluate at each call; ``None`` or ``0`` evaluates the
        whole grid, deterministically.
    stratified : bool
        ``True`` (default): every ``s``-th grid point from a random offset, with
        ``s = ceil(n / query_points)``, so that each call samples the whole interval evenly;
        ``False``: ``query_points`` distinct points drawn uniformly at random. Both draw from
        torch's global generator.
    """

    def __init__(self, query_points: int | None = None, *, stratified: bool = True) -> None:
        if query_points is not None and query_points < 0:
            raise ValueError(f"query_points must be non-negative, got {query_points}")
        self.query_points = query_points or None
        self.stratified = stratified

    def query(self, n: int) -> torch.Tensor | None:
        """Grid indices for one call on a grid of ``n`` points (``None``: all of them)."""
        if self.query_points is None or self.query_points >= n:
            return None
        if self.stratified:
            stride = math.ceil(n / self.query_points)
            offset = int(torch.randint(stride, ()))
            return torch.arange(offset, n, stride)
        return torch.randperm(n)[: self.query_points]

    def __call__(self, model: nn.Module, beta: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
        query = self.query(kernel.shape[-1])
        if query is None:
            return relative_l2_loss(model(beta), kernel)
        return relative_l2_loss(model(beta, query), kernel[:, query])


def kernel_errors(model: nn.Module, dataset: KernelDataset, batch: int = 1000) -> np.ndarray:
    """Relative L2 error of ``model`` on every sample of ``dataset`` (float64 comparison)."""
    model.eval()
    errors = []
    with torch.no_grad():
        for first in range(0, len(dataset), batch):
            part = dataset.subset(slice(first, first + batch))
            beta, _ = part.tensors()
            prediction = model(beta).to(torch.float64)
            errors.append(relative_l2(prediction, torch.as_tensor(part.kernel)).numpy())
    return np.concatenate(errors)


def fit_kernel_operator(
    train: KernelDataset,
    test: KernelDataset | None = None,
    *,
    network: dict[str, Any] | None = None,
    epochs: int,
    batch_size: int,
    lr: float,
    query_points: int | None = None,
    stratified: bool = True,
    weight_decay: float = 0.0,
    schedule: Schedule = "cosine",
    lbfgs_rounds: int = 0,
    lbfgs_iterations: int = 25,
    seed: int = 0,
    eval_every: int = 0,
    progress: bool | None = None,
    threads: int | None = 1,
) -> tuple[KernelDeepONet, TrainingHistory]:
    """Build a kernel DeepONet, fit its normalization to ``train`` and train it.

    The network is a :class:`~nobackstep_tutorial.operators.KernelDeepONet`.

    Parameters
    ----------
    train : KernelDataset
        Training pairs.
    test : KernelDataset, optional
        Held-out pairs; their mean relative L2 error is recorded in the history.
    network : dict, optional
        Keyword arguments of the network (default ``BETA_TO_K_NETWORK``, with
        ``grid_points`` taken from the data).
    epochs, batch_size, lr, weight_decay, schedule, lbfgs_rounds, lbfgs_iterations, seed :
        Passed to :func:`train_network`.
    query_points : int, optional
        Grid points per Adam step (:class:`KernelLoss`); L-BFGS always uses the whole grid.
    stratified : bool
        Evenly spread query points with a random offset (else uniformly random points).
    eval_every : int
        Test-error period in epochs.
    progress : bool or None
        Progress bar, see :func:`train_network`.
    threads : int, optional
        Torch threads while training (default one, see :func:`train_network`).

    Returns
    -------
    model : KernelDeepONet
        The trained network, in evaluation mode.
    history : TrainingHistory
    """
    kwargs = {**BETA_TO_K_NETWORK, **(network or {}), "grid_points": int(train.x.size)}
    torch.manual_seed(seed)
    model = KernelDeepONet(**kwargs)
    model.fit_normalization(train.beta, train.kernel)
    beta, kernel = train.tensors()
    eval_fn = None
    if test is not None:
        beta_test, kernel_test = test.tensors(torch.float64)

        def eval_fn(m: nn.Module) -> float:
            return float(relative_l2(m(beta_test).double(), kernel_test).mean())

    history = train_network(
        model,
        KernelLoss(query_points, stratified=stratified),
        (beta, kernel),
        epochs=epochs,
        batch_size=batch_size,
        lr=lr,
        weight_decay=weight_decay,
        schedule=schedule,
        seed=seed,
        lbfgs_rounds=lbfgs_rounds,
        lbfgs_iterations=lbfgs_iterations,
        lbfgs_loss_fn=KernelLoss(None),
        eval_fn=eval_fn,
        eval_every=eval_every,
        progress=progress,
        description="beta -> k",
        threads=threads,
    )
    return model, history


def beta_to_k_data(seed: int | None = None, samples: int | None = None) -> KernelDataset:
    """The data set of :data:`BETA_TO_K_DATA` (optionally with another seed or size)."""
    config = BETA_TO_K_DATA
    return kernel_dataset(
        samples or config["samples"],
        n=config["n"],
        gamma_range=tuple(config["gamma_range"]),
        amplitude=config["amplitude"],
        seed=config["seed"] if seed is None else seed,
        method=config["label_method"],
    )


def train_beta_to_k(data_dir: Path | None = None, *, progress: bool | None = None) -> Path:
    """Train the shipped kernel operator and write ``beta_to_k.pt`` and ``beta_to_k.json``.

    The data (:data:`BETA_TO_K_DATA`), the network (:data:`BETA_TO_K_NETWORK`) and the
    recipe (:data:`BETA_TO_K_TRAINING`) are fixed, and so are the seeds, so the command
    reproduces the same operator on the same machine and software.

    Parameters
    ----------
    data_dir : Path, optional
        Output folder (default ``data/``).
    progress : bool or None
        Progress bar, see :func:`train_network`.

    Returns
    -------
    Path
        The metadata file written.
    """
    data = beta_to_k_data()
    train, test = data.split(BETA_TO_K_DATA["train"])
    labels = label_error(data.subset(slice(0, 200)))
    load_before = os.getloadavg()
    model, history = fit_kernel_operator(
        train,
        test,
        network=BETA_TO_K_NETWORK,
        progress=progress,
        eval_every=10,
        **BETA_TO_K_TRAINING,
    )
    load_after = os.getloadavg()
    train_errors, test_errors = kernel_errors(model, train), kernel_errors(model, test)
    metadata = {
        "train_seconds": round(history.seconds, 2),
        "parameters": count_parameters(model),
        "train_rel_l2": float(train_errors.mean()),
        "test_rel_l2": float(test_errors.mean()),
        "test_rel_l2_max": float(test_errors.max()),
        "config": {
            "data": BETA_TO_K_DATA,
            "network": BETA_TO_K_NETWORK,
            "training": BETA_TO_K_TRAINING,
        },
        "seed": BETA_TO_K_TRAINING["seed"],
        "torch_version": torch.__version__,
        "device": "cpu",
        "threads": BETA_TO_K_TRAINING["threads"],
        "threads_available": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "loadavg_before": [round(v, 2) for v in load_before],
        "loadavg_after": [round(v, 2) for v in load_after],
        "gamma_range": BETA_TO_K_DATA["gamma_range"],
        "amplitude": BETA_TO_K_DATA["amplitude"],
        "n": BETA_TO_K_DATA["n"],
        "sensors": BETA_TO_K_NETWORK["sensors"],
        "label_method": BETA_TO_K_DATA["label_method"],
        "label_rel_l2_max": float(labels.max()),
        "label_error_reference": "richardson on a 4x finer grid, first 200 samples",
        "history": _rounded(history.to_dict()),
    }
    return save_pretrained(
        "beta_to_k",
        model,
        kind="kernel",
        x=data.x,
        bound=float(BETA_TO_K_DATA["amplitude"]),
        metadata=metadata,
        data_dir=data_dir,
    )


def _rounded(record: dict[str, Any]) -> dict[str, Any]:
    """Floats of a history to four significant digits (keeps the metadata file small)."""
    out: dict[str, Any] = {}
    for key, value in record.items():
        if isinstance(value, list):
            out[key] = [float(f"{v:.4g}") if isinstance(v, float) else v for v in value]
        elif isinstance(value, float):
            out[key] = float(f"{value:.4g}")
        else:
            out[key] = value
    return out
