"""Companion package of the book *Neural operators for PDE backstepping*.

The public API (see ``API.md`` of the project) is re-exported here: plants, kernel solvers,
simulators, the paper's bounds and the learned operators. The names that need torch (the
learned operators, their data sets and training) are imported from their modules on first
use, so ``import nobackstep_tutorial`` and the NumPy parts of the package load without torch.

Where things live, and where a new one goes:

* **The numerics**, in one folder per plant class, each module named for what it holds and
  torch-free but for the differentiable solver and the Lipschitz search of ``transport``:
  :mod:`~nobackstep_tutorial.transport` (the paper's plant: kernel solvers, simulator,
  bounds, certificates, feedback law, observer, the ball of plants),
  :mod:`~nobackstep_tutorial.pide` (Chapter 6), :mod:`~nobackstep_tutorial.reaction_diffusion`
  (Chapter 8), :mod:`~nobackstep_tutorial.adaptive` (Chapter 7) and
  :mod:`~nobackstep_tutorial.hyperbolic2x2` (Chapter 9). What all of them use stays
  at the top: grids and quadrature (``grids``), argument checks (``validation``), the
  solvers' estimates of their own error (``resolution``), plant families and random
  functions (``plants``), progress bars (``progress``), shipped files (``resources``),
  atomic writes and bounded reads (``files``), figures (``plotting``). A **new plant class**
  is a new folder beside them (``kernels``, ``simulate``, ``check``, ...) plus one learned
  map; a new family of an existing plant goes into ``plants``. These modules never import
  ``nobackstep_tutorial.learning``.
* **The learning wing**, :mod:`nobackstep_tutorial.learning`, in layers whose imports run
  one way: the shared core (``networks``, ``fit``: the one training loop, ``metrics``), the
  architectures (one module each: ``kernel_deeponet``, ``pod_networks``,
  ``feedback_networks``, ...) and their table ``architectures``, the storage of trained
  operators (``storage``: records, checksums, saving and reading), the checked call
  (``checked``: the base class ``LearnedOperator``, which knows no kind of operator), the
  learned maps (one module each, named after the map: ``beta_to_k``, ``feedback_law``,
  ``f_to_k``, ``lambda_to_k``), each with its operator class and its check, and last the
  ``registry`` that maps a record's kind to its class (``load_pretrained``). A **new
  architecture** is a module in ``learning`` whose class is decorated with
  ``networks.saveable("name")`` and listed in ``architectures``. A **new learned map** is a
  module ``learning/<input>_to_<output>.py`` holding its data set, recipe (a call of
  ``fit.train_network``) and a trainer that saves it with ``storage.save_pretrained``; its
  name goes into ``train.TRAINERS`` so that ``python -m nobackstep_tutorial.train NAME``
  regenerates ``data/NAME.pt``. A map with a new way of being called is a new kind: a
  subclass of ``checked.LearnedOperator`` beside the map (its inputs, its check, its
  fallback), its kind in ``storage.KINDS`` and its class in ``registry``.
* Shipped files (weights, benchmark results) are found by ``resources``.
"""

from __future__ import annotations

import importlib
from typing import Any

from .adaptive.laws import project_to_ball
from .adaptive.loop import AdaptiveTrajectory, simulate_adaptive
from .hyperbolic2x2.check import Residual2x2, kernel_residual_2x2
from .hyperbolic2x2.examples import ArzParameters, arz_coefficients, chapter_example, finite_time
from .hyperbolic2x2.kernels import control_2x2, gain_2x2, solve_2x2_kernels
from .hyperbolic2x2.observer import (
    OutputFeedback2x2,
    observer_gains_2x2,
    simulate_2x2_output_feedback,
    solve_2x2_observer_kernels,
)
from .hyperbolic2x2.robustness import gain_error_norm, gain_margin_2x2, window_gain_2x2
from .hyperbolic2x2.simulate import Trajectory2x2, kernel_controller_2x2, simulate_2x2
from .pide.ball import PidePlantSample, pide_ball_functions, pide_held_out_functions
from .pide.check import pide_kernel_residual, pide_relative_residual
from .pide.coarse import coarse_pide_kernel
from .pide.kernels import pide_kernel_gradient, richardson_pide_kernel, solve_pide_kernel
from .pide.simulate import pide_kernel_controller, simulate_pide
from .plants import chebyshev_beta, pide_f, random_smooth_functions
from .reaction_diffusion.data import RdKernelData, rd_kernel_dataset, rd_lambda_samples
from .reaction_diffusion.kernels import (
    RdResidual,
    rd_coarse_remainder,
    rd_inverse_transform,
    rd_kernel_bound,
    rd_kernel_constant,
    rd_kernel_first_term,
    rd_kernel_residual,
    rd_transform,
    solve_rd_kernel,
)
from .reaction_diffusion.observer import (
    RdCollocatedObserver,
    RdObserver,
    rd_observer_gain,
    rd_observer_kernel,
)
from .reaction_diffusion.simulate import rd_kernel_controller, simulate_rd
from .reaction_diffusion.stability import (
    RdCertificate,
    RdCheck,
    rd_certificate,
    rd_certify,
    rd_closed_loop_rate,
    rd_epsilon_star,
)
from .transport.ball import PlantSample, ball_functions, held_out_functions
from .transport.bounds import (
    attraction_radius,
    closed_loop_growth_rate,
    decay_rate,
    epsilon_star,
    feedback_epsilon_star,
    feedback_lipschitz_constant,
    inverse_kernel_bound,
    kernel_sup_bound,
    lipschitz_constant,
    lipschitz_constant_proof,
    lipschitz_constant_sharp,
    overshoot,
    residual_bound,
    sharp_epsilon,
)
from .transport.check import KernelCheck, UntrustedKernelWarning, check_kernels
from .transport.feedback import feedback_law
from .transport.kernels import backstepping_control, series_terms, solve_kernel
from .transport.margin import StabilityMargin, stability_margin, zero_frequency_margin
from .transport.observer import OutletObserver
from .transport.simulate import Trajectory, kernel_controller, simulate
from .transport.spectrum import Spectrum, closed_loop_spectrum, small_gain_abscissa
from .transport.stability import (
    Certificate,
    CertifiedFeedback,
    best_lyapunov_weight,
    certificate,
    certified_feedback,
    certify,
    compatible_state,
    delta_from_error,
    inverse_kernel,
    kernel_residual,
    lyapunov_decay_rate,
    lyapunov_functional,
    target_state,
)

__version__ = "0.1.0"

# Names of the learning wing -> the module that defines them (imported on first access).
_LAZY: dict[str, str] = {
    "DeepONet": "learning.networks",
    "MLP": "learning.networks",
    "KernelDeepONet": "learning.kernel_deeponet",
    "CoarseCorrectionONet": "learning.correction_networks",
    "KernelQuadratureFeedback": "learning.feedback_networks",
    "BilinearDeepONet": "learning.bilinear_feedback",
    "KernelOmegaFeedback": "learning.bilinear_feedback",
    "PaperFeedbackNet": "learning.feedback_networks",
    "TrainingHistory": "learning.fit",
    "train_network": "learning.fit",
    "relative_l2": "learning.metrics",
    "triangle_relative_l2": "learning.metrics",
    "LearnedOperator": "learning.checked",
    "OutOfDistributionWarning": "learning.checked",
    "PideKernelOperator": "learning.pide_operator",
    "count_parameters": "learning.storage",
    "load_pretrained": "learning.registry",
    "save_pretrained": "learning.storage",
    "KernelDataset": "learning.kernel_data",
    "fit_kernel_operator": "learning.beta_to_k",
    "fit_correction_operator": "learning.beta_to_k",
    "kernel_dataset": "learning.kernel_data",
    "kernel_errors": "learning.beta_to_k",
    "label_error": "learning.kernel_data",
    "ball_dataset": "learning.kernel_data",
    "held_out_dataset": "learning.kernel_data",
    "compose_with": "learning.feedback_law",
    "fit_feedback_law": "learning.feedback_law",
    "fit_omega": "learning.feedback_law",
}

__all__ = [
    "MLP",
    "AdaptiveTrajectory",
    "ArzParameters",
    "BilinearDeepONet",
    "Certificate",
    "CertifiedFeedback",
    "CoarseCorrectionONet",
    "DeepONet",
    "KernelCheck",
    "KernelDataset",
    "KernelDeepONet",
    "KernelOmegaFeedback",
    "KernelQuadratureFeedback",
    "LearnedOperator",
    "OutOfDistributionWarning",
    "OutletObserver",
    "OutputFeedback2x2",
    "PaperFeedbackNet",
    "PideKernelOperator",
    "PidePlantSample",
    "PlantSample",
    "RdCertificate",
    "RdCheck",
    "RdCollocatedObserver",
    "RdKernelData",
    "RdObserver",
    "RdResidual",
    "Residual2x2",
    "Spectrum",
    "StabilityMargin",
    "TrainingHistory",
    "Trajectory",
    "Trajectory2x2",
    "UntrustedKernelWarning",
    "arz_coefficients",
    "attraction_radius",
    "backstepping_control",
    "ball_dataset",
    "ball_functions",
    "best_lyapunov_weight",
    "certificate",
    "certified_feedback",
    "certify",
    "chapter_example",
    "chebyshev_beta",
    "check_kernels",
    "closed_loop_growth_rate",
    "closed_loop_spectrum",
    "coarse_pide_kernel",
    "compatible_state",
    "compose_with",
    "control_2x2",
    "count_parameters",
    "decay_rate",
    "delta_from_error",
    "epsilon_star",
    "feedback_epsilon_star",
    "feedback_law",
    "feedback_lipschitz_constant",
    "finite_time",
    "fit_correction_operator",
    "fit_feedback_law",
    "fit_kernel_operator",
    "fit_omega",
    "gain_2x2",
    "gain_error_norm",
    "gain_margin_2x2",
    "held_out_dataset",
    "held_out_functions",
    "inverse_kernel",
    "inverse_kernel_bound",
    "kernel_controller",
    "kernel_controller_2x2",
    "kernel_dataset",
    "kernel_errors",
    "kernel_residual",
    "kernel_residual_2x2",
    "kernel_sup_bound",
    "label_error",
    "lipschitz_constant",
    "lipschitz_constant_proof",
    "lipschitz_constant_sharp",
    "load_pretrained",
    "lyapunov_decay_rate",
    "lyapunov_functional",
    "observer_gains_2x2",
    "overshoot",
    "pide_ball_functions",
    "pide_f",
    "pide_held_out_functions",
    "pide_kernel_controller",
    "pide_kernel_gradient",
    "pide_kernel_residual",
    "pide_relative_residual",
    "project_to_ball",
    "random_smooth_functions",
    "rd_certificate",
    "rd_certify",
    "rd_closed_loop_rate",
    "rd_coarse_remainder",
    "rd_epsilon_star",
    "rd_inverse_transform",
    "rd_kernel_bound",
    "rd_kernel_constant",
    "rd_kernel_controller",
    "rd_kernel_dataset",
    "rd_kernel_first_term",
    "rd_kernel_residual",
    "rd_lambda_samples",
    "rd_observer_gain",
    "rd_observer_kernel",
    "rd_transform",
    "relative_l2",
    "residual_bound",
    "richardson_pide_kernel",
    "save_pretrained",
    "series_terms",
    "sharp_epsilon",
    "simulate",
    "simulate_2x2",
    "simulate_2x2_output_feedback",
    "simulate_adaptive",
    "simulate_pide",
    "simulate_rd",
    "small_gain_abscissa",
    "solve_2x2_kernels",
    "solve_2x2_observer_kernels",
    "solve_kernel",
    "solve_pide_kernel",
    "solve_rd_kernel",
    "stability_margin",
    "target_state",
    "train_network",
    "triangle_relative_l2",
    "window_gain_2x2",
    "zero_frequency_margin",
]


def __getattr__(name: str) -> Any:
    """Import a torch-based public name from its module on first access (PEP 562).

    ``LearnedOperator`` imports the registry of operator classes too, so that
    ``LearnedOperator(kind=...)`` finds the class of every kind.
    """
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    if name == "LearnedOperator":
        importlib.import_module(".learning.registry", __name__)
    value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
