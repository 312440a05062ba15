"""Observation and reward terms of the locomotion task, for numpy and torch alike.

Arrays may have any leading batch shape (``(..., k)``); pass ``xp=torch`` for torch.

Frames: ``_b`` quantities are in the trunk (base) frame B (x forward, y left, z up).
Every 12-vector is in :data:`~pcbf_gym.robots.go2_constants.JOINT_NAMES` order.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np

from pcbf_gym.locomotion.config import RewardScales
from pcbf_gym.robots import go2_constants as C

__all__ = [
    "CRITIC_LAYOUT",
    "FOOT_CONTACT_GAP",
    "OBS_LAYOUT",
    "OBS_SCALES",
    "critic_observation",
    "fallen",
    "feet_air_time",
    "observation",
    "ramp_command",
    "reward_terms",
    "total_reward",
]

#: Observation pieces and their sizes, in order (45 values in all).
OBS_LAYOUT: tuple[tuple[str, int], ...] = (
    ("ang_vel_b", 3),
    ("gravity_b", 3),
    ("command", 3),
    ("joint_pos", 12),
    ("joint_vel", 12),
    ("last_action", 12),
)
#: Multipliers that bring each piece to order one.
OBS_SCALES: dict[str, float] = {"ang_vel_b": 0.25, "joint_vel": 0.05}
#: The PPO critic's observation (49 values): the actor's, then what only the simulator
#: knows, the trunk's linear velocity in B (m/s, x2) and its height error (m).
CRITIC_LAYOUT: tuple[tuple[str, int], ...] = (*OBS_LAYOUT, ("lin_vel_b", 3), ("height_err", 1))
#: Half widths of the uniform observation noise at ``obs_noise = 1`` (unscaled units).
OBS_NOISE: dict[str, float] = {
    "ang_vel_b": 0.2,
    "gravity_b": 0.05,
    "joint_pos": 0.01,
    "joint_vel": 1.5,
}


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


def fallen(height: Any, gravity_b_z: Any, fall_height: float, fall_tilt: float) -> Any:
    """Whether the trunk is below ``fall_height`` (m) or tilted beyond ``fall_tilt`` (rad).

    ``gravity_b_z`` is gravity's z in the trunk frame (-1 upright): the tilt exceeds
    ``fall_tilt`` exactly when ``-gravity_b_z < cos(fall_tilt)``.
    """
    return (height < fall_height) | (-gravity_b_z < math.cos(fall_tilt))


def ramp_command(command: Any, target: Any, step_limit: Any, xp: ModuleType = np) -> Any:
    """Move ``command`` toward ``target`` by at most ``step_limit`` per component.

    Args:
        command: ``(..., 3)`` current command (vx m/s, vy m/s, wz rad/s).
        target: ``(..., 3)`` where it goes, same units.
        step_limit: ``(3,)`` largest change per call (``inf``: jump to the target), of the
            array type of ``command`` (see ``LocomotionConfig.command_step_limit``).
        xp: ``numpy`` or ``torch``.

    Returns:
        The next command, ``(..., 3)``.
    """
    return command + xp.clip(target - command, -step_limit, step_limit)


def observation(parts: dict[str, Any], xp: ModuleType = np) -> Any:
    """Concatenate the scaled pieces of :data:`OBS_LAYOUT` into ``(..., 45)``.

    Args:
        parts: Each piece with shape ``(..., size)``: ``ang_vel_b`` rad/s, ``gravity_b``
            (unit vector), ``command`` (vx, vy, wz), ``joint_pos`` offset from the
            standing pose, rad, ``joint_vel`` rad/s, ``last_action``.
        xp: The array module (numpy or torch).
    """
    return xp.concatenate([parts[k] * OBS_SCALES.get(k, 1.0) for k, _ in OBS_LAYOUT], -1)


def critic_observation(obs: Any, lin_vel_b: Any, height_err: Any, xp: ModuleType = np) -> Any:
    """The critic's ``(..., 49)`` observation of :data:`CRITIC_LAYOUT`.

    Args:
        obs: ``(..., 45)`` actor observation (:func:`observation`).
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
