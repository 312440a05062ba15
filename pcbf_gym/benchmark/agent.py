"""``Agent``: the protocol between the library's episode runner and every policy.

The benchmark (:mod:`pcbf_gym.benchmark.episode`) drives agents it does not know: the
scripted and learned agents and the baselines' closed-loop agents live in the
top-level ``agents`` package, which imports the library, never the other way round.
This module is the one contract they share; it lives beside the runner because the
runner is the only library code that drives an agent.

A step's timings: the safety filter and the local planner of a wrapper stack report
their own (``info["safety"]["filter_time"]``, ``info["mariner"]["plan_time"]``); an
agent that runs its own CBF or planner inside ``act`` (the baselines) reports them
through :meth:`Agent.timings`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

__all__ = ["Agent", "StepTimings"]


@dataclass(frozen=True)
class StepTimings:
    """Wall times of the last ``act`` call's own safety and planning work.

    Attributes:
        cbf: The agent's CBF evaluation (barrier and QP), s; None if it has none.
        lp: The agent's local-planner call, s; None if it has none.
    """

    cbf: float | None = None
    lp: float | None = None


class Agent(ABC):
    """A policy from observations to body-frame velocity commands.

    Subclasses implement ``act``; stateful agents also override ``reset``, which the
    episode runner calls after every ``env.reset``; agents with their own CBF or
    planner override ``timings``.
    """

    @abstractmethod
    def act(self, obs: Mapping[str, Any]) -> NDArray[np.float32]:
        """Command for one observation.

        Args:
            obs: The environment's observation dict (body-frame quantities).

        Returns:
            (3,) float32 ``(vx, vy, wz)``: body-frame linear velocity, m/s, and yaw rate,
            rad/s (counter-clockwise positive).
        """

    def reset(self, env: gym.Env | None = None) -> None:  # noqa: B027 (optional hook)
        """Start a new episode: forget per-episode state (no-op for stateless agents).

        Args:
            env: The (wrapped) env, already reset on the episode's world, for agents
                that look at it (e.g. baseline B's rollout-based direction choice, or
                fitting their limits into its action box); None outside an episode
                runner.
        """

    def timings(self) -> StepTimings:
        """Wall times of the agent's own CBF and planner in the last ``act`` call."""
        return StepTimings()

    def safety(self) -> Mapping[str, Any] | None:
        """The last ``act`` call's own safety outcome, for an agent that is its own filter.

        Returns:
            None (the default: the agent filters nothing, or a wrapper reports
            ``info["safety"]``), or a mapping with ``infeasible`` (bool: the agent's
            safety condition could not be met, e.g. its solver failed or no command was
            admissible) and ``intervention`` (``|u - u_ref|``, or None when the agent
            has no reference command to compare with).
        """
        return None

    def __call__(self, obs: Mapping[str, Any]) -> NDArray[np.float32]:
        """Alias of ``act``."""
        return self.act(obs)
