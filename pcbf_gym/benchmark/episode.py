"""One episode of an :class:`~pcbf_gym.benchmark.agent.Agent` in a (wrapped) ``Go2NavEnv``.

:func:`drive_episode` is the one closed loop of the project's evaluations: the
benchmark's tasks (:func:`pcbf_gym.benchmark.runner.run_episode`) and
``scripts/evaluate.py`` both drive their agents through it.

Timings per step: the CBF time is the wrapper stack's ``info["safety"]["filter_time"]``
when it has a safety filter, else the agent's own (:meth:`Agent.timings`); the
local-planner time is ``info["mariner"]["plan_time"]`` on Mariner's update steps,
else the agent's own. Steps with neither are not timed.

Safety per step (:class:`~pcbf_gym.benchmark.metrics.SafetyTrace`): the wrapper stack's
``info["safety"]`` when it has a safety filter, else the agent's own
(:meth:`Agent.safety`). Among moving obstacles (``info["obstacle_pose"]``) the episode
keeps each obstacle's centre at every pose.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from pcbf_gym.benchmark.agent import Agent
from pcbf_gym.benchmark.metrics import SafetyTrace

__all__ = ["Episode", "drive_episode"]


@dataclass
class Episode:
    """What one episode leaves behind.

    Attributes:
        poses: (T, 3) float64 ``(x, y, yaw)`` base poses, m and rad, frame W: the reset
            pose followed by the pose after each step (``steps = T - 1``).
        steps: Control steps taken.
        reward: Sum of the step rewards (the return).
        success: The last step reached the goal.
        collision: The last step was in contact.
        fell: The last step ended in a fall (legged body).
        terminated: The env terminated the episode (goal, contact or fall).
        truncated: The last step was truncated (``TimeLimit``).
        min_obstacle_distance: Smallest ``info["min_obstacle_distance"]`` over the reset
            and every step, m.
        t_cbf: Wall time of each timed CBF evaluation, s.
        t_lp: Wall time of each timed local-planner call, s.
        dt: The env's control period, s.
        frames: ``env.render()`` after the reset and after each step (when asked for).
        end_speed: The robot's planar speed ``|(vx, vy)|`` after the last step, m/s
            (``info["velocity_b"]``; 0 before any step).
        obstacle_xy: ``(T, K, 2)`` obstacle centres at each pose, m, frame W, when the
            obstacles move (``info["obstacle_pose"]``); None otherwise.
        safety: The safety layer's per-step record.
    """

    poses: NDArray[np.float64]
    steps: int
    reward: float
    success: bool
    collision: bool
    fell: bool
    terminated: bool
    truncated: bool
    min_obstacle_distance: float
    t_cbf: list[float]
    t_lp: list[float]
    dt: float
    frames: list[Any] = field(default_factory=list)
    end_speed: float = 0.0
    obstacle_xy: NDArray[np.float64] | None = None
    safety: SafetyTrace = field(default_factory=SafetyTrace)


def _cbf_time(info: Mapping[str, Any], agent: Agent) -> float | None:
    safety = info.get("safety")
    if safety is not None and "filter_time" in safety:
        return safety["filter_time"]
    return agent.timings().cbf


def _lp_time(info: Mapping[str, Any], agent: Agent) -> float | None:
    mar = info.get("mariner")
    if mar is not None and mar.get("updated") and "plan_time" in mar:
        return mar["plan_time"]
    return agent.timings().lp


def _safety(info: Mapping[str, Any], agent: Agent) -> Mapping[str, Any] | None:
    safety = info.get("safety")
    return safety if safety is not None else agent.safety()


def _obstacle_xy(info: Mapping[str, Any]) -> NDArray[np.float64] | None:
    pose = info.get("obstacle_pose")
    return None if pose is None else np.asarray(pose, dtype=np.float64)[:, :2]


def drive_episode(
    env: gym.Env,
    agent: Agent,
    seed: int | None = None,
    options: Mapping[str, Any] | None = None,
    max_steps: int | None = None,
    stop_on_truncation: bool = True,
    render: bool = False,
    on_step: Callable[[Mapping[str, Any]], None] | None = None,
) -> Episode:
    """Reset ``env`` and ``agent`` and drive the agent until the episode ends.

    Args:
        env: The env (a ``Go2NavEnv`` under any wrappers); its infos carry ``pose``,
            ``success``, ``collision``, ``fall`` and ``min_obstacle_distance``.
        agent: The policy; ``agent.reset(env)`` runs after ``env.reset``.
        seed: ``env.reset`` seed.
        options: ``env.reset`` options (e.g. ``{"world_id": k}``).
        max_steps: Stop after this many steps; None: no limit of its own.
        stop_on_truncation: Stop on a truncated step too, not only on a terminated one
            (the benchmark's horizon is ``max_steps`` alone).
        render: Collect ``env.render()`` frames.
        on_step: Called with each step's ``info`` (e.g. ``SafetyStats.add``).

    Returns:
        The :class:`Episode`.

    Raises:
        ValueError: If neither ``max_steps`` nor ``stop_on_truncation`` bounds the loop.
    """
    if max_steps is None and not stop_on_truncation:
        raise ValueError("max_steps must be given when stop_on_truncation is False")
    obs, info = env.reset(seed=seed, options=None if options is None else dict(options))
    agent.reset(env)
    poses, t_cbf, t_lp = [info["pose"]], [], []
    frames = [env.render()] if render else []
    min_dist = float(info["min_obstacle_distance"])
    first_xy = _obstacle_xy(info)
    obstacle_xy = None if first_xy is None else [first_xy]
    trace, end_speed = SafetyTrace(), 0.0
    reward, steps = 0.0, 0
    success = collision = fell = term = trunc = False
    while max_steps is None or steps < max_steps:
        obs, r, term, trunc, info = env.step(agent.act(obs))
        steps += 1
        reward += float(r)
        poses.append(info["pose"])
        for times, t in ((t_cbf, _cbf_time(info, agent)), (t_lp, _lp_time(info, agent))):
            if t is not None:
                times.append(t)
        min_dist = min(min_dist, float(info["min_obstacle_distance"]))
        trace.add(_safety(info, agent))
        if obstacle_xy is not None:
            obstacle_xy.append(_obstacle_xy(info))
        if "velocity_b" in info:
            end_speed = float(np.hypot(*np.asarray(info["velocity_b"], dtype=np.float64)[:2]))
        success, collision = bool(info["success"]), bool(info["collision"])
        fell = bool(info["fall"])
        if on_step is not None:
            on_step(info)
        if render:
            frames.append(env.render())
        if term or (trunc and stop_on_truncation):
            break
    return Episode(
        poses=np.array(poses, dtype=np.float64),
        steps=steps,
        reward=reward,
        success=success,
        collision=collision,
        fell=fell,
        terminated=bool(term),
        truncated=bool(trunc),
        min_obstacle_distance=min_dist,
        t_cbf=t_cbf,
        t_lp=t_lp,
        dt=float(env.unwrapped.config.control_dt),
        frames=frames,
        end_speed=end_speed,
        obstacle_xy=None if obstacle_xy is None else np.stack(obstacle_xy),
        safety=trace,
    )
