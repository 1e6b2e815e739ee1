"""Training data for the kernel operator: Chebyshev recirculations and their kernels.

The paper's data set draws ``gamma ~ U(2, 10)`` and pairs ``beta = 6 cos(gamma arccos x)``
with its backstepping kernel. The labels here come from the fourth-order solver
(``solve_kernel(..., "richardson")``), and a thousand of them take about a second, so the data
set is regenerated from its seed whenever it is needed instead of being stored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .grids import FloatArray, check_grid
from .kernels import KernelMethod, solve_kernel
from .plants import PAPER_AMPLITUDE, chebyshev_beta

PAPER_GAMMA_RANGE: tuple[float, float] = (2.0, 10.0)


@dataclass(frozen=True)
class KernelDataset:
    """Pairs ``(beta_i, k_i)`` on one grid.

    Attributes
    ----------
    x : ndarray, shape (n,)
        The grid.
    gamma : ndarray, shape (samples,)
        The Chebyshev frequencies.
    amplitude : float
        The amplitude (sup norm) of every ``beta``.
    beta : ndarray, shape (samples, n)
        Recirculation coefficients.
    kernel : ndarray, shape (samples, n)
        Their kernels.
    """

    x: FloatArray
    gamma: FloatArray
    amplitude: float
    beta: FloatArray
    kernel: FloatArray

    def __len__(self) -> int:
        return int(self.gamma.size)

    def subset(self, index: slice | np.ndarray) -> KernelDataset:
        """The samples selected by ``index``."""
        return KernelDataset(
            self.x, self.gamma[index], self.amplitude, self.beta[index], self.kernel[index]
        )

    def split(self, n_train: int) -> tuple[KernelDataset, KernelDataset]:
        """The first ``n_train`` samples and the rest (the draws are already random)."""
        if not 0 < n_train < len(self):
            raise ValueError(f"n_train must be between 1 and {len(self) - 1}, got {n_train}")
        return self.subset(slice(0, n_train)), self.subset(slice(n_train, None))

    def tensors(self, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
        """``beta`` and ``kernel`` as torch tensors."""
        return (
            torch.as_tensor(self.beta, dtype=dtype),
            torch.as_tensor(self.kernel, dtype=dtype),
        )


def kernel_dataset(
    samples: int,
    *,
    n: int = 1001,
    gamma_range: tuple[float, float] = PAPER_GAMMA_RANGE,
    amplitude: float = PAPER_AMPLITUDE,
    seed: int = 0,
    method: KernelMethod = "richardson",
) -> KernelDataset:
    """Draw ``gamma ~ U(gamma_range)`` and solve for the kernels of ``amplitude T_gamma``.

    Parameters
    ----------
    samples : int
        Number of pairs.
    n : int
        Grid size.
    gamma_range : (float, float)
        Bounds of the uniform distribution of ``gamma``.
    amplitude : float
        Amplitude of ``beta``.
    seed : int
        Seed of ``numpy.random.default_rng``.
    method : str
        Kernel solver (default the fourth-order ``"richardson"``).

    Returns
    -------
    KernelDataset

    Raises
    ------
    ValueError
        For fewer than one sample or an empty or reversed ``gamma_range``.
    """
    if samples < 1:
        raise ValueError(f"samples must be positive, got {samples}")
    low, high = (float(v) for v in gamma_range)
    if not (np.isfinite(low) and np.isfinite(high) and low < high):
        raise ValueError(f"gamma_range must be (low, high) with low < high, got {gamma_range}")
    x, _ = check_grid(np.linspace(0.0, 1.0, n))
    gamma = np.random.default_rng(seed).uniform(low, high, samples)
    beta = chebyshev_beta(x, gamma, amplitude)
    return KernelDataset(x, gamma, float(amplitude), beta, solve_kernel(beta, x, method))


def label_error(dataset: KernelDataset, refine: int = 4) -> FloatArray:
    """Relative L2 error of each label against the same solver on a ``refine`` times finer grid.

    Parameters
    ----------
    dataset : KernelDataset
        Labels to check (computed with the fourth-order solver).
    refine : int
        Refinement factor of the reference grid.

    Returns
    -------
    ndarray, shape (samples,)
    """
    n = dataset.x.size
    fine = np.linspace(0.0, 1.0, refine * (n - 1) + 1)
    beta = chebyshev_beta(fine, dataset.gamma, dataset.amplitude)
    reference = solve_kernel(beta, fine, "richardson")[:, ::refine]
    difference = np.linalg.norm(dataset.kernel - reference, axis=1)
    return difference / np.linalg.norm(reference, axis=1)
