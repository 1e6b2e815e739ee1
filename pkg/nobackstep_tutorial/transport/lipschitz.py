"""How Lipschitz the kernel operator ``K: beta -> k`` really is, measured on the grid.

Lemma 1 of the paper bounds ``||K(beta1) - K(beta2)|| / ||beta1 - beta2||`` (sup norms) by
``e^{3B}`` on ``||beta|| <= B``. This module measures that ratio: for random pairs
(:func:`random_pair_ratios`) and for the worst pairs that projected gradient ascent through
the differentiable solver can find (:func:`worst_case_lipschitz`). It also computes the
iteration the proof uses for ``k1 - k2`` (:func:`difference_terms`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid, check_values, convolve
from ..plants import random_smooth_functions
from .kernels import solve_kernel
from .torch_kernels import solve_kernel_torch


def _checked_pair(beta1: ArrayLike, beta2: ArrayLike, x: ArrayLike):
    grid, h = check_grid(x)
    first = check_values(beta1, grid, "beta1")
    second = check_values(beta2, grid, "beta2")
    if first.shape != second.shape:
        raise ValueError(
            f"beta1 and beta2 must have the same shape, got {first.shape} and {second.shape}"
        )
    return grid, h, first, second


def difference_terms(beta1: ArrayLike, beta2: ArrayLike, x: ArrayLike, n_terms: int) -> FloatArray:
    """The proof's iteration for ``k1 - k2``.

    ``dk^0 = -dbeta + dbeta * k2`` and ``dk^(m+1) = beta1 * dk^m``. Since
    ``k1 - k2 = beta1 * (k1 - k2) - dbeta + dbeta * k2`` with ``dbeta = beta1 - beta2``, the
    terms sum to ``K(beta1) - K(beta2)``. Convolutions use the trapezoid rule and ``k2`` is the
    trapezoid kernel, so the sum converges to the difference of the trapezoid kernels.

    Parameters
    ----------
    beta1, beta2 : array_like, shape (n,) or (batch, n)
        The two coefficients on the grid.
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    n_terms : int
        Number of terms, at least 1.

    Returns
    -------
    ndarray, shape (n_terms, n) or (n_terms, batch, n)

    Raises
    ------
    ValueError
        For a bad grid, mismatched or non-finite inputs, or ``n_terms < 1``.
    """
    grid, h, first, second = _checked_pair(beta1, beta2, x)
    if isinstance(n_terms, bool) or int(n_terms) != n_terms or n_terms < 1:
        raise ValueError(f"n_terms must be a positive integer, got {n_terms!r}")
    delta = first - second
    terms = np.empty((int(n_terms), *first.shape))
    terms[0] = -delta + convolve(delta, solve_kernel(second, grid), h)
    for m in range(1, int(n_terms)):
        terms[m] = convolve(first, terms[m - 1], h)
    return terms


def kernel_ratio(beta1: ArrayLike, beta2: ArrayLike, x: ArrayLike) -> FloatArray | float:
    """``||K(beta1) - K(beta2)||_inf / ||beta1 - beta2||_inf``, sup norms over the grid.

    Parameters
    ----------
    beta1, beta2 : array_like, shape (n,) or (batch, n)
        Pairs of coefficients; each pair must differ somewhere.
    x : array_like, shape (n,)
        Uniform grid on [0, 1].

    Returns
    -------
    float or ndarray, shape (batch,)

    Raises
    ------
    ValueError
        For bad input or a pair with ``beta1 == beta2``.
    """
    grid, _, first, second = _checked_pair(beta1, beta2, x)
    separation = np.max(np.abs(first - second), axis=-1)
    if np.any(separation == 0):
        raise ValueError("beta1 and beta2 must differ: the ratio is undefined for equal pairs")
    change = np.max(np.abs(solve_kernel(first, grid) - solve_kernel(second, grid)), axis=-1)
    ratio = change / separation
    return float(ratio) if np.ndim(ratio) == 0 else ratio


def random_pair_ratios(
    B: float,
    x: ArrayLike,
    n_pairs: int,
    rng: np.random.Generator | int,
    *,
    kind: str = "chebyshev",
    separation: float | None = None,
) -> FloatArray:
    """Kernel ratios of random smooth pairs with ``||beta1||, ||beta2|| <= B``.

    Parameters
    ----------
    B : float
        Bound on the sup norms, positive.
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    n_pairs : int
        Number of pairs.
    rng : numpy.random.Generator or int
        Random generator or seed.
    kind : {"chebyshev", "fourier"}
        Basis of :func:`~nobackstep_tutorial.plants.random_smooth_functions`.
    separation : float, optional
        ``None``: two independent functions, sup norms uniform in ``[0, B]``. A number: a
        random ``beta1`` plus a random perturbation of that sup norm, clipped back to
        ``[-B, B]`` (close pairs, which probe the derivative of ``K``).

    Returns
    -------
    ndarray, shape (n_pairs,)
        The ratios of :func:`kernel_ratio`.
    """
    if not (np.isfinite(B) and B > 0):
        raise ValueError(f"B must be positive and finite, got {B!r}")
    generator = np.random.default_rng(rng)
    grid, _ = check_grid(x)
    norms = generator.uniform(0.0, B, n_pairs)
    beta1 = random_smooth_functions(grid, n_pairs, norms, generator, kind=kind)
    if separation is None:
        norms2 = generator.uniform(0.0, B, n_pairs)
        beta2 = random_smooth_functions(grid, n_pairs, norms2, generator, kind=kind)
    else:
        if not (np.isfinite(separation) and separation > 0):
            raise ValueError(f"separation must be positive and finite, got {separation!r}")
        step = random_smooth_functions(grid, n_pairs, separation, generator, kind=kind)
        beta2 = np.clip(beta1 + step, -B, B)
    return kernel_ratio(beta1, beta2, grid)


@dataclass(frozen=True)
class WorstCase:
    """The result of :func:`worst_case_lipschitz`.

    Attributes
    ----------
    ratio : float
        The largest ratio found.
    beta1, beta2 : ndarray, shape (n,)
        The pair that attains it (both inside ``[-B, B]``).
    history : ndarray, shape (steps + 1, restarts)
        The ratio ``||K(beta1) - K(beta2)|| / ||beta1 - beta2||`` of every restart after
        every step (row 0: the random start); NaN where a restart's ``d`` collapsed to zero.
    """

    ratio: float
    beta1: FloatArray
    beta2: FloatArray
    history: FloatArray


def _pair(center: torch.Tensor, direction: torch.Tensor, separation: float):
    half = 0.5 * separation * direction
    return center + half, center - half


def worst_case_lipschitz(
    B: float,
    x: ArrayLike,
    *,
    separation: float | None = None,
    restarts: int = 8,
    steps: int = 150,
    learning_rate: float = 0.05,
    seed: int = 0,
    threads: int = 1,
) -> WorstCase:
    """Search for the pair ``||beta1||, ||beta2|| <= B`` with the largest kernel ratio.

    The pair is ``beta1 = c + s d / 2``, ``beta2 = c - s d / 2`` with ``s = separation``,
    ``|c| <= B - s / 2`` and ``|d| <= 1`` pointwise, so that both functions lie in
    ``[-B, B]`` and ``||beta1 - beta2|| = s ||d|| <= s``. Adam ascends
    ``||K(beta1) - K(beta2)|| / s`` through
    :func:`~nobackstep_tutorial.transport.torch_kernels.solve_kernel_torch`. That objective is a
    lower
    bound of the ratio of :func:`kernel_ratio` and equals it once ``||d|| = 1``; unlike the
    ratio it is not invariant under scaling ``d``, so the ascent drives ``d`` to the edge of
    its box instead of wandering along the invariant direction. After every step ``c`` and
    ``d`` are clipped back to their boxes (exact projections). The step sizes decay to zero
    on a cosine schedule. Every restart starts from random smooth functions.

    Parameters
    ----------
    B : float
        Bound on both sup norms, positive.
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    separation : float, optional
        ``s``; default ``1e-4 B``. Small values probe the derivative of ``K``.
    restarts : int
        Independent starts, optimized together as a batch.
    steps : int
        Adam steps.
    learning_rate : float
        Adam step for ``d``; the step for ``c`` is ``learning_rate * B``.
    seed : int
        Seed of the random starts.
    threads : int
        Torch intra-op threads during the search (restored afterwards). The tensors are
        small, and one thread is fastest; on a loaded machine two threads can be tens of
        times slower.

    Returns
    -------
    WorstCase

    Raises
    ------
    ValueError
        For a bad grid, ``B <= 0``, a separation outside ``(0, 2B]``, or bad counts.
    """
    grid, h = check_grid(x)
    if not (np.isfinite(B) and B > 0):
        raise ValueError(f"B must be positive and finite, got {B!r}")
    scale = 1e-4 * B if separation is None else float(separation)
    if not (np.isfinite(scale) and 0 < scale <= 2 * B):
        raise ValueError(f"separation must lie in (0, 2B] = (0, {2 * B:.4g}], got {separation!r}")
    if restarts < 1 or steps < 0 or threads < 1:
        raise ValueError(
            f"need restarts >= 1, steps >= 0 and threads >= 1, got {restarts}, {steps}, {threads}"
        )
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _ascend(B, grid, h, scale, restarts, steps, learning_rate, seed)
    finally:
        torch.set_num_threads(previous_threads)


def _ascend(
    B: float,
    grid: FloatArray,
    h: float,
    scale: float,
    restarts: int,
    steps: int,
    learning_rate: float,
    seed: int,
) -> WorstCase:
    generator = np.random.default_rng(seed)
    start = random_smooth_functions(grid, restarts, generator.uniform(0, B, restarts), generator)
    turn = random_smooth_functions(grid, restarts, 1.0, generator)
    center = torch.tensor(start, requires_grad=True)
    direction = torch.tensor(turn, requires_grad=True)
    optimizer = torch.optim.Adam(
        [
            {"params": [center], "lr": learning_rate * B},
            {"params": [direction], "lr": learning_rate},
        ]
    )

    def project() -> None:
        with torch.no_grad():
            center.clamp_(-(B - scale / 2), B - scale / 2)
            direction.clamp_(-1.0, 1.0)

    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, max(steps, 1))
    project()
    history = np.empty((steps + 1, restarts))
    best_ratio, best_pair = -np.inf, (start[0], start[0])
    for step in range(steps + 1):
        optimizer.zero_grad()
        beta1, beta2 = _pair(center, direction, scale)
        kernels = solve_kernel_torch(torch.stack([beta1, beta2]), h)
        change = (kernels[0] - kernels[1]).abs().amax(-1)
        distance = (beta1 - beta2).abs().amax(-1)
        values = (change / distance).detach().numpy()
        values = np.where(distance.detach().numpy() > 0, values, np.nan)  # d = 0: no pair
        history[step] = values
        top = int(np.nanargmax(values)) if np.isfinite(values).any() else 0
        if values[top] > best_ratio:
            best_ratio = float(values[top])
            best_pair = (beta1[top].detach().numpy().copy(), beta2[top].detach().numpy().copy())
        if step == steps:
            break
        # Adam normalizes every coordinate, and each belongs to one restart: no log needed.
        (-change.sum() / scale).backward()
        optimizer.step()
        schedule.step()
        project()
    return WorstCase(ratio=best_ratio, beta1=best_pair[0], beta2=best_pair[1], history=history)
