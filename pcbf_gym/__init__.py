"""pcbf_gym: point-cloud control barrier functions and preview planning for navigation.

Importing the package registers its Gymnasium environments (``pcbf_gym/Go2Nav-v0`` and
friends, see :mod:`pcbf_gym.envs`).
"""

from pcbf_gym.envs import ENV_IDS

__version__ = "0.1.0"

__all__ = ["ENV_IDS", "__version__"]
