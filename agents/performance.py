"""The paper's performance controller: a P(D) law toward a body-frame target.

The paper's performance controller: with the target ``p = (x, y)`` in
the robot's body frame B (x forward, y left, m),

    v  = K_v * p                      clipped to ||v|| <= v_max   (norm of the 2D vector)
    wz = K_w * atan2(y, x)            clipped to |wz| <= w_max

with K_v = 1.0 1/s, K_w = 1.5 1/s, v_max = 1.0 m/s, w_max = 2.0 rad/s. The command
``(vx, vy, wz)`` is the reference ``u_ref`` of the Vessel CBF-QP filter. The robot is
holonomic in the plane, so it moves straight at the target while turning to face it.

The paper calls the law PD. Its derivative term is optional here and off by default
(``kd_v = kd_w = 0``): it acts on the change of the target error between consecutive
calls, ``kd_v * (p_k - p_{k-1}) / dt`` and ``kd_w * wrap(theta_k - theta_{k-1}) / dt``
(``theta = atan2(y, x)``, difference wrapped to [-pi, pi)), added before clipping.
Because the body-frame target moves as the robot moves and turns, this term damps the
approach. It needs the previous error, so ``PerformanceController`` keeps it between
calls (cleared by ``reset``) and the pure ``performance_command`` takes it as an argument.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.base import Agent
from pcbf_gym.config import Config, NonNegative, Positive
from pcbf_gym.utils.frames import wrap_angle

__all__ = [
    "PerformanceController",
    "PerformanceControllerConfig",
    "performance_command",
]

TARGET_KEYS: tuple[str, ...] = ("subgoal", "goal")
"""Observation keys tried in order for the target: the local subgoal, else the goal."""


@dataclass(frozen=True)
class PerformanceControllerConfig(Config):
    """Gains and limits of the performance controller (defaults: the paper's values).

    Attributes:
        k_v: Proportional linear gain ``K_v``, 1/s, >= 0: ``v = k_v * p_target_b``.
        k_w: Proportional yaw gain ``K_w``, 1/s, >= 0: ``wz = k_w * heading error``.
        v_max: Limit on the norm of the linear command ``(vx, vy)``, m/s, > 0.
        w_max: Limit on ``|wz|``, rad/s, > 0.
        kd_v: Derivative linear gain, s, >= 0 (0 = pure P, the default).
        kd_w: Derivative yaw gain, s, >= 0 (0 = pure P, the default).
        dt: Time between consecutive ``act`` calls, s, > 0, for the derivative term
            (the environment's control period, 0.1 s); unused when both kd are 0.
    """

    k_v: NonNegative = 1.0
    k_w: NonNegative = 1.5
    v_max: Positive = 1.0
    w_max: Positive = 2.0
    kd_v: NonNegative = 0.0
    kd_w: NonNegative = 0.0
    dt: Positive = 0.1


def _as_target(value: Any, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a (2,) or (3,) body-frame position in m") from err
    if arr.shape not in ((2,), (3,)):
        raise ValueError(
            f"{name} must be a (2,) or (3,) body-frame position in m, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN/inf), got {arr.tolist()}")
    return arr[:2]


def performance_command(
    target_b: Any,
    config: PerformanceControllerConfig | None = None,
    previous_target_b: Any = None,
) -> NDArray[np.float64]:
    """The performance controller's command toward a body-frame target.

    Args:
        target_b: (2,) or (3,) target position, m, body frame B (x forward, y left; a
            third, vertical entry is ignored).
        config: Gains and limits; ``PerformanceControllerConfig()`` if None.
        previous_target_b: The target of the previous call, same shape rules, for the
            derivative term; None (e.g. first step) disables it for this call.

    Returns:
        (3,) float64 ``(vx, vy, wz)``: m/s, m/s, rad/s, body frame, with
        ``||(vx, vy)|| <= v_max`` and ``|wz| <= w_max``. A target at the origin gives
        zeros (its heading is taken as 0).

    Raises:
        ValueError: If a target is not (2,)/(3,) or holds NaN/inf, or ``config`` has the
            wrong type.
    """
    cfg = PerformanceControllerConfig() if config is None else config
    if not isinstance(cfg, PerformanceControllerConfig):
        raise ValueError(f"config must be a PerformanceControllerConfig, got {type(cfg).__name__}")
    p = _as_target(target_b, "target_b")
    heading = math.atan2(p[1], p[0])
    v = cfg.k_v * p
    wz = cfg.k_w * heading
    if previous_target_b is not None and (cfg.kd_v > 0.0 or cfg.kd_w > 0.0):
        p_prev = _as_target(previous_target_b, "previous_target_b")
        heading_prev = math.atan2(p_prev[1], p_prev[0])
        v = v + cfg.kd_v * (p - p_prev) / cfg.dt
        wz += cfg.kd_w * wrap_angle(heading - heading_prev) / cfg.dt
    speed = float(np.hypot(v[0], v[1]))
    if speed > cfg.v_max:
        v = v * (cfg.v_max / speed)
    wz = min(max(wz, -cfg.w_max), cfg.w_max)
    return np.array([v[0], v[1], wz], dtype=np.float64)


class PerformanceController(Agent):
    """The paper's performance controller as an ``Agent`` (see the module docstring).

    ``act`` steers toward ``obs["subgoal"]`` when the observation has one (a local
    target, e.g. from Mariner or the global path), else toward ``obs["goal"]``.

    Args:
        config: Gains and limits; ``PerformanceControllerConfig()`` if None.

    Raises:
        ValueError: If ``config`` is not a ``PerformanceControllerConfig``.
    """

    def __init__(self, config: PerformanceControllerConfig | None = None) -> None:
        cfg = PerformanceControllerConfig() if config is None else config
        if not isinstance(cfg, PerformanceControllerConfig):
            raise ValueError(
                f"config must be a PerformanceControllerConfig, got {type(cfg).__name__}"
            )
        self.config = cfg
        self._previous: NDArray[np.float64] | None = None

    def reset(self, env: gym.Env | None = None) -> None:
        """Forget the previous target (the derivative term restarts at zero; ``env`` unused)."""
        self._previous = None

    def act(self, obs: Mapping[str, Any]) -> NDArray[np.float32]:
        """Command toward the observation's subgoal (or goal).

        Args:
            obs: Observation dict holding ``"subgoal"`` and/or ``"goal"``: (2,) or (3,)
                body-frame position, m.

        Returns:
            (3,) float32 ``(vx, vy, wz)``, m/s, m/s, rad/s, body frame.

        Raises:
            ValueError: If ``obs`` is not a mapping, has neither key, or the target is
                malformed or not finite.
        """
        if not isinstance(obs, Mapping):
            raise ValueError(f"obs must be an observation dict, got {type(obs).__name__}")
        key = next((k for k in TARGET_KEYS if k in obs), None)
        if key is None:
            raise ValueError(
                f"obs has no target: expected one of the keys {TARGET_KEYS}, got {sorted(obs)}"
            )
        target = _as_target(obs[key], f'obs["{key}"]')
        cmd = performance_command(target, self.config, self._previous)
        self._previous = target.copy()
        return cmd.astype(np.float32)
