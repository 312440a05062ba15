"""Names in an agent config resolved to Stable-Baselines3 and PyTorch objects.

- :func:`algorithm_class`: ``algo: PPO`` -> ``stable_baselines3.PPO``.
- :func:`resolve_hyperparameters`: ``lin_<v>`` schedules (:class:`LinearSchedule`),
  ``train_freq`` lists and ``action_noise`` specs -> the algorithm's keyword arguments.
- :func:`resolve_policy_kwargs`: extractor, activation and optimiser names -> classes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import stable_baselines3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from torch import optim

from pcbf_gym.rl.features import activation_class, features_extractor_class
from pcbf_gym.rl.lagrangian import PPOLagrangian
from pcbf_gym.utils.checks import ConfigError, require

__all__ = [
    "EXTRA_ALGORITHMS",
    "SCHEDULED",
    "LinearSchedule",
    "algorithm_class",
    "resolve_hyperparameters",
    "resolve_policy_kwargs",
]

SCHEDULED = ("learning_rate", "clip_range", "clip_range_vf")
"""Hyperparameters that accept a ``lin_<v>`` schedule."""
ACTION_NOISES = {"normal": NormalActionNoise, "ornstein_uhlenbeck": OrnsteinUhlenbeckActionNoise}


#: Algorithms of pcbf_gym beside SB3's, by config name.
EXTRA_ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"PPOLagrangian": PPOLagrangian}


def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """``getattr(stable_baselines3, name)`` or one of :data:`EXTRA_ALGORITHMS`.

    Raises:
        ConfigError: If there is no algorithm of that name (the message lists them).
    """
    if isinstance(name, str) and name in EXTRA_ALGORITHMS:
        return EXTRA_ALGORITHMS[name]
    cls = getattr(stable_baselines3, name, None) if isinstance(name, str) else None
    if not (isinstance(cls, type) and issubclass(cls, BaseAlgorithm)):
        names = sorted(
            n
            for n in dir(stable_baselines3)
            if isinstance(getattr(stable_baselines3, n), type)
            and issubclass(getattr(stable_baselines3, n), BaseAlgorithm)
        )
        names += sorted(EXTRA_ALGORITHMS)
        raise ConfigError(f"unknown algorithm {name!r}: known are {', '.join(names)}")
    return cls


@dataclass(frozen=True)
class LinearSchedule:
    """``progress_remaining -> initial * progress_remaining`` (``lin_<v>`` in configs)."""

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        """The value at ``progress_remaining`` (1 at the start of training, 0 at the end)."""
        return progress_remaining * self.initial


def _schedule(value: Any, key: str) -> Any:
    if isinstance(value, str):
        if not value.startswith("lin_"):
            raise ConfigError(
                f"hyperparameters.{key}: a string must be 'lin_<value>', got {value!r}"
            )
        try:
            return LinearSchedule(float(value[4:]))
        except ValueError as err:
            raise ConfigError(f"hyperparameters.{key}: bad linear schedule {value!r}") from err
    return value


def _action_noise(spec: Any, action_dim: int) -> Any:
    """The SB3 action noise of ``{type: normal | ornstein_uhlenbeck, sigma: s}``."""
    name = "hyperparameters.action_noise"
    ok = isinstance(spec, Mapping) and set(spec) == {"type", "sigma"}
    ok = ok and isinstance(spec["type"], str) and spec["type"] in ACTION_NOISES
    require(ok, name, spec, "{type: normal | ornstein_uhlenbeck, sigma: <std>}")
    try:  # YAML 1.1 reads ``1e-1`` as a string, so numeric text counts too
        sigma = float(spec["sigma"])
    except (TypeError, ValueError):
        sigma = math.nan
    ok = math.isfinite(sigma) and sigma >= 0
    require(ok, f"{name}.sigma", spec["sigma"], "a finite number >= 0")
    return ACTION_NOISES[spec["type"]](mean=np.zeros(action_dim), sigma=sigma * np.ones(action_dim))


def resolve_hyperparameters(hyper: Mapping[str, Any], action_dim: int) -> dict[str, Any]:
    """The algorithm's keyword arguments from config values (see :mod:`agents.sb3.config`).

    Args:
        hyper: ``AgentConfig.hyperparameters``.
        action_dim: Action dimension (for ``action_noise``).

    Raises:
        ConfigError: On a malformed schedule or action noise.
    """
    out = dict(hyper)
    for key in SCHEDULED:
        if key in out:
            out[key] = _schedule(out[key], key)
    if isinstance(out.get("train_freq"), list):
        out["train_freq"] = tuple(out["train_freq"])
    if out.get("action_noise") is not None:
        out["action_noise"] = _action_noise(out["action_noise"], action_dim)
    return out


def resolve_policy_kwargs(policy_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """Policy keyword arguments with class names resolved to classes.

    Raises:
        ConfigError: On an unknown extractor, activation or optimiser name.
    """
    out = dict(policy_kwargs)
    name = out.get("features_extractor_class")
    if isinstance(name, str):
        out["features_extractor_class"] = features_extractor_class(name)
    name = out.get("activation_fn")
    if isinstance(name, str):
        out["activation_fn"] = activation_class(name)
    name = out.get("optimizer_class")
    if isinstance(name, str):
        cls = getattr(optim, name, None)
        if not (isinstance(cls, type) and issubclass(cls, optim.Optimizer)):
            raise ConfigError(f"policy_kwargs.optimizer_class {name!r} is not a torch.optim class")
        out["optimizer_class"] = cls
    return out
