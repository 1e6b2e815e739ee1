"""The one training loop of the package: seeded minibatch Adam, an L-BFGS finish, a history.

Every learner trains through :func:`train_network`: the kernel operator of Chapter 3
(:func:`~nobackstep_tutorial.learning.beta_to_k.fit_kernel_operator`), the feedback-law
learners of Chapter 5 (:func:`~nobackstep_tutorial.learning.feedback_law.fit_feedback_law`)
and the MLP branches of the PIDE operators of Chapter 6
(:func:`~nobackstep_tutorial.learning.f_to_k.train_design`). A learner supplies its network,
a loss ``loss_fn(model, *batch)`` and its training tensors; the loop does the rest:

* minibatches, reshuffled every epoch (or drawn with replacement), from a seeded generator,
  with torch's global generator seeded too, so a run repeats bit for bit on the same machine;
* AdamW with a learning-rate schedule (constant, cosine with an optional warm-up, one-cycle,
  or the paper's step decay), then optionally rounds of full-batch L-BFGS;
* a time budget ``max_seconds``, early stopping on a validation error (``validation_fn``,
  ``patience``), a :class:`TrainingHistory` of losses, evaluations and timings;
* a progress bar (``tqdm.auto``: a widget in Jupyter, text on a terminal, nothing under
  pytest or when the output is not a terminal), see :func:`show_progress`.
"""

from __future__ import annotations

import copy
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import torch
from torch import nn
from tqdm.auto import tqdm

Schedule = Literal["constant", "cosine", "onecycle", "step"]
SCHEDULES: tuple[str, ...] = ("constant", "cosine", "onecycle", "step")
Sampling = Literal["shuffle", "replacement"]
SAMPLINGS: tuple[str, ...] = ("shuffle", "replacement")
# A progress bar appears only for a loop still running after this many seconds.
PROGRESS_DELAY = 2.0


def show_progress(progress: bool | None = None) -> bool:
    """Whether to draw a progress bar: ``progress`` itself, or the automatic choice for ``None``.

    Automatically, a bar is drawn in a Jupyter kernel and on a terminal, and never under
    pytest (a chapter under nbval included) or when the output goes to a file.
    """
    if progress is not None:
        return bool(progress)
    if "PYTEST_CURRENT_TEST" in os.environ or "PYTEST_VERSION" in os.environ:
        return False
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    if shell is not None and type(shell).__name__ == "ZMQInteractiveShell":
        return True
    return sys.stderr is not None and sys.stderr.isatty()


def progress_bar(total: int, description: str, progress: bool | None = None) -> tqdm:
    """A ``tqdm.auto`` bar of ``total`` steps, shown as :func:`show_progress` decides.

    A loop that ends within ``PROGRESS_DELAY`` seconds draws nothing.
    """
    return tqdm(
        total=total,
        desc=description,
        disable=not show_progress(progress),
        mininterval=1.0,
        delay=PROGRESS_DELAY,
    )


@dataclass
class TrainingHistory:
    """What happened during :func:`train_network`.

    Attributes
    ----------
    epoch_loss : list of float
        Mean minibatch loss of each Adam epoch.
    learning_rate : list of float
        Learning rate after the last step of each epoch (the rate a next step would use).
    eval_epochs, eval_loss : list
        Epochs (counted from 1; L-BFGS rounds continue the count) and values of ``eval_fn``.
    eval_seconds : list of float
        Training time (evaluations excluded) when each evaluation was made.
    validation_loss : list of float
        Values of ``validation_fn`` at the same epochs (empty without one).
    lbfgs_loss : list of float
        Full-batch loss after each round of L-BFGS iterations.
    adam_seconds, lbfgs_seconds : float
        Wall-clock time of each phase (evaluations excluded).
    stopped : str
        ``"completed"``, ``"time budget"`` (``max_seconds`` reached) or ``"early stopping"``
        (the validation error stopped improving).
    best_epoch : int or None
        With early stopping, the epoch whose weights were kept (the best validation error).
    loadavg : list of float
        The one-minute load average before and after training (the CPU may be shared).
    """

    epoch_loss: list[float] = field(default_factory=list)
    learning_rate: list[float] = field(default_factory=list)
    eval_epochs: list[int] = field(default_factory=list)
    eval_loss: list[float] = field(default_factory=list)
    eval_seconds: list[float] = field(default_factory=list)
    validation_loss: list[float] = field(default_factory=list)
    lbfgs_loss: list[float] = field(default_factory=list)
    adam_seconds: float = 0.0
    lbfgs_seconds: float = 0.0
    stopped: str = "completed"
    best_epoch: int | None = None
    loadavg: list[float] = field(default_factory=list)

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

    def to_dict(self, digits: int | None = None) -> dict[str, Any]:
        """A JSON-serializable copy; with ``digits``, floats rounded to that many significant
        digits (keeps a metadata file small)."""
        record = {**asdict(self), "seconds": self.seconds}
        if digits is None:
            return record

        def rounded(value: Any) -> Any:
            return float(f"{value:.{digits}g}") if isinstance(value, float) else value

        return {
            key: [rounded(v) for v in value] if isinstance(value, list) else rounded(value)
            for key, value in record.items()
        }


def _schedule(
    optimizer: torch.optim.Optimizer,
    schedule: str,
    total_steps: int,
    steps_per_epoch: int,
    *,
    final_fraction: float,
    warmup_steps: int,
    warmup_fraction: float,
    step_epochs: int,
    step_factor: float,
) -> torch.optim.lr_scheduler.LRScheduler:
    if schedule == "constant":
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: 1.0)
    if schedule == "cosine":

        def cosine(step: int) -> float:
            if step < warmup_steps:
                return (step + 1) / warmup_steps
            progress = min((step - warmup_steps) / max(total_steps - warmup_steps, 1), 1.0)
            return final_fraction + (1 - final_fraction) * 0.5 * (1 + math.cos(math.pi * progress))

        return torch.optim.lr_scheduler.LambdaLR(optimizer, cosine)
    if schedule == "onecycle":
        return torch.optim.lr_scheduler.OneCycleLR(
            optimizer,
            max_lr=[group["lr"] for group in optimizer.param_groups],
            total_steps=total_steps,
            pct_start=warmup_fraction,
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
    epochs: int = 0,
    batch_size: int,
    steps: int | None = None,
    sampling: Sampling = "shuffle",
    lr: float = 1e-3,
    weight_decay: float = 0.0,
    schedule: Schedule = "cosine",
    final_lr_fraction: float = 1e-3,
    warmup_steps: int = 0,
    warmup_fraction: float = 0.3,
    step_epochs: int = 50,
    step_factor: float = 0.5,
    seed: int = 0,
    lbfgs_rounds: int = 0,
    lbfgs_iterations: int = 20,
    lbfgs_tolerance: tuple[float, float] = (0.0, 0.0),
    lbfgs_loss_fn: Callable[..., torch.Tensor] | None = None,
    eval_fn: Callable[[nn.Module], float] | None = None,
    eval_every: int = 0,
    validation_fn: Callable[[nn.Module], float] | None = None,
    patience: int | None = None,
    max_seconds: float | None = None,
    progress: bool | None = None,
    description: str = "training",
    threads: int | None = None,
) -> TrainingHistory:
    """Train ``model`` by minibatch Adam, optionally finished by full-batch L-BFGS.

    Parameters
    ----------
    model : nn.Module
        Trained in place; only its parameters with ``requires_grad`` are optimized.
    loss_fn : callable
        ``loss_fn(model, *batch) -> scalar Tensor``, where ``batch`` holds the rows of each
        tensor of ``data`` selected for one step. It may draw random numbers from torch's
        global generator (seeded here).
    data : sequence of Tensor
        Training tensors with the same first dimension (e.g. inputs and labels).
    epochs : int
        Number of passes over the data with Adam (``0`` skips Adam).
    batch_size : int
        Minibatch size.
    steps : int, optional
        Number of Adam steps in all, in place of ``epochs`` (the last epoch may be partial).
    sampling : {"shuffle", "replacement"}
        ``"shuffle"``: the data are reshuffled every epoch and split into batches (the last,
        short batch is kept). ``"replacement"``: every batch is drawn uniformly with
        replacement; an epoch is then ``ceil(samples / batch_size)`` steps.
    lr, weight_decay : float
        Adam's (peak) learning rate and its decoupled weight decay (AdamW).
    schedule : {"constant", "cosine", "onecycle", "step"}
        Learning-rate schedule, updated every step: cosine decay to ``final_lr_fraction * lr``
        (after a linear warm-up of ``warmup_steps``); one-cycle warm-up over the fraction
        ``warmup_fraction`` of the steps and decay to the same final rate; or multiplication
        by ``step_factor`` every ``step_epochs`` epochs (the paper's StepLR).
    final_lr_fraction : float
        End of the cosine and one-cycle schedules, relative to ``lr``.
    warmup_steps, warmup_fraction :
        The cosine schedule's warm-up steps and the one-cycle schedule's warm-up fraction.
    step_epochs, step_factor :
        The step schedule's period and factor.
    seed : int
        Seeds torch's global generator and the batch sampler.
    lbfgs_rounds, lbfgs_iterations : int
        Full-batch L-BFGS after Adam: ``lbfgs_rounds`` rounds of ``lbfgs_iterations``
        iterations (strong Wolfe line search); the loss is recorded after each round.
    lbfgs_tolerance : (float, float)
        L-BFGS's ``tolerance_grad`` and ``tolerance_change`` (zero: never stop early).
    lbfgs_loss_fn : callable, optional
        Loss for L-BFGS, called as ``lbfgs_loss_fn(model, *data)`` on the whole data set; it
        must be deterministic. Default ``loss_fn``.
    eval_fn : callable, optional
        ``eval_fn(model) -> float``, e.g. a test error; called without gradients in eval mode
        every ``eval_every`` epochs, after every L-BFGS round and at the end.
    eval_every : int
        Evaluation period in epochs (``0``: only at the end).
    validation_fn : callable, optional
        ``validation_fn(model) -> float``, an error on held-out *validation* data (not the
        test set), evaluated with ``eval_fn``; recorded in the history.
    patience : int, optional
        Early stopping: stop when the validation error has not improved for ``patience``
        evaluations in a row. The weights of the best evaluation are returned (its epoch is
        ``history.best_epoch``), whether training stopped early or not. Needs
        ``validation_fn`` and ``eval_every``.
    max_seconds : float, optional
        Time budget (training time, evaluations excluded): stop, after the current step or
        L-BFGS round, once it is spent.
    progress : bool or None
        Progress bar; ``None`` decides automatically (:func:`show_progress`).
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
        For empty or mismatched data, non-positive sizes, an unknown schedule or sampling,
        or early stopping without a validation error to watch.
    """
    if not data or any(t.shape[0] != data[0].shape[0] for t in data):
        raise ValueError("data must be tensors with the same, non-zero first dimension")
    samples = int(data[0].shape[0])
    if samples == 0 or batch_size < 1 or epochs < 0 or lbfgs_rounds < 0:
        raise ValueError(
            f"need samples > 0, batch_size >= 1, epochs >= 0 and lbfgs_rounds >= 0, got "
            f"{samples}, {batch_size}, {epochs}, {lbfgs_rounds}"
        )
    if steps is not None and steps < 0:
        raise ValueError(f"steps must be non-negative, got {steps}")
    if schedule not in SCHEDULES:
        raise ValueError(f"unknown schedule {schedule!r}; choose one of {', '.join(SCHEDULES)}")
    if sampling not in SAMPLINGS:
        raise ValueError(f"unknown sampling {sampling!r}; choose one of {', '.join(SAMPLINGS)}")
    if patience is not None and (patience < 1 or validation_fn is None or eval_every < 1):
        raise ValueError("early stopping needs patience >= 1, a validation_fn and eval_every >= 1")
    if max_seconds is not None and not max_seconds > 0:
        raise ValueError(f"max_seconds must be positive, got {max_seconds}")
    parameters = [p for p in model.parameters() if p.requires_grad]
    if not parameters:
        raise ValueError("the model has no trainable parameters")
    previous_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    steps_per_epoch = math.ceil(samples / batch_size)
    loop = _Loop(
        model=model,
        parameters=parameters,
        loss_fn=loss_fn,
        data=data,
        batch_size=batch_size,
        steps_per_epoch=steps_per_epoch,
        total_steps=epochs * steps_per_epoch if steps is None else steps,
        sampling=sampling,
        eval_fn=eval_fn,
        eval_every=eval_every,
        validation_fn=validation_fn,
        patience=patience,
        max_seconds=max_seconds,
    )
    try:
        return loop.run(
            seed=seed,
            optimizer_options={"lr": lr, "weight_decay": weight_decay},
            schedule_options={
                "schedule": schedule,
                "final_fraction": final_lr_fraction,
                "warmup_steps": warmup_steps,
                "warmup_fraction": warmup_fraction,
                "step_epochs": step_epochs,
                "step_factor": step_factor,
            },
            lbfgs_options={
                "rounds": lbfgs_rounds,
                "iterations": lbfgs_iterations,
                "tolerance": lbfgs_tolerance,
                "loss_fn": lbfgs_loss_fn or loss_fn,
            },
            progress=progress,
            description=description,
        )
    finally:
        torch.set_num_threads(previous_threads)


def train_cosine_lbfgs(
    model: nn.Module,
    loss_fn: Callable[..., torch.Tensor],
    data: Sequence[torch.Tensor],
    *,
    steps: int,
    batch_size: int,
    lr: float,
    final_lr_fraction: float,
    seed: int,
    lbfgs_steps: int,
    description: str,
    progress: bool | None = None,
    max_seconds: float | None = None,
    threads: int | None = None,
) -> TrainingHistory:
    """The recipe of the POD networks of the 2-D kernels (f_to_k, f_to_k_paper, lambda_to_k).

    :func:`train_network` with ``steps`` Adam steps on batches drawn with replacement, the
    rate warming up over the first twentieth of the steps and then decaying by a cosine to
    ``final_lr_fraction`` of ``lr``, and one round of ``lbfgs_steps`` full-batch L-BFGS
    iterations (none when ``lbfgs_steps`` is 0) with tolerances ``(1e-14, 1e-16)``: their
    losses are small and smooth, so L-BFGS stops on its iteration count rather than early.
    The other arguments are :func:`train_network`'s.
    """
    return train_network(
        model,
        loss_fn,
        data,
        steps=steps,
        batch_size=batch_size,
        sampling="replacement",
        lr=lr,
        schedule="cosine",
        warmup_steps=max(1, steps // 20),
        final_lr_fraction=final_lr_fraction,
        seed=seed,
        lbfgs_rounds=1 if lbfgs_steps else 0,
        lbfgs_iterations=lbfgs_steps,
        lbfgs_tolerance=(1e-14, 1e-16),
        max_seconds=max_seconds,
        progress=progress,
        description=description,
        threads=threads,
    )


@dataclass
class _Loop:
    """The state of one run of :func:`train_network` (arguments already checked)."""

    model: nn.Module
    parameters: list[nn.Parameter]
    loss_fn: Callable[..., torch.Tensor]
    data: Sequence[torch.Tensor]
    batch_size: int
    steps_per_epoch: int
    total_steps: int
    sampling: str
    eval_fn: Callable[[nn.Module], float] | None
    eval_every: int
    validation_fn: Callable[[nn.Module], float] | None
    patience: int | None
    max_seconds: float | None
    history: TrainingHistory = field(default_factory=TrainingHistory)
    best: tuple[float, int, dict[str, torch.Tensor]] | None = None
    since_best: int = 0

    def over_budget(self, running: float = 0.0) -> bool:
        """Whether the time budget is spent (``running``: seconds of the unfinished phase)."""
        return self.max_seconds is not None and self.history.seconds + running >= self.max_seconds

    def evaluate(self, epoch: int) -> None:
        """Record ``eval_fn`` and ``validation_fn``; update the early-stopping state."""
        if self.eval_fn is None and self.validation_fn is None:
            return
        history = self.history
        self.model.eval()
        with torch.no_grad():
            if self.eval_fn is not None:
                history.eval_loss.append(float(self.eval_fn(self.model)))
            if self.validation_fn is not None:
                history.validation_loss.append(float(self.validation_fn(self.model)))
        history.eval_epochs.append(epoch)
        history.eval_seconds.append(history.seconds)
        self.model.train()
        if self.patience is None or self.validation_fn is None:
            return
        value = history.validation_loss[-1]
        if self.best is None or value < self.best[0]:
            state = copy.deepcopy(self.model.state_dict())
            self.best, self.since_best = (value, epoch, state), 0
        else:
            self.since_best += 1
            if self.since_best >= self.patience:
                history.stopped = "early stopping"

    def run(
        self,
        *,
        seed: int,
        optimizer_options: dict[str, float],
        schedule_options: dict[str, Any],
        lbfgs_options: dict[str, Any],
        progress: bool | None,
        description: str,
    ) -> TrainingHistory:
        torch.manual_seed(seed)
        sampler = torch.Generator().manual_seed(seed)
        history = self.history
        history.loadavg.append(os.getloadavg()[0])
        epochs = math.ceil(self.total_steps / self.steps_per_epoch)
        self.model.train()
        bar = progress_bar(epochs + lbfgs_options["rounds"], description, progress)
        epoch = 0
        if self.total_steps:
            optimizer = torch.optim.AdamW(self.parameters, **optimizer_options)
            scheduler = _schedule(
                optimizer,
                total_steps=self.total_steps,
                steps_per_epoch=self.steps_per_epoch,
                **schedule_options,
            )
            while epoch < epochs and history.stopped == "completed":
                epoch += 1
                self._adam_epoch(epoch, optimizer, scheduler, sampler)
                if self.over_budget():
                    history.stopped = "time budget"
                elif self.eval_every and epoch % self.eval_every == 0 and epoch < epochs:
                    self.evaluate(epoch)
                bar.update()
                bar.set_postfix(loss=f"{history.epoch_loss[-1]:.2e}", refresh=False)
        if lbfgs_options["rounds"] and history.stopped == "completed":
            epoch = self._lbfgs(epoch, bar, **lbfgs_options)
        bar.close()
        if not (history.eval_epochs and history.eval_epochs[-1] == epoch):
            self.evaluate(epoch)
        if self.best is not None:  # early stopping: keep the best validated weights
            self.model.load_state_dict(self.best[2])
            history.best_epoch = self.best[1]
        history.loadavg.append(os.getloadavg()[0])
        self.model.eval()
        return history

    def _adam_epoch(self, epoch: int, optimizer, scheduler, sampler: torch.Generator) -> None:
        """One epoch (or what is left of the step budget) of Adam steps."""
        history, size = self.history, self.batch_size
        start = time.perf_counter()
        done = (epoch - 1) * self.steps_per_epoch
        count = min(self.steps_per_epoch, self.total_steps - done)
        samples = int(self.data[0].shape[0])
        order = torch.randperm(samples, generator=sampler) if self.sampling == "shuffle" else None
        total, seen = 0.0, 0
        for step in range(count):
            if order is not None:
                rows = order[step * size : (step + 1) * size]
            else:
                rows = torch.randint(0, samples, (size,), generator=sampler)
            loss = self.loss_fn(self.model, *(t[rows] for t in self.data))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            total += float(loss.detach()) * rows.numel()
            seen += rows.numel()
            if self.over_budget(time.perf_counter() - start):
                break
        history.epoch_loss.append(total / seen)
        history.learning_rate.append(optimizer.param_groups[0]["lr"])
        history.adam_seconds += time.perf_counter() - start

    def _lbfgs(
        self,
        epoch: int,
        bar: tqdm,
        *,
        rounds: int,
        iterations: int,
        tolerance: tuple[float, float],
        loss_fn: Callable[..., torch.Tensor],
    ) -> int:
        """Rounds of full-batch L-BFGS; returns the epoch count reached."""
        history = self.history
        optimizer = torch.optim.LBFGS(
            self.parameters,
            lr=1.0,
            max_iter=iterations,
            history_size=50,
            tolerance_grad=tolerance[0],
            tolerance_change=tolerance[1],
            line_search_fn="strong_wolfe",
        )

        def closure() -> torch.Tensor:
            optimizer.zero_grad(set_to_none=True)
            loss = loss_fn(self.model, *self.data)
            loss.backward()
            return loss

        for round_ in range(1, rounds + 1):
            start = time.perf_counter()
            optimizer.step(closure)
            with torch.no_grad():
                history.lbfgs_loss.append(float(loss_fn(self.model, *self.data)))
            history.lbfgs_seconds += time.perf_counter() - start
            epoch += 1
            bar.update()
            bar.set_postfix(loss=f"{history.lbfgs_loss[-1]:.2e}", refresh=False)
            if self.over_budget():
                history.stopped = "time budget"
            if round_ == rounds or history.stopped != "completed":
                break
            self.evaluate(epoch)
            if history.stopped != "completed":
                break
        return epoch
