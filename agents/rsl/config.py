"""The rsl_rl PPO config: a YAML file under ``configs/rl/`` (``rsl_ppo.yaml``) as dataclasses.

YAML (every key optional; unknown keys raise :class:`~pcbf_gym.utils.checks.ConfigError`)::

    num_envs: 64                   # batched worlds (Go2NavVecEnv)
    device: cpu                    # env, filter and learner: cpu | cuda | cuda:K
    iterations: 300                # train_rsl.py --iterations
    runner: {num_steps_per_env: 32, save_interval: 50}
    algorithm: {learning_rate: 3.0e-4, gamma: 0.995, ...}     # rsl_rl PPO's arguments
    policy: {actor_hidden_dims: [128, 128], activation: elu, init_std: 0.6, ...}
    env: {id: pcbf_gym/Go2Nav-v0, kwargs: {observation: {mode: sectors}}}
    filter: {enabled: true, overrides: {}}
    learner: {intervention_penalty: 0.0}
    eval: {world_start: 100000, n_worlds: 50}

``env``, ``filter``, ``learner`` and ``eval`` are the SB3 config's sections
(:mod:`agents.sb3.config`), so both stacks build the same env, and
:meth:`RslPPOConfig.agent_config` hands them to the SB3 tooling (``make_env``,
``scripts/evaluate.py``). :meth:`RslPPOConfig.train_cfg` is the ``train_cfg`` dict of
rsl_rl 6.1's ``OnPolicyRunner``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from agents.sb3.config import CONFIG_DIR, AgentConfig, LearnerSections, config_to_dict
from pcbf_gym.config import (
    Config,
    NonNegative,
    Positive,
    PositiveInt,
    Probability,
    load_yaml,
)
from pcbf_gym.rl.rsl_vec import POLICY_GROUP
from pcbf_gym.utils.checks import integer, require

__all__ = [
    "RslAlgorithmSection",
    "RslPPOConfig",
    "RslPolicySection",
    "RslRunnerSection",
    "load_rsl_config",
    "save_rsl_config",
]

Activation = Literal["elu", "selu", "relu", "lrelu", "tanh", "sigmoid", "softplus", "gelu", "swish"]


def _layers(name: str, dims: tuple[int, ...]) -> None:
    require(len(dims) >= 1, name, dims, "at least one hidden layer")
    for d in dims:
        integer(name, d, minimum=1)


@dataclass(frozen=True)
class RslRunnerSection(Config):
    """``OnPolicyRunner``'s own settings.

    Attributes:
        num_steps_per_env: Rollout length per env and iteration (an iteration collects
            ``num_envs * num_steps_per_env`` transitions).
        save_interval: Iterations between checkpoints ``model_<it>.pt`` (the last one
            is always saved).
    """

    num_steps_per_env: PositiveInt = 32
    save_interval: PositiveInt = 50


@dataclass(frozen=True)
class RslAlgorithmSection(Config):
    """rsl_rl's ``PPO`` arguments (its defaults, bar ``gamma`` and the learning rate).

    Attributes:
        num_learning_epochs: Passes over each rollout.
        num_mini_batches: Mini-batches per pass.
        clip_param: PPO's ratio clip.
        gamma: Discount (episodes to the goal take ~150-300 steps at 10 Hz).
        lam: GAE lambda.
        value_loss_coef: Weight of the value loss.
        entropy_coef: Weight of the entropy bonus.
        learning_rate: Adam's initial step size.
        max_grad_norm: Gradient-norm clip.
        use_clipped_value_loss: Clip the value update as the policy's.
        schedule: ``adaptive`` (the step size follows ``desired_kl``) or ``fixed``.
        desired_kl: Target KL of the adaptive schedule.
    """

    num_learning_epochs: PositiveInt = 5
    num_mini_batches: PositiveInt = 4
    clip_param: Positive = 0.2
    gamma: Probability = 0.995
    lam: Probability = 0.95
    value_loss_coef: NonNegative = 1.0
    entropy_coef: NonNegative = 0.005
    learning_rate: Positive = 3.0e-4
    max_grad_norm: Positive = 1.0
    use_clipped_value_loss: bool = True
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    desired_kl: Positive = 0.01


@dataclass(frozen=True)
class RslPolicySection(Config):
    """The actor and critic MLPs (rsl_rl ``MLPModel``) and the Gaussian action noise.

    Attributes:
        actor_hidden_dims: Hidden layer widths of the actor.
        critic_hidden_dims: Hidden layer widths of the critic.
        activation: Activation of both.
        init_std: Initial action std, in the normalised ``[-1, 1]`` action range.
        std_type: ``scalar`` (learn the std) or ``log`` (learn its log).
        obs_normalization: Running mean/std normalisation of the observations inside
            both models (exported with the actor).
    """

    actor_hidden_dims: tuple[int, ...] = (128, 128)
    critic_hidden_dims: tuple[int, ...] = (128, 128)
    activation: Activation = "elu"
    init_std: Positive = 0.6
    std_type: Literal["scalar", "log"] = "scalar"
    obs_normalization: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        _layers("RslPolicySection.actor_hidden_dims", self.actor_hidden_dims)
        _layers("RslPolicySection.critic_hidden_dims", self.critic_hidden_dims)


@dataclass(frozen=True)
class RslPPOConfig(LearnerSections):
    """rsl_rl PPO on the batched Go2 env (see the module docstring for the YAML).

    Attributes:
        num_envs: Batched worlds.
        device: Device of the env, the filter and the learner (``cpu``, ``cuda``, ``cuda:K``).
        iterations: Default number of learning iterations.
        runner: ``OnPolicyRunner`` settings.
        algorithm: PPO's arguments.
        policy: Actor and critic.
        env, filter, learner, eval: As :class:`~agents.sb3.config.LearnerSections` (env: a
            pcbf_gym kinematic navigation id; filter: the batched Warp filter; learner:
            ``store_applied_action`` must stay false, PPO learns from its own actions).

    Raises:
        ConfigError: On a bad value, a non-batchable env, the applied-action switch, or
            held-out worlds that overlap the training worlds.
    """

    num_envs: PositiveInt = 64
    device: str = "cpu"
    iterations: PositiveInt = 300
    runner: RslRunnerSection = field(default_factory=RslRunnerSection)
    algorithm: RslAlgorithmSection = field(default_factory=RslAlgorithmSection)
    policy: RslPolicySection = field(default_factory=RslPolicySection)

    def __post_init__(self) -> None:
        super().__post_init__()
        require(
            not self.learner.store_applied_action,
            "learner.store_applied_action",
            True,
            "false (PPO learns from its own sampled actions)",
        )
        # the SB3 config owns the batched-env and held-out-world rules
        self.agent_config()

    def agent_config(self) -> AgentConfig:
        """The SB3 :class:`~agents.sb3.AgentConfig` of the same env stack (batched).

        Its ``env``, ``filter``, ``learner`` and ``eval`` sections are these, with
        ``vec_env="batched"``, ``n_envs=num_envs`` and ``env_device=device``, for
        :func:`agents.sb3.make_batched_vec_env` and :func:`agents.sb3.make_env`.
        """
        return AgentConfig(
            n_envs=self.num_envs,
            vec_env="batched",
            env_device=self.device,
            env=self.env,
            filter=self.filter,
            learner=self.learner,
            eval=self.eval,
        )

    def train_cfg(self) -> dict[str, Any]:
        """The ``train_cfg`` of rsl_rl 6.1's ``OnPolicyRunner`` (a fresh dict; it edits it)."""
        p = self.policy
        model = {
            "class_name": "MLPModel",
            "activation": p.activation,
            "obs_normalization": p.obs_normalization,
        }
        algorithm = config_to_dict(self.algorithm)  # type: ignore[arg-type]
        return {
            "num_steps_per_env": self.runner.num_steps_per_env,
            "save_interval": self.runner.save_interval,
            "obs_groups": {"actor": [POLICY_GROUP], "critic": [POLICY_GROUP]},
            "algorithm": {"class_name": "PPO", **algorithm},
            "actor": {
                **model,
                "hidden_dims": list(p.actor_hidden_dims),
                "distribution_cfg": {
                    "class_name": "GaussianDistribution",
                    "init_std": p.init_std,
                    "std_type": p.std_type,
                },
            },
            "critic": {**model, "hidden_dims": list(p.critic_hidden_dims)},
            "logger": "tensorboard",
        }


def load_rsl_config(path_or_name: str | Path) -> RslPPOConfig:
    """An :class:`RslPPOConfig` from a YAML path, or by name from ``configs/rl/``.

    Raises:
        FileNotFoundError: If neither the path nor ``configs/rl/<name>.yaml`` exists.
        ConfigError: On unknown keys or invalid values.
    """
    path = Path(path_or_name)
    if not path.exists():
        path = CONFIG_DIR / f"{path_or_name}.yaml"
        if not path.exists():
            raise FileNotFoundError(f"no config file {str(path_or_name)!r} and no {path}")
    return load_yaml(RslPPOConfig, path)


def save_rsl_config(cfg: RslPPOConfig, path: str | Path) -> Path:
    """Write ``cfg`` as YAML, every field (:func:`load_rsl_config` reads it back)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))  # type: ignore[arg-type]
    return path
