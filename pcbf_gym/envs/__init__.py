"""The navigation task (ids are registered by :mod:`pcbf_gym.registration`)."""

from __future__ import annotations

from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.envs.go2_nav import Go2NavEnv
from pcbf_gym.registration import ENV_IDS

__all__ = ["ENV_IDS", "Go2NavConfig", "Go2NavEnv"]
