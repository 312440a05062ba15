"""A trained Stable-Baselines3 model as an :class:`~agents.base.Agent`.

:class:`SB3Agent` gives physical commands from raw observations, so that a learned
policy is evaluated beside the scripted agents, in the same envs.
"""

from __future__ import annotations

import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from agents.base import Agent
from agents.sb3.algorithms import algorithm_class
from agents.sb3.config import VECNORMALIZE, AgentConfig
from agents.sb3.factories import LEARNER_ACTION_RANGE

__all__ = ["SB3Agent"]


class SB3Agent(Agent):
    """A trained SB3 model as an :class:`~agents.base.Agent` (physical commands).

    ``act`` normalises the raw observation with the training run's ``VecNormalize``
    statistics (if any), asks the model for a normalised action in ``[-1, 1]`` and maps
    it to the physical action box: the inverse of the factory's ``RescaleAction``. It
    therefore acts in :func:`~agents.sb3.factories.make_env` ``(cfg, learner=False)``
    envs, with or without the filter, like the scripted agents.

    Args:
        model: A trained model whose action space is ``LEARNER_ACTION_RANGE``.
        action_space: The physical action ``Box`` (the env's).
        obs_normalizer: ``VecNormalize`` with the training statistics, or None.
        deterministic: Use the policy's mean action.

    Raises:
        TypeError: If ``action_space`` is not a bounded Box.
    """

    def __init__(
        self,
        model: BaseAlgorithm,
        action_space: gym.spaces.Box,
        obs_normalizer: VecNormalize | None = None,
        deterministic: bool = True,
    ) -> None:
        if not isinstance(action_space, gym.spaces.Box) or not action_space.is_bounded():
            raise TypeError(f"action_space must be a bounded Box, got {action_space}")
        self.model = model
        self.obs_normalizer = obs_normalizer
        self.deterministic = bool(deterministic)
        self._low = action_space.low.astype(np.float64)
        self._span = (action_space.high - action_space.low).astype(np.float64)

    @classmethod
    def load(
        cls,
        model_path: str | Path,
        config: AgentConfig,
        action_space: gym.spaces.Box,
        vecnormalize_path: str | Path | None = None,
        deterministic: bool = True,
        device: str = "cpu",
    ) -> SB3Agent:
        """Load a saved model (and ``VecNormalize`` statistics).

        Args:
            model_path: The ``.zip`` saved by ``model.save``.
            config: The run's config (its ``algo`` loads the model).
            action_space: The physical action ``Box``.
            vecnormalize_path: Statistics saved by ``VecNormalize.save``; None: look
                for :data:`VECNORMALIZE` beside the model when the config normalises.
            deterministic: Use the policy's mean action.
            device: PyTorch device.

        Raises:
            FileNotFoundError: If the model, or the statistics a normalising config
                needs, are missing.
        """
        model_path = Path(model_path)
        if not model_path.exists():
            raise FileNotFoundError(f"no model file {model_path}")
        model = algorithm_class(config.algo).load(model_path, device=device)
        normalizer = None
        if config.normalize.enabled:
            stats = Path(vecnormalize_path or model_path.with_name(VECNORMALIZE))
            if not stats.exists():
                raise FileNotFoundError(
                    f"the config normalises observations but {stats} (VecNormalize "
                    "statistics) is missing; pass vecnormalize_path"
                )
            with stats.open("rb") as f:
                normalizer = pickle.load(f)  # the run's own statistics
            normalizer.training = False
        return cls(model, action_space, normalizer, deterministic)

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        """Physical command ``(vx, vy, wz)`` for a raw observation."""
        if not isinstance(obs, Mapping):
            raise ValueError(f"obs must be an observation dict, got {type(obs).__name__}")
        o: Any = {k: np.asarray(v) for k, v in obs.items()}
        if self.obs_normalizer is not None and self.obs_normalizer.norm_obs:
            o = self.obs_normalizer.normalize_obs(o)
        action, _ = self.model.predict(o, deterministic=self.deterministic)
        lo, hi = LEARNER_ACTION_RANGE
        unit = (np.clip(np.asarray(action, np.float64), lo, hi) - lo) / (hi - lo)
        return (self._low + self._span * unit).astype(np.float32)
