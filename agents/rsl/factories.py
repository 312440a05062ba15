"""The rsl_rl learner env of an :class:`~agents.rsl.config.RslPPOConfig`.

:func:`make_rsl_vec_env` is the SB3 batched stack of
:func:`agents.sb3.make_batched_vec_env` (``Go2NavVecEnv`` with ``SAME_STEP`` autoreset
and the training worlds -> ``VesselSafetyFilterVec`` (Warp) -> ``LearnerFeedbackVec``
-> ``RescaleAction`` to ``[-1, 1]``), under rsl_rl's ``VecEnv`` interface
(:class:`~pcbf_gym.rl.rsl_vec.RslVecEnv`) instead of SB3's: both learners see the same
env, the filter acting on physical commands and the learner on normalised ones.
"""

from __future__ import annotations

from agents.rsl.config import RslPPOConfig
from agents.sb3.factories import make_batched_vec_env
from pcbf_gym.rl.rsl_vec import RslVecEnv

__all__ = ["make_rsl_vec_env"]


def make_rsl_vec_env(
    cfg: RslPPOConfig, seed: int, *, use_filter: bool | None = None, window: int = 100
) -> RslVecEnv:
    """``cfg.num_envs`` batched worlds on ``cfg.device``; env ``i`` first reset with ``seed + i``.

    Args:
        cfg: The config.
        seed: Seed of the first reset.
        use_filter: Override ``cfg.filter.enabled``.
        window: Episodes of :meth:`RslVecEnv.summary`'s final success rate.
    """
    sb3 = make_batched_vec_env(cfg.agent_config(), seed, cfg.num_envs, use_filter=use_filter)
    return RslVecEnv(sb3.env, seed=seed, window=window)
