"""Baseline B as a closed-loop agent: SDF barrier + circulation CBF-QP + direction choice.

BASELINES.md B.4 chooses the circulation direction by rolling the closed loop forward;
this module implements its "simpler variant (choice)": one set of rollouts at the start
of each episode, one per direction (counter-clockwise, clockwise), in a private copy of
the env on the same world. The direction whose rollout reaches the goal in the fewest
steps is kept for the episode (if neither does, the one that ends nearer the goal).
The periodic re-planning of the full method is not implemented.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from agents.base import Agent
from pcbf_gym.baselines.circulation import CCW, CW, CirculationFilter
from pcbf_gym.baselines.sdf_barrier import SDFBarrier

__all__ = ["CirculationAgent"]


class CirculationAgent(Agent):
    """Drives toward ``obs["goal"]`` with baseline B's circulation CBF-QP.

    Needs the ``cloud`` observation mode (``obs["points"]``, ``obs["mask"]``).

    Args:
        barrier: The SDF barrier (defaults: like-for-like footprint 1.0 x 0.6 m).
        filter: The circulation QP.
        rollout_steps: Horizon of each direction rollout, steps.

    Attributes:
        omega: The direction chosen for the current episode (``CCW`` or ``CW``).
        last_cbf_time: Wall time (s) of the last barrier + QP evaluation.
    """

    def __init__(
        self,
        barrier: SDFBarrier | None = None,
        filter: CirculationFilter | None = None,
        rollout_steps: int = 600,
    ) -> None:
        self.barrier = barrier or SDFBarrier()
        self.filter = filter or CirculationFilter()
        self.rollout_steps = int(rollout_steps)
        self.omega = CCW
        self.last_cbf_time = math.nan

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """``(3,)`` float32 command ``(vx, vy, wz)`` for the current direction."""
        return self._act(obs, self.omega)

    def _act(self, obs: dict[str, np.ndarray], omega: int) -> np.ndarray:
        t0 = time.perf_counter()
        cloud = np.asarray(obs["points"])[np.asarray(obs["mask"]).astype(bool)]
        r = self.barrier(cloud)
        u, _ = self.filter.solve(np.asarray(obs["goal"], dtype=np.float64), r, omega)
        self.last_cbf_time = time.perf_counter() - t0
        return u.astype(np.float32)

    def on_reset(self, env: Any) -> None:
        """Choose the circulation direction by rolling out both in a copy of ``env``."""
        from pcbf_gym.envs import Go2NavEnv

        base = env.unwrapped
        scores = {}
        for omega in (CCW, CW):
            sim = Go2NavEnv(base.config)
            obs, info = sim.reset(seed=0, options={"world": base.world})
            steps = self.rollout_steps
            for k in range(self.rollout_steps):
                obs, _, term, _, info = sim.step(self._act(obs, omega))
                if term:
                    steps = k + 1
                    break
            ok = bool(info["success"])
            scores[omega] = (not ok, steps if ok else info["distance_to_goal"])
            sim.close()
        self.omega = min(scores, key=scores.get)
