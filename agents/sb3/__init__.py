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

The names of ``__all__`` are the public import path (``from agents.sb3 import AgentConfig``).
They need the ``rl`` extra (``pip install 'pcbf-gym[rl]'``).
"""

# first: without torch or SB3 it raises the error that names the [rl] extra
import pcbf_gym.rl  # noqa: F401
from agents.sb3 import config, factories
from agents.sb3.agent import SB3Agent
from agents.sb3.algorithms import LinearSchedule, algorithm_class
from agents.sb3.config import *  # noqa: F403 (all of config.__all__)
from agents.sb3.factories import *  # noqa: F403 (all of factories.__all__)

__all__ = ["LinearSchedule", "SB3Agent", "algorithm_class"]
__all__ += config.__all__
__all__ += factories.__all__
