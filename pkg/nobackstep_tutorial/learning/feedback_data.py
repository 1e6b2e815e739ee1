"""Data sets of the learned feedback law ``(beta, u) -> U``: the paper's recipe and better ones.

A data set pairs plants ``beta`` (the paper's Chebyshev family, ``gamma ~ U(2, 6)``) with
states ``u`` and labels ``U = (K(beta) * u)(1)`` from
:func:`~nobackstep_tutorial.transport.feedback.feedback_law`. Three recipes for the states, each 100
plants times 500 states by default:

``"paper"``
    The published code's: 500 white-noise states on the grid, 400 with values
    ``U(-10, 15)`` and 100 with values ``U(-1, 1)``, the same 500 for every plant.
``"smooth"``
    Random polynomials of controlled sup norm
    (:func:`~nobackstep_tutorial.plants.random_smooth_functions`), fresh for every plant, in
    the same two magnitudes: 400 with sup norm ``U(0, 15)``, 100 with sup
    norm ``U(0, 1)``.
``"closed-loop"``
    Half smooth states as above, half snapshots of closed-loop trajectories of the plant
    under the exact law plus a random dither on the boundary input (so that the states
    include the ripples an imperfect law leaves behind), each trajectory scaled to a
    random sup norm up to 15 (the closed loop is linear, so scaling it keeps it a
    trajectory).
``"trajectories"``
    Closed-loop snapshots only, as above (a test set for the states a loop visits).

The recipe, the experiments and the trainers of the learned law are in
:mod:`~nobackstep_tutorial.learning.feedback_law` (kept apart only for the package's limit of
600 lines a module).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid, quadrature_weights
from ..plants import chebyshev_beta, random_smooth_functions
from ..transport.kernels import solve_kernel
from ..transport.simulate import kernel_controller, simulate
from .fit import progress_bar

RECIPES: tuple[str, ...] = ("paper", "smooth", "closed-loop", "trajectories")
GAMMA_RANGE: tuple[float, float] = (2.0, 6.0)
STATE_BOUND = 15.0
# The random polynomials of the smooth states: degree 9, coefficients decaying like 1/(1+j).
SMOOTH = {"kind": "chebyshev", "n_modes": 10, "smoothness": 1.0}


@dataclass(frozen=True)
class FeedbackDataset:
    """Pairs ``(beta, u)`` with their exact controls, stored without repeating plants.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Grid.
    beta : ndarray, shape (n_plants, n)
        The distinct plants.
    kernel : ndarray, shape (n_plants, n)
        Their exact kernels (fourth-order solver).
    plant : ndarray of int, shape (n_pairs,)
        Which plant each pair uses.
    u : ndarray, shape (n_pairs, n)
        The states.
    U : ndarray, shape (n_pairs,)
        The exact controls ``(k * u)(1)``.
    recipe : str
        How the states were drawn.
    """

    x: FloatArray
    beta: FloatArray
    kernel: FloatArray
    plant: np.ndarray
    u: FloatArray
    U: FloatArray
    recipe: str

    def __len__(self) -> int:
        return int(self.plant.size)

    @property
    def state_bound(self) -> float:
        """Largest sup norm of a state in the set."""
        return float(np.max(np.abs(self.u)))

    def pairs(self) -> tuple[FloatArray, FloatArray]:
        """``(beta, u)`` for every pair, shape ``(n_pairs, n)`` each."""
        return self.beta[self.plant], self.u


def white_noise_states(
    x: ArrayLike, rng: np.random.Generator, n_large: int = 400, n_small: int = 100
) -> FloatArray:
    """The published code's states: i.i.d. ``U(-10, 15)`` and ``U(-1, 1)`` grid values.

    Returns
    -------
    ndarray, shape (n_large + n_small, n)
    """
    grid, _ = check_grid(x)
    return np.concatenate(
        [rng.uniform(-10, 15, (n_large, grid.size)), rng.uniform(-1, 1, (n_small, grid.size))]
    )


def smooth_states(
    x: ArrayLike, rng: np.random.Generator, n_large: int = 400, n_small: int = 100
) -> FloatArray:
    """Random polynomials with sup norms ``U(0, 15)`` (``n_large``) and ``U(0, 1)``.

    Degree 9, coefficients decaying like ``1 / (1 + j)`` (``SMOOTH``).

    Returns
    -------
    ndarray, shape (n_large + n_small, n)
    """
    norms = np.concatenate([rng.uniform(0, STATE_BOUND, n_large), rng.uniform(0, 1, n_small)])
    return random_smooth_functions(x, n_large + n_small, norms, rng, **SMOOTH)


def closed_loop_states(
    beta: ArrayLike,
    kernel: ArrayLike,
    x: ArrayLike,
    rng: np.random.Generator,
    *,
    n_trajectories: int = 5,
    n_snapshots: int = 50,
    t_end: float = 2.0,
    dither: float = 0.5,
) -> FloatArray:
    """Snapshots of closed-loop trajectories under the exact law plus a random dither.

    Each trajectory starts from a random polynomial of sup norm one; its boundary input is
    the exact law plus ``a d(t)``, with ``d`` a random polynomial in time of sup norm one and
    ``a ~ U(0, dither)``. Snapshots are taken at random grid times in ``[0, t_end]`` and the
    trajectory is scaled so that its largest snapshot has sup norm ``U(0, 15)``.

    Parameters
    ----------
    beta, kernel : array_like, shape (n,)
        The plant and its exact kernel.
    x : array_like, shape (n,)
        Uniform grid.
    rng : numpy.random.Generator
        Seeded source of randomness.
    n_trajectories, n_snapshots : int
        Trajectories, and snapshots drawn from each.
    t_end : float
        Length of each trajectory.
    dither : float
        Largest dither amplitude, relative to the initial state's sup norm.

    Returns
    -------
    ndarray, shape (n_trajectories * n_snapshots, n)
    """
    grid, _ = check_grid(x)
    exact = kernel_controller(kernel, grid)
    time_grid = np.linspace(0.0, 1.0, 201)
    states = []
    for _ in range(n_trajectories):
        u0 = random_smooth_functions(grid, 1, 1.0, rng, **SMOOTH)[0]
        amplitude = rng.uniform(0, dither)
        wiggle = amplitude * random_smooth_functions(time_grid, 1, 1.0, rng, **SMOOTH)[0]

        def control(t, u, wiggle=wiggle):
            return exact(t, u) + float(np.interp(t / t_end, time_grid, wiggle))

        run = simulate(beta, grid, u0, t_end, controller=control)
        picks = run.u[rng.integers(0, run.t.size, n_snapshots)]
        peak = np.max(np.abs(picks))
        states.append(picks * (rng.uniform(0, STATE_BOUND) / peak))
    return np.concatenate(states)


def make_dataset(
    recipe: str,
    x: ArrayLike,
    n_plants: int,
    rng: np.random.Generator,
    *,
    states_per_plant: int = 500,
    progress: bool | None = None,
) -> FeedbackDataset:
    """Draw a data set of ``n_plants * states_per_plant`` pairs by one of ``RECIPES``.

    Parameters
    ----------
    recipe : {"paper", "smooth", "closed-loop", "trajectories"}
        How the states are drawn (see the module documentation).
    x : array_like, shape (n,)
        Uniform grid.
    n_plants : int
        Number of plants, ``gamma ~ U(2, 6)``.
    rng : numpy.random.Generator
        Seeded source of randomness.
    states_per_plant : int
        States per plant; four fifths of them large and one fifth small for the first two
        recipes, half smooth and half closed-loop for the third, all closed-loop for the
        fourth (in trajectories of 50 snapshots, or fewer when there are fewer states).
    progress : bool or None
        Progress bar over the plants (see
        :func:`~nobackstep_tutorial.learning.fit.show_progress`).

    Returns
    -------
    FeedbackDataset

    Raises
    ------
    ValueError
        For an unknown recipe or non-positive sizes.
    """
    grid, _ = check_grid(x)
    if recipe not in RECIPES:
        raise ValueError(f"unknown recipe {recipe!r}; choose one of {', '.join(RECIPES)}")
    if n_plants < 1 or states_per_plant < 2:
        raise ValueError("n_plants must be positive and states_per_plant at least 2")
    beta = chebyshev_beta(grid, rng.uniform(*GAMMA_RANGE, n_plants))
    kernel = solve_kernel(beta, grid, "richardson")
    n_large = (4 * states_per_plant) // 5
    shared = white_noise_states(grid, rng, n_large, states_per_plant - n_large)
    blocks = []
    with progress_bar(n_plants, f"{recipe} states", progress) as bar:
        for i in range(n_plants):
            if recipe == "paper":
                blocks.append(shared)
            elif recipe == "smooth":
                blocks.append(smooth_states(grid, rng, n_large, states_per_plant - n_large))
            else:
                n_loop = states_per_plant if recipe == "trajectories" else states_per_plant // 2
                n_traj = max(1, n_loop // 50)
                loop = closed_loop_states(
                    beta[i],
                    kernel[i],
                    grid,
                    rng,
                    n_trajectories=n_traj,
                    n_snapshots=n_loop // n_traj,
                )
                rest = states_per_plant - loop.shape[0]
                if rest:
                    smooth = smooth_states(grid, rng, (4 * rest) // 5, rest - (4 * rest) // 5)
                    loop = np.concatenate([smooth, loop])
                blocks.append(loop)
            bar.update()
    u = np.concatenate(blocks)
    plant = np.repeat(np.arange(n_plants), states_per_plant)
    controls = (kernel[plant][:, ::-1] * u) @ quadrature_weights(grid)
    return FeedbackDataset(
        x=grid, beta=beta, kernel=kernel, plant=plant, u=u, U=controls, recipe=recipe
    )
