"""Reaction coefficients to learn from, and labelled kernel data sets (NumPy only).

:func:`rd_lambda_samples` draws functions ``lam`` on [0, 1] with ``sup |lam| <= bound`` from
named families. Every parameter is drawn before any function is evaluated, so one seed gives
the same functions on every grid: this is what lets :func:`rd_kernel_dataset` evaluate each
``lam`` exactly on a refined grid for Richardson labels, and measure the labels' own error
against a reference on a grid four times finer.

Training families (``family="training"`` mixes them 1 : 2 : 2):

``"constant"``
    ``lam = c``, ``c ~ U(-bound, bound)``: the closed-form kernels.
``"chebyshev"``
    ``lam = a + b cos(gamma arccos x)``, ``gamma ~ U(1, 6)``: oscillations that crowd towards
    ``x = 1``, as the paper's family for ``beta``.
``"smooth"``
    Random Chebyshev series ``sum_j c_j T_j(2x - 1)``, ``j <= 8``, ``c_j ~ N(0, (1 + j)^-4)``.

Held-out families (``family="held-out"`` mixes them equally): ``"bump"`` (a Gaussian bump
on a constant), ``"fourier"`` (random sine-cosine series, period 1) and ``"ramp"``
(``a + b x^p``, ``p ~ U(1, 3)``). The shapes of the non-constant families are rescaled to a
sup norm ``r ~ U(0, bound)`` with a random sign, measured on a dense grid of 4097 points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid
from ..pide.kernels import richardson_pide_kernel
from .kernels import MIN_POINTS, solve_rd_kernel

RD_BOUND = 25.0
TRAINING_FAMILIES: tuple[str, ...] = ("constant", "chebyshev", "smooth")
HELD_OUT_FAMILIES: tuple[str, ...] = ("bump", "fourier", "ramp")
MIXTURES: dict[str, tuple[tuple[str, ...], tuple[float, ...]]] = {
    "training": (TRAINING_FAMILIES, (0.2, 0.4, 0.4)),
    "held-out": (HELD_OUT_FAMILIES, (1 / 3, 1 / 3, 1 / 3)),
}
SUP_GRID = np.linspace(0.0, 1.0, 4097)  # where the sup norm is measured (grid-independent)
SMOOTH_DEGREE = 8
FOURIER_MODES = 4
MAX_DATASET_BYTES = 2 * 1024**3


def _shapes(family: str, params: FloatArray, x: FloatArray) -> FloatArray:
    """Unscaled shapes of one family at the points ``x``; ``params`` has shape (N, 12)."""
    p = params
    if family == "constant":
        return np.ones((p.shape[0], x.size))
    if family == "chebyshev":  # a + b cos(gamma arccos x), |a| + |b| = 1
        weight, gamma = p[:, 0:1], 1.0 + 5.0 * p[:, 1:2]
        sign = np.where(p[:, 2:3] < 0.5, -1.0, 1.0)
        return (1.0 - weight) * sign + weight * np.cos(gamma * np.arccos(x))
    if family == "smooth":
        degrees = np.arange(SMOOTH_DEGREE + 1)
        coefficients = p[:, 3 : 3 + SMOOTH_DEGREE + 1] * (1.0 + degrees) ** -2.0
        basis = np.polynomial.chebyshev.chebvander(2.0 * x - 1.0, SMOOTH_DEGREE)
        return coefficients @ basis.T
    if family == "bump":  # offset + exp(-(x - c)^2 / (2 w^2))
        centre, width = p[:, 0:1], 0.08 + 0.22 * p[:, 1:2]
        offset = 0.5 * (2.0 * p[:, 2:3] - 1.0)
        return offset + np.exp(-((x - centre) ** 2) / (2.0 * width**2))
    if family == "fourier":
        modes = np.arange(1, FOURIER_MODES + 1)
        cosines = p[:, 3 : 3 + FOURIER_MODES] / modes
        sines = p[:, 3 + FOURIER_MODES : 3 + 2 * FOURIER_MODES] / modes
        phase = 2.0 * np.pi * modes[None, :, None] * x[None, None, :]
        return (
            p[:, 2:3]
            + np.einsum("nm,nmx->nx", cosines, np.cos(phase))
            + np.einsum("nm,nmx->nx", sines, np.sin(phase))
        )
    if family == "ramp":  # a + b x^p
        power = 1.0 + 2.0 * p[:, 1:2]
        return (2.0 * p[:, 0:1] - 1.0) + np.where(p[:, 2:3] < 0.5, -1.0, 1.0) * x**power
    known = ", ".join((*TRAINING_FAMILIES, *HELD_OUT_FAMILIES, *MIXTURES))
    raise ValueError(f"unknown family {family!r}; choose one of {known}")


def _check_count(n_samples: int) -> int:
    if isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    return int(n_samples)


def rd_lambda_samples(
    x: ArrayLike,
    n_samples: int,
    seed: int,
    *,
    family: str = "training",
    bound: float = RD_BOUND,
) -> tuple[FloatArray, np.ndarray]:
    """Random reaction coefficients with ``sup |lam| <= bound``, the same on every grid.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    n_samples : int
        Number of functions.
    seed : int
        Seed of ``numpy.random.default_rng``; one seed gives the same functions on any grid.
    family : str
        A family name (see the module documentation), ``"training"`` or ``"held-out"``.
    bound : float
        The sup-norm bound, positive.

    Returns
    -------
    lam : ndarray, shape (n_samples, n)
    families : ndarray of str, shape (n_samples,)
        The family of each sample.

    Raises
    ------
    ValueError
        For a bad grid, count, bound or family.
    """
    grid, _ = check_grid(x)
    count = _check_count(n_samples)
    if not (np.isfinite(bound) and bound > 0):
        raise ValueError(f"bound must be positive and finite, got {bound!r}")
    names, weights = MIXTURES.get(family, ((family,), (1.0,)))
    for name in names:
        _shapes(name, np.zeros((1, 12)), grid[:1])  # rejects unknown names before drawing
    rng = np.random.default_rng(seed)
    choice = rng.choice(len(names), size=count, p=np.asarray(weights) / np.sum(weights))
    params = rng.uniform(size=(count, 12))
    params[:, 3:] = rng.standard_normal((count, 9))  # series coefficients
    radius = bound * rng.uniform(size=count)
    sign = np.where(rng.uniform(size=count) < 0.5, -1.0, 1.0)
    constants = bound * rng.uniform(-1.0, 1.0, size=count)
    lam = np.empty((count, grid.size))
    for index, name in enumerate(names):
        rows = np.flatnonzero(choice == index)
        if rows.size == 0:
            continue
        if name == "constant":
            lam[rows] = constants[rows, None]
            continue
        shape = _shapes(name, params[rows], grid)
        peak = np.max(np.abs(_shapes(name, params[rows], SUP_GRID)), axis=-1, keepdims=True)
        lam[rows] = (sign[rows] * radius[rows])[:, None] * shape / np.maximum(peak, 1e-300)
    return lam, np.asarray(names)[choice]


@dataclass(frozen=True)
class RdKernelData:
    """A labelled data set ``lam -> K`` (:func:`rd_kernel_dataset`).

    Attributes
    ----------
    x : ndarray, shape (n,)
    lam : ndarray, shape (n_samples, n)
    kernel : ndarray, shape (n_samples, n, n)
        Fourth-order labels, zero above the diagonal.
    families : ndarray of str, shape (n_samples,)
    label_error : ndarray, shape (n_checked,)
        Relative L2 error of the first ``n_checked`` labels against a reference on a grid
        four times finer (both Richardson-extrapolated, ``lam`` evaluated exactly).
    seconds : float
        Wall time of the labels (without the check).
    seed : int
    """

    x: FloatArray
    lam: FloatArray
    kernel: FloatArray
    families: np.ndarray
    label_error: FloatArray
    seconds: float
    seed: int
    family: str = field(default="training")


def rd_relative_l2(estimate: ArrayLike, reference: ArrayLike) -> FloatArray:
    """Relative L2 (Frobenius) error over the last two axes."""
    a, b = np.asarray(estimate), np.asarray(reference)
    return np.linalg.norm(a - b, axis=(-2, -1)) / np.linalg.norm(b, axis=(-2, -1))


def _labels(
    x: FloatArray, rows: slice, count: int, seed: int, family: str, bound: float, refine: int
) -> FloatArray:
    """Richardson labels on ``x`` for the draws ``rows`` of ``count``, solved on grids of
    ``refine (n-1) + 1`` and twice as many intervals, ``lam`` evaluated exactly on both."""
    coarse = np.linspace(0.0, 1.0, refine * (x.size - 1) + 1)
    fine = np.linspace(0.0, 1.0, 2 * refine * (x.size - 1) + 1)
    lam_c = rd_lambda_samples(coarse, count, seed, family=family, bound=bound)[0][rows]
    lam_f = rd_lambda_samples(fine, count, seed, family=family, bound=bound)[0][rows]
    kernel = richardson_pide_kernel(
        solve_rd_kernel(lam_c, coarse, estimate=False), solve_rd_kernel(lam_f, fine, estimate=False)
    )
    return kernel[..., ::refine, ::refine]


def rd_kernel_dataset(
    x: ArrayLike,
    n_samples: int,
    seed: int,
    *,
    family: str = "training",
    bound: float = RD_BOUND,
    n_checked: int = 8,
    chunk: int = 64,
) -> RdKernelData:
    """Kernels of random ``lam`` by the fourth-order solver, with their accuracy measured.

    Parameters
    ----------
    x : array_like, shape (n,)
        The grid of the data set (for example ``np.linspace(0, 1, 101)``).
    n_samples : int
        Number of pairs.
    seed : int
        Seed of :func:`rd_lambda_samples`.
    family, bound
        Passed to :func:`rd_lambda_samples`.
    n_checked : int
        How many labels (the first ones) are checked against a grid four times finer.
    chunk : int
        Kernels solved per batch (memory: ``chunk (2n)^2`` floats).

    Returns
    -------
    RdKernelData

    Raises
    ------
    ValueError
        For bad arguments, or a data set above 2 GiB.
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    count = _check_count(n_samples)
    size = count * grid.size**2 * 8
    if size > MAX_DATASET_BYTES:
        raise ValueError(
            f"{count} kernels on {grid.size} points take {size / 1024**3:.1f} GiB, above "
            f"{MAX_DATASET_BYTES / 1024**3:.0f} GiB: build the data set in parts"
        )
    checked = int(n_checked)
    if not 0 <= checked <= count:
        raise ValueError(f"n_checked must be between 0 and n_samples, got {n_checked!r}")
    if isinstance(chunk, bool) or int(chunk) != chunk or chunk < 1:
        raise ValueError(f"chunk must be a positive integer, got {chunk!r}")
    lam, families = rd_lambda_samples(grid, count, seed, family=family, bound=bound)
    kernel = np.empty((count, grid.size, grid.size))
    start = time.perf_counter()
    for first in range(0, count, chunk):  # in chunks, to bound the memory of the fine solves
        rows = slice(first, min(first + chunk, count))
        kernel[rows] = _labels(grid, rows, count, seed, family, bound, 1)
    seconds = time.perf_counter() - start
    if checked:
        reference = _labels(grid, slice(0, checked), count, seed, family, bound, 4)
        label_error = rd_relative_l2(kernel[:checked], reference)
    else:
        label_error = np.empty(0)
    return RdKernelData(
        x=grid,
        lam=lam,
        kernel=kernel,
        families=families,
        label_error=label_error,
        seconds=seconds,
        seed=int(seed),
        family=family,
    )
