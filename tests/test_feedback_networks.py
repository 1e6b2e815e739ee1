"""The two learners of the feedback law: structure, exactness in u, training and storage."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch
from helpers import save_small

from nobackstep_tutorial import OutOfDistributionWarning, load_pretrained
from nobackstep_tutorial.feedback import quadrature_weights
from nobackstep_tutorial.feedback_data import make_dataset
from nobackstep_tutorial.feedback_networks import (
    KernelMLP,
    KernelQuadratureFeedback,
    PaperFeedbackNet,
    TrainingConfig,
    count_parameters,
    fit,
    interpolation_matrix,
    predict,
)
from nobackstep_tutorial.train import TRAINERS


def test_paper_network_has_the_published_parameter_count() -> None:
    assert count_parameters(PaperFeedbackNet(n=100)) == 415_507
    out = PaperFeedbackNet(n=11)(torch.zeros(3, 11), torch.zeros(3, 11))
    assert out.shape == (3,)


def test_kernel_quadrature_is_exactly_linear_in_u_and_zero_at_zero() -> None:
    torch.manual_seed(0)
    network = KernelQuadratureFeedback(n=21).double()
    beta = torch.randn(4, 21, dtype=torch.float64)
    u1, u2 = torch.randn(4, 21, dtype=torch.float64), torch.randn(4, 21, dtype=torch.float64)
    with torch.no_grad():
        combined = network(beta, 2.0 * u1 - 3.0 * u2)
        separate = 2.0 * network(beta, u1) - 3.0 * network(beta, u2)
        assert torch.allclose(combined, separate, rtol=1e-12, atol=1e-12)
        assert torch.all(network(beta, torch.zeros_like(u1)) == 0)
        # the trapezoid rule applied to the network's own kernel
        kernel = network.kernel(beta)
        weights = torch.as_tensor(quadrature_weights(np.linspace(0, 1, 21)))
        assert torch.allclose(network(beta, u1), (kernel.flip(-1) * u1) @ weights)


def test_interpolation_matrices_subsample_and_are_exact_for_cubics() -> None:
    assert np.array_equal(
        interpolation_matrix(1001, 101) @ np.arange(1001.0), np.arange(0, 1001.0, 10)
    )
    fine, coarse = np.linspace(0, 1, 1001), np.linspace(0, 1, 101)
    cubic = coarse**3 - 2 * coarse
    assert np.allclose(interpolation_matrix(101, 1001) @ cubic, fine**3 - 2 * fine, atol=1e-12)


def test_kernel_quadrature_wraps_a_kernel_net_on_another_grid() -> None:
    torch.manual_seed(0)
    network = KernelQuadratureFeedback(
        n=11, kernel_architecture="kernel-mlp", kernel_kwargs={"n": 21}, kernel_points=21
    )
    inner = network.kernel_net
    assert isinstance(inner, KernelMLP)
    beta = torch.randn(2, 11)
    with torch.no_grad():
        fine_beta = beta @ torch.as_tensor(interpolation_matrix(11, 21), dtype=torch.float32).T
        assert torch.allclose(network.kernel(beta), inner(fine_beta)[:, ::2], atol=1e-6)
    with pytest.raises(ValueError, match="unknown kernel architecture"):
        KernelQuadratureFeedback(n=11, kernel_architecture="nope")


@pytest.mark.parametrize("network_class", [PaperFeedbackNet, KernelQuadratureFeedback])
def test_fit_is_reproducible_and_lowers_the_loss(network_class) -> None:
    x = np.linspace(0, 1, 21)
    data = make_dataset("smooth", x, 4, np.random.default_rng(0), states_per_plant=50)
    runs = []
    for _ in range(2):
        torch.manual_seed(0)
        network = network_class(n=21)
        history = fit(network, data, TrainingConfig(epochs=3, batch_size=20, learning_rate=1e-3))
        runs.append((network, history))
    (a, history), (b, _) = runs
    for p, q in zip(a.state_dict().values(), b.state_dict().values(), strict=True):
        assert torch.equal(p, q)
    assert history["loss"][-1] < history["loss"][0]
    assert predict(a, *data.pairs()).shape == (len(data),)


def test_fit_rejects_unknown_options() -> None:
    x = np.linspace(0, 1, 11)
    data = make_dataset("smooth", x, 2, np.random.default_rng(0), states_per_plant=10)
    with pytest.raises(ValueError, match="normalize"):
        fit(KernelQuadratureFeedback(n=11), data, TrainingConfig(epochs=1, normalize="max"))
    with pytest.raises(ValueError, match="supervision"):
        fit(KernelQuadratureFeedback(n=11), data, TrainingConfig(epochs=1, supervision="u"))
    with pytest.raises(ValueError, match="kernel"):
        fit(PaperFeedbackNet(n=11), data, TrainingConfig(epochs=1, supervision="kernel"))


def test_kernel_supervision_fits_the_kernels() -> None:
    x = np.linspace(0, 1, 21)
    data = make_dataset("smooth", x, 8, np.random.default_rng(0), states_per_plant=50)
    torch.manual_seed(0)
    network = KernelQuadratureFeedback(n=21)
    history = fit(network, data, TrainingConfig(epochs=5, batch_size=20, supervision="kernel"))
    assert history["loss"][-1] < 0.1 * history["loss"][0]


def test_feedback_operator_round_trip_and_state_bound_warning(tmp_path) -> None:
    torch.manual_seed(0)
    network = KernelQuadratureFeedback(n=11)
    save_small(tmp_path, "fb", network, "feedback", 11, state_bound=15.0)
    record = json.loads((tmp_path / "fb.json").read_text())
    assert record["architecture"] == "kernel-quadrature-feedback"
    operator = load_pretrained("fb", tmp_path)
    beta, u = np.full((2, 11), 3.0), np.ones((2, 11))
    with torch.no_grad():
        expected = (
            network(
                torch.as_tensor(beta, dtype=torch.float32), torch.as_tensor(u, dtype=torch.float32)
            )
            .double()
            .numpy()
        )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.array_equal(operator(beta, u), expected)
        assert isinstance(operator(beta[0], u[0]), float)
    with pytest.warns(OutOfDistributionWarning, match="u is"):
        operator(beta, 20 * u)


def test_feedback_law_is_a_registered_trainer() -> None:
    assert TRAINERS["feedback_law"] == "feedback_training:train_feedback_law"


def test_experiment_registry() -> None:
    from nobackstep_tutorial.feedback_training import (
        CONFIGS,
        DATA_SETS,
        LEARNERS,
        MOST_ROBUST,
        build_learner,
        test_set,
        training_set,
    )

    assert all(plants * states == 50_000 for _, plants, states in DATA_SETS.values())
    assert set(CONFIGS) == set(LEARNERS) and MOST_ROBUST[0] in LEARNERS
    assert MOST_ROBUST[1] in DATA_SETS
    assert {CONFIGS[name].epochs for name in LEARNERS} == {20}
    assert isinstance(build_learner("paper-net"), PaperFeedbackNet)
    for name, message in (
        (build_learner, "learner"),
        (training_set, "data set"),
        (test_set, "test"),
    ):
        with pytest.raises(ValueError, match=message):
            name("nope")
    smooth = test_set("smooth")
    assert len(smooth) == 4000 and smooth.beta.shape == (20, 101)


def test_compose_with_a_trained_kernel_operator() -> None:
    from nobackstep_tutorial import LearnedOperator
    from nobackstep_tutorial.feedback_training import compose_with

    torch.manual_seed(0)
    inner = KernelMLP(n=21)
    kernel_op = LearnedOperator(
        name="k", kind="kernel", network=inner, x=np.linspace(0, 1, 21), bound=6.0
    )
    network = compose_with(kernel_op, n=11)
    beta = np.random.default_rng(0).uniform(-6, 6, (3, 11))
    fine = interpolation_matrix(11, 21) @ beta.T
    with torch.no_grad():
        expected = inner(torch.as_tensor(fine.T, dtype=torch.float32))[:, ::2]
        got = network.kernel(torch.as_tensor(beta, dtype=torch.float32))
    assert torch.allclose(got, expected, atol=1e-5)
    with pytest.raises(ValueError, match="kernel operator"):
        compose_with(
            LearnedOperator(
                name="f", kind="feedback", network=inner, x=np.linspace(0, 1, 21), bound=6.0
            )
        )


def test_shipped_feedback_law_composes_the_kernel_operator(tmp_path) -> None:
    import shutil

    from nobackstep_tutorial.feedback_training import compose_with, train_feedback_law
    from nobackstep_tutorial.pretrained import default_data_dir

    with pytest.raises(ValueError, match="beta_to_k"):
        train_feedback_law(tmp_path)
    for suffix in (".json", ".pt"):
        shutil.copy(default_data_dir() / f"beta_to_k{suffix}", tmp_path)
    train_feedback_law(tmp_path)
    law = load_pretrained("feedback_law", tmp_path)
    kernel_op = load_pretrained("beta_to_k", tmp_path)
    assert law.metadata["state_bound"] is None and law.bound == kernel_op.bound
    x = np.linspace(0, 1, 101)
    beta = np.stack([6 * np.cos(g * np.arccos(x)) for g in (2.5, 5.0)])
    u = np.stack([np.sin(np.pi * x), 30 * x])  # far above any training state: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        controls = law(beta, u)
    with torch.no_grad():
        expected = compose_with(kernel_op)(
            torch.as_tensor(beta, dtype=torch.float32), torch.as_tensor(u, dtype=torch.float32)
        )
    assert np.allclose(controls, expected.double().numpy(), rtol=1e-6, atol=1e-6)
    # the composed kernel is the kernel operator's, read at every tenth point
    fine = np.stack([6 * np.cos(g * np.arccos(kernel_op.x)) for g in (2.5, 5.0)])
    with torch.no_grad():
        kernel = law.network.kernel(torch.as_tensor(beta, dtype=torch.float32)).double().numpy()
    assert np.allclose(kernel, kernel_op(fine)[:, ::10], rtol=1e-5, atol=1e-5)


def test_shipped_feedback_law_is_built_from_the_shipped_kernel_operator() -> None:
    # data/feedback_law.* must be regenerated whenever data/beta_to_k.* is retrained.
    law, kernel_op = load_pretrained("feedback_law"), load_pretrained("beta_to_k")
    assert law.metadata["config"]["kernel_operator_sha256"] == kernel_op.metadata["weights_sha256"]
    assert law.metadata["train_seconds"] == kernel_op.metadata["train_seconds"]
    inner = law.network.kernel_net.state_dict()
    assert all(torch.equal(v, inner[k]) for k, v in kernel_op.network.state_dict().items())
