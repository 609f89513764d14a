"""Inverse RL and reward learning: a reward over the per-step features phi(s, a) is learned from
demonstrations, and the planner the expert uses drives with it.

* :mod:`~drive_il.algos.reward.model` -- the reward models (linear over a feature subset, the
  bounded MLP) and the one way to save and load their parameters (numpy, light);
* :mod:`~drive_il.algos.reward.nets` -- the torch module that trains the MLP reward;
* :mod:`~drive_il.algos.reward.planner_policy` -- the planner driven by learned rewards, its
  per-step mixture over several rewards, and feature expectations (Abbeel & Ng's mu);
* :mod:`~drive_il.algos.reward.apprenticeship` -- apprenticeship learning (Abbeel & Ng 2004),
  with the feature-matching math in :mod:`~drive_il.algos.reward.feature_matching`;
* :mod:`~drive_il.algos.reward.maxent` -- MaxEnt IRL (Ziebart et al. 2008; deep: Wulfmeier et al.
  2015), on the grid MDPs of :mod:`~drive_il.algos.reward.maxent_grid` with the soft value
  iteration of :mod:`~drive_il.algos.reward.soft_vi`.
"""
