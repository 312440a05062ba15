"""Env and model factories of an :class:`~agents.sb3.config.AgentConfig`.

- :func:`make_env`: one env, ``gym.make(id)`` -> (:class:`~pcbf_gym.rl.WorldSchedule`)
  -> (``GlobalWaypoints``) -> (``MarinerSubgoal``) -> (``VesselSafetyFilter``) and,
  for a learner, -> :class:`~pcbf_gym.rl.LearnerFeedback` -> ``RescaleAction`` to
  ``[-1, 1]``. The env and the filter speak physical units (m/s, rad/s); only the
  learner sees the normalised range, so the rescale sits outside the filter.
- :func:`make_env_fn` / :func:`make_vec_env`: the picklable per-rank constructor
  (``Monitor`` outermost) and the ``DummyVecEnv``/``SubprocVecEnv`` (+ ``VecNormalize``);
  with ``vec_env="batched"``, :func:`make_batched_vec_env`: the same stack on one
  device-batched env (:func:`make_batched_env`, which the rsl_rl stack shares).
- :func:`build_model`: the SB3 model.
"""

from __future__ import annotations

import inspect
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import RescaleAction
from gymnasium.wrappers.vector import RescaleAction as VecRescaleAction
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecNormalize,
)

from agents.sb3.algorithms import algorithm_class, resolve_hyperparameters, resolve_policy_kwargs
from agents.sb3.config import AgentConfig
from pcbf_gym.envs.config import WorldSourceConfig
from pcbf_gym.rl.sb3_vec import SB3VecEnv
from pcbf_gym.rl.wrappers import LearnerFeedback, LearnerFeedbackVec, WorldSchedule
from pcbf_gym.utils.checks import ConfigError
from pcbf_gym.worlds.generators import PAPER_WORLD_CACHE_SIZE, prefetch_paper_worlds
from pcbf_gym.wrappers import (
    GlobalWaypoints,
    MarinerSubgoal,
    MarinerSubgoalVec,
    VesselSafetyFilter,
    VesselSafetyFilterVec,
)

__all__ = [
    "LEARNER_ACTION_RANGE",
    "build_model",
    "make_batched_env",
    "make_batched_vec_env",
    "make_env",
    "make_env_fn",
    "make_vec_env",
]

log = logging.getLogger(__name__)

LEARNER_ACTION_RANGE = (-1.0, 1.0)
"""The learner's normalised action range (the ``RescaleAction`` of the factory)."""


def make_env(
    cfg: AgentConfig,
    *,
    seed: int | None = None,
    world_ids: Sequence[int] | None = None,
    shuffle_worlds: bool = False,
    use_filter: bool | None = None,
    learner: bool = True,
    render_mode: str | None = None,
) -> gym.Env:
    """One env with the configured wrapper stack.

    Args:
        cfg: The config.
        seed: Seeds the action space and a shuffled world schedule (the env itself is
            seeded by its first ``reset(seed=...)``, which SB3's ``VecEnv.seed`` does).
        world_ids: Episode worlds (:class:`~pcbf_gym.rl.WorldSchedule`); None: the
            env's own choice.
        shuffle_worlds: Draw from ``world_ids`` at random (training) instead of
            cycling (evaluation).
        use_filter: Override ``cfg.filter.enabled`` (e.g. evaluate without it).
        learner: Add ``LearnerFeedback`` and ``RescaleAction`` to ``[-1, 1]`` (an SB3
            learner); False gives the physical-unit env an agent acts in.
        render_mode: Passed to ``gym.make``.

    Returns:
        The wrapped env.
    """
    kwargs = cfg.env.make_kwargs()
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    if cfg.env.max_episode_steps is not None:
        kwargs["max_episode_steps"] = cfg.env.max_episode_steps
    env = gym.make(cfg.env.make_id, **kwargs)
    if world_ids is not None:
        env = WorldSchedule(env, world_ids, shuffle=shuffle_worlds, seed=seed)
    if cfg.global_waypoints.enabled:
        gw = cfg.global_waypoints
        env = GlobalWaypoints(
            env, planner=gw.build_planner(), exclude=gw.exclude, advance_radius=gw.advance_radius
        )
    if cfg.mariner.enabled:
        m = cfg.mariner
        env = MarinerSubgoal(env, m.build_config(), backend=m.backend, device=m.device)
    if cfg.filter.enabled if use_filter is None else use_filter:
        env = VesselSafetyFilter(env, cfg.filter.build_config())
    if learner:
        lo, hi = LEARNER_ACTION_RANGE
        env = LearnerFeedback(env, cfg.learner.intervention_penalty, action_range=(lo, hi))
        env = RescaleAction(env, np.float32(lo), np.float32(hi))
    if seed is not None:
        env.action_space.seed(seed)
    return env


def make_env_fn(
    cfg: AgentConfig,
    rank: int,
    seed: int,
    *,
    world_ids: Sequence[int] | None = None,
    shuffle_worlds: bool | None = None,
    use_filter: bool | None = None,
) -> Callable[[], gym.Env]:
    """A picklable constructor of the learner env of vectorised slot ``rank``.

    Args:
        cfg: The config.
        rank: Slot index; the env's seed is ``seed + rank``.
        seed: Base seed.
        world_ids: Episode worlds; None: ``cfg.env.train_worlds`` (drawn at random).
        shuffle_worlds: Random (True) or cyclic order; None: random for the training
            worlds, cyclic for given ones.
        use_filter: Override ``cfg.filter.enabled``.

    Returns:
        A function building ``Monitor(make_env(...))``.
    """
    if world_ids is None and cfg.env.train_worlds is not None:
        world_ids = range(*cfg.env.train_worlds)
        shuffle = True if shuffle_worlds is None else shuffle_worlds
    else:
        shuffle = bool(shuffle_worlds)

    def _init() -> gym.Env:
        env = make_env(
            cfg,
            seed=seed + rank,
            world_ids=world_ids,
            shuffle_worlds=shuffle,
            use_filter=use_filter,
        )
        return Monitor(env)

    return _init


def make_vec_env(
    cfg: AgentConfig,
    seed: int,
    *,
    n_envs: int | None = None,
    vec_env: str | None = None,
    world_ids: Sequence[int] | None = None,
    shuffle_worlds: bool | None = None,
    use_filter: bool | None = None,
    training: bool = True,
) -> VecEnv:
    """The vectorised learner env (``VecNormalize`` on top when enabled).

    Args:
        cfg: The config.
        seed: Base seed (slot ``i`` gets ``seed + i``).
        n_envs: Override ``cfg.n_envs``.
        vec_env: Override ``cfg.vec_env``.
        world_ids: Episode worlds (default: the training worlds, see
            :func:`make_env_fn`).
        shuffle_worlds: See :func:`make_env_fn`.
        use_filter: Override ``cfg.filter.enabled``.
        training: For ``VecNormalize``: update statistics and normalise rewards
            (False for evaluation envs, whose statistics ``EvalCallback`` syncs).

    Raises:
        ConfigError: If ``normalize.obs_keys`` names entries the observation lacks.
    """
    n = cfg.n_envs if n_envs is None else n_envs
    kind = cfg.vec_env if vec_env is None else vec_env
    if kind == "batched":
        venv = make_batched_vec_env(cfg, seed, n, use_filter=use_filter)
        return _normalized(cfg, venv, training)
    fns = [
        make_env_fn(
            cfg, i, seed, world_ids=world_ids, shuffle_worlds=shuffle_worlds, use_filter=use_filter
        )
        for i in range(n)
    ]
    if kind == "subproc":
        venv: VecEnv = SubprocVecEnv(fns, start_method=cfg.start_method)
    else:
        venv = DummyVecEnv(fns)
    return _normalized(cfg, venv, training)


def make_batched_vec_env(
    cfg: AgentConfig, seed: int, n_envs: int, *, use_filter: bool | None = None
) -> VecEnv:
    """The learner env on one device-batched env (``vec_env="batched"``), unnormalised.

    :func:`make_batched_env` -> ``RescaleAction`` to ``[-1, 1]`` -> ``SB3VecEnv`` (which
    also keeps ``Monitor``'s episode statistics): the per-env stack of
    :func:`make_env_fn`, batched. Env ``i`` is seeded ``seed + i`` at the first reset.
    """
    env = make_batched_env(cfg, n_envs, use_filter=use_filter)
    lo, hi = LEARNER_ACTION_RANGE
    env = VecRescaleAction(env, np.float32(lo), np.float32(hi))
    venv = SB3VecEnv(env)
    venv.seed(seed)
    return venv


def make_batched_env(
    cfg: AgentConfig, n_envs: int, *, use_filter: bool | None = None
) -> gym.vector.VectorEnv:
    """The batched learner stack in physical units (the learner's rescale goes outside).

    ``Go2NavVecEnv`` on ``cfg.env_device`` (``SAME_STEP`` autoreset, training worlds
    drawn from ``env.train_worlds`` at every reset, draws from ``env.rng``) ->
    (``MarinerSubgoalVec``) -> (``VesselSafetyFilterVec``, Warp) -> ``LearnerFeedbackVec``.
    Not reset yet.
    """
    kwargs = cfg.env.make_kwargs()
    if cfg.env.max_episode_steps is not None:
        kwargs["max_episode_steps"] = cfg.env.max_episode_steps
    if cfg.env.train_worlds is not None:
        kwargs["world"] = {**kwargs.get("world", {}), "id_range": tuple(cfg.env.train_worlds)}
    env: gym.vector.VectorEnv = gym.make_vec(
        cfg.env.make_id,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        device=cfg.env_device,
        autoreset_mode=AutoresetMode.SAME_STEP,
        rng=cfg.env.rng,
        **kwargs,
    )
    _prefetch_train_worlds(cfg, env.unwrapped.config.world)
    if cfg.mariner.enabled:
        m = cfg.mariner
        # device None: on the env's device (Warp backend), where no step leaves it
        env = MarinerSubgoalVec(env, m.build_config(), backend=m.backend, device=None)
    if cfg.filter.enabled if use_filter is None else use_filter:
        env = VesselSafetyFilterVec(
            env, cfg.filter.build_config(), backend="warp", device=cfg.env_device
        )
    lo, hi = LEARNER_ACTION_RANGE
    return LearnerFeedbackVec(env, cfg.learner.intervention_penalty, action_range=(lo, hi))


def _prefetch_train_worlds(cfg: AgentConfig, world: WorldSourceConfig) -> None:
    """Generate a finite set of paper training worlds up front, in worker processes.

    Thousands of batched envs autoreset dozens of times per step; from a set that fits
    ``paper_world``'s cache every world is then generated once, here, in parallel,
    instead of one by one during the first steps.
    """
    ids = cfg.env.train_worlds
    if world.source != "paper" or ids is None or ids[1] - ids[0] > PAPER_WORLD_CACHE_SIZE:
        return
    start = time.perf_counter()
    made = prefetch_paper_worlds(range(*ids), world.paper)
    if made:
        log.info("generated %d training worlds in %.1f s", made, time.perf_counter() - start)


def _normalized(cfg: AgentConfig, venv: VecEnv, training: bool) -> VecEnv:
    """``venv`` under ``VecNormalize`` when ``cfg.normalize`` enables it."""
    norm = cfg.normalize
    if not norm.enabled:
        return venv
    keys = _normalized_keys(venv, norm.obs_keys)
    gamma = cfg.hyperparameters.get("gamma", _default(cfg.algo, "gamma", 0.99))
    return VecNormalize(
        venv,
        training=training,
        norm_obs=norm.norm_obs,
        norm_reward=norm.norm_reward and training,
        clip_obs=norm.clip_obs,
        clip_reward=norm.clip_reward,
        gamma=gamma,
        norm_obs_keys=keys,
    )


def _normalized_keys(venv: VecEnv, obs_keys: Sequence[str] | None) -> list[str] | None:
    """The Dict entries ``VecNormalize`` normalises (None for a non-Dict observation).

    Raises:
        ConfigError: If ``obs_keys`` names entries that are not Box entries (``venv``
            is closed first).
    """
    space = venv.observation_space
    if not isinstance(space, gym.spaces.Dict):
        return None
    boxes = [k for k, s in space.spaces.items() if isinstance(s, gym.spaces.Box)]
    keys = list(obs_keys) if obs_keys is not None else boxes
    bad = sorted(set(keys) - set(boxes))
    if bad:
        venv.close()
        raise ConfigError(
            f"normalize.obs_keys {bad} are not Box entries of the observation; "
            f"its Box entries are {boxes}"
        )
    return keys


def _default(algo: str, name: str, fallback: Any) -> Any:
    """The default of argument ``name`` of algorithm ``algo`` (``fallback`` if none)."""
    param = inspect.signature(algorithm_class(algo).__init__).parameters.get(name)
    if param is None or param.default is inspect.Parameter.empty:
        return fallback
    return param.default


def build_model(
    cfg: AgentConfig,
    seed: int,
    tensorboard_log: str | Path | None = None,
    *,
    env: VecEnv | None = None,
    verbose: int = 0,
) -> BaseAlgorithm:
    """The SB3 model of ``cfg`` (untrained).

    Args:
        cfg: The config.
        seed: Seeds the model, its envs and PyTorch.
        tensorboard_log: TensorBoard directory (None: no TensorBoard; needs the
            ``tensorboard`` package).
        env: The training env; None builds :func:`make_vec_env` ``(cfg, seed)``.
        verbose: SB3 verbosity.

    Returns:
        ``cfg.algorithm(policy, env, **hyperparameters, policy_kwargs=..., seed=seed)``.
    """
    venv = make_vec_env(cfg, seed) if env is None else env
    action_dim = int(np.prod(venv.action_space.shape or (1,)))
    kwargs = resolve_hyperparameters(cfg.hyperparameters, action_dim)
    kwargs.setdefault("verbose", verbose)
    policy_kwargs = resolve_policy_kwargs(cfg.policy_kwargs)
    return cfg.algorithm(
        cfg.policy,
        venv,
        policy_kwargs=policy_kwargs or None,
        tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
        seed=seed,
        **kwargs,
    )
