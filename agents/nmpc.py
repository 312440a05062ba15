"""Baseline A as a closed-loop agent: ellipse obstacles + discrete-time CBF NMPC.

Each step: the cloud's ground projection is segmented and bounded by ellipses
(:mod:`~pcbf_gym.baselines.ellipse_fit`), and the NMPC (:mod:`~pcbf_gym.baselines.nmpc`)
plans toward the goal around them; the first control ``(v, w)`` is sent as
``(v, 0, w)`` (as Jian et al., ICRA 2023, do). Timings for the benchmark
(:meth:`NMPCAgent.timings`): the CBF time is the obstacle model (segmentation + ellipse
fits, and the tracker when on), the local-planner time the NMPC solve.

With ``tracking`` (a :class:`~pcbf_gym.baselines.tracking.TrackerConfig`) the ellipses
are tracked across scans by constant-velocity Kalman filters in the world frame (the
robot's own motion removed with its pose, read from the env's body at each step: the
odometry), and the NMPC predicts each ellipse's centre over its horizon as
``c_k = c + v k T``.
"""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np

from agents.base import Agent
from pcbf_gym.baselines.ellipse_fit import EllipseFitConfig, fit_ellipses
from pcbf_gym.baselines.nmpc import EllipseNMPC, NMPCConfig, NMPCInfo
from pcbf_gym.baselines.tracking import EllipseTracker, TrackerConfig
from pcbf_gym.benchmark.agent import StepTimings
from pcbf_gym.config import replace

__all__ = ["NMPCAgent"]


class NMPCAgent(Agent):
    """Drives toward ``obs["goal"]`` with baseline A's NMPC.

    Needs the ``cloud`` observation mode (``obs["points"]``, ``obs["mask"]``).

    Args:
        fit: Segmentation and ellipse-fit settings.
        nmpc: NMPC settings. :meth:`reset` with an env narrows its speed and yaw-rate bounds to
            the env's action box, so that the plan is what the robot can execute.
        tracking: Track the ellipses (constant-velocity Kalman filters) and predict their
            centres over the horizon; None: static ellipses. Needs :meth:`reset` with the
            env (the robot's pose).

    Attributes:
        last_cbf_time: Wall time (s) of the last obstacle-model update.
        last_lp_time: Wall time (s) of the last NMPC solve.
        last_info: The last :class:`~pcbf_gym.baselines.nmpc.NMPCInfo`.
    """

    def __init__(
        self,
        fit: EllipseFitConfig | None = None,
        nmpc: NMPCConfig | None = None,
        tracking: TrackerConfig | None = None,
    ) -> None:
        self.fit = fit or EllipseFitConfig()
        self.nmpc_config = nmpc or NMPCConfig()
        self.nmpc = EllipseNMPC(self.nmpc_config)
        self.tracker = None if tracking is None else EllipseTracker(tracking)
        self._body = None
        self.last_cbf_time = self.last_lp_time = math.nan
        self.last_info: NMPCInfo | None = None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """``(3,)`` float32 command ``(v, 0, w)``."""
        t0 = time.perf_counter()
        cloud = np.asarray(obs["points"])[np.asarray(obs["mask"]).astype(bool)]
        ellipses = tuple(fit_ellipses(cloud[:, :2], self.fit))
        velocities = None
        if self.tracker is not None:
            if self._body is None:
                raise RuntimeError("tracking needs the robot's pose: call reset(env) first")
            pose = self._body.pose
            self.tracker.update(ellipses, pose)
            ellipses, velocities = self.tracker.body_obstacles(pose)
        self.last_cbf_time = time.perf_counter() - t0
        goal = np.asarray(obs["goal"], dtype=np.float64)
        u, info = self.nmpc.solve(goal, ellipses, velocities)
        self.last_lp_time, self.last_info = info.solve_time, info
        return np.array([u[0], 0.0, u[1]], dtype=np.float32)

    def timings(self) -> StepTimings:
        """The last step's obstacle-model time (CBF) and NMPC solve time (planner), s."""
        return StepTimings(cbf=self.last_cbf_time, lp=self.last_lp_time)

    def safety(self) -> dict:
        """``infeasible``: the last solve failed (a safeguard ran); no reference to compare."""
        ok = self.last_info is None or self.last_info.success
        return {"infeasible": not ok, "intervention": None}

    def reset(self, env: gym.Env | None = None) -> None:
        """Forget the warm start and the tracks; with ``env``, fit the NMPC into its box."""
        if self.tracker is not None:
            self.tracker.reset()
            self._body = None if env is None else env.unwrapped.robot
        if env is not None:
            high = np.asarray(env.action_space.high, dtype=np.float64)
            cfg = replace(
                self.nmpc_config,
                v_max=min(self.nmpc_config.v_max, float(high[0])),
                w_max=min(self.nmpc_config.w_max, float(high[2])),
            )
            if cfg != self.nmpc.config:
                self.nmpc = EllipseNMPC(cfg)
        self.nmpc.reset()
