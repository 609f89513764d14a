"""Equivalent actions: probabilities over classes of actions with the same effect (pure numpy).

At a state, two meta-actions are equivalent when they leave the ego in the same control state
(:func:`drive_il.ope.targets.action_classes` labels each action with the smallest action
equivalent to it, e.g. LANE_LEFT in the leftmost lane is IDLE); equivalent actions have
identical transitions and rewards. Two consequences for importance sampling:

* :func:`lumped` gives the probability of each action's class, sum_{a' ~ a} pi(a' | s). The
  episodes, read as sequences of classes, are the same episodes, so importance ratios may be
  taken between the classes, pi_e(c_t) / pi_b(c_t): the same expectation, a smaller variance
  (a greedy target that picks IDLE where FASTER is the same action does not zero the weight of
  every episode whose behavior took FASTER there).
* :func:`merge_equivalent` spreads a target's mass within each class as a reference
  distribution does: another policy with exactly the same value, whose per-action ratio to the
  reference is the class ratio.
"""

from __future__ import annotations

import numpy as np


def lumped(probs: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """sum_{a' ~ a} p(a') for every action a: ``probs`` (T, ..., N_ACTIONS) per step, with
    ``classes`` (T, N_ACTIONS) the class label of every action at each step."""
    same = (classes[:, :, None] == classes[:, None, :]).astype(np.float64)  # (T, a, a')
    return np.einsum("t...b,tab->t...a", np.asarray(probs, dtype=np.float64), same)


def merge_equivalent(target: np.ndarray, behavior: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """Spread the target's mass on each class of equivalent actions in proportion to the
    behavior's probabilities within the class (unchanged where the behavior gives the class 0).

    Rows (T, N_ACTIONS) each. The result is another policy with exactly the same value
    (equivalent actions have the same effect) whose importance ratio is the class ratio
    pi_e(class) / pi_b(class): e.g. a greedy target that picks IDLE where FASTER is the same
    action no longer gets weight 0 from every episode whose behavior took FASTER there.
    """
    out = np.array(target, dtype=np.float64, copy=True)
    for t in range(out.shape[0]):
        for c in np.unique(classes[t]):
            members = classes[t] == c
            if members.sum() < 2:
                continue
            mass_b = behavior[t, members].sum()
            if mass_b > 0:
                out[t, members] = out[t, members].sum() * behavior[t, members] / mass_b
    return out


__all__ = ["lumped", "merge_equivalent"]
