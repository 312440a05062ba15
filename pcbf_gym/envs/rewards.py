"""Reward terms of the navigation task: pure functions of one transition.

The reward is the sum of the weighted terms; each term is reported in ``info`` as
``reward_<name>`` so that ``reward == sum(info["reward_*"])`` (tested).
"""

from __future__ import annotations

from pcbf_gym.envs.config import RewardConfig

__all__ = ["TERMS", "reward_terms"]

TERMS = ("progress", "success", "collision", "time")


def reward_terms(
    weights: RewardConfig, prev_distance: float, distance: float, success: bool, collision: bool
) -> dict[str, float]:
    """Weighted terms of one step.

    Args:
        weights: Term weights.
        prev_distance: Distance to the goal before the step, m.
        distance: Distance to the goal after the step, m.
        success: The step reached the goal.
        collision: The step ended in contact.

    Returns:
        ``{term: value}`` for every name in :data:`TERMS`.
    """
    return {
        "progress": weights.progress * (prev_distance - distance),
        "success": weights.success * float(success),
        "collision": -weights.collision * float(collision),
        "time": -weights.time,
    }
