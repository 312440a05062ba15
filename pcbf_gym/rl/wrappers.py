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
import torch
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from pcbf_gym.utils.arrays import host_array

__all__ = [
    "APPLIED_ACTION_KEY",
    "LearnerFeedback",
    "LearnerFeedbackVec",
    "RescaleActionVec",
    "WorldSchedule",
    "affine_map",
    "applied_action_algorithm",
    "intervention_reward",
]

APPLIED_ACTION_KEY = "applied_action"
"""``info`` key of the applied action in the learner's normalised range."""


def _float64(x: Any) -> Any:
    """``x`` as float64 in its own kind: a torch tensor stays on its device, else numpy."""
    return x.to(torch.float64) if isinstance(x, torch.Tensor) else np.asarray(x, np.float64)


def _float32(x: Any) -> Any:
    return x.to(torch.float32) if isinstance(x, torch.Tensor) else np.asarray(x, np.float32)


def _kind_of(x: Any, like: Any) -> Any:
    """``x`` as the kind of ``like``: a tensor on its device, or numpy (a copy when they differ).

    Only host paths mix kinds (a numpy filter on a torch env), so the copy costs no extra sync.
    """
    if isinstance(like, torch.Tensor):
        return torch.as_tensor(x, device=like.device)
    return host_array(x)


def intervention_reward(safety: dict[str, Any], penalty: float) -> Any:
    """``-penalty * |u_safe - u_ref|^2`` of ``info["safety"]`` (one env, or batched).

    Args:
        safety: The filter's ``info["safety"]``: ``u_safe``, ``u_ref`` ``(..., D)``
            physical commands (m/s, rad/s), numpy arrays or torch tensors.
        penalty: ``lambda >= 0``.

    Returns:
        ``(...)`` float64, the reward term (<= 0): a tensor on the commands' device for
        tensors, else numpy. 0 where ``u_ref`` is not finite: the filter rejects such a
        proposal (a device filter stops that env and flags it), and a NaN reward would
        stop the learner.
    """
    du = _float64(safety["u_safe"]) - _float64(safety["u_ref"])
    xp = torch if isinstance(du, torch.Tensor) else np
    return -penalty * xp.nan_to_num((du * du).sum(-1), nan=0.0, posinf=0.0)


def affine_map(x: Any, low: Any, high: Any, new_low: Any, new_high: Any) -> Any:
    """``x`` in ``[low, high]`` mapped affinely onto ``[new_low, new_high]``, elementwise.

    One statement for numpy arrays and torch tensors (the bounds of the same kind, or
    Python floats); e.g. a physical command in the action box expressed in the
    learner's ``[-1, 1]``.
    """
    return new_low + (new_high - new_low) * ((x - low) / (high - low))


class _Constants:
    """Numpy constants and their torch copies, made once per device.

    The copy for the wrapped env's device is made at construction, so a device step
    never copies host data; another device gets its copy at first use.
    """

    def __init__(self, *arrays: np.ndarray, device: Any = None) -> None:
        self.numpy = arrays
        self._torch: dict[torch.device, tuple[torch.Tensor, ...]] = {}
        if device is not None:
            self._make(torch.device(device))

    def _make(self, device: torch.device) -> tuple[torch.Tensor, ...]:
        made = tuple(torch.as_tensor(a, device=device) for a in self.numpy)
        self._torch[made[0].device] = made  # keyed as tensors name it (cuda -> cuda:0)
        return made

    def like(self, x: Any) -> tuple[Any, ...]:
        """The constants of ``x``'s kind (on its device for a tensor)."""
        if not isinstance(x, torch.Tensor):
            return self.numpy
        got = self._torch.get(x.device)
        return got if got is not None else self._make(x.device)


def _env_device(env: Any) -> Any:
    """The torch device of a device-batched env (``env.unwrapped.device``), else None."""
    return getattr(env.unwrapped, "device", None)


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
        self._high = box.high.astype(np.float64)

    def normalise(self, action: Any) -> np.ndarray:
        """A physical action expressed in ``action_range`` (float32)."""
        unit = affine_map(_float64(action), self._low, self._high, *self.action_range)
        return unit.astype(np.float32)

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
    float32 ``applied_action``, ``(N,)`` float64 ``reward_intervention`` (with the
    filter) and ``(N,)`` bool ``is_success``, and subtracts the penalty from the
    rewards. Torch in, torch out on the same device (no host round trip: a
    device-batched env's step stays on the device); numpy stays numpy. The penalty
    takes the rewards' kind.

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
        # the single-env wrapper owns the checks
        one = LearnerFeedback(_SpaceOnly(env.single_action_space), intervention_penalty,
                              action_range)  # fmt: skip
        self.intervention_penalty = one.intervention_penalty
        self.action_range = one.action_range
        self._bounds = _Constants(one._low, one._high, device=_env_device(env))

    def normalise(self, actions: Any) -> Any:
        """``(N, D)`` physical actions in ``action_range``, float32, of the input's kind."""
        x = _float64(actions)
        return _float32(affine_map(x, *self._bounds.like(x), *self.action_range))

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step the envs; add the applied actions, the penalty and ``is_success``."""
        obs, reward, terminated, truncated, info = self.env.step(actions)
        safety = info.get("safety")
        if safety is not None:
            penalty = _kind_of(intervention_reward(safety, self.intervention_penalty), reward)
            info["reward_intervention"] = penalty
            reward = reward + _float32(penalty)
            applied = safety["u_safe"]
        else:
            applied = info.get("action_applied", actions)
        info[APPLIED_ACTION_KEY] = self.normalise(applied)
        if "success" in info:
            success = info["success"]
            info["is_success"] = (
                success.to(torch.bool, copy=True)
                if isinstance(success, torch.Tensor)
                else np.array(success, dtype=bool)
            )
        return obs, reward, terminated, truncated, info


def _rescale_coefficients(
    box: spaces.Box, low: float, high: float
) -> tuple[np.ndarray, np.ndarray]:
    """Gymnasium's ``RescaleAction`` coefficients: ``env action = (a - intercept) / gradient``.

    The same float32 arithmetic as ``gymnasium.wrappers.utils.rescale_box`` (finite
    bounds), so that :class:`RescaleActionVec` and the single env's ``RescaleAction``
    send bit-identical commands.
    """
    wide = getattr(np, "float128", np.float64)
    new_low, new_high = np.full(box.shape, low, box.dtype), np.full(box.shape, high, box.dtype)
    gradient = (new_high - new_low) / (box.high.astype(wide) - box.low.astype(wide))
    gradient = gradient.astype(box.dtype)
    return gradient, gradient * -box.low + new_low


class RescaleActionVec(gym.vector.VectorActionWrapper, gym.utils.RecordConstructorArgs):
    """Gymnasium's vector ``RescaleAction`` for numpy batches and device tensors alike.

    The learner acts in ``[min_action, max_action]`` (the single action space becomes
    that float32 ``Box``); the env gets ``(a - intercept) / gradient`` in one batched
    statement, bit-identical to Gymnasium's ``RescaleAction`` (which maps env by env, in
    numpy only). A torch batch stays on its device (the coefficients are copied to the
    wrapped env's device once), a numpy batch stays numpy.

    Args:
        env: A vector env whose single action space is a bounded float ``Box``.
        min_action: Lower bound of the learner's actions (every component).
        max_action: Upper bound, ``> min_action``.

    Raises:
        TypeError: If the single action space is not a bounded float ``Box``.
        ValueError: If the bounds are not finite with ``min_action < max_action``.
    """

    def __init__(
        self, env: gym.vector.VectorEnv, min_action: float = -1.0, max_action: float = 1.0
    ) -> None:
        box = env.single_action_space
        ok = isinstance(box, spaces.Box) and box.is_bounded()
        if not (ok and np.issubdtype(box.dtype, np.floating)):
            raise TypeError(f"RescaleActionVec needs a bounded float Box action space, got {box}")
        lo, hi = float(min_action), float(max_action)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(
                f"min_action, max_action must be finite with min < max, got {min_action}, "
                f"{max_action}"
            )
        gym.utils.RecordConstructorArgs.__init__(self, min_action=lo, max_action=hi)
        gym.vector.VectorActionWrapper.__init__(self, env)
        self._coefficients = _Constants(*_rescale_coefficients(box, lo, hi),
                                        device=_env_device(env))  # fmt: skip
        self.single_action_space = spaces.Box(lo, hi, box.shape, box.dtype)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def actions(self, actions: Any) -> Any:
        """``(N, A)`` learner actions as the env's physical ones (same kind and device)."""
        if not isinstance(actions, torch.Tensor):
            actions = np.asarray(actions)
        gradient, intercept = self._coefficients.like(actions)
        return (actions - intercept) / gradient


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
