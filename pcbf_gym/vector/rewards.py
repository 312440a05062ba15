"""The navigation reward terms for N transitions at once (torch, on the env's device).

The terms and weights of :func:`pcbf_gym.envs.rewards.reward_terms`, batched; a test
checks both give the same values.
"""

from __future__ import annotations

import torch

from pcbf_gym.envs.config import RewardConfig
from pcbf_gym.envs.rewards import TERMS

__all__ = ["reward_terms_batch"]


def reward_terms_batch(
    weights: RewardConfig,
    prev_distance: torch.Tensor,
    distance: torch.Tensor,
    success: torch.Tensor,
    collision: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """Weighted terms of N steps.

    Args:
        weights: Term weights.
        prev_distance: ``(N,)`` float64 distance to the goal before the step, m.
        distance: ``(N,)`` float64 distance after the step, m.
        success: ``(N,)`` bool, the step reached the goal.
        collision: ``(N,)`` bool, the step ended in contact.

    Returns:
        ``{term: (N,) float64}`` for every name in :data:`~pcbf_gym.envs.rewards.TERMS`.
    """
    terms = {
        "progress": weights.progress * (prev_distance - distance),
        "success": weights.success * success.to(distance.dtype),
        "collision": -weights.collision * collision.to(distance.dtype),
        "time": torch.full_like(distance, -weights.time),
    }
    return {name: terms[name] for name in TERMS}
