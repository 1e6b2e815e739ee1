"""Companion package of the book *Neural operators for PDE backstepping*.

The public API (see ``API.md`` of the project) is re-exported here: plants, kernel solvers,
simulators, the paper's bounds and the learned operators.
"""

from .bounds import (
    attraction_radius,
    decay_rate,
    epsilon_star,
    feedback_epsilon_star,
    kernel_sup_bound,
    lipschitz_constant,
    overshoot,
    residual_bound,
)
from .datasets import KernelDataset, kernel_dataset
from .kernels import backstepping_control, series_terms, solve_kernel
from .operators import DeepONet, KernelDeepONet
from .plants import chebyshev_beta, pide_f
from .pretrained import LearnedOperator, OutOfDistributionWarning, load_pretrained
from .simulate import Trajectory, kernel_controller, simulate
from .training import relative_l2, train_network

__version__ = "0.1.0"

__all__ = [
    "DeepONet",
    "KernelDataset",
    "KernelDeepONet",
    "LearnedOperator",
    "OutOfDistributionWarning",
    "Trajectory",
    "attraction_radius",
    "backstepping_control",
    "chebyshev_beta",
    "decay_rate",
    "epsilon_star",
    "feedback_epsilon_star",
    "kernel_controller",
    "kernel_dataset",
    "kernel_sup_bound",
    "lipschitz_constant",
    "load_pretrained",
    "overshoot",
    "pide_f",
    "relative_l2",
    "residual_bound",
    "series_terms",
    "simulate",
    "solve_kernel",
    "train_network",
]
