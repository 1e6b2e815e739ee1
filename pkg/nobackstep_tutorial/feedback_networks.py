"""Two learners of the feedback law ``(beta, u) -> U`` and the loop that trains them.

``PaperFeedbackNet`` (architecture ``"paper-feedback"``)
    The published code's composed network (the paper's Figure 5): a DeepONet on the
    concatenated inputs ``[u, beta]`` meant to produce the kernel, two dense layers meant to
    form its product with ``u``, a second DeepONet meant to integrate, and three linear
    layers down to the scalar ``U``. Nothing forces the pieces to do what they are meant to:
    the network is one nonlinear function of ``(beta, u)``.
``KernelQuadratureFeedback`` (architecture ``"kernel-quadrature-feedback"``)
    The composition of operators the paper proposes: a kernel network ``beta -> k_hat``
    (by default :class:`KernelMLP`, architecture ``"kernel-mlp"``; any registered kernel
    network on any grid can be wrapped) followed by the fixed trapezoid rule for
    ``(k_hat * u)(1)``. It is exactly linear in ``u``. :func:`fit` trains it on the controls
    or on the kernels.

Both take float tensors ``beta`` and ``u`` of shape ``(batch, n)`` and return ``(batch,)``,
the calling convention of a ``"feedback"`` :class:`~nobackstep_tutorial.pretrained.LearnedOperator`.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import torch
from scipy.interpolate import CubicSpline
from torch import nn

from .feedback import quadrature_weights
from .feedback_data import FeedbackDataset
from .grids import check_grid
from .pretrained import register_architecture


def _activation(name: str) -> nn.Module:
    activations = {"relu": nn.ReLU, "silu": nn.SiLU, "tanh": nn.Tanh}
    if name not in activations:
        raise ValueError(f"unknown activation {name!r}; choose one of {', '.join(activations)}")
    return activations[name]()


def mlp(sizes: Sequence[int], activation: str = "relu", last_activation: bool = False):
    """A dense network ``sizes[0] -> ... -> sizes[-1]`` with Glorot-normal weights.

    Parameters
    ----------
    sizes : sequence of int
        Layer widths, input first; at least two entries.
    activation : {"relu", "silu", "tanh"}
        Nonlinearity between layers.
    last_activation : bool
        Apply it after the last layer too (the trunk of a DeepONet in the published code).

    Returns
    -------
    torch.nn.Sequential
    """
    if len(sizes) < 2:
        raise ValueError(f"an MLP needs at least an input and an output size, got {sizes}")
    layers: list[nn.Module] = []
    for i, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        linear = nn.Linear(fan_in, fan_out)
        nn.init.xavier_normal_(linear.weight)
        nn.init.zeros_(linear.bias)
        layers.append(linear)
        if i < len(sizes) - 2 or last_activation:
            layers.append(_activation(activation))
    return nn.Sequential(*layers)


class DeepONet(nn.Module):
    """``G(v)(y_i) = sum_p b_p(v) t_p(y_i) + b_0`` on a fixed set of query points ``y``.

    The branch net sees the input function's sensor values, the trunk net the query
    coordinates; as in DeepXDE's ``DeepONetCartesianProd`` (which the published code used)
    the trunk's output passes through the activation too, and one scalar bias is added.
    """

    def __init__(self, branch: Sequence[int], trunk: Sequence[int], activation: str = "relu"):
        super().__init__()
        if branch[-1] != trunk[-1]:
            raise ValueError(f"branch and trunk must end in the same width, got {branch}, {trunk}")
        self.branch = mlp(branch, activation)
        self.trunk = mlp(trunk, activation, last_activation=True)
        self.bias = nn.Parameter(torch.zeros(1))

    def forward(self, values: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """``values`` (batch, sensors), ``queries`` (points, dim) -> (batch, points)."""
        return self.branch(values) @ self.trunk(queries).T + self.bias


@register_architecture("paper-feedback")
class PaperFeedbackNet(nn.Module):
    """The published code's network for ``(beta, u) -> U`` (the paper's Figure 5).

    ``[u, beta]`` (2n values) -> DeepONet (branch ``[2n, 256, 256]``, trunk ``[1, 128, 256]``
    on the grid listed twice) -> two dense ReLU layers ``2n -> 2n`` -> a second DeepONet of the
    same shape -> linear ``2n -> 128 -> 64 -> 1``. With ``n = 100`` this is the published
    415,507 parameters. The output is multiplied by a fixed ``output_scale`` (the spread of
    the training controls) so that the network works with numbers of order one.

    Parameters
    ----------
    n : int
        Grid points.
    width : int
        Width of the DeepONets' branch and trunk outputs (256 in the published code).
    trunk_hidden : int
        Hidden width of the trunks (128).
    """

    def __init__(self, *, n: int, width: int = 256, trunk_hidden: int = 128) -> None:
        super().__init__()
        grid = torch.linspace(0.0, 1.0, n)
        self.register_buffer("queries", torch.cat([grid, grid]).reshape(-1, 1))
        self.register_buffer("output_scale", torch.ones(()))
        self.kernel_layer = DeepONet([2 * n, width, width], [1, trunk_hidden, width])
        self.product = nn.Sequential(
            nn.Linear(2 * n, 2 * n), nn.ReLU(), nn.Linear(2 * n, 2 * n), nn.ReLU()
        )
        self.integral_layer = DeepONet([2 * n, width, width], [1, trunk_hidden, width])
        self.head = nn.Sequential(nn.Linear(2 * n, 128), nn.Linear(128, 64), nn.Linear(64, 1))

    def forward(self, beta: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``beta``, ``u`` (batch, n) -> ``U`` (batch,)."""
        features = self.kernel_layer(torch.cat([u, beta], dim=-1), self.queries)
        features = self.integral_layer(self.product(features), self.queries)
        return self.head(features)[:, 0] * self.output_scale


@register_architecture("kernel-mlp")
class KernelMLP(nn.Module):
    """``beta -> k_hat`` on a fixed grid: a dense network from the ``n`` values of ``beta``
    to the ``n`` values of ``k_hat``, times a fixed ``kernel_scale``.

    On a fixed grid this is a DeepONet whose trunk is the grid's point evaluations; it
    trains far faster than one with a learned trunk, whose smooth basis functions are slow
    to resolve the oscillating kernels of the Chebyshev family.

    Parameters
    ----------
    n : int
        Grid points.
    hidden : sequence of int
        Hidden widths.
    activation : {"relu", "silu", "tanh"}
        Nonlinearity.
    """

    def __init__(
        self, *, n: int, hidden: Sequence[int] = (256, 256), activation: str = "silu"
    ) -> None:
        super().__init__()
        self.register_buffer("kernel_scale", torch.ones(()))
        self.net = mlp([n, *hidden, n], activation)

    def forward(self, beta: torch.Tensor) -> torch.Tensor:
        """``beta`` (batch, n) -> ``k_hat`` (batch, n)."""
        return self.net(beta) * self.kernel_scale


def interpolation_matrix(source: int, target: int) -> np.ndarray:
    """Matrix ``P`` (target, source) of cubic-spline interpolation between uniform grids.

    ``P @ f`` interpolates the values ``f`` on ``np.linspace(0, 1, source)`` to
    ``np.linspace(0, 1, target)``; when ``target - 1`` divides ``source - 1`` it is an exact
    subsampling.
    """
    if (source - 1) % (target - 1) == 0:
        matrix = np.zeros((target, source))
        matrix[np.arange(target), np.arange(target) * ((source - 1) // (target - 1))] = 1.0
        return matrix
    spline = CubicSpline(np.linspace(0.0, 1.0, source), np.eye(source), axis=0)
    return spline(np.linspace(0.0, 1.0, target))


@register_architecture("kernel-quadrature-feedback")
class KernelQuadratureFeedback(nn.Module):
    """A kernel network followed by exact quadrature: ``U = sum_j q_j k_hat(1 - y_j) u_j``.

    Any registered kernel network (``beta -> k_hat`` on its own grid of ``kernel_points``)
    is wrapped: ``beta`` is interpolated from this operator's grid of ``n`` points to the
    kernel net's grid, ``k_hat`` back (fixed cubic-spline matrices, a subsampling when the
    grids nest), and the trapezoid weights ``q`` of
    :func:`~nobackstep_tutorial.feedback.quadrature_weights` are a fixed buffer. The control is
    linear in ``u`` for every ``beta``: its error is ``((k - k_hat) * u)(1)``, zero for ``u = 0``.

    Parameters
    ----------
    n : int
        Grid points of ``beta`` and ``u``.
    kernel_architecture : str
        Registered name of the kernel network.
    kernel_kwargs : dict
        Its constructor arguments.
    kernel_points : int, optional
        Its grid (default ``n``).
    """

    def __init__(
        self,
        *,
        n: int,
        kernel_architecture: str = "kernel-mlp",
        kernel_kwargs: dict | None = None,
        kernel_points: int | None = None,
    ) -> None:
        super().__init__()
        from .pretrained import ARCHITECTURES, _import_architectures

        _import_architectures()
        if kernel_architecture not in ARCHITECTURES:
            raise ValueError(f"unknown kernel architecture {kernel_architecture!r}")
        points = n if kernel_points is None else kernel_points
        kwargs = {"n": points} if kernel_kwargs is None else dict(kernel_kwargs)
        self.kernel_net = ARCHITECTURES[kernel_architecture](**kwargs)
        grid, _ = check_grid(np.linspace(0.0, 1.0, n))
        as_tensor = partial(torch.as_tensor, dtype=torch.float32)
        # fixed by n and kernel_points: rebuilt on construction, not stored with the weights
        self.register_buffer("weights", as_tensor(quadrature_weights(grid)), persistent=False)
        self.resample = points != n
        if self.resample:
            to_fine, to_coarse = interpolation_matrix(n, points), interpolation_matrix(points, n)
            self.register_buffer("to_kernel_grid", as_tensor(to_fine), persistent=False)
            self.register_buffer("from_kernel_grid", as_tensor(to_coarse), persistent=False)

    def kernel(self, beta: torch.Tensor) -> torch.Tensor:
        """``k_hat`` on this operator's grid, (batch, n)."""
        if not self.resample:
            return self.kernel_net(beta)
        fine = self.kernel_net(beta @ self.to_kernel_grid.T.to(beta.dtype))
        return fine @ self.from_kernel_grid.T.to(fine.dtype)

    def forward(self, beta: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``beta``, ``u`` (batch, n) -> ``U`` (batch,)."""
        return (self.kernel(beta).flip(-1) * u) @ self.weights.to(u.dtype)


@dataclass
class TrainingConfig:
    """How a feedback learner is trained (the same budget for every learner compared).

    With ``supervision="control"`` the loss is the mean square of ``(U_hat - U) / s`` over a
    batch of pairs. With ``normalize="plant"`` (the default), ``s = ||k||``: plants count
    alike and errors are absolute in ``u``. With ``normalize="pair"``,
    ``s = ||k|| ||u||`` (L2 norms), the Cauchy-Schwarz bound of ``|U|``: every state
    magnitude counts alike too. With ``normalize="none"``, ``s`` is one constant: the
    published code's mean-squared error, which sees mostly the largest controls.

    With ``supervision="kernel"`` (for :class:`KernelQuadratureFeedback` only) the loss is
    the mean of ``||k_hat - k||^2 / ||k||^2`` over the plants of the same batches: the
    kernel network learns from the kernels the controls were computed from.
    """

    epochs: int = 30
    batch_size: int = 100
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    seed: int = 0
    threads: int = 1
    normalize: str = "plant"
    supervision: str = "control"
    extra: dict = field(default_factory=dict)


def _norms(values: np.ndarray, h: float) -> np.ndarray:
    return np.sqrt(np.sum(values**2, axis=-1) * h)


def fit(network: nn.Module, data: FeedbackDataset, config: TrainingConfig) -> dict:
    """Train ``network`` on ``data`` with Adam and a one-cycle learning-rate schedule.

    The network's ``output_scale`` (or its kernel net's ``kernel_scale``) buffer is set
    first from the data (the root-mean-square control, or the geometric mean of the
    kernels' root-mean-square values), so that its raw outputs are of order one. The
    learning rate warms up over the first tenth of the steps and then decays by a cosine
    to almost zero. Batches are drawn with a seeded generator: the run is reproducible.

    Returns
    -------
    dict
        ``seconds`` (wall clock), ``loss`` (mean loss per epoch), ``loadavg`` (the
        one-minute load average before and after, since the CPU may be shared).
    """
    if config.supervision not in ("control", "kernel"):
        raise ValueError(f"supervision must be 'control' or 'kernel', got {config.supervision!r}")
    if config.supervision == "kernel" and not hasattr(network, "kernel"):
        raise ValueError("kernel supervision needs a network with a kernel(beta) method")
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    h = float(data.x[1] - data.x[0])
    if config.normalize == "pair":
        scale = _norms(data.kernel[data.plant], h) * _norms(data.u, h)
    elif config.normalize == "plant":
        scale = _norms(data.kernel[data.plant], h)
    elif config.normalize == "none":
        scale = np.full(len(data), float(np.sqrt(np.mean(data.U**2))))
    else:
        raise ValueError(f"normalize must be 'pair', 'plant' or 'none', got {config.normalize!r}")
    scale = np.maximum(scale, 1e-12)
    if hasattr(network, "output_scale"):
        network.output_scale.fill_(float(np.sqrt(np.mean(data.U**2))))
    kernel_net = getattr(network, "kernel_net", None)
    if isinstance(kernel_net, KernelMLP):
        typical = np.sqrt(np.mean(data.kernel**2, axis=1))  # root-mean-square of each kernel
        kernel_net.kernel_scale.fill_(float(np.exp(np.mean(np.log(typical)))))
    beta = torch.as_tensor(data.beta, dtype=torch.float32)
    plant = torch.as_tensor(data.plant)
    u = torch.as_tensor(data.u, dtype=torch.float32)
    target = torch.as_tensor(data.U, dtype=torch.float32)
    weight = torch.as_tensor(1.0 / scale, dtype=torch.float32)
    kernels = torch.as_tensor(data.kernel, dtype=torch.float32)
    kernel_weight = 1.0 / torch.sum(kernels**2, dim=-1)
    steps_per_epoch = math.ceil(len(data) / config.batch_size)
    optimizer = torch.optim.Adam(
        network.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
    )
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer,
        max_lr=config.learning_rate,
        total_steps=config.epochs * steps_per_epoch,
        pct_start=0.1,
    )
    losses = []
    load_before = os.getloadavg()[0]
    start = time.perf_counter()
    network.train()
    for _ in range(config.epochs):
        order = torch.randperm(len(data), generator=generator)
        total = 0.0
        for batch in order.split(config.batch_size):
            optimizer.zero_grad()
            if config.supervision == "kernel":
                plants = plant[batch]
                squared = torch.sum((network.kernel(beta[plants]) - kernels[plants]) ** 2, dim=-1)
                loss = torch.mean(squared * kernel_weight[plants])
            else:
                prediction = network(beta[plant[batch]], u[batch])
                loss = torch.mean(((prediction - target[batch]) * weight[batch]) ** 2)
            loss.backward()
            optimizer.step()
            schedule.step()
            total += float(loss.detach()) * batch.numel()
        losses.append(total / len(data))
    seconds = time.perf_counter() - start
    network.eval()
    torch.set_num_threads(previous_threads)
    return {
        "seconds": seconds,
        "loss": losses,
        "loadavg": [load_before, os.getloadavg()[0]],
    }


def predict(network: nn.Module, beta: np.ndarray, u: np.ndarray, batch: int = 4096) -> np.ndarray:
    """Evaluate a learner on NumPy pairs ``(batch, n)`` in chunks, returning float64."""
    outputs = []
    with torch.no_grad():
        for start in range(0, beta.shape[0], batch):
            b = torch.as_tensor(beta[start : start + batch], dtype=torch.float32)
            v = torch.as_tensor(u[start : start + batch], dtype=torch.float32)
            outputs.append(network(b, v).double().numpy())
    return np.concatenate(outputs)


def count_parameters(network: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in network.parameters() if p.requires_grad)
