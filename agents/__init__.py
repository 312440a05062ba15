"""Agents: policies mapping a ``Go2NavEnv`` observation to a body-frame velocity command.

An agent's ``act(obs)`` returns a float32 ``(3,)`` command ``(vx, vy, wz)`` in the robot's
body frame (m/s, m/s, rad/s): the reference ``u_ref`` that the Vessel CBF-QP filter then
makes safe. The protocol (:class:`Agent`) is the library's
(:mod:`pcbf_gym.benchmark.agent`); the benchmark's built-in methods are registered by
:mod:`agents.benchmark_methods`, the baselines' closed-loop agents are
:mod:`agents.nmpc` and :mod:`agents.circulation`.

The Stable-Baselines3 factory (:mod:`agents.sb3`: ``AgentConfig``, ``build_model``,
``make_env``, ``make_vec_env``, ``SB3Agent``, ...) is exported here too, but loaded on
first use, so that importing the scripted agents does not import PyTorch.
"""

from __future__ import annotations

import importlib
from typing import Any

from agents.base import Agent, StepTimings
from agents.performance import (
    PerformanceController,
    PerformanceControllerConfig,
    performance_command,
)

_SB3_EXPORTS = (
    "AgentConfig",
    "SB3Agent",
    "build_model",
    "load_agent_config",
    "make_env",
    "make_env_fn",
    "make_vec_env",
)

__all__ = [
    "Agent",
    "PerformanceController",
    "PerformanceControllerConfig",
    "StepTimings",
    "performance_command",
    *_SB3_EXPORTS,
]


def __getattr__(name: str) -> Any:
    """Load the SB3 exports from :mod:`agents.sb3` on first access."""
    if name in _SB3_EXPORTS:
        return getattr(importlib.import_module("agents.sb3"), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
