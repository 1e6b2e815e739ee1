"""Kernel maps for the adaptive loop: the solver or a callable, timed and checked at run time.

An adaptive controller computes a kernel from its current estimate at (almost) every step.
:class:`CheckedKernelMap` wraps whatever computes it, the package's solver or a learned
operator, so that the loop can rely on its output: it refuses a wrong shape or non-finite
values with a ``ValueError`` that says when it happened, measures the time spent, records the
warnings a learned operator emits, and computes the run-time residual of every kernel
(:func:`~nobackstep_tutorial.transport.stability.kernel_residual`), the quantity that the stability
theorem of Chapter 7 asks to stay small.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, convolve, integrate
from ..transport.kernels import solve_kernel
from ..validation import as_real_array, recording_warnings, warn

KernelMap = Callable[[FloatArray], ArrayLike]


class CheckedKernelMap:
    """A kernel map ``beta_hat -> k_hat`` with timing, validation and the run-time residual.

    Parameters
    ----------
    kernel_map : "solver" or callable
        ``"solver"``: :func:`~nobackstep_tutorial.transport.kernels.solve_kernel` (trapezoid). A
        callable is called on a copy of the estimate; the package's warnings it emits (a
        learned operator's :class:`~nobackstep_tutorial.transport.check.UntrustedKernelWarning`
        and out-of-distribution warnings) are recorded and counted instead of being shown at
        every call (:meth:`report_warnings` shows each once). Recording uses
        :func:`~nobackstep_tutorial.validation.recording_warnings`, private to the thread, and
        leaves the process's warning filters alone; other warnings pass through as usual.
    x : ndarray, shape (n,)
        The grid (already checked).
    check : bool
        Compute the residual ``k_hat + beta_hat - beta_hat * k_hat`` of every kernel.

    Attributes
    ----------
    times, residual, residual_sup : list of float
        When each kernel was computed, and the L2 and sup norms of its residual (NaN
        without the check).
    seconds, check_seconds : float
        Wall time spent in the map and in the check.
    """

    def __init__(self, kernel_map: str | KernelMap, x: FloatArray, check: bool) -> None:
        if isinstance(kernel_map, str):
            if kernel_map != "solver":
                raise ValueError(
                    f"kernel_map must be 'solver' or a callable beta_hat -> k_hat, "
                    f"got {kernel_map!r}"
                )
            self.map: KernelMap = lambda beta_hat: solve_kernel(beta_hat, x)
            self.capture = False
        elif callable(kernel_map):
            self.map, self.capture = kernel_map, True
        else:
            raise ValueError(
                f"kernel_map must be 'solver' or a callable beta_hat -> k_hat, got {kernel_map!r}"
            )
        self.x, self.check = x, check
        self.times: list[float] = []
        self.residual: list[float] = []
        self.residual_sup: list[float] = []
        self.seconds = 0.0
        self.check_seconds = 0.0
        self.warned: dict[tuple[type[Warning], str], int] = {}
        self.h = float(x[1] - x[0])

    def __call__(self, beta_hat: FloatArray, t: float) -> FloatArray:
        """The kernel of ``beta_hat`` at time ``t`` (used in error messages), checked.

        Raises
        ------
        ValueError
            If the map returns the wrong shape or non-finite values.
        """
        start = time.perf_counter()
        if self.capture:
            with recording_warnings() as caught:
                result = self.map(beta_hat.copy())
            for key in caught:
                self.warned[key] = self.warned.get(key, 0) + 1
        else:
            result = self.map(beta_hat)
        self.seconds += time.perf_counter() - start
        kernel = as_real_array(result, f"kernel_map's answer at t = {t:.6g}")
        if kernel.shape != self.x.shape:
            raise ValueError(
                f"kernel_map returned shape {kernel.shape} at t = {t:.6g}; "
                f"expected the grid's shape {self.x.shape}"
            )
        if not np.all(np.isfinite(kernel)):
            raise ValueError(f"kernel_map returned non-finite values at t = {t:.6g}")
        self.times.append(t)
        if self.check:
            start = time.perf_counter()
            # kernel_residual without re-validating the grid and the arrays at every step
            with np.errstate(over="ignore"):  # a huge residual is recorded as inf
                delta = kernel + beta_hat - convolve(beta_hat, kernel, self.h)
                self.residual.append(float(np.sqrt(integrate(delta**2, self.h))))
            self.residual_sup.append(float(np.max(np.abs(delta))))
            self.check_seconds += time.perf_counter() - start
        else:
            self.residual.append(math.nan)
            self.residual_sup.append(math.nan)
        return kernel

    def report_warnings(self) -> tuple[tuple[str, str, int], ...]:
        """Re-emit each distinct warning once; return (category, message, count) triples."""
        for (category, message), count in self.warned.items():
            warn(f"{message} [kernel_map warned {count} times in this run]", category, stacklevel=3)
        return tuple((c.__name__, m, n) for (c, m), n in self.warned.items())
