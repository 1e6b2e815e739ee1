"""A network that corrects a coarse solve of the PIDE kernel: ``PideCorrectionNet``.

The whole-ball operator ``(g, f) -> k`` of Chapter 6 (architecture
``"pide-coarse-correction"``), the two-dimensional counterpart of
:class:`~nobackstep_tutorial.learning.correction_networks.CoarseCorrectionONet`::

    k_hat = G(g, f) + c r_hat(g, f),

where ``G`` is the cheap guess of :func:`~nobackstep_tutorial.pide.coarse.coarse_pide_kernel`
(Romberg extrapolation of trapezoid solves on every fourth and every second point,
interpolated to the full triangle) and ``r_hat`` is a POD network: an MLP reads the plant's
*shape* (``f / s`` and ``g / s`` at the coarse points, ``s = max(sup_T |f|, sup |g|)``), the
coarse solution ``/ s`` and the size ``s``, and returns the coefficients of ``(k - G) / c``
in a POD basis fitted to the training data. The scale ``c`` is ``s`` (``scale="size"``) or
the root mean square of the difference of the two coarse solves (``scale="indicator"``, an
estimate of the guess's error). Either is zero for ``f = 0, g = 0``, which gives
``k_hat = 0`` exactly. With ``use_guess=False`` the same network predicts ``k / s`` from the
plant alone (a plain POD network on the same inputs, the comparison design of Chapter 6).

The recipe and the trainer are in :mod:`~nobackstep_tutorial.learning.f_to_k_ball`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..pide.coarse import (
    COARSE_LEVELS,
    COARSE_STRIDE,
    INTERPOLATION_DEGREE,
    coarse_pide_solution,
    interpolate_triangle,
    triangle_interpolation_matrix,
)
from .networks import MLP, saveable
from .pod_networks import PodDecoder


@saveable("pide-coarse-correction")
class PideCorrectionNet(PodDecoder):
    """``k_hat = G(g, f) + s r_hat``: a learned POD correction to a coarse PIDE solve.

    Parameters
    ----------
    n : int
        Grid points of ``np.linspace(0, 1, n)``.
    stride : int
        Coarsening of the guess and of the sensors (``n - 1`` a multiple of it).
    output_modes : int
        POD modes of the output.
    hidden : sequence of int
        Hidden widths of the MLP.
    activation : str
        Nonlinearity.
    bound : float
        Sup-norm bound of the training ``f`` and ``g`` (scales the size feature).
    use_guess : bool
        ``True``: correct the coarse guess (and read the coarse kernel); ``False``: predict
        ``k / s`` from the plant alone.
    degree : int
        Degree of the guess's interpolation.
    levels : int
        Levels of the coarse solve (2: Romberg on the coarse grid and the one twice as
        fine, see :func:`~nobackstep_tutorial.pide.coarse.coarse_pide_solution`).

    scale : {"size", "indicator"}
        What multiplies the learned correction: ``"size"``, ``s``; ``"indicator"``, the
        root mean square ``d`` of the difference of the two coarse solves (an estimate of
        their error, zero only for a zero plant), so that the correction is as small as the
        guess's error. With ``"indicator"`` the MLP also reads that difference ``/ s``.

    Attributes
    ----------
    accepts_g : bool
        Always ``True``: called as ``network(f, g)``.
    """

    accepts_g = True

    def __init__(
        self,
        *,
        n: int,
        stride: int = COARSE_STRIDE,
        output_modes: int = 120,
        hidden: Sequence[int] = (512, 512),
        activation: str = "silu",
        bound: float = 16.0,
        use_guess: bool = True,
        degree: int = INTERPOLATION_DEGREE,
        levels: int = COARSE_LEVELS,
        scale: str = "size",
    ) -> None:
        super().__init__(n, output_modes, torch.float64)
        triangle_interpolation_matrix(n, stride, degree)  # validates n, stride, degree
        if not (np.isfinite(bound) and bound > 0):
            raise ValueError(f"bound must be positive and finite, got {bound!r}")
        if levels not in (1, 2) or (levels == 2 and stride % 2):
            raise ValueError(f"levels must be 1, or 2 with an even stride; got {levels!r}")
        if scale not in ("size", "indicator") or (scale == "indicator" and levels != 2):
            raise ValueError(f"scale must be 'size', or 'indicator' with levels 2; got {scale!r}")
        self.stride, self.degree, self.levels = int(stride), int(degree), int(levels)
        self.scale = scale
        self.bound, self.use_guess = float(bound), bool(use_guess)
        coarse = (n - 1) // stride + 1
        self.coarse_points = coarse
        coarse_rows, coarse_cols = np.tril_indices(coarse)
        self.register_buffer("sensor_rows", torch.as_tensor(coarse_rows), persistent=False)
        self.register_buffer("sensor_cols", torch.as_tensor(coarse_cols), persistent=False)
        blocks = 1 + int(use_guess) + int(use_guess and scale == "indicator")
        features = coarse_rows.size * blocks + coarse + 1
        self.register_buffer("input_shift", torch.zeros(features))
        self.register_buffer("input_scale", torch.ones(features))
        self.mlp = MLP([features, *hidden, output_modes], activation)

    def sizes(self, f: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """``s = max(sup_T |f|, sup |g|)`` per sample, on the grid (batch, 1)."""
        return torch.maximum(self.triangle(f).abs().amax(1), g.abs().amax(1))[:, None]

    def guess_parts(
        self, f: torch.Tensor, g: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The coarse kernel's triangle entries (with the difference of the two coarse
        solves, for ``scale="indicator"``), the interpolated guess and the correction's
        scale (batch, 1), all float64."""
        size = self.sizes(f, g).to(torch.float64)
        if not self.use_guess:
            empty = f.new_zeros((f.shape[0], 0), dtype=torch.float64)
            return empty, f.new_zeros(f.shape, dtype=torch.float64), size
        grid = np.linspace(0.0, 1.0, self.n)
        f_np = f.detach().to(torch.float64).numpy()
        g_np = g.detach().to(torch.float64).numpy()
        if self.scale == "indicator":
            coarse, difference = coarse_pide_solution(
                f_np, grid, g_np, self.stride, self.levels, return_difference=True
            )
            scale = torch.as_tensor(np.sqrt(np.mean(difference**2, axis=-1)))[:, None]
            coarse_parts = torch.as_tensor(np.concatenate([coarse, difference], axis=-1))
        else:
            coarse = coarse_pide_solution(f_np, grid, g_np, self.stride, self.levels)
            coarse_parts, scale = torch.as_tensor(coarse), size
        guess = interpolate_triangle(coarse, self.n, self.stride, self.degree)
        return coarse_parts, torch.as_tensor(guess), scale

    def features(self, f: torch.Tensor, g: torch.Tensor, coarse: torch.Tensor) -> torch.Tensor:
        """The MLP's raw input: ``f / s`` and ``g / s`` at the sensors, the coarse parts of
        :meth:`guess_parts` ``/ s`` and the size feature ``2 s / B - 1``."""
        size = self.sizes(f, g).to(torch.float64)
        scale = size.clamp_min(1e-300)
        s = self.stride
        f_c = f[:, ::s, ::s].to(torch.float64)[:, self.sensor_rows, self.sensor_cols]
        parts = [f_c / scale, g[:, ::s].to(torch.float64) / scale]
        if self.use_guess:
            parts.append(coarse / scale)
        parts.append(2.0 * size / self.bound - 1.0)
        return torch.cat(parts, dim=1)

    def fit_normalization(self, features: torch.Tensor) -> None:
        """Standardize the MLP's inputs with the statistics of the training features."""
        with torch.no_grad():
            self.input_shift.copy_(features.mean(0).float())
            self.input_scale.copy_(features.std(0).clamp_min(1e-6).float())

    def branch(self, features: torch.Tensor) -> torch.Tensor:
        """Normalized POD coefficients (float64) from the raw features."""
        inputs = ((features - self.input_shift) / self.input_scale).float()
        return self.mlp(inputs).to(torch.float64)

    def forward(self, f: torch.Tensor, g: torch.Tensor | None = None) -> torch.Tensor:
        """Kernels (batch, n, n), zero above the diagonal, for ``f`` (batch, n, n), ``g``."""
        if f.ndim != 3 or f.shape[1:] != (self.n, self.n):
            raise ValueError(f"f must have shape (batch, {self.n}, {self.n}), got {tuple(f.shape)}")
        if g is None:
            g = f.new_zeros(f.shape[:2])
        if g.shape != f.shape[:2]:
            raise ValueError(f"g must have shape {tuple(f.shape[:2])}, got {tuple(g.shape)}")
        coarse, guess, scale = self.guess_parts(f, g)
        correction = self.decode(self.branch(self.features(f, g, coarse)))
        return guess + scale[:, :, None] * correction
