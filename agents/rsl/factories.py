"""The rsl_rl learner env of an :class:`~agents.rsl.config.RslPPOConfig`.

:func:`make_rsl_vec_env` is the batched stack of :func:`agents.sb3.make_batched_env`
(``Go2NavVecEnv`` with ``SAME_STEP`` autoreset, the training worlds and ``env.rng``'s
draws -> (``MarinerSubgoalVec``) -> ``VesselSafetyFilterVec`` (Warp) ->
``LearnerFeedbackVec``) -> :class:`~pcbf_gym.rl.wrappers.RescaleActionVec` to
``[-1, 1]``, under rsl_rl's ``VecEnv`` interface (:class:`~pcbf_gym.rl.rsl_vec.RslVecEnv`):
the SB3 batched learner's env (which rescales with Gymnasium's numpy ``RescaleAction``
instead, bit-identically), the filter acting on physical commands and the learner on
normalised ones. With ``env.rng: device`` every wrapper whose step is device-resident
keeps the step on the device: the rescale, the learner feedback and the adapter are.
"""

from __future__ import annotations

from agents.rsl.config import RslPPOConfig
from agents.sb3.factories import LEARNER_ACTION_RANGE, make_batched_env
from pcbf_gym.rl.rsl_vec import RslVecEnv
from pcbf_gym.rl.wrappers import RescaleActionVec

__all__ = ["make_rsl_vec_env"]


def make_rsl_vec_env(
    cfg: RslPPOConfig, seed: int, *, use_filter: bool | None = None, window: int = 100
) -> RslVecEnv:
    """``cfg.num_envs`` batched worlds on ``cfg.device``; env ``i`` first reset with ``seed + i``.

    ``extras["log"]`` comes once per rollout of ``cfg.runner.num_steps_per_env`` steps.

    Args:
        cfg: The config.
        seed: Seed of the first reset.
        use_filter: Override ``cfg.filter.enabled``.
        window: Episodes of :meth:`RslVecEnv.summary`'s final success rate.
    """
    env = make_batched_env(cfg.agent_config(), cfg.num_envs, use_filter=use_filter)
    env = RescaleActionVec(env, *LEARNER_ACTION_RANGE)
    return RslVecEnv(env, seed=seed, window=window, steps_per_log=cfg.runner.num_steps_per_env)
