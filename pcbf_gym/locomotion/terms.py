"""Reward terms and the critic's observation of the locomotion task, for numpy and torch.

The policy's own observation (:func:`~pcbf_gym.robots.legged_policy.observation`), the
command ramp and the fall test (:mod:`pcbf_gym.robots.legged_control`) belong to the
legged body, which runs the policy in navigation too; they are used here from there.

Arrays may have any leading batch shape (``(..., k)``); pass ``xp=torch`` for torch.

Frames and joint order as in :mod:`pcbf_gym.robots.legged_policy`.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from pcbf_gym.locomotion.config import RewardScales
from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.legged_policy import OBS_LAYOUT

__all__ = [
    "CRITIC_LAYOUT",
    "FOOT_CONTACT_GAP",
    "critic_observation",
    "feet_air_time",
    "reward_terms",
    "total_reward",
]

#: The PPO critic's observation (49 values): the actor's, then what only the simulator
#: knows, the trunk's linear velocity in B (m/s, x2) and its height error (m).
CRITIC_LAYOUT: tuple[tuple[str, int], ...] = (*OBS_LAYOUT, ("lin_vel_b", 3), ("height_err", 1))

#: A foot whose sphere bottom is this close to the floor counts as touching it, m. A
#: height test rather than MuJoCo's contact list, so that the batched env, which has no
#: cheap contact list on the device, counts touchdowns the same way.
FOOT_CONTACT_GAP = 0.005


def feet_air_time(foot_center_z: Any, air: Any, dt: float, xp: ModuleType = np) -> tuple:
    """Touchdowns and swing times of the 4 feet from their heights.

    Args:
        foot_center_z: ``(..., 4)`` foot-sphere centre heights above the floor, m.
        air: ``(..., 4)`` time each foot has been in the air, s.
        dt: Control period, s.
        xp: The array module.

    Returns:
        ``touchdown`` (..., 4) bool, ``air_time`` (..., 4) s of the swings that just
        ended (0 elsewhere), and the updated ``air``.
    """
    contact = foot_center_z - C.FOOT_RADIUS < FOOT_CONTACT_GAP
    touchdown = contact & (air > 0)
    return touchdown, xp.where(touchdown, air, 0.0), xp.where(contact, 0.0, air + dt)


def critic_observation(obs: Any, lin_vel_b: Any, height_err: Any, xp: ModuleType = np) -> Any:
    """The critic's ``(..., 49)`` observation of :data:`CRITIC_LAYOUT`.

    Args:
        obs: ``(..., 45)`` actor observation (:func:`~pcbf_gym.robots.legged_policy.observation`).
        lin_vel_b: ``(..., 3)`` trunk linear velocity in B, m/s.
        height_err: ``(..., 1)`` trunk height minus its target, m.
        xp: The array module (numpy or torch).
    """
    return xp.concatenate([obs, 2.0 * lin_vel_b, height_err], -1)


def reward_terms(
    s: dict[str, Any], w: RewardScales, dt: float, xp: ModuleType = np
) -> dict[str, Any]:
    """Weighted reward terms, each ``(...,)``, already multiplied by ``dt``.

    Args:
        s: Step quantities: ``command`` (..., 3); ``lin_vel_b``, ``ang_vel_b`` (..., 3);
            ``gravity_b`` (..., 3); ``height`` (...,) m; ``torques``, ``joint_vel``,
            ``joint_vel_prev`` (..., 12); ``action``, ``action_prev`` (..., 12);
            ``air_time`` (..., 4) s of the swing that just ended; ``touchdown``
            (..., 4) 1 where a foot touched down this step; ``fell`` (...,) 0/1.
        w: Weights.
        dt: Control period, s.
        xp: The array module.
    """
    cmd = s["command"]
    lin_err = ((cmd[..., :2] - s["lin_vel_b"][..., :2]) ** 2).sum(-1)
    yaw_err = (cmd[..., 2] - s["ang_vel_b"][..., 2]) ** 2
    moving = ((cmd[..., :2] ** 2).sum(-1) + cmd[..., 2] ** 2 > 0.01) * 1.0
    raw = {
        "tracking_lin_vel": xp.exp(-lin_err / w.tracking_sigma),
        "tracking_ang_vel": xp.exp(-yaw_err / w.tracking_sigma),
        "lin_vel_z": s["lin_vel_b"][..., 2] ** 2,
        "ang_vel_xy": (s["ang_vel_b"][..., :2] ** 2).sum(-1),
        "orientation": (s["gravity_b"][..., :2] ** 2).sum(-1),
        "torques": (s["torques"] ** 2).sum(-1),
        "joint_acc": (((s["joint_vel"] - s["joint_vel_prev"]) / dt) ** 2).sum(-1),
        "action_rate": ((s["action"] - s["action_prev"]) ** 2).sum(-1),
        "feet_air_time": ((s["air_time"] - w.air_time_target) * s["touchdown"]).sum(-1) * moving,
        "base_height": (s["height"] - s["base_height_target"]) ** 2,
        "termination": s["fell"] * 1.0,
    }
    return {k: v * (getattr(w, k) * dt) for k, v in raw.items()}


def total_reward(terms: dict[str, Any], w: RewardScales, xp: ModuleType = np) -> Any:
    """The step reward ``(...,)``: the sum of :func:`reward_terms`' ``terms``.

    With ``w.only_positive_rewards`` the sum of every term but ``termination`` is
    clipped at zero before the fall penalty is added.
    """
    rest = sum(v for k, v in terms.items() if k != "termination")
    if w.only_positive_rewards:
        rest = xp.clip(rest, 0.0, None) if xp is np else xp.clamp(rest, min=0.0)
    return rest + terms["termination"]
