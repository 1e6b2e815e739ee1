"""The learned PIDE kernel operator ``(f, g) -> k`` that checks its own answers.

:func:`~nobackstep_tutorial.learning.pretrained.load_pretrained` returns a
:class:`PideKernelOperator` for every operator of kind ``"kernel2d"`` (``f_to_k``,
``f_to_k_paper``). Called as
``op(f)`` or ``op(f, g)``, it evaluates the network and then, by default, the residual of the
kernel equations at the network's answer on every second grid point
(:func:`~nobackstep_tutorial.pide_check.pide_relative_residual`: one triangular matrix
product per kernel, no solve). The residual estimates the relative error of the answer;
where it exceeds :attr:`PideKernelOperator.residual_tolerance` the answer is not
trustworthy, and the operator warns
(:class:`~nobackstep_tutorial.kernel_check.UntrustedKernelWarning`, the warning of the 1-D
kernel operators too), also replaces those kernels by the solver's (``policy="fallback"``),
or raises (``policy="raise"``). ``check=False`` skips the check, for callers who verify the
answers themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..kernel_check import POLICIES, apply_policy
from ..pide import solve_pide_kernel
from ..pide_check import pide_relative_residual
from .pretrained import LearnedOperator

#: The relative residual above which a learned kernel is reported. It is the accuracy target
#: for f -> k on the held-out families (2e-2); the residual estimates the relative L2 error.
RESIDUAL_TOLERANCE = 2e-2
#: The check's subgrid: every second point (51 of the 101 of f_to_k and f_to_k_paper).
CHECK_STRIDE = 2


@dataclass
class PideKernelOperator(LearnedOperator):
    """A learned ``(f, g) -> k`` for the PIDE, with a run-time check of every answer.

    Call it as ``op(f, g=None, *, check=True, policy="warn")``:

    f : array_like, shape (batch, n, n) or (n, n)
        ``F[..., i, j] = f(x_i, x_j)`` on the operator's grid (entries above the diagonal
        are ignored).
    g : array_like, shape (batch, n) or (n,), optional
        The coefficient of ``u(0, t)``; ``None`` is ``g = 0``. A network trained for
        ``g = 0`` only (``f_to_k_paper``) refuses a non-zero ``g`` with ``ValueError``.
    check : bool
        Compute the kernel-equation residual of every answer (default). ``False`` returns
        the network's answer unchecked.
    policy : {"warn", "fallback", "raise"}
        What to do with a kernel whose relative residual exceeds
        :attr:`PideKernelOperator.residual_tolerance`: emit
        :class:`~nobackstep_tutorial.kernel_check.UntrustedKernelWarning` with the residual
        (``"warn"``), also return :func:`~nobackstep_tutorial.pide.solve_pide_kernel`'s kernel
        in its place (``"fallback"``, which the warning says), or raise ``ValueError``
        (``"raise"``).

    Returns the kernels ``K[..., i, j] = k_hat(x_i, x_j)``, zero above the diagonal, of the
    shape of ``f``. The sup-norm warning of
    :class:`~nobackstep_tutorial.learning.pretrained.LearnedOperator` stays.

    Attributes
    ----------
    residual_tolerance : float
        Relative residual above which an answer is reported (:data:`RESIDUAL_TOLERANCE`).
    check_stride : int
        The check runs on every ``check_stride``-th grid point (:data:`CHECK_STRIDE`; 1: the
        whole grid): the residual on the subgrid estimates the error there, at an eighth of
        the cost for a stride of 2, with the check's own error (fourth order) about
        ``2e-4`` instead of ``1e-5``, far below the tolerance.
    """

    residual_tolerance: float = RESIDUAL_TOLERANCE
    check_stride: int = CHECK_STRIDE

    @property
    def accepts_g(self) -> bool:
        """Whether the network takes ``g`` as a second input."""
        return bool(getattr(self.network, "accepts_g", False))

    def __call__(  # type: ignore[override]
        self,
        f: ArrayLike,
        g: ArrayLike | None = None,
        *,
        check: bool = True,
        policy: str = "warn",
    ) -> np.ndarray:
        """Evaluate and check (see the class documentation)."""
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {policy!r}")
        if not isinstance(check, bool):
            raise ValueError(f"check must be True or False, got {check!r}")
        values = self._prepare(f, "f", 2, self.bound)
        single = values.ndim == 2
        batch_f = values[None] if single else values
        if g is None:
            batch_g = np.zeros(batch_f.shape[:-1])
        else:
            coefficient = self._prepare(g, "g", 1, self.metadata.get("g_bound"))
            if coefficient.shape != values.shape[:-1]:
                raise ValueError(
                    f"g must have shape {values.shape[:-1]} to match f of shape {values.shape}, "
                    f"got {coefficient.shape}"
                )
            batch_g = coefficient[None] if single else coefficient
        if not self.accepts_g and np.any(batch_g != 0.0):
            raise ValueError(
                f"{self.name} was trained for g = 0 only and cannot take a non-zero g; pass "
                "g=None, or use nobackstep_tutorial.solve_pide_kernel(f, x, g=g)"
            )
        inputs = (batch_f, batch_g) if self.accepts_g else (batch_f,)
        output = self.review((batch_f, batch_g), self.evaluate(inputs), check=check, policy=policy)
        return output[0] if single else output

    def review(  # type: ignore[override]
        self,
        inputs: tuple[np.ndarray, ...],
        output: np.ndarray,
        *,
        check: bool = True,
        policy: str = "warn",
    ) -> np.ndarray:
        """Refuse a non-finite answer; then check each kernel's residual (see the class).

        Raises
        ------
        ValueError
            If the network's output has non-finite values, or (``policy="raise"``) if an
            answer fails the check.
        """
        output = np.tril(super().review(inputs, output))
        if not check:
            return output
        f, g = inputs
        step = self.check_stride
        if (self.x.size - 1) % step or (self.x.size - 1) // step < 4:
            step = 1  # the subgrid must be a uniform grid of at least 5 points
        residual = pide_relative_residual(
            output[..., ::step, ::step], f[..., ::step, ::step], self.x[::step], g[..., ::step]
        )
        failing = residual > self.residual_tolerance
        if not np.any(failing):
            return output
        worst = float(np.max(residual))
        message = (
            f"{self.name}: {int(failing.sum())} of {failing.size} kernels fail the "
            f"kernel-equation check, relative residual up to {worst:.3g} (tolerance "
            f"{self.residual_tolerance:.3g}). The residual estimates the relative error of "
            "the learned kernel (within a factor of about 3): this answer is not trustworthy, "
            "and a feedback law built on it may lose the stability that Theorem 4 guarantees "
            "only for small kernel errors"
        )
        return apply_policy(
            message,
            policy,
            output,
            failing,
            lambda: solve_pide_kernel(f[failing], self.x, g=g[failing]),
            replacement="the solver's kernel (solve_pide_kernel)",
            noun="kernels",
            stacklevel=3,
        )
