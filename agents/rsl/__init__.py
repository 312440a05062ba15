"""rsl_rl PPO on the device-batched Go2 env, and its trained policies as agents.

- :mod:`agents.rsl.config`: :class:`RslPPOConfig` (``configs/rl/rsl_ppo.yaml``: runner,
  PPO, actor/critic, and the SB3 config's env, filter, learner and eval sections) and
  :func:`load_rsl_config`.
- :mod:`agents.rsl.factories`: :func:`make_rsl_vec_env`, the batched learner env as an
  rsl_rl ``VecEnv``.
- :mod:`agents.rsl.agent`: :class:`RslAgent` (an exported actor acting on the single
  env), :func:`export_policy`, :func:`load_policy`, :func:`is_rsl_run`.

Needs the ``rsl-rl`` extra (``pip install 'pcbf-gym[rsl-rl]'``: rsl_rl, and the ``rl``
extra's PyTorch and Stable-Baselines3).
"""

# first: without rsl_rl it raises the error that names the [rsl-rl] extra
import pcbf_gym.rl.rsl_vec  # noqa: F401
from agents.rsl import agent, config, factories
from agents.rsl.agent import *  # noqa: F403 (all of agent.__all__)
from agents.rsl.config import *  # noqa: F403 (all of config.__all__)
from agents.rsl.factories import *  # noqa: F403 (all of factories.__all__)

__all__ = [*agent.__all__, *config.__all__, *factories.__all__]
