"""The Go2 locomotion task: velocity tracking with the 12-joint legged model.

:class:`Go2LocomotionEnv` (id ``pcbf_gym/Go2Locomotion-v0``) is what a velocity-tracking
policy is trained on; :mod:`~pcbf_gym.locomotion.terms` holds its observation and reward
terms, written once for numpy and torch.
"""

from pcbf_gym.locomotion.config import (
    CommandConfig,
    LocomotionConfig,
    RandomizationConfig,
    RewardScales,
)

__all__ = ["CommandConfig", "LocomotionConfig", "RandomizationConfig", "RewardScales"]
