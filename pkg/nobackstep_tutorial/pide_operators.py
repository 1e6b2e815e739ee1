"""Learned operators ``f -> k`` for the PIDE kernel: data, networks and training.

The data follow the paper's published code: ``f(x, y) = beta1(x) beta2(y)`` with Chebyshev
factors of amplitude 4 and ``gamma1, gamma2 ~ U(3, 6)`` on a 101 x 101 grid, 900 training
and 100 test kernels. The labels here are sixth order (Romberg extrapolation of the
second-order solver on the grid and on the grid refined twice and four times), so that they
are far more accurate than any network trained on them.

Every network maps ``f`` (batch, n, n) to ``k_hat`` (batch, n, n), zero above the diagonal,
and decodes its output in a POD basis of the training kernels (the *trunk* of a POD-DeepONet
(Lu et al., 2022): ``k_hat = mean + sum_m c_m phi_m``. The designs differ in the
*branch* that computes the coefficients ``c`` from ``f``:

``"pca-pod-net"``
    ``f`` is first reduced to its coordinates in a PCA basis of the training inputs; the
    branch is a polynomial of those coordinates (fitted by least squares), an MLP of them
    (trained by Adam and L-BFGS), or both added together.
``"subsampled-pod-net"``
    An MLP on ``f`` subsampled to a coarser grid, the design of the project's first try.

Bases, means and scales are registered buffers, so that a saved ``state_dict`` carries
everything the network needs.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
import torch
from torch import nn

from .grids import FloatArray
from .pide import pide_kernel_gradient, richardson_pide_kernel, solve_pide_kernel
from .plants import pide_f
from .pretrained import count_parameters, register_architecture, save_pretrained

GRID_POINTS = 101
GAMMA_RANGE = (3.0, 6.0)
AMPLITUDE = 4.0
N_TRAIN, N_TEST = 900, 100
DATA_SEED = 2023
LABEL_LEVELS = 3  # Romberg on 101, 201 and 401 points: sixth order
ACTIVATIONS = {"tanh": nn.Tanh, "silu": nn.SiLU, "gelu": nn.GELU}
DTYPES = {"float32": torch.float32, "float64": torch.float64}


# --------------------------------------------------------------------------------------
# data


@dataclass(frozen=True)
class KernelData:
    """A data set of plant coefficients and kernels on the grid ``x``.

    Attributes
    ----------
    x : ndarray, shape (n,)
    gamma1, gamma2 : ndarray, shape (samples,)
        Frequencies of the two Chebyshev factors of each ``f``.
    f : ndarray, shape (samples, n, n)
    k : ndarray, shape (samples, n, n)
        Sixth-order kernels (zero above the diagonal).
    """

    x: FloatArray
    gamma1: FloatArray
    gamma2: FloatArray
    f: FloatArray
    k: FloatArray

    def split(self, n_train: int) -> tuple[KernelData, KernelData]:
        """The first ``n_train`` samples and the rest."""
        first = slice(None, n_train)
        rest = slice(n_train, None)
        return (
            KernelData(
                self.x, self.gamma1[first], self.gamma2[first], self.f[first], self.k[first]
            ),
            KernelData(self.x, self.gamma1[rest], self.gamma2[rest], self.f[rest], self.k[rest]),
        )


def accurate_pide_kernels(
    gamma1: FloatArray,
    gamma2: FloatArray,
    n: int = GRID_POINTS,
    levels: int = LABEL_LEVELS,
    chunk: int = 25,
) -> FloatArray:
    """Extrapolated kernels of ``f = beta1(x) beta2(y)`` on ``np.linspace(0, 1, n)``.

    Romberg extrapolation (:func:`~nobackstep_tutorial.pide.richardson_pide_kernel`) of the
    trapezoid solver on ``levels`` grids, ``n``, ``2n - 1``, ``4n - 3``, ..., with ``f``
    evaluated exactly on each: order ``2 levels``. Computed in chunks of ``chunk`` kernels to
    bound the memory.
    """
    gamma1 = np.atleast_1d(np.asarray(gamma1, dtype=np.float64))
    gamma2 = np.atleast_1d(np.asarray(gamma2, dtype=np.float64))
    kernels = np.empty((gamma1.size, n, n))
    for start in range(0, gamma1.size, chunk):
        part = slice(start, start + chunk)
        solutions = []
        for level in range(levels):
            grid = np.linspace(0.0, 1.0, (n - 1) * 2**level + 1)
            f = pide_f(grid, gamma1[part], gamma2[part], AMPLITUDE)
            solutions.append(solve_pide_kernel(f, grid))
        kernels[part] = richardson_pide_kernel(*solutions) if levels > 1 else solutions[0]
    return kernels


def make_dataset(
    n_samples: int = N_TRAIN + N_TEST,
    seed: int = DATA_SEED,
    n: int = GRID_POINTS,
    subset: slice | None = None,
) -> KernelData:
    """The paper's data distribution with sixth-order labels, from a fixed seed.

    Parameters
    ----------
    n_samples : int
        Number of kernels (the first 900 of the default are the training set).
    seed : int
        Seed of ``numpy.random.default_rng`` for ``gamma1, gamma2 ~ U(3, 6)``.
    n : int
        Grid points.
    subset : slice, optional
        Build only these samples of the data set (``slice(900, None)``: the test set).

    Returns
    -------
    KernelData
    """
    rng = np.random.default_rng(seed)
    gamma1 = rng.uniform(*GAMMA_RANGE, n_samples)
    gamma2 = rng.uniform(*GAMMA_RANGE, n_samples)
    if subset is not None:
        gamma1, gamma2 = gamma1[subset], gamma2[subset]
    x = np.linspace(0.0, 1.0, n)
    return KernelData(
        x=x,
        gamma1=gamma1,
        gamma2=gamma2,
        f=pide_f(x, gamma1, gamma2, AMPLITUDE),
        k=accurate_pide_kernels(gamma1, gamma2, n),
    )


def relative_l2(estimate: FloatArray, reference: FloatArray) -> FloatArray:
    """Relative L2 error over the triangle, one value per sample: ``||e|| / ||k||``."""
    n = reference.shape[-1]
    rows, cols = np.tril_indices(n)
    error = (estimate - reference)[..., rows, cols]
    return np.linalg.norm(error, axis=-1) / np.linalg.norm(reference[..., rows, cols], axis=-1)


def gradient_errors(estimate: FloatArray, reference: FloatArray, x: FloatArray) -> dict:
    """Mean relative L2 errors of ``k``, ``k_x`` and ``k_y`` (derivatives by differences)."""
    est_x, est_y = pide_kernel_gradient(estimate, x)
    ref_x, ref_y = pide_kernel_gradient(reference, x)
    return {
        "k": float(relative_l2(estimate, reference).mean()),
        "k_x": float(relative_l2(est_x, ref_x).mean()),
        "k_y": float(relative_l2(est_y, ref_y).mean()),
        "k_max": float(relative_l2(estimate, reference).max()),
    }


# --------------------------------------------------------------------------------------
# networks


def _mlp(sizes: list[int], activation: str, dtype: torch.dtype) -> nn.Sequential:
    layers: list[nn.Module] = []
    for index, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(fan_in, fan_out, dtype=dtype))
        if index < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


def monomial_exponents(dimension: int, degree: int) -> list[tuple[int, ...]]:
    """Index tuples of the monomials of degree 1 .. ``degree`` in ``dimension`` variables."""
    return [
        combo
        for d in range(1, degree + 1)
        for combo in itertools.combinations_with_replacement(range(dimension), d)
    ]


def fit_principal_coordinates(
    values: np.ndarray, mean: torch.Tensor, basis: torch.Tensor, scale: torch.Tensor
) -> np.ndarray:
    """Fit a PCA basis to ``values`` (samples, size), store it, return scaled coordinates.

    The buffers ``mean`` (size,), ``basis`` (modes, size) and ``scale`` (modes,) are filled
    in place with the sample mean, the leading ``modes`` principal directions and the
    standard deviation of each coordinate; the result is ``(values - mean) @ basis.T / scale``.
    """
    centre = values.mean(axis=0)
    directions = principal_components(values - centre, basis.shape[0])
    coordinates = (values - centre) @ directions.T
    spread = coordinates.std(axis=0)
    mean.copy_(torch.as_tensor(centre))
    basis.copy_(torch.as_tensor(directions))
    scale.copy_(torch.as_tensor(spread))
    return coordinates / spread


def monomial_steps(exponents: list[tuple[int, ...]]) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """How to build the monomials of :func:`monomial_exponents` degree by degree.

    For every degree ``d >= 2``, the pair ``(parents, variables)`` says that the ``i``-th
    monomial of degree ``d`` is the ``parents[i]``-th monomial of degree ``d - 1`` times the
    coordinate ``variables[i]``.

    Raises
    ------
    ValueError
        If ``exponents`` is not ordered by degree, with every degree-1 monomial in order and
        every monomial's prefix among those of the previous degree.
    """
    if not exponents:
        return []
    by_degree: dict[int, list[tuple[int, ...]]] = {}
    for combo in exponents:
        by_degree.setdefault(len(combo), []).append(combo)
    ordered = [combo for d in sorted(by_degree) for combo in by_degree[d]]
    dimension = len(by_degree.get(1, []))
    if ordered != list(exponents) or by_degree.get(1) != [(i,) for i in range(dimension)]:
        raise ValueError("exponents must be ordered by degree, starting with (0,), (1,), ...")
    steps = []
    for d in sorted(by_degree)[1:]:
        previous = {combo: i for i, combo in enumerate(by_degree.get(d - 1, []))}
        if any(combo[:-1] not in previous for combo in by_degree[d]):
            raise ValueError(f"a monomial of degree {d} has no prefix among degree {d - 1}")
        parents = torch.tensor([previous[combo[:-1]] for combo in by_degree[d]])
        variables = torch.tensor([combo[-1] for combo in by_degree[d]])
        steps.append((parents, variables))
    return steps


def principal_components(snapshots: np.ndarray, modes: int) -> np.ndarray:
    """Leading ``modes`` principal directions (modes, size) of centred snapshots (samples, size).

    The method of snapshots: the eigenvectors of the small Gram matrix ``X X^T`` map to the
    right singular vectors of ``X``; a QR step restores orthonormality lost to rounding in
    the weakest modes.
    """
    gram = snapshots @ snapshots.T
    values, vectors = np.linalg.eigh(gram)
    order = np.argsort(values)[::-1][:modes]
    directions = vectors[:, order].T @ snapshots
    q, r = np.linalg.qr(directions.T)
    return (q * np.sign(np.diag(r))).T


class PodDecoder(nn.Module):
    """Shared part of the networks: the triangle's indices and the POD output basis."""

    def __init__(self, n: int, output_modes: int, dtype: torch.dtype) -> None:
        super().__init__()
        self.n = n
        rows, cols = np.tril_indices(n)
        self.register_buffer("rows", torch.as_tensor(rows), persistent=False)
        self.register_buffer("cols", torch.as_tensor(cols), persistent=False)
        size = rows.size
        self.register_buffer("output_mean", torch.zeros(size, dtype=dtype))
        self.register_buffer("output_basis", torch.zeros(output_modes, size, dtype=dtype))
        self.register_buffer("output_scale", torch.ones(output_modes, dtype=dtype))

    def triangle(self, f: torch.Tensor) -> torch.Tensor:
        """The entries ``j <= i`` of ``f`` (batch, n, n) as (batch, n (n + 1) / 2)."""
        return f[:, self.rows, self.cols]

    def decode(self, coefficients: torch.Tensor) -> torch.Tensor:
        """Kernels (batch, n, n) from normalized POD coefficients (batch, modes)."""
        values = self.output_mean + (coefficients * self.output_scale) @ self.output_basis
        out = values.new_zeros(values.shape[0], self.n, self.n)
        out[:, self.rows, self.cols] = values
        return out

    def set_output_basis(self, kernels: np.ndarray) -> np.ndarray:
        """Fit the POD basis to training kernels; return their normalized coefficients."""
        values = kernels[:, np.asarray(self.rows), np.asarray(self.cols)]
        return fit_principal_coordinates(
            values, self.output_mean, self.output_basis, self.output_scale
        )


@register_architecture("pca-pod-net")
class PcaPodNet(PodDecoder):
    """POD-DeepONet whose branch acts on the PCA coordinates of ``f``.

    ``a = (f - mean_f) . psi / scale`` are the coordinates of ``f`` in its first
    ``input_modes`` principal components; the normalized POD coefficients are
    ``polynomial(a) + mlp(a)``, a polynomial of degree ``degree`` (its coefficients a linear
    layer on the monomials) plus an optional MLP with the hidden widths ``hidden``.

    Parameters
    ----------
    n : int
        Grid points.
    input_modes, output_modes : int
        PCA modes of ``f``, POD modes of ``k``.
    degree : int
        Degree of the polynomial part (0: none).
    hidden : list of int
        Hidden widths of the MLP part (empty: none).
    activation : {"tanh", "silu", "gelu"}
    dtype : {"float32", "float64"}
    """

    def __init__(
        self,
        *,
        n: int,
        input_modes: int,
        output_modes: int,
        degree: int = 1,
        hidden: list[int] | None = None,
        activation: str = "tanh",
        dtype: str = "float64",
    ) -> None:
        torch_dtype = DTYPES[dtype]
        super().__init__(n, output_modes, torch_dtype)
        size = self.rows.numel()
        self.register_buffer("input_mean", torch.zeros(size, dtype=torch_dtype))
        self.register_buffer("input_basis", torch.zeros(input_modes, size, dtype=torch_dtype))
        self.register_buffer("input_scale", torch.ones(input_modes, dtype=torch_dtype))
        self.exponents = monomial_exponents(input_modes, degree)
        self._monomial_steps = monomial_steps(self.exponents)
        self.polynomial = (
            nn.Linear(len(self.exponents), output_modes, dtype=torch_dtype) if degree else None
        )
        widths = list(hidden or [])
        self.mlp = (
            _mlp([input_modes, *widths, output_modes], activation, torch_dtype) if widths else None
        )
        if self.polynomial is None and self.mlp is None:
            raise ValueError("give a polynomial degree >= 1, hidden widths, or both")

    def prepare(self, f: torch.Tensor) -> torch.Tensor:
        """Normalized PCA coordinates of ``f`` (batch, input_modes)."""
        return ((self.triangle(f) - self.input_mean) @ self.input_basis.T) / self.input_scale

    def monomials(self, a: torch.Tensor) -> torch.Tensor:
        """All monomials of degree 1 .. ``degree`` of the coordinates (batch, features).

        In the order of ``self.exponents``, one vectorized product per degree (see
        :func:`monomial_steps`).
        """
        blocks = [a]
        for parents, variables in self._monomial_steps:
            blocks.append(blocks[-1][:, parents] * a[:, variables])
        return torch.cat(blocks, dim=1)

    def branch(self, a: torch.Tensor) -> torch.Tensor:
        """Normalized POD coefficients from the coordinates."""
        out = 0.0
        if self.polynomial is not None:
            out = out + self.polynomial(self.monomials(a))
        if self.mlp is not None:
            out = out + self.mlp(a)
        return out

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.decode(self.branch(self.prepare(f)))

    def novelty(self, f: torch.Tensor) -> torch.Tensor:
        """Relative distance of ``f`` from the span of the training inputs' PCA basis.

        Small on the training family; of order one for an ``f`` unlike the training data, on
        which the branch is extrapolating (batch,).
        """
        centred = self.triangle(f) - self.input_mean
        projection = (centred @ self.input_basis.T) @ self.input_basis
        return (centred - projection).norm(dim=1) / self.triangle(f).norm(dim=1)

    def fit_inputs(self, inputs: np.ndarray) -> np.ndarray:
        """Fit the PCA basis to training inputs; return their normalized coordinates."""
        values = inputs[:, np.asarray(self.rows), np.asarray(self.cols)]
        return fit_principal_coordinates(
            values, self.input_mean, self.input_basis, self.input_scale
        )


@register_architecture("subsampled-pod-net")
class SubsampledPodNet(PodDecoder):
    """POD-DeepONet whose branch is an MLP on ``f`` subsampled by ``stride`` in x and y.

    Parameters
    ----------
    n : int
        Grid points.
    stride : int
        Subsampling step (4 turns 101 points into 26).
    output_modes : int
        POD modes of ``k``.
    hidden : list of int
        Hidden widths of the MLP.
    activation : {"tanh", "silu", "gelu"}
    dtype : {"float32", "float64"}
    """

    def __init__(
        self,
        *,
        n: int,
        stride: int,
        output_modes: int,
        hidden: list[int],
        activation: str = "silu",
        dtype: str = "float32",
    ) -> None:
        torch_dtype = DTYPES[dtype]
        super().__init__(n, output_modes, torch_dtype)
        self.stride = stride
        coarse = len(range(0, n, stride))
        self.register_buffer("input_scale", torch.ones((), dtype=torch_dtype))
        self.mlp = _mlp([coarse * coarse, *hidden, output_modes], activation, torch_dtype)

    def prepare(self, f: torch.Tensor) -> torch.Tensor:
        """The branch's input: ``f`` on the coarse grid, flattened and scaled."""
        return f[:, :: self.stride, :: self.stride].flatten(1) / self.input_scale

    def branch(self, inputs: torch.Tensor) -> torch.Tensor:
        """Normalized POD coefficients from the prepared input."""
        return self.mlp(inputs)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.decode(self.branch(self.prepare(f)))

    def fit_inputs(self, inputs: np.ndarray) -> np.ndarray:
        """Set the input scale to the training sup norm; return the prepared inputs."""
        self.input_scale.fill_(float(np.abs(inputs).max()))
        with torch.no_grad():
            return self.prepare(torch.as_tensor(inputs, dtype=self.output_basis.dtype)).numpy()


# --------------------------------------------------------------------------------------
# training


def _relative_coefficient_loss(
    predicted: torch.Tensor, target: torch.Tensor, scale: torch.Tensor, norms: torch.Tensor
) -> torch.Tensor:
    """Mean squared relative L2 error of the kernels, computed in the orthonormal POD basis."""
    return ((((predicted - target) * scale).norm(dim=1) / norms) ** 2).mean()


def fit_polynomial(network: PcaPodNet, a: np.ndarray, targets: np.ndarray, norms: np.ndarray):
    """Least-squares fit of the polynomial part, weighted like the relative L2 loss."""
    with torch.no_grad():
        features = network.monomials(torch.as_tensor(a, dtype=network.input_basis.dtype))
    design = np.hstack([np.ones((a.shape[0], 1)), features.double().numpy()])
    weights = (1.0 / norms)[:, None]
    scale = network.output_scale.double().numpy()
    solution, *_ = scipy.linalg.lstsq(
        design * weights, targets * scale * weights, lapack_driver="gelsy"
    )
    solution /= scale
    with torch.no_grad():
        network.polynomial.bias.copy_(torch.as_tensor(solution[0]))
        network.polynomial.weight.copy_(torch.as_tensor(solution[1:].T))


def train_network(network: nn.Module, train: KernelData, config: dict[str, Any]) -> dict:
    """Fit the bases, then train the branch of ``network`` on ``train``; return a log.

    ``config`` keys: ``seed``; ``adam_steps``, ``batch_size``, ``learning_rate`` (warm-up and
    cosine schedule) and ``lbfgs_steps`` for the trained parts. A polynomial part is fitted
    by least squares first; an MLP part then learns what it leaves.
    """
    torch.manual_seed(config.get("seed", 0))
    generator = torch.Generator().manual_seed(config.get("seed", 0))
    targets = network.set_output_basis(train.k)
    dtype = network.output_basis.dtype
    rows, cols = np.tril_indices(train.x.size)
    norms = np.linalg.norm(train.k[:, rows, cols], axis=1)
    inputs = network.fit_inputs(train.f)
    if getattr(network, "polynomial", None) is not None:
        fit_polynomial(network, inputs, targets, norms)
        network.polynomial.requires_grad_(False)
    x_all = torch.as_tensor(inputs, dtype=dtype)
    y_all = torch.as_tensor(targets, dtype=dtype)
    n_all = torch.as_tensor(norms, dtype=dtype)
    features = network.branch

    trainable = [p for p in network.parameters() if p.requires_grad]
    log = {"adam_steps": 0, "lbfgs_steps": 0}
    steps = config.get("adam_steps", 0) if trainable else 0
    if steps:
        optimizer = torch.optim.Adam(trainable, lr=config.get("learning_rate", 2e-3))
        warmup = max(1, steps // 20)
        floor = 1.0 / config.get("final_div_factor", 100.0)

        def factor(step: int) -> float:  # linear warm-up, then cosine decay to `floor`
            if step < warmup:
                return (step + 1) / warmup
            progress = (step - warmup) / max(1, steps - warmup)
            return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))

        schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
        batch = config.get("batch_size", 50)
        for _ in range(steps):
            index = torch.randint(0, x_all.shape[0], (batch,), generator=generator)
            optimizer.zero_grad()
            loss = _relative_coefficient_loss(
                features(x_all[index]), y_all[index], network.output_scale, n_all[index]
            )
            loss.backward()
            optimizer.step()
            schedule.step()
        log["adam_steps"] = steps
    lbfgs = config.get("lbfgs_steps", 0) if trainable else 0
    if lbfgs:
        optimizer = torch.optim.LBFGS(
            trainable,
            lr=1.0,
            max_iter=lbfgs,
            history_size=50,
            line_search_fn="strong_wolfe",
            tolerance_grad=1e-14,
            tolerance_change=1e-16,
        )

        def closure() -> torch.Tensor:
            optimizer.zero_grad()
            loss = _relative_coefficient_loss(features(x_all), y_all, network.output_scale, n_all)
            loss.backward()
            return loss

        optimizer.step(closure)
        log["lbfgs_steps"] = lbfgs
    network.requires_grad_(True)
    return log


def predict(network: nn.Module, f: np.ndarray, batch: int = 100) -> np.ndarray:
    """Evaluate a network on ``f`` (samples, n, n) in batches, as float64 NumPy."""
    dtype = network.output_basis.dtype
    outputs = []
    network.eval()
    with torch.no_grad():
        for start in range(0, f.shape[0], batch):
            chunk = torch.as_tensor(f[start : start + batch], dtype=dtype)
            outputs.append(network(chunk).double().numpy())
    return np.concatenate(outputs)


# The designs compared in Chapter 6 (benchmarks/compare_pide_operators.py) and the one shipped.
DESIGNS: dict[str, dict[str, Any]] = {
    "subsampled MLP branch": {
        "architecture": "subsampled-pod-net",
        "network": {"stride": 4, "output_modes": 80, "hidden": [256, 256, 256]},
        "training": {"adam_steps": 10000, "batch_size": 30, "learning_rate": 2e-3},
    },
    "PCA MLP branch": {
        "architecture": "pca-pod-net",
        "network": {"input_modes": 10, "output_modes": 80, "degree": 0, "hidden": [256] * 3},
        "training": {
            "adam_steps": 6000,
            "batch_size": 64,
            "learning_rate": 2e-3,
            "lbfgs_steps": 3000,
        },
    },
    "PCA polynomial branch": {
        "architecture": "pca-pod-net",
        "network": {"input_modes": 10, "output_modes": 80, "degree": 5},
        "training": {},
    },
}
SHIPPED_DESIGN = "PCA polynomial branch"


def build_network(design: dict[str, Any], n: int = GRID_POINTS) -> nn.Module:
    """Instantiate the network of a design on a grid of ``n`` points."""
    from .pretrained import ARCHITECTURES

    return ARCHITECTURES[design["architecture"]](n=n, **design["network"])


def run_design(name: str, train: KernelData, test: KernelData, seed: int = 0) -> tuple:
    """Train one design; return the network and its measured errors and cost."""
    design = DESIGNS[name]
    torch.manual_seed(seed)
    network = build_network(design, train.x.size)
    start = time.perf_counter()
    log = train_network(network, train, {"seed": seed, **design["training"]})
    seconds = time.perf_counter() - start
    train_errors = gradient_errors(predict(network, train.f), train.k, train.x)
    test_errors = gradient_errors(predict(network, test.f), test.k, test.x)
    stored = sum(b.numel() for b in network.state_dict().values())
    return network, {
        "design": name,
        "architecture": design["architecture"],
        "parameters": count_parameters(network),
        "stored_values": int(stored),
        "train_seconds": seconds,
        "train": train_errors,
        "test": test_errors,
        "log": log,
        "load": list(os.getloadavg()),
    }


def train_f_to_k(data_dir: Path | None = None) -> Path:
    """``python -m nobackstep_tutorial.train f_to_k``: data, training and ``data/f_to_k.*``."""
    torch.set_num_threads(1)
    start = time.perf_counter()
    data = make_dataset()
    data_seconds = time.perf_counter() - start
    train, test = data.split(N_TRAIN)
    network, record = run_design(SHIPPED_DESIGN, train, test)
    metadata = {
        "train_seconds": record["train_seconds"],
        "data_seconds": data_seconds,
        "parameters": record["parameters"],
        "stored_values": record["stored_values"],
        "train_rel_l2": record["train"]["k"],
        "test_rel_l2": record["test"]["k"],
        "test_max_rel_l2": record["test"]["k_max"],
        "test_rel_l2_k_x": record["test"]["k_x"],
        "test_rel_l2_k_y": record["test"]["k_y"],
        "config": {"design": SHIPPED_DESIGN, **DESIGNS[SHIPPED_DESIGN]},
        "data": {
            "seed": DATA_SEED,
            "gamma_range": list(GAMMA_RANGE),
            "amplitude": AMPLITUDE,
            "n_train": N_TRAIN,
            "n_test": N_TEST,
            "labels": "Romberg extrapolation of the trapezoid solver on 101, 201, 401 points",
        },
        "seed": 0,
        "torch_version": torch.__version__,
        "device": "cpu",
        "torch_threads": torch.get_num_threads(),
        "load": record["load"],
    }
    return save_pretrained(
        "f_to_k",
        network,
        kind="kernel2d",
        x=data.x,
        bound=float(np.abs(train.f).max()),
        metadata=metadata,
        data_dir=data_dir,
    )
