"""Companion package of the book *Neural operators for PDE backstepping*.

The public API (see ``API.md`` of the project) is re-exported here: plants, kernel solvers,
simulators, the paper's bounds and the learned operators.
"""

from .bounds import (
    attraction_radius,
    decay_rate,
    epsilon_star,
    feedback_epsilon_star,
    feedback_lipschitz_constant,
    kernel_sup_bound,
    lipschitz_constant,
    lipschitz_constant_proof,
    lipschitz_constant_sharp,
    overshoot,
    residual_bound,
)
from .feedback import feedback_law
from .kernels import backstepping_control, series_terms, solve_kernel
from .pide import pide_kernel_gradient, richardson_pide_kernel, solve_pide_kernel
from .pide_simulate import pide_kernel_controller, simulate_pide
from .plants import chebyshev_beta, pide_f, random_smooth_functions
from .pretrained import LearnedOperator, OutOfDistributionWarning, load_pretrained
from .simulate import Trajectory, kernel_controller, simulate

__version__ = "0.1.0"

__all__ = [
    "LearnedOperator",
    "OutOfDistributionWarning",
    "Trajectory",
    "attraction_radius",
    "backstepping_control",
    "chebyshev_beta",
    "decay_rate",
    "epsilon_star",
    "feedback_epsilon_star",
    "feedback_law",
    "feedback_lipschitz_constant",
    "kernel_controller",
    "kernel_sup_bound",
    "lipschitz_constant",
    "lipschitz_constant_proof",
    "lipschitz_constant_sharp",
    "load_pretrained",
    "overshoot",
    "pide_f",
    "pide_kernel_controller",
    "pide_kernel_gradient",
    "random_smooth_functions",
    "residual_bound",
    "richardson_pide_kernel",
    "series_terms",
    "simulate",
    "simulate_pide",
    "solve_kernel",
    "solve_pide_kernel",
]
