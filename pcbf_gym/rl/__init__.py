"""Reinforcement learning with Stable-Baselines3 behind the Vessel safety filter.

- :mod:`pcbf_gym.rl.wrappers`: what the learner sees of the filter
  (:class:`LearnerFeedback`, :func:`applied_action_algorithm`) and per-episode world
  choice (:class:`WorldSchedule`).
- :mod:`pcbf_gym.rl.callbacks`: :class:`SafetyTelemetryCallback` (collisions,
  interventions, barrier values, QP fallbacks, filter time per rollout) and
  :class:`SaveVecNormalize` (normalisation statistics beside a saved model).
- :mod:`pcbf_gym.rl.features`: :class:`PointNetExtractor` for raw point clouds.
- :mod:`pcbf_gym.rl.vec_safety_filter`: :class:`VesselSafetyFilterSB3`, the safety
  filter on SB3's ``DummyVecEnv``/``SubprocVecEnv`` (the single wrapper's options and
  ``info["safety"]``).
- :mod:`pcbf_gym.rl.lagrangian`: :class:`PPOLagrangian` (PPO with a cost critic and a
  Lagrange multiplier against a per-episode cost limit), the constrained-RL baseline.

- :mod:`pcbf_gym.rl.rsl_vec`: :class:`~pcbf_gym.rl.rsl_vec.RslVecEnv`, a batched env as
  rsl_rl's ``VecEnv``, and :class:`~pcbf_gym.rl.rsl_vec.RslPolicy`, its exported actor
  on the single env. Not imported here: it needs the ``rsl-rl`` extra.
- :mod:`pcbf_gym.rl.episode_tally`: :class:`~pcbf_gym.rl.episode_tally.EpisodeTally`,
  a batched env's episode statistics kept on its device (what ``RslVecEnv`` logs).

These modules import Stable-Baselines3 and PyTorch (the ``rl`` extra:
``pip install 'pcbf-gym[rl]'``); the rest of pcbf_gym does not. The agent factory
built on them is :mod:`agents.sb3`.
"""

from pcbf_gym.utils.optional import missing_extra

try:
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401
except ImportError as err:
    raise missing_extra(err, extra="rl", user="pcbf_gym.rl") from err

from pcbf_gym.rl.callbacks import (
    SafetyStats,
    SafetyTelemetryCallback,
    SaveVecNormalize,
    progress_bar_callback,
)
from pcbf_gym.rl.features import (
    FEATURES_EXTRACTORS,
    PointNetExtractor,
    features_extractor_class,
    register_features_extractor,
)
from pcbf_gym.rl.lagrangian import LagrangeMultiplier, PPOLagrangian
from pcbf_gym.rl.vec_safety_filter import VesselSafetyFilterSB3
from pcbf_gym.rl.wrappers import (
    APPLIED_ACTION_KEY,
    LearnerFeedback,
    WorldSchedule,
    applied_action_algorithm,
)

__all__ = [
    "APPLIED_ACTION_KEY",
    "FEATURES_EXTRACTORS",
    "LagrangeMultiplier",
    "LearnerFeedback",
    "PPOLagrangian",
    "PointNetExtractor",
    "SafetyStats",
    "SafetyTelemetryCallback",
    "SaveVecNormalize",
    "VesselSafetyFilterSB3",
    "WorldSchedule",
    "applied_action_algorithm",
    "features_extractor_class",
    "progress_bar_callback",
    "register_features_extractor",
]
