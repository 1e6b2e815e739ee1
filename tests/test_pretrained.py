"""Saving, loading and calling learned operators, with a tiny registered network."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch
from helpers import save_small

from nobackstep_tutorial.pretrained import (
    LearnedOperator,
    OutOfDistributionWarning,
    load_pretrained,
    register_architecture,
    save_pretrained,
)


@register_architecture("test-linear")
class LinearKernel(torch.nn.Module):
    def __init__(self, *, n: int) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(n, n, dtype=torch.float64)

    def forward(self, beta: torch.Tensor) -> torch.Tensor:
        return self.layer(beta)


@register_architecture("test-feedback")
class LinearFeedback(torch.nn.Module):
    def __init__(self, *, n: int) -> None:
        super().__init__()
        self.weights = torch.nn.Parameter(torch.ones(n, dtype=torch.float64))

    def forward(self, beta: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return (beta * u) @ self.weights


@pytest.fixture
def saved(tmp_path):
    torch.manual_seed(0)
    network = LinearKernel(n=11)
    save_small(tmp_path, "op", network, "kernel", 11)
    return tmp_path, network


def test_round_trip_gives_identical_outputs(saved) -> None:
    folder, network = saved
    operator = load_pretrained("op", folder)
    beta = np.random.default_rng(0).uniform(-6, 6, (4, 11))
    with torch.no_grad():
        expected = network(torch.as_tensor(beta)).numpy()
    assert np.array_equal(operator(beta), expected)
    assert operator(beta[0]).shape == (11,)
    assert operator.bound == 6.0 and operator.x.size == 11
    assert operator.metadata["seed"] == 0


def test_corrupted_weights_are_refused(saved) -> None:
    folder, _ = saved
    weights = folder / "op.pt"
    weights.write_bytes(weights.read_bytes()[:-8] + b"garbage!")
    with pytest.raises(ValueError, match="checksum"):
        load_pretrained("op", folder)


def test_mismatched_architecture_is_refused(saved) -> None:
    folder, _ = saved
    meta = json.loads((folder / "op.json").read_text())
    meta["architecture_kwargs"] = {"n": 12}
    (folder / "op.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="do not fit"):
        load_pretrained("op", folder)


def test_missing_operator_names_the_train_command(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"nobackstep_tutorial\.train"):
        load_pretrained("beta_to_k", tmp_path)


def test_out_of_distribution_warns_and_bad_shapes_raise(saved) -> None:
    operator = load_pretrained("op", saved[0])
    with pytest.warns(OutOfDistributionWarning, match="training bound"):
        operator(np.full(11, 7.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        operator(np.full(11, 6.0))
    with pytest.raises(ValueError, match="shape"):
        operator(np.zeros(12))
    with pytest.raises(ValueError, match="non-finite"):
        operator(np.full(11, np.nan))


def test_feedback_operator_returns_scalars() -> None:
    operator = LearnedOperator(
        name="fb",
        kind="feedback",
        network=LinearFeedback(n=5),
        x=np.linspace(0, 1, 5),
        bound=6.0,
        metadata={"state_bound": 1.0},
    )
    assert operator(np.ones(5), np.ones(5)) == pytest.approx(5.0)
    assert operator(np.ones((3, 5)), np.ones((3, 5))).shape == (3,)
    with pytest.warns(OutOfDistributionWarning, match="u is"):
        operator(np.ones(5), np.full(5, 2.0))
    with pytest.raises(ValueError, match="two inputs"):
        operator(np.ones(5))


def test_metadata_must_be_complete(tmp_path) -> None:
    with pytest.raises(ValueError, match="lacks"):
        save_pretrained(
            "op",
            LinearKernel(n=3),
            kind="kernel",
            x=np.linspace(0, 1, 3),
            bound=1.0,
            metadata={},
            data_dir=tmp_path,
        )
