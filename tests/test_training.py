"""Training loop, loss and data sets of the learned kernel operator, and the shipped weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from nobackstep_tutorial import chebyshev_beta, load_pretrained, solve_kernel
from nobackstep_tutorial.datasets import kernel_dataset, label_error
from nobackstep_tutorial.pretrained import REQUIRED_METADATA, default_data_dir
from nobackstep_tutorial.train import TRAINERS
from nobackstep_tutorial.training import (
    BETA_TO_K_DATA,
    KernelLoss,
    TrainingHistory,
    fit_kernel_operator,
    kernel_errors,
    relative_l2,
    relative_l2_loss,
    train_network,
)

TINY_NETWORK = {
    "sensors": 11,
    "branch_hidden": [32],
    "trunk_hidden": [32],
    "trunk_features": 4,
    "latent": 16,
    "input_components": 6,
}


def test_relative_l2_closed_form() -> None:
    target = torch.tensor([[3.0, 4.0], [1.0, 0.0]])
    prediction = torch.tensor([[3.0, 4.5], [0.0, 0.0]])
    assert torch.allclose(relative_l2(prediction, target), torch.tensor([0.1, 1.0]))
    assert float(relative_l2_loss(prediction, target)) == pytest.approx(0.55)
    with pytest.raises(ValueError, match="shapes differ"):
        relative_l2(prediction, target[:, :1])


@settings(max_examples=30, deadline=None)
@given(st.floats(1e-3, 1e3), st.integers(0, 2**16))
def test_relative_l2_is_scale_invariant(scale: float, seed: int) -> None:
    generator = torch.Generator().manual_seed(seed)
    target = torch.randn(3, 17, generator=generator, dtype=torch.float64) + 2.0
    prediction = target + 0.1 * torch.randn(3, 17, generator=generator, dtype=torch.float64)
    assert torch.allclose(
        relative_l2(scale * prediction, scale * target), relative_l2(prediction, target)
    )


def test_kernel_dataset_is_reproducible_and_accurate() -> None:
    first = kernel_dataset(20, n=101, seed=5)
    second = kernel_dataset(20, n=101, seed=5)
    assert np.array_equal(first.kernel, second.kernel)
    assert np.all((first.gamma >= 2) & (first.gamma <= 10))
    assert np.allclose(first.beta, chebyshev_beta(first.x, first.gamma))
    assert np.allclose(first.kernel, solve_kernel(first.beta, first.x, "richardson"))
    assert not np.array_equal(first.gamma, kernel_dataset(20, n=101, seed=6).gamma)
    train, test = first.split(15)
    assert len(train) == 15 and len(test) == 5
    # fourth-order labels: far more accurate than any network error quoted in the book
    assert label_error(first).max() < 1e-4


def test_kernel_dataset_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="samples"):
        kernel_dataset(0)
    with pytest.raises(ValueError, match="gamma_range"):
        kernel_dataset(5, gamma_range=(3.0, 2.0))
    with pytest.raises(ValueError, match="n_train"):
        kernel_dataset(5, n=11).split(5)


def test_train_network_reduces_the_loss_and_is_seeded() -> None:
    def run() -> tuple[list[float], torch.Tensor]:
        torch.manual_seed(0)
        model = torch.nn.Sequential(torch.nn.Linear(3, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1))
        inputs = torch.linspace(-1, 1, 96).reshape(32, 3)
        targets = torch.sin(inputs.sum(1, keepdim=True))

        def loss_fn(m, x, y):
            return torch.mean((m(x) - y) ** 2)

        history = train_network(
            model,
            loss_fn,
            (inputs, targets),
            epochs=60,
            batch_size=8,
            lr=1e-2,
            schedule="onecycle",
            lbfgs_rounds=2,
            lbfgs_iterations=10,
            progress=False,
        )
        assert len(history.epoch_loss) == 60 and len(history.lbfgs_loss) == 2
        return history.epoch_loss + history.lbfgs_loss, model[0].weight.detach().clone()

    losses, weights = run()
    assert losses[-1] < 0.05 * losses[0]
    again, weights_again = run()
    assert again == losses and torch.equal(weights, weights_again)


@pytest.mark.parametrize("schedule", ["constant", "cosine", "onecycle", "step"])
def test_schedules_end_where_they_should(schedule: str) -> None:
    model = torch.nn.Linear(1, 1)
    data = (torch.zeros(4, 1), torch.zeros(4, 1))
    history = train_network(
        model,
        lambda m, x, y: torch.mean((m(x) - y) ** 2),
        data,
        epochs=4,
        batch_size=2,
        lr=0.1,
        schedule=schedule,
        step_epochs=2,
        step_factor=0.5,
        progress=False,
    )
    final = {"constant": 0.1, "cosine": 1e-4, "onecycle": 1e-4, "step": 0.025}[schedule]
    assert history.learning_rate[-1] == pytest.approx(final, rel=0.05)


def test_train_network_rejects_bad_arguments() -> None:
    model = torch.nn.Linear(1, 1)
    data = (torch.zeros(4, 1), torch.zeros(3, 1))
    with pytest.raises(ValueError, match="first dimension"):
        train_network(model, lambda m, x, y: x.sum(), data, epochs=1, batch_size=2)
    with pytest.raises(ValueError, match="schedule"):
        train_network(
            model, lambda m, x, y: x.sum(), data[:1], epochs=1, batch_size=2, schedule="exp"
        )


def test_kernel_loss_on_a_subset_of_points() -> None:
    class Exact(torch.nn.Module):
        def forward(self, beta, query=None):
            return beta if query is None else beta[:, query]

    beta = torch.randn(4, 30)
    assert float(KernelLoss(7)(Exact(), beta, beta)) == 0.0
    assert float(KernelLoss(None)(Exact(), beta, 2 * beta)) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        KernelLoss(-1)


def test_fit_kernel_operator_learns_a_tiny_problem() -> None:
    train, test = kernel_dataset(60, n=41, gamma_range=(2.0, 4.0), seed=1).split(50)
    model, history = fit_kernel_operator(
        train,
        test,
        network=TINY_NETWORK,
        epochs=30,
        batch_size=10,
        lr=3e-3,
        query_points=16,
        lbfgs_rounds=1,
        lbfgs_iterations=10,
        eval_every=10,
        progress=False,
    )
    assert history.epoch_loss[-1] < 0.5 * history.epoch_loss[0]
    errors = kernel_errors(model, test)
    assert errors.shape == (10,)
    assert history.eval_loss[-1] == pytest.approx(errors.mean(), rel=1e-3)
    assert history.eval_epochs == [10, 20, 31]
    assert np.all(np.diff(history.eval_seconds) > 0)
    assert history.eval_seconds[-1] == pytest.approx(history.seconds)


def test_seconds_to_reach_reads_the_first_crossing() -> None:
    history = TrainingHistory(
        eval_epochs=[5, 10, 15], eval_loss=[0.3, 0.08, 0.1], eval_seconds=[1.0, 2.0, 3.0]
    )
    assert history.seconds_to_reach(0.1) == 2.0
    assert history.seconds_to_reach(0.3) == 1.0
    assert history.seconds_to_reach(0.01) is None


def test_beta_to_k_is_a_registered_trainer() -> None:
    assert TRAINERS["beta_to_k"] == "training:train_beta_to_k"


@pytest.mark.skipif(
    not (default_data_dir() / "beta_to_k.pt").exists(), reason="weights not generated yet"
)
def test_shipped_beta_to_k_operator() -> None:
    operator = load_pretrained("beta_to_k")
    assert all(key in operator.metadata for key in REQUIRED_METADATA)
    assert operator.kind == "kernel" and operator.bound == BETA_TO_K_DATA["amplitude"]
    assert operator.metadata["test_rel_l2"] <= 5e-3
    assert operator.metadata["device"] == "cpu"
    assert (default_data_dir() / "beta_to_k.pt").stat().st_size < 4e6
    # on data it has never seen: a new seed of the same distribution
    fresh = kernel_dataset(50, n=operator.x.size, seed=12345)
    errors = np.linalg.norm(operator(fresh.beta) - fresh.kernel, axis=1) / np.linalg.norm(
        fresh.kernel, axis=1
    )
    assert errors.mean() <= 5e-3
