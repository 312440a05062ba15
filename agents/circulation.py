"""Baseline B as a closed-loop agent: SDF barrier + circulation CBF-QP + direction choice.

Baseline B (Unlu et al., ICRA 2024) chooses the circulation direction by rolling the
closed loop forward.
Two variants (``choice=``):

- ``"replan"`` (default, the method as specified): every 1.5 s, roll the barrier + QP
  loop forward from the current pose among the current cloud for each direction
  (:func:`~pcbf_gym.baselines.direction_choice.choose_direction`), keep the shortest
  successful rollout, and switch only when it is shorter than 0.7x the current one's.
- ``"episode"`` (the "simpler variant (choice)"): one set of rollouts at the start of
  each episode, one per direction (counter-clockwise, clockwise), in a private copy of
  the env on the same world; the direction whose rollout reaches the goal in the
  fewest steps is kept for the episode (if neither does, the one that ends nearer the
  goal).
"""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np

from agents.base import Agent
from pcbf_gym.baselines.circulation import CCW, CW, CirculationFilter
from pcbf_gym.baselines.direction_choice import DirectionChoiceConfig, choose_direction
from pcbf_gym.baselines.sdf_barrier import SDFBarrier
from pcbf_gym.benchmark.agent import StepTimings
from pcbf_gym.envs import Go2NavEnv
from pcbf_gym.utils.checks import one_of

__all__ = ["CHOICES", "CirculationAgent"]

#: Direction-choice variants (see the module docstring).
CHOICES = ("replan", "episode")


class CirculationAgent(Agent):
    """Drives toward ``obs["goal"]`` with baseline B's circulation CBF-QP.

    Needs the ``cloud`` observation mode (``obs["points"]``, ``obs["mask"]``).

    Args:
        barrier: The SDF barrier (defaults: like-for-like footprint 1.0 x 0.6 m).
        filter: The circulation QP.
        choice: One of :data:`CHOICES`.
        rollouts: Rollout and switching rules of ``"replan"``.
        rollout_steps: Horizon of each env-copy rollout of ``"episode"``, steps.

    Attributes:
        omega: The current direction (``CCW``, ``CW``, or None for no circulation).
        last_cbf_time: Wall time (s) of the last barrier + QP evaluation.
        last_choice_time: Wall time (s) of the last re-plan's rollouts (``"replan"``).
        switches: Direction changes in the current episode.
    """

    def __init__(
        self,
        barrier: SDFBarrier | None = None,
        filter: CirculationFilter | None = None,
        choice: str = "replan",
        rollouts: DirectionChoiceConfig | None = None,
        rollout_steps: int = 600,
    ) -> None:
        one_of("choice", choice, CHOICES)
        self.barrier = barrier or SDFBarrier()
        self.filter = filter or CirculationFilter()
        self.choice = choice
        self.rollouts = rollouts or DirectionChoiceConfig()
        self.rollout_steps = int(rollout_steps)
        self.omega: int | None = CCW
        self.last_cbf_time = self.last_choice_time = math.nan
        self.switches = 0
        self._steps = 0

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """``(3,)`` float32 command ``(vx, vy, wz)`` for the current direction."""
        if self.choice == "replan" and self._steps % self.rollouts.replan_period == 0:
            self._replan(obs)
        self._steps += 1
        return self._act(obs, self.omega)

    def _cloud(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.asarray(obs["points"], dtype=np.float64)[np.asarray(obs["mask"]).astype(bool)]

    def _replan(self, obs: dict[str, np.ndarray]) -> None:
        t0 = time.perf_counter()
        goal = np.asarray(obs["goal"], dtype=np.float64)
        omega, _ = choose_direction(
            self.omega, self._cloud(obs), goal, self.barrier, self.filter, self.rollouts
        )
        self.switches += int(omega != self.omega and self._steps > 0)
        self.omega = omega
        self.last_choice_time = time.perf_counter() - t0

    def _act(self, obs: dict[str, np.ndarray], omega: int | None) -> np.ndarray:
        t0 = time.perf_counter()
        r = self.barrier(self._cloud(obs))
        u, _ = self.filter.solve(np.asarray(obs["goal"], dtype=np.float64), r, omega)
        self.last_cbf_time = time.perf_counter() - t0
        return u.astype(np.float32)

    def timings(self) -> StepTimings:
        """The last step's barrier + QP time (its CBF), s; it has no local planner."""
        return StepTimings(cbf=self.last_cbf_time)

    def reset(self, env: gym.Env | None = None) -> None:
        """Start a new episode (the ``"replan"`` variant re-plans on the next step).

        Args:
            env: The env, reset on the episode's world; the ``"episode"`` variant picks
                its direction here by rollouts in a copy of it (without an env it keeps
                the current direction).
        """
        self._steps = self.switches = 0
        if self.choice == "episode" and env is not None:
            self._choose_in_env_copy(env)

    def _choose_in_env_copy(self, env: gym.Env) -> None:
        """Roll out both directions in a copy of ``env`` and keep the faster one."""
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
