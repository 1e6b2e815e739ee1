"""Discretization-error estimates of the 2-D kernel solvers, from the grid of every second point.

A solver of order ``p`` on the grid ``h`` and on the grid ``2 h`` (every second point of the
same grid, the same problem sampled there) gives ``K_h - K_{2h} ~ (2^p - 1) e_h`` in the
asymptotic range, so ``|K_h - K_{2h}| / (2^p - 1)`` estimates the error ``e_h`` of the answer
at a quarter (1-D lattices) or an eighth (row marches) of the solve's cost. Before the
asymptotic range the estimate is rough, but large exactly when the grid does not resolve
the kernel; a coefficient with structure between the coarse points (a spike at one grid
point) changes the coarse problem and is reported too, correctly: the grid cannot tell it
from noise.

:func:`warn_if_unresolved` turns the estimate into the package's
:class:`~nobackstep_tutorial.validation.UnderResolvedWarning`, worded as
:func:`~nobackstep_tutorial.transport.kernels.solve_kernel` words it for the 1-D kernel.
"""

from __future__ import annotations

import math

import numpy as np

from .grids import FloatArray
from .validation import UnderResolvedWarning, warn

WARN_ABOVE = 1e-2
"""The estimated relative error (sup norm, of the answer's size) above which a solver warns."""
TARGET = 1e-3
"""The accuracy that the warning's advice on the number of points aims at."""


def coarse_points(n: int, minimum: int) -> bool:
    """Whether the grid of ``n`` points has a grid of every second point with ``minimum``."""
    return n % 2 == 1 and (n + 1) // 2 >= minimum


def relative_change(fine: FloatArray, coarse: FloatArray, order: int) -> FloatArray:
    """Per kernel (leading axes), ``max |K_h - K_{2h}| / ((2^order - 1) max |K_h|)``.

    ``fine`` has shape ``(..., n, n)``, ``coarse`` the shape ``(..., m, m)`` with
    ``n = 2 m - 1``; kernels that vanish (``max |K_h| = 0``) get 0 where ``coarse`` vanishes
    too, else ``inf``.
    """
    sampled = fine[..., ::2, ::2]
    with np.errstate(over="ignore", invalid="ignore"):
        change = np.max(np.abs(np.tril(sampled - coarse)), axis=(-2, -1)) / (2**order - 1)
        size = np.max(np.abs(np.tril(fine)), axis=(-2, -1))
        estimate = np.where(size > 0, change / np.where(size > 0, size, 1.0), 0.0)
    estimate = np.where((size == 0) & (change > 0), np.inf, estimate)
    return np.where(np.isnan(estimate), np.inf, estimate)


def points_for(n: int, estimate: float, order: int, target: float = TARGET) -> int:
    """The grid size at which an error ``estimate`` on ``n`` points (order ``order``) drops to
    ``target``, from ``e ~ h^order``."""
    if not math.isfinite(estimate) or estimate <= target:
        return n
    factor = (estimate / target) ** (1.0 / order)
    return math.ceil((n - 1) * factor) + 1


COARSE_SOURCE = "estimated from the same solve on every second point"


def warn_if_unresolved(
    estimate: FloatArray,
    n: int,
    method: str,
    order: int,
    what: str,
    stacklevel: int = 3,
    source: str = COARSE_SOURCE,
) -> float:
    """Warn with :class:`~nobackstep_tutorial.validation.UnderResolvedWarning` when the
    worst ``estimate`` exceeds
    :data:`WARN_ABOVE`; return the worst estimate. ``source`` says how it was estimated."""
    worst = float(np.max(estimate, initial=0.0))
    if worst > WARN_ABOVE:
        size = "more than 100 %" if not worst <= 1 else f"about {worst:.1%}"
        needed = points_for(n, worst, order)
        advice = (
            f"n >= {needed:,} points bring it below {TARGET:.1%}"
            if math.isfinite(worst) and worst <= 1
            else "refine the grid several times"
        )
        count = int(np.sum(estimate > WARN_ABOVE))
        batch = f" ({count} of {np.size(estimate)} kernels)" if np.size(estimate) > 1 else ""
        warn(
            f"the grid does not resolve this {what}: on n = {n} points the {method} kernel is "
            f"off by {size} of its size{batch} ({source}); {advice}",
            UnderResolvedWarning,
            stacklevel=stacklevel + 1,
        )
    return worst
