"""Stable-Baselines3 agents built from YAML configs, in the style of the RL Zoo.

- :mod:`agents.sb3.config`: :class:`AgentConfig` (one file under ``configs/rl/``:
  algorithm, hyperparameters, envs, normalisation, wrapper stack; the YAML is
  documented there) and its I/O (:func:`load_agent_config`, :func:`save_agent_config`,
  :func:`override_config`).
- :mod:`agents.sb3.algorithms`: config names resolved to SB3/PyTorch objects
  (:func:`algorithm_class`, :class:`LinearSchedule`).
- :mod:`agents.sb3.factories`: :func:`make_env`, :func:`make_env_fn`,
  :func:`make_vec_env` and :func:`build_model`.
- :mod:`agents.sb3.agent`: :class:`SB3Agent`, a trained model as an
  :class:`~agents.base.Agent` (physical commands from raw observations), for
  evaluation beside the scripted agents.

The names below are the public import path (``from agents.sb3 import AgentConfig``).
They need the ``rl`` extra (``pip install 'pcbf-gym[rl]'``).
"""

# first: without torch or SB3 it raises the error that names the [rl] extra
import pcbf_gym.rl  # noqa: F401
from agents.sb3.agent import SB3Agent
from agents.sb3.algorithms import LinearSchedule, algorithm_class
from agents.sb3.config import (
    CONFIG_DIR,
    FINAL_MODEL,
    RUN_CONFIG,
    VECNORMALIZE,
    AgentConfig,
    EnvConfig,
    EvalConfig,
    FilterSection,
    LearnerConfig,
    MarinerSection,
    NormalizeConfig,
    WaypointsSection,
    config_to_dict,
    deep_merge,
    load_agent_config,
    override_config,
    save_agent_config,
)
from agents.sb3.factories import (
    LEARNER_ACTION_RANGE,
    build_model,
    make_env,
    make_env_fn,
    make_vec_env,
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
