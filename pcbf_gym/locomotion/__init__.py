"""The Go2 locomotion task: velocity tracking with the 12-joint legged model.

:class:`Go2LocomotionEnv` (id ``pcbf_gym/Go2Locomotion-v0``) is what a velocity-tracking
policy is trained on; :mod:`~pcbf_gym.locomotion.terms` holds its reward terms, written
once for numpy and torch (the policy's observation, command ramp and fall test belong to
the legged body that runs the policy: :mod:`pcbf_gym.robots.legged_policy`,
:mod:`pcbf_gym.robots.legged_control`). :mod:`~pcbf_gym.locomotion.batched` runs it for
thousands of robots, :mod:`~pcbf_gym.locomotion.ppo` trains on that (with the mirror
maps of :mod:`~pcbf_gym.locomotion.symmetry`),
:class:`~pcbf_gym.robots.legged_policy.LocomotionPolicy` runs the exported result with
numpy (the trained policy ships with the package), and
:mod:`~pcbf_gym.locomotion.evaluation` measures how well it tracks.
"""

from pcbf_gym.locomotion.config import (
    CommandConfig,
    LocomotionConfig,
    RandomizationConfig,
    RewardScales,
)

__all__ = ["CommandConfig", "LocomotionConfig", "RandomizationConfig", "RewardScales"]
