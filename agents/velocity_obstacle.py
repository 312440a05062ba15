"""The velocity-obstacle shield as a closed-loop agent.

Each step: the inner agent (default: the performance controller toward ``obs["goal"]``,
which Mariner's subgoal may replace) gives the reference ``u_ref``; the cloud's ground
projection is segmented and bounded by ellipses (baseline A's obstacle model,
:mod:`~pcbf_gym.baselines.ellipse_fit`), tracked by constant-velocity Kalman filters
(:mod:`~pcbf_gym.baselines.tracking`, the robot's pose read from the env's body: the
odometry), and the shield (:mod:`~pcbf_gym.baselines.velocity_obstacle`) sends the
admissible command closest to ``u_ref``, or a stop. Timings: the CBF time is the whole
shield (fits, tracker and the velocity choice).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.base import Agent, StepTimings
from agents.performance import PerformanceController
from pcbf_gym.baselines.ellipse_fit import EllipseFitConfig, fit_ellipses
from pcbf_gym.baselines.tracking import EllipseTracker, TrackerConfig
from pcbf_gym.baselines.velocity_obstacle import (
    VelocityObstacleShield,
    VOConfig,
    VOResult,
    discs_from_ellipses,
)

__all__ = ["VOAgent"]


class VOAgent(Agent):
    """An inner agent's command, shielded by truncated velocity obstacles.

    Needs the ``cloud`` observation mode and :meth:`reset` with the env (its action box
    and the robot's pose).

    Args:
        inner: The reference policy (default: :class:`PerformanceController`).
        vo: Shield settings.
        fit: Segmentation and ellipse-fit settings.
        tracking: Tracker settings.

    Attributes:
        last: The last :class:`~pcbf_gym.baselines.velocity_obstacle.VOResult`.
    """

    def __init__(
        self,
        inner: Agent | None = None,
        vo: VOConfig | None = None,
        fit: EllipseFitConfig | None = None,
        tracking: TrackerConfig | None = None,
    ) -> None:
        self.inner = inner if inner is not None else PerformanceController()
        self.vo = vo or VOConfig()
        self.fit = fit or EllipseFitConfig()
        self.tracker = EllipseTracker(tracking)
        self.shield: VelocityObstacleShield | None = None
        self._body: Any = None
        self.last: VOResult | None = None
        self._time = math.nan

    def reset(self, env: gym.Env | None = None) -> None:
        """Forget the tracks; with ``env``, take its action box and the robot's body."""
        self.inner.reset(env)
        self.tracker.reset()
        self.last = None
        if env is not None:
            box = env.action_space
            self.shield = VelocityObstacleShield(box.low, box.high, self.vo)
            self._body = env.unwrapped.robot

    def act(self, obs: Mapping[str, Any]) -> NDArray[np.float32]:
        """``(3,)`` float32 shielded command ``(vx, vy, wz)``."""
        if self.shield is None or self._body is None:
            raise RuntimeError("VOAgent needs reset(env) first (action box and robot pose)")
        u_ref = np.asarray(self.inner.act(obs), dtype=np.float64)
        t0 = time.perf_counter()
        cloud = np.asarray(obs["points"])[np.asarray(obs["mask"]).astype(bool)]
        pose = self._body.pose
        self.tracker.update(tuple(fit_ellipses(cloud[:, :2], self.fit)), pose)
        ellipses, velocities = self.tracker.body_obstacles(pose)
        centers, radii = discs_from_ellipses(ellipses)
        self.last = self.shield(u_ref, centers, radii, velocities)
        self._time = time.perf_counter() - t0
        return self.last.u.astype(np.float32)

    def timings(self) -> StepTimings:
        """The last step's shield time (fits, tracker, choice), s, as the CBF time."""
        return StepTimings(cbf=self._time)

    def safety(self) -> dict | None:
        """``infeasible``: no admissible candidate (the stop); ``intervention``: ``|u - u_ref|``."""
        if self.last is None:
            return None
        return {"infeasible": not self.last.admissible, "intervention": self.last.intervention}
