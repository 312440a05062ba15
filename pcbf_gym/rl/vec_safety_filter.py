"""``VesselSafetyFilterSB3``: the Vessel safety filter on a Stable-Baselines3 ``VecEnv``.

Gymnasium's vector envs have :class:`~pcbf_gym.wrappers.VesselSafetyFilterVec`; SB3's
``DummyVecEnv`` / ``SubprocVecEnv`` speak another interface (``step_async`` /
``step_wait``, a list of infos, automatic resets with ``terminal_observation``). This
``VecEnvWrapper`` filters each sub-env's action with its own
:class:`~pcbf_gym.wrappers.safety_filter.SafetyFilterCore`, the same core as the single
:class:`~pcbf_gym.wrappers.VesselSafetyFilter`: the same options (config, ``barrier=``,
a cloud-source callable), the same inter-sample check and scan watchdog, and the same
``info["safety"]`` keys in every sub-env's info.

The sub-envs' actions must be the physical body-frame commands the filter reasons about
(``(vx, vy, wz)`` m/s, m/s, rad/s, or the 6-D twist): put this wrapper on a ``VecEnv`` of
such envs, outside any ``VecNormalize`` of observations (the filter reads the raw cloud
from ``info``, or from the observation with ``cloud_source="obs"``). An agent acting in
``[-1, 1]`` needs its rescaling outside the filter (as :mod:`agents.sb3` builds it, per
env).

Example:
    >>> from stable_baselines3.common.env_util import make_vec_env  # doctest: +SKIP
    >>> venv = VesselSafetyFilterSB3(make_vec_env("pcbf_gym/Go2Nav-v0", n_envs=4))
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from pcbf_gym.cbf import Barrier
from pcbf_gym.config import coerce
from pcbf_gym.wrappers.safety_filter import SafetyFilterConfig, SafetyFilterCore

__all__ = ["VesselSafetyFilterSB3"]


class _SubEnv:
    """What a filter core reads of sub-env ``i``: the spaces and its declared attributes.

    Attribute reads go to the sub-env through ``VecEnv.get_attr`` (also across processes
    for ``SubprocVecEnv``); a missing attribute raises ``AttributeError`` as for an env.
    """

    def __init__(self, venv: VecEnv, index: int) -> None:
        self._venv, self._index = venv, index
        self.action_space = venv.action_space
        self.observation_space = venv.observation_space

    @property
    def unwrapped(self) -> _SubEnv:
        return self

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return self._venv.get_attr(name, indices=[self._index])[0]


def _one(obs: Any, i: int) -> Any:
    """Sub-env ``i``'s observation from SB3's batched one (a dict of arrays or an array)."""
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


class VesselSafetyFilterSB3(VecEnvWrapper):
    """Filter every sub-env's action of an SB3 ``VecEnv`` through the Vessel CBF-QP.

    Args:
        venv: An SB3 ``VecEnv`` whose action space is a ``(3,)`` or ``(6,)`` Box of
            physical body-frame commands, and whose envs report a cloud (see
            :mod:`pcbf_gym.wrappers.cloud_source`).
        config: :class:`~pcbf_gym.wrappers.SafetyFilterConfig`, a mapping or a YAML path.
        cloud_source: Optional callable ``f(env, obs, info) -> (K, 3)`` (``env`` is a
            view of the sub-env whose attributes read through ``get_attr``).
        barrier: Optional point-cloud CBF used instead of the config's Vessel (shared by
            the sub-envs: barriers are stateless).
        **overrides: :class:`~pcbf_gym.wrappers.SafetyFilterConfig` fields.

    Raises:
        TypeError: If the action space is not a 3-D or 6-D Box.
        ConfigError: On settings that do not fit the sub-envs.
    """

    def __init__(
        self,
        venv: VecEnv,
        config: SafetyFilterConfig | dict | str | None = None,
        cloud_source: Callable[..., Any] | None = None,
        barrier: Barrier | None = None,
        **overrides: Any,
    ) -> None:
        if not isinstance(venv, VecEnv):
            raise TypeError(f"VesselSafetyFilterSB3 wraps an SB3 VecEnv, got {type(venv).__name__}")
        super().__init__(venv)
        self.config = coerce(SafetyFilterConfig, config, overrides)
        self._views = [_SubEnv(venv, i) for i in range(venv.num_envs)]
        self.cores = [
            SafetyFilterCore(view, self.config, cloud_source, barrier) for view in self._views
        ]
        self._obs: Any = None

    def reset(self) -> Any:
        """Reset every sub-env and read the first clouds."""
        obs = self.venv.reset()
        for i, core in enumerate(self.cores):
            core.observe(self._views[i], _one(obs, i), self.venv.reset_infos[i], reset=True)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Filter the ``(num_envs, m)`` actions and send the safe ones to the sub-envs."""
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, *self.action_space.shape):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, {self.action_space.shape[0]}), "
                f"got {actions.shape}"
            )
        self.venv.step_async(
            np.stack([c.filter(a) for c, a in zip(self.cores, actions, strict=True)])
        )

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step the sub-envs; ``infos[i]["safety"]`` reports env i's filtered action.

        A sub-env that finished was reset by the ``VecEnv``: its next cloud comes from the
        new episode's first observation and reset info.
        """
        obs, rewards, dones, infos = self.venv.step_wait()
        for i, core in enumerate(self.cores):
            infos[i]["safety"] = core.last
            if dones[i]:
                core.observe(self._views[i], _one(obs, i), self.venv.reset_infos[i], reset=True)
            else:
                core.observe(self._views[i], _one(obs, i), infos[i])
        return obs, rewards, dones, infos
