"""Gymnasium environments of pcbf_gym (registered on ``import pcbf_gym``).

| id | world |
| --- | --- |
| ``pcbf_gym/Go2Nav-v0`` | the paper's random worlds (a new one per episode) |
| ``pcbf_gym/Go2NavWall-v0`` | the ablation wall of boxes across the start-goal line |
| ``pcbf_gym/Go2NavEmpty-v0`` | an open field |
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.envs.go2_nav import Go2NavEnv

__all__ = ["ENV_IDS", "Go2NavConfig", "Go2NavEnv", "register_envs"]

ENV_IDS = {
    "pcbf_gym/Go2Nav-v0": {"world": {"source": "paper"}},
    "pcbf_gym/Go2NavWall-v0": {"world": {"source": "wall"}},
    "pcbf_gym/Go2NavEmpty-v0": {"world": {"source": "empty"}},
}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` with Gymnasium (idempotent)."""
    steps = Go2NavConfig().max_episode_steps
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="pcbf_gym.envs.go2_nav:Go2NavEnv",
                max_episode_steps=steps,
                kwargs=kwargs,
            )


register_envs()
