"""Adaptive backstepping: the plant's ``beta`` unknown, its kernel recomputed as it is learned.

The plant ``u_t = u_x + beta(x) u(0, t)``, ``u(1, t) = U(t)`` is run with the feedback
``U = integral_0^1 k_hat(1 - y) u(y, t) dy``, where ``k_hat(t)`` is the kernel of the current
estimate ``beta_hat(t)``: certainty equivalence. The estimate follows one of the update laws
of :mod:`nobackstep_tutorial.adaptive.laws` (the passive identifier or the Lyapunov design),
and the kernel comes from a *kernel map* ``beta_hat -> k_hat``: the package's second-order
solver, or any callable such as a learned operator. This is the use case that motivates
learning the kernel operator: the kernel must be recomputed whenever the estimate changes.

The plant itself is stepped by :func:`nobackstep_tutorial.transport.simulate.simulate` (exact
transport
along characteristics for ``dt = dx``, trapezoid rule for the recirculation), run in segments
with the adaptive loop as its ``controller``: at every new time the loop receives the new
interior state, advances the estimate, recomputes the kernel and returns the control.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid, check_values, integrate, trapezoid_weights
from ..transport.kernels import solve_kernel
from ..transport.simulate import check_time_step, simulate
from ..validation import real_number
from .kernel_maps import CheckedKernelMap, KernelMap
from .laws import LyapunovLaw, PassiveIdentifier

DESIGNS: tuple[str, ...] = ("passive", "lyapunov")
DEFAULT_GAINS: dict[str, float] = {"passive": 10.0, "lyapunov": 0.5}
MAX_STEPS = 5_000_000  # about an hour of simulation here: beyond it, ask for a coarser grid
MAX_STORED_BYTES = 2**30  # the stored snapshots (four arrays of nt x n floats)
# The Lyapunov law's norm integral e^{cx} w^2 must stay a float: e^c below 1e130 or so.
MAX_WEIGHT = 300.0
# The update laws square the state (its norm): a larger initial state overflows them.
MAX_INITIAL_STATE = 1e100
SEGMENT_STEPS = 500  # plant steps per call of simulate (bounds its own storage)


@dataclass(frozen=True)
class AdaptiveTrajectory:
    """An adaptive closed-loop run, stored every ``store_every`` steps.

    Attributes
    ----------
    t : ndarray, shape (nt,)
        Stored times, from 0 to the final time.
    x : ndarray, shape (n,)
        Spatial grid.
    u : ndarray, shape (nt, n)
        Plant state, ``u[i, j] = u(x_j, t_i)``.
    beta_hat : ndarray, shape (nt, n)
        The estimate at the stored times.
    kernel : ndarray, shape (nt, n)
        The kernel in use at the stored times.
    u_hat : ndarray, shape (nt, n), or None
        The passive identifier's observer state (``None`` for the Lyapunov design).
    beta : ndarray, shape (n,)
        The plant's true coefficient (unknown to the controller).
    kernel_t : ndarray, shape (nk,)
        Times at which the kernel was computed (``0`` and every ``kernel_every`` steps).
    residual : ndarray, shape (nk,)
        L2 norm of the run-time residual ``delta_hat = k_hat + beta_hat - beta_hat * k_hat``
        of each computed kernel (the kernel-equation residual at the estimate; NaN when the
        check was off).
    residual_sup : ndarray, shape (nk,)
        Its sup norm.
    kernel_seconds : float
        Wall time spent in the kernel map.
    check_seconds : float
        Wall time spent computing the residuals.
    wall_seconds : float
        Wall time of the whole run.
    kernel_warnings : tuple of (str, str, int)
        Warnings the kernel map emitted: (category, message, count), each distinct one
        re-emitted once at the end of the run.
    design : str
        ``"passive"`` or ``"lyapunov"``.
    gain, damping, weight, bound : float
        The law's parameters (``damping`` is used by the passive design, ``weight`` by the
        Lyapunov design).
    dt : float
        Time step.
    kernel_every : int or None
        Kernel recomputed every ``kernel_every`` steps; ``None``: frozen at ``t = 0``.
    """

    t: FloatArray
    x: FloatArray
    u: FloatArray
    beta_hat: FloatArray
    kernel: FloatArray
    u_hat: FloatArray | None
    beta: FloatArray
    kernel_t: FloatArray
    residual: FloatArray
    residual_sup: FloatArray
    kernel_seconds: float
    check_seconds: float
    wall_seconds: float
    kernel_warnings: tuple[tuple[str, str, int], ...]
    design: str
    gain: float
    damping: float
    weight: float
    bound: float
    dt: float
    kernel_every: int | None

    @property
    def U(self) -> FloatArray:  # noqa: N802 - the paper's symbol for the control
        """Boundary control ``U(t_i) = u(1, t_i)``, shape (nt,)."""
        return self.u[:, -1]

    @property
    def kernel_calls(self) -> int:
        """How many kernels were computed."""
        return int(self.kernel_t.size)

    def l2(self) -> FloatArray:
        """Spatial L2 norm ``||u(t_i)||``, shape (nt,)."""
        return np.sqrt(integrate(self.u**2, float(self.x[1] - self.x[0])))

    def estimate_error(self) -> FloatArray:
        """``||beta - beta_hat(t_i)||_L2``, shape (nt,)."""
        return np.sqrt(integrate((self.beta - self.beta_hat) ** 2, float(self.x[1] - self.x[0])))

    def kernel_error(self) -> FloatArray:
        """``||k - k_hat(t_i)||_inf`` against the true plant's kernel (solver), shape (nt,)."""
        exact = solve_kernel(self.beta, self.x)
        return np.max(np.abs(exact - self.kernel), axis=1)


def _check_positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        real_number(value, name)  # raises, naming the argument
    number = float(value)
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        need = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be {need} and finite, got {value}")
    return number


def _check_every(value: int | None, name: str, *, allow_none: bool) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        extra = " or None" if allow_none else ""
        raise ValueError(f"{name} must be a positive integer{extra}, got {value!r}")
    return int(value)


class AdaptiveController:
    """The controller that :func:`simulate_adaptive` hands to the plant simulator.

    The simulator is :func:`~nobackstep_tutorial.transport.simulate.simulate`; at every new time the
    controller advances the estimate with the update law, recomputes the kernel
    when due, returns the certainty-equivalence control ``U = integral k_hat(1 - y) u(y) dy``
    (the trapezoid rule, as :func:`~nobackstep_tutorial.transport.simulate.kernel_controller`) and
    stores a snapshot when due.
    """

    def __init__(
        self,
        law: PassiveIdentifier | LyapunovLaw,
        source: CheckedKernelMap,
        kernel0: FloatArray,
        x: FloatArray,
        dt: float,
        kernel_every: int | None,
        store_every: int,
        stored: dict[str, FloatArray | None],
    ) -> None:
        self.law, self.source, self.dt = law, source, dt
        self.kernel_every, self.store_every = kernel_every, store_every
        self.weights = trapezoid_weights(x.size, float(x[1] - x[0]))
        self.kernel = kernel0
        self.gain_weights = self.weights * kernel0[::-1]
        self.step = 0
        self.stored = stored
        self.state = law.u.copy()

    @staticmethod
    def _diverged(what: str, now: float, u_new: FloatArray) -> None:
        raise ValueError(
            f"{what} left the float64 range at t = {now:.4g} (the state reached max |u| = "
            f"{float(np.max(np.abs(u_new))):.3g}): the adaptive loop diverged; it is unstable "
            "or the grid and step do not resolve it (lower the gain or the weight, check the "
            "kernel map, or refine the grid)"
        )

    def __call__(self, t: float, u_new: FloatArray) -> float:
        """The control at the new time, given the new interior state ``u_new``.

        ``t`` is the time within the current call of the simulator
        (:func:`~nobackstep_tutorial.transport.simulate.simulate`, run in segments); the controller
        keeps its own clock.
        """
        self.step += 1
        now = self.step * self.dt
        beta_hat = self.law.advance(u_new)
        if not np.all(np.isfinite(beta_hat)):
            self._diverged("the estimate beta_hat", now, u_new)
        if self.kernel_every is not None and self.step % self.kernel_every == 0:
            self.kernel = self.source(beta_hat, now)
            self.gain_weights = self.weights * self.kernel[::-1]
        with np.errstate(over="ignore", invalid="ignore"):
            control = float(self.gain_weights @ u_new)
        if not math.isfinite(control):
            self._diverged("the control", now, u_new)
        state = u_new.copy()
        state[-1] = control
        self.law.commit(state, self.kernel)
        self.state = state
        if self.step % self.store_every == 0:
            row = self.step // self.store_every
            self.stored["u"][row] = state
            self.stored["beta_hat"][row] = beta_hat
            self.stored["kernel"][row] = self.kernel
            if self.stored["u_hat"] is not None:
                self.stored["u_hat"][row] = self.law.u_hat
        return control


def simulate_adaptive(
    beta: ArrayLike,
    x: ArrayLike,
    u0: ArrayLike,
    t_end: float,
    *,
    beta_hat0: ArrayLike | None = None,
    kernel_map: str | KernelMap = "solver",
    design: str = "passive",
    gain: float | None = None,
    damping: float = 10.0,
    weight: float = 6.0,
    bound: float = 6.0,
    kernel_every: int | None = 1,
    store_every: int = 1,
    check: bool | None = None,
    dt: float | None = None,
) -> AdaptiveTrajectory:
    """Simulate the adaptive closed loop with ``beta`` unknown to the controller.

    Parameters
    ----------
    beta : array_like, shape (n,)
        The plant's recirculation coefficient (used only to simulate the plant).
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    u0 : array_like, shape (n,)
        Initial state.
    t_end : float
        Final time.
    beta_hat0 : array_like, shape (n,), optional
        Initial estimate, inside the ball ``||beta_hat0||_inf <= bound``; default zero.
    kernel_map : "solver" or callable
        ``"solver"``: :func:`~nobackstep_tutorial.transport.kernels.solve_kernel` (trapezoid, second
        order). A callable ``kernel_map(beta_hat) -> k_hat`` (shape (n,) in and out), for
        example a learned operator: its warnings are counted and each re-emitted once.
    design : {"passive", "lyapunov"}
        The update law (:mod:`nobackstep_tutorial.adaptive.laws`).
    gain : float, optional
        Adaptation gain ``gamma >= 0`` (``0``: the estimate never moves); default
        ``DEFAULT_GAINS[design]``, the values Chapter 7 chose for the book's plant.
    damping : float
        The passive identifier's damping ``gamma0 >= 0``.
    weight : float
        The Lyapunov design's weight ``c > 0`` of ``||w||_c^2 = integral e^{cx} w^2``.
    bound : float
        Radius ``B`` of the projection ball.
    kernel_every : int or None
        Recompute the kernel every ``kernel_every`` steps (``1``: every step); ``None``
        freezes it at the kernel of ``beta_hat0`` (the estimate still evolves).
    store_every : int
        Store the state, estimate and kernel every ``store_every`` steps; it must divide the
        number of steps, so that the final time is stored.
    check : bool, optional
        Compute the run-time residual of every kernel
        (:func:`~nobackstep_tutorial.transport.stability.kernel_residual`). Default: for a callable
        kernel map, not for the solver (whose residual is rounding error, as the solver solves
        the discrete kernel equation exactly).
    dt : float, optional
        Time step; default ``dx`` (exact transport). Steps above ``dx`` raise ``ValueError``.

    Returns
    -------
    AdaptiveTrajectory

    Raises
    ------
    ValueError
        For a bad grid, mismatched or non-finite arrays, ``beta_hat0`` outside the ball, a
        negative or non-finite gain, an unknown design or kernel map, a kernel map returning
        the wrong shape or non-finite values, an unstable ``dt``, more than ``MAX_STEPS`` steps,
        or snapshots larger than ``MAX_STORED_BYTES`` (raise ``store_every``); also when the
        closed loop diverges so far that the state leaves the float64 range (the plant
        simulator's check, which names the time).
    """
    start_wall = time.perf_counter()
    grid, h = check_grid(x)
    plant = check_values(beta, grid, "beta")
    state0 = check_values(u0, grid, "u0")
    if plant.ndim != 1 or state0.ndim != 1:
        raise ValueError("simulate_adaptive takes one beta and one u0, both of shape (n,)")
    if float(np.max(np.abs(state0))) > MAX_INITIAL_STATE:
        raise ValueError(
            f"u0 has values up to {float(np.max(np.abs(state0))):.3g}: the update laws square "
            f"the state, which leaves float64 beyond {MAX_INITIAL_STATE:.0e}; scale u0 down "
            "(the closed loop is linear in it, the estimate's dynamics are not)"
        )
    if design not in DESIGNS:
        raise ValueError(f"unknown design {design!r}; choose one of {', '.join(DESIGNS)}")
    gain = _check_positive(DEFAULT_GAINS[design] if gain is None else gain, "gain", allow_zero=True)
    damping = _check_positive(damping, "damping", allow_zero=True)
    weight = _check_positive(weight, "weight")
    if design == "lyapunov" and weight > MAX_WEIGHT:
        raise ValueError(
            f"weight = {weight:.4g} is too large: the Lyapunov law's norm integral of "
            f"e^(weight x) w^2 leaves float64 (e^{weight:.4g}); at most {MAX_WEIGHT:g}"
        )
    bound = _check_positive(bound, "bound")
    kernel_every = _check_every(kernel_every, "kernel_every", allow_none=True)
    store_every = _check_every(store_every, "store_every", allow_none=False)
    if beta_hat0 is None:
        estimate0 = np.zeros_like(grid)
    else:
        estimate0 = check_values(beta_hat0, grid, "beta_hat0")
        if estimate0.ndim != 1:
            raise ValueError(f"beta_hat0 must have shape (n,), got {estimate0.shape}")
        if np.max(np.abs(estimate0)) > bound:
            raise ValueError(
                f"beta_hat0 lies outside the ball: ||beta_hat0||_inf = "
                f"{np.max(np.abs(estimate0)):.4g} > bound = {bound:.4g}"
            )
    dt, steps = check_time_step(dt, h, t_end, stores_every_step=False)
    if steps > MAX_STEPS:
        raise ValueError(
            f"{steps} time steps requested (t_end = {t_end:.4g}, dt = {dt:.3g}); at most "
            f"{MAX_STEPS} are allowed: shorten t_end or use a coarser grid"
        )
    if steps % store_every:
        raise ValueError(f"store_every = {store_every} must divide the {steps} time steps")
    stored_rows = steps // store_every + 1
    stored_bytes = 4 * stored_rows * grid.size * 8
    if stored_bytes > MAX_STORED_BYTES:
        raise ValueError(
            f"storing {stored_rows} snapshots of {grid.size} points needs "
            f"{stored_bytes / 2**20:.0f} MiB (limit {MAX_STORED_BYTES / 2**20:.0f} MiB): "
            "raise store_every"
        )
    if check is None:
        check = not isinstance(kernel_map, str)
    if not isinstance(check, bool):
        raise ValueError(f"check must be True, False or None, got {check!r}")

    source = CheckedKernelMap(kernel_map, grid, check)
    kernel0 = source(estimate0, 0.0)  # validates the kernel map before any large allocation
    if design == "passive":
        law = PassiveIdentifier(state0, estimate0, dt, h, gain=gain, damping=damping, bound=bound)
    else:
        law = LyapunovLaw(
            state0, estimate0, kernel0, dt, h, gain=gain, weight=weight, bound=bound, x=grid
        )
    stored = {
        "u": np.empty((stored_rows, grid.size)),
        "beta_hat": np.empty((stored_rows, grid.size)),
        "kernel": np.empty((stored_rows, grid.size)),
        "u_hat": np.empty((stored_rows, grid.size)) if design == "passive" else None,
    }
    stored["u"][0], stored["beta_hat"][0], stored["kernel"][0] = state0, estimate0, kernel0
    if stored["u_hat"] is not None:
        stored["u_hat"][0] = state0
    loop = AdaptiveController(law, source, kernel0, grid, dt, kernel_every, store_every, stored)
    done = 0
    while done < steps:
        segment = min(SEGMENT_STEPS, steps - done)
        simulate(plant, grid, loop.state, segment * dt, controller=loop, dt=dt)
        done += segment
    return AdaptiveTrajectory(
        t=np.linspace(0.0, dt * steps, steps + 1)[::store_every],  # the times simulate uses
        x=grid,
        u=stored["u"],
        beta_hat=stored["beta_hat"],
        kernel=stored["kernel"],
        u_hat=stored["u_hat"],
        beta=plant,
        kernel_t=np.asarray(source.times),
        residual=np.asarray(source.residual),
        residual_sup=np.asarray(source.residual_sup),
        kernel_seconds=source.seconds,
        check_seconds=source.check_seconds,
        wall_seconds=time.perf_counter() - start_wall,
        kernel_warnings=source.report_warnings(),
        design=design,
        gain=gain,
        damping=damping,
        weight=weight,
        bound=bound,
        dt=dt,
        kernel_every=kernel_every,
    )
