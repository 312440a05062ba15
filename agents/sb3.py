"""Stable-Baselines3 agents built from YAML configs, in the style of the RL Zoo.

One :class:`AgentConfig` (a file under ``configs/rl/``) says everything a training
run needs: the algorithm (any Stable-Baselines3 algorithm, by class name), the policy
and its keyword arguments, the algorithm's hyperparameters, the number and kind of
parallel envs, observation/reward normalisation, the env and its keyword arguments
(observation mode, reward weights, LiDAR, ...) and the wrapper stack. The factory
functions build from it:

- :func:`make_env`: one env, ``gym.make(id)`` -> (:class:`~pcbf_gym.rl.WorldSchedule`)
  -> (``GlobalWaypoints``) -> (``MarinerSubgoal``) -> (``VesselSafetyFilter``) and,
  for a learner, -> :class:`~pcbf_gym.rl.LearnerFeedback` -> ``RescaleAction`` to
  ``[-1, 1]``. The env and the filter speak physical units (m/s, rad/s); only the
  learner sees the normalised range, so the rescale sits outside the filter.
- :func:`make_env_fn` / :func:`make_vec_env`: the picklable per-rank constructor
  (``Monitor`` outermost) and the ``DummyVecEnv``/``SubprocVecEnv`` (+ ``VecNormalize``).
- :func:`build_model`: the SB3 model.
- :class:`SB3Agent`: a trained model as an :class:`~agents.base.Agent` (physical
  commands from raw observations), for evaluation beside the scripted agents.

YAML (every key optional; unknown keys raise :class:`~pcbf_gym.config.ConfigError`)::

    algo: PPO                      # getattr(stable_baselines3, algo)
    policy: MultiInputPolicy
    n_timesteps: 1000000
    hyperparameters: {n_steps: 512, learning_rate: lin_3e-4}   # the algorithm's kwargs
    policy_kwargs: {net_arch: [64, 64], activation_fn: tanh}  # names resolve to classes
    n_envs: 8
    vec_env: subproc               # dummy | subproc
    normalize: {enabled: true, norm_obs: true, norm_reward: true}
    env: {id: pcbf_gym/Go2Nav-v0, kwargs: {observation: {mode: sectors}}}
    global_waypoints: {enabled: false}
    mariner: {enabled: false, overrides: {every: 5}}
    filter: {enabled: true, overrides: {qp: {gamma: 2.0}}}
    learner: {intervention_penalty: 0.0, store_applied_action: false}
    eval: {world_start: 100000, n_worlds: 50, freq: 25000}

Value conventions: ``learning_rate``, ``clip_range`` and ``clip_range_vf`` accept
``lin_<v>`` (linear decay from ``v`` to 0, as in the RL Zoo); ``train_freq`` accepts a
list (``[1, episode]``); ``action_noise`` accepts ``{type: normal |
ornstein_uhlenbeck, sigma: s}``; in ``policy_kwargs``, ``features_extractor_class``
names a registered extractor (:data:`pcbf_gym.rl.FEATURES_EXTRACTORS`),
``activation_fn`` an activation (:data:`pcbf_gym.rl.features.ACTIVATIONS`) and
``optimizer_class`` a ``torch.optim`` class.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import math
import multiprocessing
import pickle
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import stable_baselines3
import yaml
from gymnasium.envs.registration import registry
from gymnasium.wrappers import RescaleAction
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize
from torch import optim

import pcbf_gym
from agents.base import Agent
from pcbf_gym.config import ConfigError, coerce, load_yaml, replace
from pcbf_gym.envs.config import OBS_MODES, Go2NavConfig
from pcbf_gym.planning import GlobalPlannerConfig
from pcbf_gym.rl.features import activation_class, features_extractor_class
from pcbf_gym.rl.wrappers import LearnerFeedback, WorldSchedule, applied_action_algorithm
from pcbf_gym.wrappers import (
    GlobalWaypoints,
    MarinerSubgoal,
    MarinerSubgoalConfig,
    SafetyFilterConfig,
    VesselSafetyFilter,
)

__all__ = [
    "CONFIG_DIR",
    "FINAL_MODEL",
    "LEARNER_ACTION_RANGE",
    "RUN_CONFIG",
    "VECNORMALIZE",
    "AgentConfig",
    "EnvConfig",
    "EvalConfig",
    "FilterSection",
    "LearnerConfig",
    "LinearSchedule",
    "MarinerSection",
    "NormalizeConfig",
    "SB3Agent",
    "WaypointsSection",
    "algorithm_class",
    "build_model",
    "config_to_dict",
    "deep_merge",
    "load_agent_config",
    "make_env",
    "make_env_fn",
    "make_vec_env",
    "override_config",
    "save_agent_config",
]

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs" / "rl"
"""Where :func:`load_agent_config` looks up a config given by name."""
LEARNER_ACTION_RANGE = (-1.0, 1.0)
"""The learner's normalised action range (the ``RescaleAction`` of the factory)."""
RUN_CONFIG = "config.yaml"
"""File name of the resolved config in a run directory."""
FINAL_MODEL = "final_model.zip"
"""File name of the model saved at the end of training."""
VECNORMALIZE = "vecnormalize.pkl"
"""File name of the ``VecNormalize`` statistics beside a model."""

VEC_ENVS = ("dummy", "subproc")
SCHEDULED = ("learning_rate", "clip_range", "clip_range_vf")
RESERVED = {
    "policy": "AgentConfig.policy",
    "env": "the factory (make_vec_env)",
    "seed": "the seed argument of build_model / --seed",
    "policy_kwargs": "AgentConfig.policy_kwargs",
    "tensorboard_log": "the tensorboard_log argument of build_model",
    "_init_setup_model": "Stable-Baselines3",
}


# ---------------------------------------------------------------------------- configs
def _check_mapping(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where} must be a mapping, got {value!r}")
    bad = [k for k in value if not isinstance(k, str)]
    if bad:
        raise ConfigError(f"{where} keys must be strings, got {bad}")
    return dict(value)


def _check_bool(value: Any, where: str) -> None:
    if not isinstance(value, bool):
        raise ConfigError(f"{where} must be true or false, got {value!r}")


def _check_int(value: Any, where: str, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{where} must be an integer >= {low}, got {value!r}")


def _build(cls: type, overrides: Mapping[str, Any], where: str) -> Any:
    """``cls()`` with ``overrides`` merged in (nested mappings keep the other defaults)."""
    try:
        return coerce(cls, None, dict(overrides))
    except (TypeError, ValueError) as err:  # ConfigError is a ValueError
        raise ConfigError(f"{where}: {err}") from err


def deep_merge(base: Mapping[str, Any], updates: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``updates`` merged in, recursively for nested mappings (copies)."""
    out = copy.deepcopy(dict(base))
    for key, value in updates.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


@dataclass(frozen=True)
class NormalizeConfig:
    """``VecNormalize`` settings (running mean/std of observations and returns).

    Attributes:
        enabled: Wrap the vectorised env in ``VecNormalize``.
        norm_obs: Normalise observations.
        norm_reward: Normalise rewards (by a running estimate of the return's std).
        obs_keys: Dict entries to normalise; None: every ``Box`` entry (a cloud's
            ``mask`` is not a Box). For ``points`` list the others, e.g.
            ``[goal, last_action]``: per-ray statistics of a cloud mean little.
        clip_obs: Clip normalised observations to ``[-clip_obs, clip_obs]``.
        clip_reward: Clip normalised rewards likewise.
    """

    enabled: bool = False
    norm_obs: bool = True
    norm_reward: bool = True
    obs_keys: tuple[str, ...] | None = None
    clip_obs: float = 10.0
    clip_reward: float = 10.0

    def __post_init__(self) -> None:
        for name in ("enabled", "norm_obs", "norm_reward"):
            _check_bool(getattr(self, name), f"normalize.{name}")
        for name in ("clip_obs", "clip_reward"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ConfigError(f"normalize.{name} must be a number > 0, got {v!r}")


@dataclass(frozen=True)
class EnvConfig:
    """The environment.

    Attributes:
        id: A Gymnasium id; pcbf_gym's (``pcbf_gym/Go2Nav-v0``, ...) are made as
            ``pcbf_gym:<id>`` so that ``SubprocVecEnv`` children import the package.
        kwargs: Keyword arguments of the env, merged recursively into the id's
            registered ones (for Go2Nav: any ``Go2NavConfig`` field, e.g.
            ``observation: {mode: sectors}``, ``reward: {collision: 10}``,
            ``lidar: {n_rays: 256}``).
        max_episode_steps: Time limit; None keeps the registered one.
        train_worlds: ``[start, stop)`` of the world ids drawn (uniformly) for
            training episodes, so that held-out worlds are never trained on; None lets
            the env draw (for sources without world ids, e.g. ``wall``).
    """

    id: str = "pcbf_gym/Go2Nav-v0"
    kwargs: dict[str, Any] = field(default_factory=dict)
    max_episode_steps: int | None = None
    train_worlds: tuple[int, int] | None = (0, 100_000)

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ConfigError(f"env.id must be a Gymnasium id, got {self.id!r}")
        object.__setattr__(self, "kwargs", _check_mapping(self.kwargs, "env.kwargs"))
        if self.max_episode_steps is not None:
            _check_int(self.max_episode_steps, "env.max_episode_steps", 1)
        if self.train_worlds is not None:
            _check_range(self.train_worlds, "env.train_worlds")
        if self.registered_id in pcbf_gym.ENV_IDS:
            kwargs = {k: v for k, v in self.make_kwargs().items() if k != "render_mode"}
            try:
                replace(Go2NavConfig(), **kwargs)
            except (TypeError, ValueError) as err:
                raise ConfigError(f"env.kwargs: {err}") from err

    @property
    def registered_id(self) -> str:
        """The id without a ``module:`` prefix."""
        return self.id.split(":", 1)[-1]

    @property
    def make_id(self) -> str:
        """The id to pass to ``gym.make`` (importing pcbf_gym for its own ids)."""
        if ":" not in self.id and self.id in pcbf_gym.ENV_IDS:
            return f"pcbf_gym:{self.id}"
        return self.id

    def make_kwargs(self) -> dict[str, Any]:
        """``kwargs`` merged into the registered ones (``gym.make`` replaces them whole)."""
        spec = registry.get(self.registered_id)
        base = dict(spec.kwargs) if spec is not None else {}
        return deep_merge(base, self.kwargs)

    @property
    def obs_mode(self) -> str | None:
        """``observation.mode`` of a pcbf_gym env (None for other envs)."""
        if self.registered_id not in pcbf_gym.ENV_IDS:
            return None
        mode = self.make_kwargs().get("observation", {}).get("mode")
        return mode if mode is not None else Go2NavConfig().observation.mode


def _check_range(value: Any, where: str) -> None:
    ok = (
        isinstance(value, tuple)
        and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        and 0 <= value[0] < value[1]
    )
    if not ok:
        raise ConfigError(f"{where} must be [start, stop) world ids, 0 <= start < stop: {value!r}")


@dataclass(frozen=True)
class WaypointsSection:
    """``GlobalWaypoints`` (RRT* path waypoints as the goal).

    Attributes:
        enabled: Add the wrapper.
        planner: ``GlobalPlannerConfig`` overrides.
        advance_radius: Waypoint switch distance, m.
        exclude: Obstacle indices left out of the planner's map.
    """

    enabled: bool = False
    planner: dict[str, Any] = field(default_factory=dict)
    advance_radius: float = 1.0
    exclude: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        _check_bool(self.enabled, "global_waypoints.enabled")
        object.__setattr__(
            self, "planner", _check_mapping(self.planner, "global_waypoints.planner")
        )
        _build(GlobalPlannerConfig, self.planner, "global_waypoints.planner")
        r = self.advance_radius
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not r > 0:
            raise ConfigError(f"global_waypoints.advance_radius must be > 0 m, got {r!r}")


@dataclass(frozen=True)
class MarinerSection:
    """``MarinerSubgoal`` (preview subgoal in the observation).

    Attributes:
        enabled: Add the wrapper.
        overrides: ``MarinerSubgoalConfig`` overrides (default ``mode: add``: the
            learner sees ``subgoal`` beside ``goal``).
        backend: ``"numpy"`` or ``"warp"``.
        device: Warp device.
    """

    enabled: bool = False
    overrides: dict[str, Any] = field(default_factory=dict)
    backend: str = "numpy"
    device: str = "cpu"

    def __post_init__(self) -> None:
        _check_bool(self.enabled, "mariner.enabled")
        object.__setattr__(self, "overrides", _check_mapping(self.overrides, "mariner.overrides"))
        self.build_config()
        if self.backend not in ("numpy", "warp"):
            raise ConfigError(f"mariner.backend must be 'numpy' or 'warp', got {self.backend!r}")

    def build_config(self) -> MarinerSubgoalConfig:
        """The wrapper's ``MarinerSubgoalConfig``."""
        return _build(MarinerSubgoalConfig, self.overrides, "mariner.overrides")


@dataclass(frozen=True)
class FilterSection:
    """``VesselSafetyFilter``.

    Attributes:
        enabled: Filter every action through the Vessel CBF-QP.
        overrides: ``SafetyFilterConfig`` overrides (``configs/safety_filter.yaml``
            lists the keys), merged into its defaults.
    """

    enabled: bool = True
    overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_bool(self.enabled, "filter.enabled")
        object.__setattr__(self, "overrides", _check_mapping(self.overrides, "filter.overrides"))
        self.build_config()

    def build_config(self) -> SafetyFilterConfig:
        """The wrapper's ``SafetyFilterConfig``."""
        return _build(SafetyFilterConfig, self.overrides, "filter.overrides")


@dataclass(frozen=True)
class LearnerConfig:
    """What the learner sees of the filter (:mod:`pcbf_gym.rl.wrappers` says why).

    Attributes:
        intervention_penalty: ``lambda >= 0``: reward ``-= lambda * |u_safe - u_ref|^2``
            (0, the default: the filter is part of the environment).
        store_applied_action: Off-policy algorithms store the applied (filtered)
            action in the replay buffer instead of the sampled one (default False).
    """

    intervention_penalty: float = 0.0
    store_applied_action: bool = False

    def __post_init__(self) -> None:
        lam = self.intervention_penalty
        if (
            isinstance(lam, bool)
            or not isinstance(lam, (int, float))
            or not (math.isfinite(lam) and lam >= 0)
        ):
            raise ConfigError(f"learner.intervention_penalty must be finite and >= 0, got {lam!r}")
        _check_bool(self.store_applied_action, "learner.store_applied_action")


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation on held-out worlds (``EvalCallback`` in training, ``evaluate.py``).

    Attributes:
        world_start: First held-out world id.
        n_worlds: Number of held-out worlds (ids ``world_start ..``); one episode each.
        freq: Env steps (all envs together) between evaluations during training; 0
            disables the callback.
        deterministic: Evaluate the policy's mean action.
    """

    world_start: int = 100_000
    n_worlds: int = 50
    freq: int = 25_000
    deterministic: bool = True

    def __post_init__(self) -> None:
        _check_int(self.world_start, "eval.world_start", 0)
        _check_int(self.n_worlds, "eval.n_worlds", 1)
        _check_int(self.freq, "eval.freq", 0)
        _check_bool(self.deterministic, "eval.deterministic")

    @property
    def world_ids(self) -> range:
        """The held-out world ids."""
        return range(self.world_start, self.world_start + self.n_worlds)


@dataclass(frozen=True)
class AgentConfig:
    """A complete SB3 training setup (see the module docstring for the YAML).

    Attributes:
        algo: Stable-Baselines3 algorithm class name (``PPO``, ``SAC``, ``TD3``, ...).
        policy: Policy name of that algorithm (``MultiInputPolicy`` for Dict obs).
        n_timesteps: Default training budget, env steps (``train.py --timesteps``).
        hyperparameters: Keyword arguments of the algorithm's constructor.
        policy_kwargs: Keyword arguments of the policy (``net_arch``,
            ``features_extractor_class``, ...).
        n_envs: Parallel envs.
        vec_env: ``"dummy"`` (one process) or ``"subproc"`` (one process per env).
        start_method: Multiprocessing start method of ``subproc`` (None: SB3's).
        normalize: ``VecNormalize``.
        env: The env and its kwargs.
        global_waypoints: ``GlobalWaypoints`` switch and settings.
        mariner: ``MarinerSubgoal`` switch and settings.
        filter: ``VesselSafetyFilter`` switch and settings.
        learner: Intervention penalty and applied-action storage.
        eval: Held-out evaluation.

    Raises:
        ConfigError: On unknown keys (also inside ``hyperparameters``,
            ``policy_kwargs``, ``env.kwargs`` and the wrapper overrides), an unknown
            algorithm, policy or extractor, or an invalid value.
    """

    algo: str = "PPO"
    policy: str = "MultiInputPolicy"
    n_timesteps: int = 1_000_000
    hyperparameters: dict[str, Any] = field(default_factory=dict)
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 1
    vec_env: str = "dummy"
    start_method: str | None = None
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    global_waypoints: WaypointsSection = field(default_factory=WaypointsSection)
    mariner: MarinerSection = field(default_factory=MarinerSection)
    filter: FilterSection = field(default_factory=FilterSection)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        cls = algorithm_class(self.algo)
        aliases = getattr(cls, "policy_aliases", {})
        if self.policy not in aliases:
            raise ConfigError(
                f"policy {self.policy!r} is not a {self.algo} policy; "
                f"valid: {', '.join(aliases) or '(none)'}"
            )
        _check_int(self.n_timesteps, "n_timesteps", 1)
        _check_int(self.n_envs, "n_envs", 1)
        if self.vec_env not in VEC_ENVS:
            raise ConfigError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        methods = multiprocessing.get_all_start_methods()
        if self.start_method is not None and self.start_method not in methods:
            raise ConfigError(
                f"start_method must be one of {methods} (or null), got {self.start_method!r}"
            )
        hyper = _check_mapping(self.hyperparameters, "hyperparameters")
        object.__setattr__(self, "hyperparameters", hyper)
        params = inspect.signature(cls.__init__).parameters
        for key in hyper:
            if key in RESERVED:
                raise ConfigError(f"hyperparameters.{key} is set by {RESERVED[key]}, not here")
        unknown = sorted(set(hyper) - set(params) - {"self"})
        if unknown:
            valid = [p for p in params if p != "self" and p not in RESERVED]
            raise ConfigError(
                f"unknown {self.algo} hyperparameter(s): {', '.join(map(repr, unknown))}; "
                f"valid keys are: {', '.join(valid)}"
            )
        pkw = _check_mapping(self.policy_kwargs, "policy_kwargs")
        object.__setattr__(self, "policy_kwargs", pkw)
        given = {"self", "observation_space", "action_space", "lr_schedule"}
        valid = [p for p in inspect.signature(aliases[self.policy].__init__).parameters]
        valid = [p for p in valid if p not in given]
        unknown = sorted(set(pkw) - set(valid))
        if unknown:
            raise ConfigError(
                f"unknown {self.policy} policy_kwargs key(s): {', '.join(map(repr, unknown))}; "
                f"valid keys are: {', '.join(valid)}"
            )
        resolve_policy_kwargs(pkw)
        resolve_hyperparameters(hyper, action_dim=1)
        if self.learner.store_applied_action and not issubclass(cls, OffPolicyAlgorithm):
            raise ConfigError(
                f"learner.store_applied_action needs an off-policy algorithm (SAC, TD3, ...); "
                f"{self.algo} is on-policy and must learn from its own sampled actions"
            )
        if self.env.train_worlds is not None:
            lo, hi = self.env.train_worlds
            ids = self.eval.world_ids
            if lo < ids.stop and ids.start < hi:
                raise ConfigError(
                    f"held-out eval worlds [{ids.start}, {ids.stop}) overlap env.train_worlds "
                    f"[{lo}, {hi}): move eval.world_start or shrink train_worlds"
                )

    @property
    def algorithm(self) -> type[BaseAlgorithm]:
        """The algorithm class the model is built with (see :func:`build_model`)."""
        cls = algorithm_class(self.algo)
        return applied_action_algorithm(cls) if self.learner.store_applied_action else cls


def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """``getattr(stable_baselines3, name)``, checked to be an algorithm.

    Raises:
        ConfigError: If SB3 has no algorithm of that name (the message lists them).
    """
    cls = getattr(stable_baselines3, name, None) if isinstance(name, str) else None
    if not (isinstance(cls, type) and issubclass(cls, BaseAlgorithm)):
        names = sorted(
            n
            for n in dir(stable_baselines3)
            if isinstance(getattr(stable_baselines3, n), type)
            and issubclass(getattr(stable_baselines3, n), BaseAlgorithm)
        )
        raise ConfigError(f"unknown algorithm {name!r}: stable_baselines3 has {', '.join(names)}")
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


def resolve_hyperparameters(hyper: Mapping[str, Any], action_dim: int) -> dict[str, Any]:
    """The algorithm's keyword arguments from config values (see the module docstring).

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
    noise = out.get("action_noise")
    if noise is not None:
        spec = _check_mapping(noise, "hyperparameters.action_noise")
        kinds = {"normal": NormalActionNoise, "ornstein_uhlenbeck": OrnsteinUhlenbeckActionNoise}
        if set(spec) != {"type", "sigma"} or spec["type"] not in kinds:
            raise ConfigError(
                "hyperparameters.action_noise must be {type: normal | ornstein_uhlenbeck, "
                f"sigma: <std>}}, got {noise!r}"
            )
        sigma = float(spec["sigma"])
        out["action_noise"] = kinds[spec["type"]](
            mean=np.zeros(action_dim), sigma=sigma * np.ones(action_dim)
        )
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


def load_agent_config(path_or_name: str | Path) -> AgentConfig:
    """An :class:`AgentConfig` from a YAML path, or by name from :data:`CONFIG_DIR`.

    Args:
        path_or_name: A file path, or a name such as ``"ppo"`` for
            ``configs/rl/ppo.yaml``.

    Raises:
        FileNotFoundError: If neither the path nor the named config exists.
        ConfigError: On unknown keys or invalid values.
    """
    path = Path(path_or_name)
    if not path.exists():
        named = CONFIG_DIR / f"{path_or_name}.yaml"
        if not named.exists():
            known = sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))
            raise FileNotFoundError(
                f"no config file {str(path)!r} and no named config {named}; "
                f"named configs: {', '.join(known) or '(none)'}"
            )
        path = named
    return load_yaml(AgentConfig, path)


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def config_to_dict(cfg: AgentConfig) -> dict[str, Any]:
    """``cfg`` as plain YAML-able data (``from_dict(AgentConfig, ...)`` inverts it)."""
    return _plain(cfg)


def save_agent_config(cfg: AgentConfig, path: str | Path) -> Path:
    """Write ``cfg`` as YAML (every field, so the file documents the run)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))
    return path


def override_config(
    cfg: AgentConfig,
    *,
    algo: str | None = None,
    n_envs: int | None = None,
    use_filter: bool | None = None,
    use_mariner: bool | None = None,
    obs_mode: str | None = None,
    n_timesteps: int | None = None,
) -> AgentConfig:
    """``cfg`` with the command-line switches applied (None leaves a value alone).

    Raises:
        ConfigError: If the result is invalid (e.g. hyperparameters of another
            algorithm, an unknown observation mode).
    """
    changes: dict[str, Any] = {}
    if algo is not None:
        changes["algo"] = algo
    if n_envs is not None:
        changes["n_envs"] = n_envs
    if n_timesteps is not None:
        changes["n_timesteps"] = n_timesteps
    if use_filter is not None:
        changes["filter"] = {"enabled": use_filter}
    if use_mariner is not None:
        changes["mariner"] = {"enabled": use_mariner}
    if obs_mode is not None:
        if obs_mode not in OBS_MODES:
            raise ConfigError(f"observation mode must be one of {OBS_MODES}, got {obs_mode!r}")
        kwargs = deep_merge(cfg.env.kwargs, {"observation": {"mode": obs_mode}})
        changes["env"] = {"kwargs": kwargs}
    return replace(cfg, **changes) if changes else cfg


# ------------------------------------------------------------------------------ envs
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
            learner); False gives the physical-unit env an :class:`Agent` acts in.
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
            env,
            planner=_build(GlobalPlannerConfig, gw.planner, "global_waypoints.planner"),
            exclude=gw.exclude,
            advance_radius=gw.advance_radius,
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
    norm = cfg.normalize
    if not norm.enabled:
        return venv
    space = venv.observation_space
    keys = None
    if isinstance(space, gym.spaces.Dict):
        boxes = [k for k, s in space.spaces.items() if isinstance(s, gym.spaces.Box)]
        keys = list(norm.obs_keys) if norm.obs_keys is not None else boxes
        bad = sorted(set(keys) - set(boxes))
        if bad:
            venv.close()
            raise ConfigError(
                f"normalize.obs_keys {bad} are not Box entries of the observation; "
                f"its Box entries are {boxes}"
            )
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


def _default(algo: str, name: str, fallback: Any) -> Any:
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


# ----------------------------------------------------------------------------- agent
class SB3Agent(Agent):
    """A trained SB3 model as an :class:`~agents.base.Agent` (physical commands).

    ``act`` normalises the raw observation with the training run's ``VecNormalize``
    statistics (if any), asks the model for a normalised action in ``[-1, 1]`` and maps
    it to the physical action box: the inverse of the factory's ``RescaleAction``. It
    therefore acts in :func:`make_env` ``(cfg, learner=False)`` envs, with or without
    the filter, like the scripted agents.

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
