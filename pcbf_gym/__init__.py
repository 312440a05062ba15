"""pcbf_gym: point-cloud control barrier functions and preview planning for navigation.

Importing the package registers its Gymnasium environments (``pcbf_gym/Go2Nav-v0`` and
friends, see :mod:`pcbf_gym.registration`) without importing MuJoCo.
"""

from pcbf_gym.registration import ENV_IDS, register_envs

__version__ = "0.1.0"

register_envs()

__all__ = ["ENV_IDS", "__version__"]
