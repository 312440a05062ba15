"""Wrappers between the safety filter and a learning agent.

Stable-Baselines3 stores the action its policy *sampled*; behind a
:class:`~pcbf_gym.wrappers.VesselSafetyFilter` the env applied another one. What the
learner should see of that is a choice; :class:`LearnerFeedback` offers the options
(stack: env -> ... -> filter -> ``LearnerFeedback`` -> ``RescaleAction`` to [-1, 1]):

1. **The applied action in ``info``** (always on): ``info["applied_action"]`` is the
   command the env received (``info["safety"]["u_safe"]`` with the filter, else the
   action itself), expressed in the learner's normalised action range (by default
   [-1, 1], the range of the ``RescaleAction`` outside). The physical ``u_ref`` and
   ``u_safe`` stay in ``info["safety"]``.
2. **An intervention penalty** (off by default, ``intervention_penalty = lambda = 0``):
   ``reward += -lambda * |u_safe - u_ref|^2`` (physical units: (m/s)^2 and (rad/s)^2),
   reported as ``info["reward_intervention"]`` so that the reward is still the sum of
   the ``info["reward_*"]`` terms. Without a filter there is no intervention and the
   term is 0, so one configuration trains filtered and unfiltered runs alike.
3. **The applied action in the replay buffer** (off-policy algorithms, off by
   default): :func:`applied_action_algorithm` derives a subclass of an SB3 off-policy
   algorithm (SAC, TD3, DDPG, ...) whose ``_store_transition`` stores
   ``info["applied_action"]`` instead of the sampled action. On-policy algorithms (PPO,
   A2C) must keep their own sample: their update needs its log-probability.

**Default: the filter is part of the environment** (options 2 and 3 off). The filter
maps the sampled action and the current scan to the applied action, so from the
learner's side it is part of the environment's dynamics, and the learner faces an
ordinary (partially observed) MDP; storing the sampled action is then exactly right
for every algorithm, and the task reward stays the env's, so returns of filtered and
unfiltered runs compare directly. The penalty teaches the policy to propose actions
the filter need not change (useful when the filter is removed at deployment) at the
price of a shaped objective. Storing ``u_safe`` makes the critic learn the unfiltered
dynamics from safe actions only, while the actor's gradient is taken at its own,
possibly unsafe, proposals, where the critic then has no data. Both are opt-in.

:class:`WorldSchedule` picks the world of each episode from a list of world ids (the
env's ``reset(options={"world_id": k})``): disjoint training and held-out worlds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pcbf_gym.utils.arrays import host_array

__all__ = [
    "APPLIED_ACTION_KEY",
    "LearnerFeedback",
    "LearnerFeedbackVec",
    "WorldSchedule",
    "applied_action_algorithm",
    "intervention_reward",
]

APPLIED_ACTION_KEY = "applied_action"
"""``info`` key of the applied action in the learner's normalised range."""


def intervention_reward(safety: dict[str, Any], penalty: float) -> np.ndarray:
    """``-penalty * |u_safe - u_ref|^2`` of ``info["safety"]`` (one env, or batched).

    Args:
        safety: The filter's ``info["safety"]``: ``u_safe``, ``u_ref`` ``(..., D)``
            physical commands (m/s, rad/s).
        penalty: ``lambda >= 0``.

    Returns:
        ``(...)`` float64, the reward term (<= 0).
    """
    du = np.asarray(safety["u_safe"], np.float64) - np.asarray(safety["u_ref"], np.float64)
    return -penalty * np.einsum("...i,...i->...", du, du)


class LearnerFeedback(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """What a learner sees of the safety filter: applied action, penalty, success flag.

    Sits directly outside the filter (physical units on both sides). Adds to ``info``:
    ``applied_action`` (see the module docstring), ``reward_intervention`` (when the
    filter reported ``info["safety"]``) and ``is_success`` (a copy of
    ``info["success"]``, the key SB3's ``EvalCallback`` reads).

    Args:
        env: An env with a ``Box`` action space in physical units (possibly a
            :class:`~pcbf_gym.wrappers.VesselSafetyFilter`).
        intervention_penalty: ``lambda >= 0``; the reward gets
            ``-lambda * |u_safe - u_ref|^2``.
        action_range: ``(min, max)`` of the learner's normalised actions (the
            ``RescaleAction`` outside); ``applied_action`` is mapped into it.

    Raises:
        TypeError: If the action space is not a bounded ``Box``.
        ValueError: If ``intervention_penalty`` is negative or not finite, or
            ``action_range`` is not ``min < max``.
    """

    def __init__(
        self,
        env: gym.Env,
        intervention_penalty: float = 0.0,
        action_range: tuple[float, float] = (-1.0, 1.0),
    ) -> None:
        box = env.action_space
        if not isinstance(box, spaces.Box) or not box.is_bounded():
            raise TypeError(f"LearnerFeedback needs a bounded Box action space, got {box}")
        lam = float(intervention_penalty)
        if not (math.isfinite(lam) and lam >= 0.0):
            raise ValueError(f"intervention_penalty must be finite and >= 0, got {lam!r}")
        lo, hi = (float(v) for v in action_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"action_range must be (min, max) with min < max, got {action_range}")
        gym.utils.RecordConstructorArgs.__init__(
            self, intervention_penalty=lam, action_range=(lo, hi)
        )
        gym.Wrapper.__init__(self, env)
        self.intervention_penalty = lam
        self.action_range = (lo, hi)
        self._low = box.low.astype(np.float64)
        self._span = (box.high - box.low).astype(np.float64)

    def normalise(self, action: Any) -> np.ndarray:
        """A physical action expressed in ``action_range`` (float32)."""
        lo, hi = self.action_range
        unit = (np.asarray(action, dtype=np.float64) - self._low) / self._span
        return (lo + (hi - lo) * unit).astype(np.float32)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env; add the applied action, the penalty and ``is_success``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        safety = info.get("safety")
        if safety is not None:
            penalty = float(intervention_reward(safety, self.intervention_penalty))
            info["reward_intervention"] = penalty
            reward = float(reward) + penalty
            applied = safety["u_safe"]
        else:
            applied = info.get("action_applied", action)
        info[APPLIED_ACTION_KEY] = self.normalise(applied)
        if "success" in info:
            info["is_success"] = bool(info["success"])
        return obs, reward, terminated, truncated, info


class LearnerFeedbackVec(gym.vector.VectorWrapper):
    """:class:`LearnerFeedback` for a vector env (the same ``info`` keys, batched).

    Sits directly outside a :class:`~pcbf_gym.wrappers.VesselSafetyFilterVec` (or on
    an unfiltered vector env) with physical actions on both sides; adds ``(N, D)``
    ``applied_action``, ``(N,)`` ``reward_intervention`` (with the filter) and ``(N,)``
    ``is_success``, and subtracts the penalty from the rewards.

    Args:
        env: A vector env whose single action space is a bounded ``Box``.
        intervention_penalty: ``lambda >= 0``.
        action_range: ``(min, max)`` of the learner's normalised actions.

    Raises:
        TypeError, ValueError: As :class:`LearnerFeedback`.
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        intervention_penalty: float = 0.0,
        action_range: tuple[float, float] = (-1.0, 1.0),
    ) -> None:
        super().__init__(env)
        # the single-env wrapper owns the checks and the normalisation
        self._one = LearnerFeedback(_SpaceOnly(env.single_action_space), intervention_penalty,
                                    action_range)  # fmt: skip
        self.intervention_penalty = self._one.intervention_penalty
        self.action_range = self._one.action_range

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step the envs; add the applied actions, the penalty and ``is_success``."""
        obs, reward, terminated, truncated, info = self.env.step(actions)
        safety = info.get("safety")
        if safety is not None:
            penalty = intervention_reward(safety, self.intervention_penalty)
            info["reward_intervention"] = penalty
            reward = host_array(reward) + penalty.astype(np.float32)
            applied = safety["u_safe"]
        else:
            applied = info.get("action_applied", actions)
        info[APPLIED_ACTION_KEY] = self._one.normalise(host_array(applied))
        if "success" in info:
            info["is_success"] = host_array(info["success"]).astype(bool)
        return obs, reward, terminated, truncated, info


class _SpaceOnly(gym.Env):
    """An env that only has an action space (for :class:`LearnerFeedback`'s checks)."""

    def __init__(self, action_space: spaces.Space) -> None:
        self.action_space = action_space


class WorldSchedule(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Choose each episode's world id from a fixed list.

    A reset whose ``options`` already name a ``world`` or ``world_id`` is passed on
    unchanged; otherwise ``options["world_id"]`` is set to the next id: in order,
    cycling (``shuffle=False``: an evaluation over ``len(world_ids)`` episodes sees
    every world once), or uniformly at random (``shuffle=True``, from a generator
    seeded by ``seed`` and re-seeded by every ``reset(seed=...)``).

    Args:
        env: An env whose ``reset`` accepts ``options={"world_id": k}`` (pcbf_gym's).
        world_ids: The ids, e.g. ``range(100_000, 100_050)`` (a ``range`` is not
            expanded).
        shuffle: Random (True) or cyclic (False) order.
        seed: Seed of the random order (None: a seeded reset's seed, else fresh entropy).

    Raises:
        ValueError: If ``world_ids`` is empty or holds a negative or non-integer id.
    """

    def __init__(
        self,
        env: gym.Env,
        world_ids: Sequence[int],
        shuffle: bool = False,
        seed: int | None = None,
    ) -> None:
        if len(world_ids) == 0:
            raise ValueError("world_ids must hold at least one world id")
        ends = (world_ids[0], world_ids[-1]) if isinstance(world_ids, range) else world_ids
        bad = [k for k in ends if isinstance(k, bool) or not isinstance(k, (int, np.integer))]
        bad += [k for k in ends if not bad and k < 0]
        if bad:
            raise ValueError(f"world ids must be integers >= 0, got {bad[:5]}")
        gym.utils.RecordConstructorArgs.__init__(
            self, world_ids=world_ids, shuffle=shuffle, seed=seed
        )
        gym.Wrapper.__init__(self, env)
        self.world_ids = world_ids
        self.shuffle = bool(shuffle)
        self._rng = np.random.default_rng(seed) if seed is not None else None
        self._next = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict]:
        """Reset the env in the next scheduled world."""
        options = dict(options or {})
        if "world" not in options and "world_id" not in options:
            options["world_id"] = self.next_world(seed)
        return self.env.reset(seed=seed, options=options)

    def next_world(self, seed: int | None = None) -> int:
        """The id of the next scheduled world (advances the schedule)."""
        if not self.shuffle:
            k = self.world_ids[self._next % len(self.world_ids)]
            self._next += 1
            return int(k)
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        self._next += 1
        return int(self.world_ids[int(self._rng.integers(len(self.world_ids)))])


class _AppliedActionStorage:
    """Mixin for SB3 off-policy algorithms: store the applied action in the buffer.

    ``_store_transition`` replaces, per env, the sampled ``buffer_action`` by
    ``policy.scale_action(info["applied_action"])`` (the applied action in the
    learner's action space, scaled as SB3 scales its own buffer actions; the identity
    for the [-1, 1] spaces the factory builds). Envs whose info lacks the key keep the
    sampled action.
    """

    def _store_transition(
        self,
        replay_buffer: Any,
        buffer_action: np.ndarray,
        new_obs: Any,
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        stored = np.array(buffer_action, copy=True)
        for i, info in enumerate(infos):
            applied = info.get(APPLIED_ACTION_KEY)
            if applied is not None:
                stored[i] = self.policy.scale_action(np.asarray(applied, dtype=np.float32))
        super()._store_transition(replay_buffer, stored, new_obs, reward, dones, infos)


_APPLIED_CLASSES: dict[type, type] = {}


def applied_action_algorithm(algorithm: type) -> type:
    """An SB3 off-policy algorithm class that stores applied actions in its buffer.

    Args:
        algorithm: An SB3 off-policy algorithm with continuous actions (SAC, TD3,
            DDPG: subclasses of ``OffPolicyAlgorithm``).

    Returns:
        ``Applied<Name>``, a subclass of ``algorithm`` (one per algorithm, cached);
        models it saves load with ``algorithm.load``.

    Raises:
        TypeError: If ``algorithm`` is not an off-policy algorithm.
    """
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    if not (isinstance(algorithm, type) and issubclass(algorithm, OffPolicyAlgorithm)):
        raise TypeError(
            "storing the applied action needs an off-policy algorithm (SAC, TD3, DDPG, ...); "
            f"{getattr(algorithm, '__name__', algorithm)!r} is not one: on-policy updates "
            "need the log-probability of the policy's own sample"
        )
    if algorithm not in _APPLIED_CLASSES:
        _APPLIED_CLASSES[algorithm] = type(
            f"Applied{algorithm.__name__}",
            (_AppliedActionStorage, algorithm),
            {"__module__": __name__, "__doc__": _AppliedActionStorage.__doc__},
        )
    return _APPLIED_CLASSES[algorithm]
