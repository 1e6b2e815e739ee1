"""The network of the 2x2 operators: two DeepONets, one per kernel, read at any location.

:class:`Coeffs2x2DeepONet` (architecture ``"coeffs2x2-deeponet"``) maps the normalized
coefficients of a 2x2 plant (:func:`~nobackstep_tutorial.hyperbolic2x2.ball.normalize_2x2`)
at ``sensors`` evenly spaced points, and ``q``, to ``K_vu`` and ``K_vv`` at given locations:
``xi`` for the gains ``K(1, xi)`` (``dimension=1``), ``(x, xi)`` for the kernels on the
triangle (``dimension=2``). Its two
:class:`~nobackstep_tutorial.learning.networks.DeepONet` s share the branch input; their
trunks read the location mapped to ``[-1, 1]`` through
:class:`~nobackstep_tutorial.learning.networks.FourierFeatures`, so an operator built on it
answers on any grid. It lives apart from its data and trainer
(:mod:`~nobackstep_tutorial.learning.coeffs_to_k2x2`) so that the registry of saveable
classes can import it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.interpolate import CubicSpline
from torch import nn

from ..hyperbolic2x2.coarse import CoarseGuess
from .networks import DeepONet, FourierFeatures, saveable


def sensor_values(values: np.ndarray, sensors: int) -> np.ndarray:
    """``values (batch, n)`` on ``linspace(0, 1, n)`` at ``sensors`` evenly spaced points.

    The grid's own points where ``n - 1`` is a multiple of ``sensors - 1``; the cubic spline
    through the values elsewhere (an error of order ``h^4``).
    """
    n = values.shape[-1]
    if (n - 1) % (sensors - 1) == 0:
        return values[..., :: (n - 1) // (sensors - 1)]
    grid = np.linspace(0.0, 1.0, n)
    return CubicSpline(grid, values, axis=-1)(np.linspace(0.0, 1.0, sensors))


@saveable("coeffs2x2-deeponet")
class Coeffs2x2DeepONet(nn.Module):
    """``(lam, mu, c1, c2, q) -> (K_vu, K_vv)`` at given locations (module notes).

    Parameters
    ----------
    sensors : int
        Sensors per coefficient; the branch reads ``4 sensors + 1`` numbers.
    dimension : int
        1: the locations are ``xi`` (gains); 2: ``(x, xi)`` (kernels).
    branch, trunk : sequence of int
        Hidden widths of the branch and trunk networks.
    latent : int
        Width ``p`` of each DeepONet's inner product.
    frequencies : int
        Fourier features of each location coordinate.
    activation : str
        Nonlinearity of all networks.
    guess_points : int
        0: the network answers alone. Otherwise it corrects the coarse solves
        (:mod:`~nobackstep_tutorial.hyperbolic2x2.coarse`): the branch also reads the finer
        solve's gains on ``guess_points`` points over their root mean square, and the
        difference of the two solves' gains over its own, and the answer is the prolonged
        finer solve plus the estimated size of its error times the network's output
        (:meth:`compose`).
    """

    def __init__(
        self,
        *,
        sensors: int = 21,
        dimension: int = 1,
        branch: Sequence[int] = (256, 256),
        trunk: Sequence[int] = (128, 128),
        latent: int = 96,
        frequencies: int = 6,
        activation: str = "silu",
        guess_points: int = 0,
    ) -> None:
        super().__init__()
        if dimension not in (1, 2):
            raise ValueError(f"dimension must be 1 or 2, got {dimension!r}")
        if sensors < 2:
            raise ValueError(f"sensors must be at least 2, got {sensors!r}")
        if guess_points < 0 or guess_points == 1:
            raise ValueError(f"guess_points must be 0 or at least 2, got {guess_points!r}")
        self.sensors = int(sensors)
        self.dimension = int(dimension)
        self.guess_points = int(guess_points)
        self.features = FourierFeatures(frequencies)
        branch_layers = [4 * self.sensors + 1 + 4 * self.guess_points, *branch, latent]
        trunk_layers = [self.features.output_dimension(self.dimension), *trunk, latent]
        self.vu = DeepONet(branch_layers, trunk_layers, activation)
        self.vv = DeepONet(branch_layers, trunk_layers, activation)

    def branch_input(
        self,
        lam: np.ndarray,
        mu: np.ndarray,
        c1: np.ndarray,
        c2: np.ndarray,
        q: np.ndarray,
        guess: CoarseGuess | None = None,
    ) -> torch.Tensor:
        """The branch's input from normalized coefficients ``(batch, n)`` and ``q (batch,)``
        (and, for a correction network, their coarse solve)."""
        parts = [sensor_values(a, self.sensors) for a in (lam, mu, c1, c2)]
        parts.append(np.asarray(q, float).reshape(-1, 1))
        if self.guess_points:
            if guess is None:
                raise ValueError("a correction network needs the coarse guess")
            for values, size in ((guess.gains, guess.scale),
                                 (guess.difference, 3 * guess.error_scale)):
                shape = values / np.maximum(size, 1e-300)[:, None, None]
                parts.append(sensor_values(shape, self.guess_points).reshape(len(shape), -1))
        return torch.as_tensor(np.concatenate(parts, axis=1), dtype=self.vu.bias.dtype)

    def compose(
        self,
        guess: CoarseGuess | None,
        output: np.ndarray,
        n: int,
        first: np.ndarray | None = None,
    ) -> np.ndarray:
        """The answer on ``n`` points from the network's ``output`` (float64, gains
        ``(batch, 2, n)`` or kernels ``(batch, 2, n, n)``): the output itself, or for a
        correction network the prolonged finer coarse solve (``first``, when the caller
        has it) plus the estimated size of its error times the output."""
        if not self.guess_points:
            return output
        if guess is None:
            raise ValueError("a correction network needs the coarse guess")
        # [compose]
        # the finer coarse solve on the caller's grid, plus the network's output in the
        # unit of that solve's estimated error, sigma
        if first is None:
            first = guess.prolonged_gains(n) if self.dimension == 1 else guess.prolonged_kernels(n)
        sigma = guess.error_scale.reshape(-1, *([1] * (output.ndim - 1)))
        return first + sigma * output
        # [end compose]

    def basis(self, locations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both trunks' outputs at ``locations (q, dimension)`` in ``[0, 1]``."""
        embedded = self.features(2.0 * locations - 1.0)
        return self.vu.trunk(embedded), self.vv.trunk(embedded)

    def forward(
        self,
        sensors: torch.Tensor,
        locations: torch.Tensor | None = None,
        *,
        basis: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """``(batch, 2, q)``: ``K_vu`` and ``K_vv`` at ``locations (q, dimension)`` in [0, 1]
        (or at the locations of trunk outputs computed beforehand by :meth:`basis`)."""
        if basis is None:
            if locations is None:
                raise ValueError("give the locations or the basis values")
            basis = self.basis(locations)
        return torch.stack(
            [self.vu(sensors, basis=basis[0]), self.vv(sensors, basis=basis[1])], dim=1
        )
