"""``Agent``: the interface every policy (scripted or learned) implements.

The protocol is the library's (:class:`pcbf_gym.benchmark.agent.Agent`: ``act``,
``reset(env=None)``, ``timings``), so that the library's episode runner can drive the
agents of this package without importing it; ``agents.base.Agent`` is its public path
for the agents.
"""

from __future__ import annotations

from pcbf_gym.benchmark.agent import Agent, StepTimings

__all__ = ["Agent", "StepTimings"]
