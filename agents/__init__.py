"""Agents: policies mapping a ``Go2NavEnv`` observation to a body-frame velocity command.

An agent's ``act(obs)`` returns a float32 ``(3,)`` command ``(vx, vy, wz)`` in the robot's
body frame (m/s, m/s, rad/s): the reference ``u_ref`` that the Vessel CBF-QP filter then
makes safe.
"""

from __future__ import annotations

from agents.base import Agent
from agents.performance import (
    PerformanceController,
    PerformanceControllerConfig,
    performance_command,
)

__all__ = [
    "Agent",
    "PerformanceController",
    "PerformanceControllerConfig",
    "performance_command",
]
