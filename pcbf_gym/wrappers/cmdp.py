"""Constrained-MDP step signature: ``(obs, reward, cost, terminated, truncated, info)``.

Safety-Gymnasium and the constrained-RL tools built on it (OmniSafe, FSRL, ...) step an
environment as ``obs, reward, cost, terminated, truncated, info = env.step(action)``:
the cost is a separate signal that a constrained learner keeps below a budget instead
of folding it into the reward. pcbf_gym's envs report the cost in ``info["cost"]``
(1.0 on a step that ends in contact, 0.0 otherwise); :class:`CMDPStep` and
:class:`CMDPStepVec` lift it into the step's return value.

They change the step's arity, so they must be the **outermost** wrapper: a Gymnasium
wrapper stacked outside them would unpack five values. ``reset`` is unchanged
(``obs, info``), as in Safety-Gymnasium.

OmniSafe cannot be installed beside this library: every Safety-Gymnasium release it
depends on pins ``gymnasium==0.28.1`` and ``mujoco==2.3.3`` (checked for
safety-gymnasium 1.0.0 and omnisafe 0.5.0), while pcbf_gym needs Gymnasium >= 1.0. To
train an OmniSafe agent on pcbf_gym, run the env in its own process (e.g. behind a
pipe or a socket in a separate virtual environment) and, on OmniSafe's side, subclass
its ``CMDP`` environment base so that ``step`` forwards the action and returns the six
values of :class:`CMDPStep` as torch tensors.

Example:
    >>> import gymnasium as gym, pcbf_gym                                  # doctest: +SKIP
    >>> env = CMDPStep(gym.make("pcbf_gym/Go2Nav-v0"))                     # doctest: +SKIP
    >>> obs, info = env.reset(seed=0)                                      # doctest: +SKIP
    >>> obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["CMDPStep", "CMDPStepVec"]


def _missing(key: str) -> KeyError:
    return KeyError(
        f"info has no {key!r}: CMDPStep needs an env that reports its per-step cost in "
        f"info[{key!r}] (pcbf_gym's envs do), or pass cost_key= naming the key it uses"
    )


class CMDPStep(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Return ``(obs, reward, cost, terminated, truncated, info)`` from ``step``.

    Args:
        env: An env whose ``info[cost_key]`` is the step's cost (a finite number).
        cost_key: The info key of the cost.

    Raises:
        KeyError: At a step whose info has no ``cost_key``.
        ValueError: If the cost is not a finite number.
    """

    def __init__(self, env: gym.Env, cost_key: str = "cost") -> None:
        if not isinstance(cost_key, str) or not cost_key:
            raise ValueError(f"cost_key must be a non-empty string, got {cost_key!r}")
        gym.utils.RecordConstructorArgs.__init__(self, cost_key=cost_key)
        gym.Wrapper.__init__(self, env)
        self.cost_key = cost_key

    def step(self, action: Any) -> tuple[Any, float, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        """Step the env; the cost comes out of ``info[cost_key]``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.cost_key not in info:
            raise _missing(self.cost_key)
        cost = float(info[self.cost_key])
        if not np.isfinite(cost):
            raise ValueError(f"info[{self.cost_key!r}] must be a finite number, got {cost!r}")
        return obs, reward, cost, terminated, truncated, info


class CMDPStepVec(gym.vector.VectorWrapper, gym.utils.RecordConstructorArgs):
    """The batched :class:`CMDPStep`: ``cost`` is a ``(num_envs,)`` float64 array.

    Works with Gymnasium's ``SyncVectorEnv``/``AsyncVectorEnv`` (their info holds
    ``info[cost_key]`` batched, with the ``_cost`` mask of the envs that reported one)
    and with any vector env that reports a ``(num_envs,)`` cost the same way. An env
    that reported no cost in a step (e.g. the step that autoresets it, under
    Gymnasium's next-step autoreset) gets cost 0.

    Args:
        env: A Gymnasium vector env.
        cost_key: The info key of the cost.

    Raises:
        KeyError: At a step whose info has no ``cost_key``.
        ValueError: If a reported cost is not finite or has the wrong shape.
    """

    def __init__(self, env: gym.vector.VectorEnv, cost_key: str = "cost") -> None:
        if not isinstance(cost_key, str) or not cost_key:
            raise ValueError(f"cost_key must be a non-empty string, got {cost_key!r}")
        gym.utils.RecordConstructorArgs.__init__(self, cost_key=cost_key)
        gym.vector.VectorWrapper.__init__(self, env)
        self.cost_key = cost_key

    def step(self, actions: Any) -> tuple[Any, Any, np.ndarray, Any, Any, dict[str, Any]]:  # type: ignore[override]
        """Step every env; ``cost[i]`` is env i's ``info[cost_key]`` (0 where absent)."""
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if self.cost_key not in info:
            raise _missing(self.cost_key)
        cost = np.asarray(info[self.cost_key], dtype=np.float64)
        if cost.shape != (self.num_envs,):
            raise ValueError(
                f"info[{self.cost_key!r}] must have shape ({self.num_envs},), got {cost.shape}"
            )
        reported = np.asarray(info.get(f"_{self.cost_key}", np.ones(self.num_envs, bool)))
        cost = np.where(reported, cost, 0.0)
        if not np.isfinite(cost).all():
            raise ValueError(f"info[{self.cost_key!r}] must be finite, got {cost}")
        return obs, reward, cost, terminated, truncated, info
