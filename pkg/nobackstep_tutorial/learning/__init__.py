"""The learning wing: every network, the one training loop, the learned maps and their files.

Three layers:

1. **The shared core.** :mod:`~nobackstep_tutorial.learning.networks` (MLP, DeepONet,
   Fourier features, the activation table, and the decorator
   :func:`~nobackstep_tutorial.learning.networks.saveable` that lets a network be saved
   and rebuilt), :mod:`~nobackstep_tutorial.learning.fit` (the one
   training loop), :mod:`~nobackstep_tutorial.learning.metrics` (``relative_l2`` and the
   losses) and :mod:`~nobackstep_tutorial.learning.pretrained` (the registry of
   architectures, saving and loading with checksums, the checked call interface
   :class:`~nobackstep_tutorial.learning.pretrained.LearnedOperator`).
2. **The architectures**, one module each, built from the core:
   :mod:`~nobackstep_tutorial.learning.kernel_deeponet`,
   :mod:`~nobackstep_tutorial.learning.pod_networks`,
   :mod:`~nobackstep_tutorial.learning.feedback_networks`,
   :mod:`~nobackstep_tutorial.learning.bilinear_feedback`,
   :mod:`~nobackstep_tutorial.learning.correction_networks`,
   :mod:`~nobackstep_tutorial.learning.pide_correction_networks`.
3. **The learned maps**, one module each, named after the map, holding its data, recipe and
   trainer: :mod:`~nobackstep_tutorial.learning.beta_to_k`,
   :mod:`~nobackstep_tutorial.learning.feedback_law` (with its data sets in
   :mod:`~nobackstep_tutorial.learning.feedback_data`),
   :mod:`~nobackstep_tutorial.learning.f_to_k` (the paper-family PIDE operator
   ``f_to_k_paper``), :mod:`~nobackstep_tutorial.learning.f_to_k_ball` (the whole-ball
   ``f_to_k``), :mod:`~nobackstep_tutorial.learning.lambda_to_k`.

The imports run one way: the architectures use ``networks`` only (they never import the
registry); ``pretrained`` imports the architectures to list them in its registry; a learned
map uses all of the core and its architectures. Importing this package itself imports
nothing (and no torch); the public names are re-exported lazily by :mod:`nobackstep_tutorial`.
"""
