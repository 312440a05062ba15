"""The agent config: dataclasses that a YAML file under ``configs/rl/`` fills in, and its I/O.

One :class:`AgentConfig` says everything a training run needs: the algorithm (any
Stable-Baselines3 algorithm, by class name), the policy and its keyword arguments, the
algorithm's hyperparameters, the number and kind of parallel envs, observation/reward
normalisation, the env and its keyword arguments (observation mode, reward weights,
LiDAR, ...) and the wrapper stack. Each section validates itself when it is built, so
a wrong YAML block fails at :func:`load_agent_config` with a message naming the key.

YAML (every key optional; unknown keys raise :class:`~pcbf_gym.utils.checks.ConfigError`)::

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
``optimizer_class`` a ``torch.optim`` class (:mod:`agents.sb3.algorithms` resolves them).
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import multiprocessing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from gymnasium.envs.registration import registry
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

import pcbf_gym
from agents.sb3.algorithms import algorithm_class, resolve_hyperparameters, resolve_policy_kwargs
from pcbf_gym.config import Config, coerce, config_path, load_yaml, replace
from pcbf_gym.envs.config import OBS_MODES, Go2NavConfig
from pcbf_gym.planning import GlobalPlannerConfig
from pcbf_gym.rl.wrappers import applied_action_algorithm
from pcbf_gym.utils import checks
from pcbf_gym.utils.checks import ConfigError, require
from pcbf_gym.wrappers import MarinerSubgoalConfig, SafetyFilterConfig

__all__ = [
    "CONFIG_DIR",
    "FINAL_MODEL",
    "RUN_CONFIG",
    "VECNORMALIZE",
    "AgentConfig",
    "EnvConfig",
    "EvalConfig",
    "FilterSection",
    "LearnerConfig",
    "LearnerSections",
    "MarinerSection",
    "NormalizeConfig",
    "WaypointsSection",
    "config_to_dict",
    "deep_merge",
    "load_agent_config",
    "override_config",
    "save_agent_config",
]

CONFIG_DIR = config_path("rl")
"""Where :func:`load_agent_config` looks up a config given by name."""
RUN_CONFIG = "config.yaml"
"""File name of the resolved config in a run directory."""
FINAL_MODEL = "final_model.zip"
"""File name of the model saved at the end of training."""
VECNORMALIZE = "vecnormalize.pkl"
"""File name of the ``VecNormalize`` statistics beside a model."""

VEC_ENVS = ("dummy", "subproc", "batched")
MARINER_BACKENDS = ("numpy", "warp")
RESERVED = {
    "policy": "AgentConfig.policy",
    "env": "the factory (make_vec_env)",
    "seed": "the seed argument of build_model / --seed",
    "policy_kwargs": "AgentConfig.policy_kwargs",
    "tensorboard_log": "the tensorboard_log argument of build_model",
    "_init_setup_model": "Stable-Baselines3",
}
"""Algorithm arguments that ``hyperparameters`` may not set, and who sets them."""


def _mapping(name: str, value: Any) -> dict[str, Any]:
    """``dict(value)`` if it is a mapping with string keys (the toolkit has no such check)."""
    require(isinstance(value, Mapping), name, value, "a mapping")
    require(all(isinstance(k, str) for k in value), name, value, "a mapping with string keys")
    return dict(value)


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
class NormalizeConfig(Config):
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
        super().__post_init__()
        for name in ("enabled", "norm_obs", "norm_reward"):
            checks.boolean(f"normalize.{name}", getattr(self, name))
        if self.obs_keys is not None:
            ok = isinstance(self.obs_keys, tuple) and all(isinstance(k, str) for k in self.obs_keys)
            require(ok, "normalize.obs_keys", self.obs_keys, "a list of observation keys or null")
        for name in ("clip_obs", "clip_reward"):
            checks.positive(f"normalize.{name}", getattr(self, name))


@dataclass(frozen=True)
class EnvConfig(Config):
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
        rng: The batched env's draws, ``Go2NavVecEnv(rng=...)``: ``host`` (the single env's)
            or ``device`` (no host sync; paper ``train_worlds``: at most 65536).
    """

    id: str = "pcbf_gym/Go2Nav-v0"
    kwargs: dict[str, Any] = field(default_factory=dict)
    max_episode_steps: int | None = None
    train_worlds: tuple[int, int] | None = (0, 100_000)
    rng: Literal["host", "device"] = "host"

    def __post_init__(self) -> None:
        super().__post_init__()
        require(isinstance(self.id, str) and bool(self.id), "env.id", self.id, "a Gymnasium id")
        object.__setattr__(self, "kwargs", _mapping("env.kwargs", self.kwargs))
        if self.max_episode_steps is not None:
            checks.integer("env.max_episode_steps", self.max_episode_steps, minimum=1)
        if self.train_worlds is not None:
            w = self.train_worlds
            ok = isinstance(w, tuple) and len(w) == 2 and all(map(checks.is_integer, w))
            what = "[start, stop) world ids with 0 <= start < stop"
            require(ok and 0 <= w[0] < w[1], "env.train_worlds", w, what)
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


@dataclass(frozen=True)
class WaypointsSection(Config):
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
        super().__post_init__()
        checks.boolean("global_waypoints.enabled", self.enabled)
        object.__setattr__(self, "planner", _mapping("global_waypoints.planner", self.planner))
        self.build_planner()
        checks.positive("global_waypoints.advance_radius", self.advance_radius)
        for i, index in enumerate(self.exclude):
            checks.integer(f"global_waypoints.exclude[{i}]", index, minimum=0)

    def build_planner(self) -> GlobalPlannerConfig:
        """The wrapper's ``GlobalPlannerConfig``."""
        return _build(GlobalPlannerConfig, self.planner, "global_waypoints.planner")


@dataclass(frozen=True)
class MarinerSection(Config):
    """``MarinerSubgoal`` (preview subgoal in the observation).

    Attributes:
        enabled: Add the wrapper.
        overrides: ``MarinerSubgoalConfig`` overrides (default ``mode: add``: the
            learner sees ``subgoal`` beside ``goal``).
        backend: ``"numpy"`` or ``"warp"``.
        device: Warp device of the single-env wrapper (the batched env's
            ``MarinerSubgoalVec`` runs on the env's device).
    """

    enabled: bool = False
    overrides: dict[str, Any] = field(default_factory=dict)
    backend: str = "numpy"
    device: str = "cpu"

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.boolean("mariner.enabled", self.enabled)
        object.__setattr__(self, "overrides", _mapping("mariner.overrides", self.overrides))
        self.build_config()
        checks.one_of("mariner.backend", self.backend, MARINER_BACKENDS)
        ok = isinstance(self.device, str) and bool(self.device)
        require(ok, "mariner.device", self.device, "a Warp device name")

    def build_config(self) -> MarinerSubgoalConfig:
        """The wrapper's ``MarinerSubgoalConfig``."""
        return _build(MarinerSubgoalConfig, self.overrides, "mariner.overrides")


@dataclass(frozen=True)
class FilterSection(Config):
    """``VesselSafetyFilter``.

    Attributes:
        enabled: Filter every action through the Vessel CBF-QP.
        overrides: ``SafetyFilterConfig`` overrides (``configs/safety_filter.yaml``
            lists the keys), merged into its defaults.
    """

    enabled: bool = True
    overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.boolean("filter.enabled", self.enabled)
        object.__setattr__(self, "overrides", _mapping("filter.overrides", self.overrides))
        self.build_config()

    def build_config(self) -> SafetyFilterConfig:
        """The wrapper's ``SafetyFilterConfig``."""
        return _build(SafetyFilterConfig, self.overrides, "filter.overrides")


@dataclass(frozen=True)
class LearnerConfig(Config):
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
        super().__post_init__()
        checks.nonnegative("learner.intervention_penalty", self.intervention_penalty)
        checks.boolean("learner.store_applied_action", self.store_applied_action)


@dataclass(frozen=True)
class EvalConfig(Config):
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
        super().__post_init__()
        checks.integer("eval.world_start", self.world_start, minimum=0)
        checks.integer("eval.n_worlds", self.n_worlds, minimum=1)
        checks.integer("eval.freq", self.freq, minimum=0)
        checks.boolean("eval.deterministic", self.deterministic)

    @property
    def world_ids(self) -> range:
        """The held-out world ids."""
        return range(self.world_start, self.world_start + self.n_worlds)


@dataclass(frozen=True)
class LearnerSections(Config):
    """The sections of every training config (SB3's :class:`AgentConfig`, rsl_rl's).

    Attributes:
        env: The env and its kwargs.
        filter: ``VesselSafetyFilter`` switch and settings.
        learner: Intervention penalty and applied-action storage.
        eval: Held-out evaluation.
    """

    env: EnvConfig = field(default_factory=EnvConfig)
    filter: FilterSection = field(default_factory=FilterSection)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


@dataclass(frozen=True)
class AgentConfig(LearnerSections):
    """A complete SB3 training setup (see the module docstring for the YAML).

    Attributes:
        algo: Stable-Baselines3 algorithm class name (``PPO``, ``SAC``, ``TD3``, ...).
        policy: Policy name of that algorithm (``MultiInputPolicy`` for Dict obs).
        n_timesteps: Default training budget, env steps (``train.py --timesteps``).
        hyperparameters: Keyword arguments of the algorithm's constructor.
        policy_kwargs: Keyword arguments of the policy (``net_arch``,
            ``features_extractor_class``, ...).
        n_envs: Parallel envs.
        vec_env: ``"dummy"`` (one process), ``"subproc"`` (one process per env) or
            ``"batched"`` (one :class:`~pcbf_gym.vector.Go2NavVecEnv` stepping all
            ``n_envs`` worlds per call on ``env_device``, with the batched Mariner and
            filter; kinematic Go2Nav ids, without ``global_waypoints``).
        env_device: Device of the ``batched`` env and its filter (``"cpu"``, ``"cuda"``).
        start_method: Multiprocessing start method of ``subproc`` (None: SB3's).
        normalize: ``VecNormalize``.
        global_waypoints: ``GlobalWaypoints`` switch and settings.
        mariner: ``MarinerSubgoal`` switch and settings.
        env, filter, learner, eval: As :class:`LearnerSections`.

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
    env_device: str = "cpu"
    start_method: str | None = None
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    global_waypoints: WaypointsSection = field(default_factory=WaypointsSection)
    mariner: MarinerSection = field(default_factory=MarinerSection)

    def __post_init__(self) -> None:
        super().__post_init__()
        cls = algorithm_class(self.algo)
        aliases = getattr(cls, "policy_aliases", {})
        what = f"a {self.algo} policy ({', '.join(aliases) or 'none'})"
        require(self.policy in aliases, "policy", self.policy, what)
        checks.integer("n_timesteps", self.n_timesteps, minimum=1)
        checks.integer("n_envs", self.n_envs, minimum=1)
        checks.one_of("vec_env", self.vec_env, VEC_ENVS)
        self._check_batched()
        if self.start_method is not None:
            methods = multiprocessing.get_all_start_methods()
            checks.one_of("start_method", self.start_method, methods)
        hyper = _mapping("hyperparameters", self.hyperparameters)
        object.__setattr__(self, "hyperparameters", hyper)
        _check_hyperparameters(self.algo, cls, hyper)
        pkw = _mapping("policy_kwargs", self.policy_kwargs)
        object.__setattr__(self, "policy_kwargs", pkw)
        _check_policy_kwargs(self.policy, aliases[self.policy], pkw)
        resolve_policy_kwargs(pkw)
        resolve_hyperparameters(hyper, action_dim=1)
        if self.learner.store_applied_action and not issubclass(cls, OffPolicyAlgorithm):
            raise ConfigError(
                f"learner.store_applied_action needs an off-policy algorithm (SAC, TD3, ...); "
                f"{self.algo} is on-policy and must learn from its own sampled actions"
            )
        self._check_worlds_disjoint()

    def _check_batched(self) -> None:
        """``vec_env="batched"`` runs what the batched env has (no global planner yet)."""
        require(bool(self.env_device), "env_device", self.env_device, "a device ('cpu', 'cuda')")
        if self.vec_env == "batched":
            require(not self.global_waypoints.enabled, "global_waypoints.enabled", True,
                    "false with vec_env='batched' (not batched yet; use 'subproc')")  # fmt: skip
            require(self.env.registered_id in pcbf_gym.ENV_IDS, "env.id", self.env.id,
                    "a pcbf_gym Go2Nav id with vec_env='batched'")  # fmt: skip

    def _check_worlds_disjoint(self) -> None:
        """Held-out evaluation worlds must never be training worlds."""
        if self.env.train_worlds is None:
            return
        lo, hi = self.env.train_worlds
        ids = self.eval.world_ids
        if lo < ids.stop and ids.start < hi:
            raise ConfigError(
                f"held-out eval worlds [{ids.start}, {ids.stop}) overlap env.train_worlds "
                f"[{lo}, {hi}): move eval.world_start or shrink train_worlds"
            )

    @property
    def algorithm(self) -> type[BaseAlgorithm]:
        """The algorithm class the model is built with (see ``build_model``)."""
        cls = algorithm_class(self.algo)
        return applied_action_algorithm(cls) if self.learner.store_applied_action else cls


def _check_hyperparameters(algo: str, cls: type[BaseAlgorithm], hyper: Mapping[str, Any]) -> None:
    """Every key of ``hyper`` is an argument of ``cls`` that the config may set.

    A subclass whose ``__init__`` passes ``**kwargs`` on takes its bases' arguments too.
    """
    params: dict[str, inspect.Parameter] = {}
    for base in cls.__mro__:
        if "__init__" not in vars(base):
            continue
        sig = inspect.signature(base.__init__).parameters
        params |= {k: v for k, v in sig.items() if v.kind is not inspect.Parameter.VAR_KEYWORD}
        if not any(v.kind is inspect.Parameter.VAR_KEYWORD for v in sig.values()):
            break
    for key in hyper:
        if key in RESERVED:
            raise ConfigError(f"hyperparameters.{key} is set by {RESERVED[key]}, not here")
    unknown = sorted(set(hyper) - set(params) - {"self"})
    if unknown:
        valid = [p for p in params if p != "self" and p not in RESERVED]
        raise ConfigError(
            f"unknown {algo} hyperparameter(s): {', '.join(map(repr, unknown))}; "
            f"valid keys are: {', '.join(valid)}"
        )


def _check_policy_kwargs(name: str, policy: type, policy_kwargs: Mapping[str, Any]) -> None:
    """Every key of ``policy_kwargs`` is an argument of ``policy`` the algorithm leaves open."""
    given = {"self", "observation_space", "action_space", "lr_schedule"}
    valid = [p for p in inspect.signature(policy.__init__).parameters if p not in given]
    unknown = sorted(set(policy_kwargs) - set(valid))
    if unknown:
        raise ConfigError(
            f"unknown {name} policy_kwargs key(s): {', '.join(map(repr, unknown))}; "
            f"valid keys are: {', '.join(valid)}"
        )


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
    given = {"algo": algo, "n_envs": n_envs, "n_timesteps": n_timesteps}
    changes: dict[str, Any] = {k: v for k, v in given.items() if v is not None}
    if use_filter is not None:
        changes["filter"] = {"enabled": use_filter}
    if use_mariner is not None:
        changes["mariner"] = {"enabled": use_mariner}
    if obs_mode is not None:
        checks.one_of("observation mode", obs_mode, OBS_MODES)
        kwargs = deep_merge(cfg.env.kwargs, {"observation": {"mode": obs_mode}})
        changes["env"] = {"kwargs": kwargs}
    return replace(cfg, **changes) if changes else cfg
