"""Reproduction of the paper's tables and figures, kept apart from the reusable library.

The library is ``torchrl_sosf.objectives`` (the losses), ``torchrl_sosf.modules`` (the
operator, heads, exploration) and ``torchrl_sosf.envs``, with the training loop in
``torchrl_sosf.experiments``; none of them imports this package, Hydra or matplotlib.
:mod:`torchrl_sosf.paper.reproduce` runs the paper's Figure 3 table (Axes, Reacher);
``examples/reproduce.py`` is its command line.
"""
