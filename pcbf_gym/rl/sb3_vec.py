"""``SB3VecEnv``: a Gymnasium vector env (``SAME_STEP`` autoreset) as an SB3 ``VecEnv``.

Stable-Baselines3 trains on its own ``VecEnv`` interface: ``step_async``/``step_wait``,
numpy observations, one ``info`` dict per env, and automatic resets within the step
that ended an episode, the last observation kept in ``info["terminal_observation"]``
(``info["TimeLimit.truncated"]`` says a time limit cut it). This adapter gives that
interface to a Gymnasium ``VectorEnv`` that resets in the same step
(``AutoresetMode.SAME_STEP``, e.g. ``Go2NavVecEnv(..., autoreset_mode="SameStep")``
under its wrappers), so SB3's algorithms, ``VecMonitor`` and ``VecNormalize`` run on
the device-batched env:

- observations and rewards become numpy arrays (torch tensors are read back from
  their device once per step);
- ``infos[i]`` holds env ``i``'s entries of the batched info (each ``(N, ...)`` entry
  indexed by ``i``, nested dicts such as ``info["safety"]`` too, entries whose Gymnasium
  mask ``info["_key"]`` excludes env ``i`` left out, the padded clouds ``points_b`` /
  ``points_b_mask`` left out unless asked for); for an env whose episode ended, the
  entries of ``info["final_info"]`` (the ended step's) replace the reset's, and
  ``terminal_observation`` is its row of ``info["final_obs"]``;
- ``is_success`` copies ``success`` (the key SB3's callbacks read);
- ``info["episode"]`` (``r`` return, ``l`` length, ``t`` seconds since the adapter was
  built) at each episode's end, what SB3's ``Monitor`` adds per env: so the adapter
  stands where a ``DummyVecEnv`` of monitored envs would, and a ``VecNormalize`` on it
  syncs with one on such an evaluation env.

Example:
    >>> venv = SB3VecEnv(Go2NavVecEnv(8, autoreset_mode="SameStep"))  # doctest: +SKIP
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from pcbf_gym.utils.arrays import host_array
from pcbf_gym.utils.checks import require

__all__ = ["DEFAULT_SKIPPED_INFO", "SB3VecEnv", "require_same_step"]

DEFAULT_SKIPPED_INFO = ("points_b", "points_b_mask")
"""Batched info entries not copied into the per-env infos (large, and in ``obs``)."""

_FINAL = ("final_obs", "final_info", "_final_obs", "_final_info")


def require_same_step(env: gym.vector.VectorEnv, interface: str) -> None:
    """Check that ``env`` resets an ended episode within its step, as ``interface`` needs.

    Raises:
        ConfigError: If ``env.metadata["autoreset_mode"]`` is not ``AutoresetMode.SAME_STEP``.
    """
    mode = env.metadata.get("autoreset_mode")
    require(
        mode == AutoresetMode.SAME_STEP,
        "env.metadata['autoreset_mode']",
        mode,
        "AutoresetMode.SAME_STEP (e.g. Go2NavVecEnv(..., autoreset_mode='SameStep')), "
        f"the semantics of {interface}",
    )


def _numpy_obs(obs: Any) -> Any:
    if isinstance(obs, dict):
        return {k: host_array(v) for k, v in obs.items()}
    return host_array(obs)


def _row(obs: Any, i: int) -> Any:
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


def _split(info: dict[str, Any], n: int, skip: Iterable[str]) -> list[dict[str, Any]]:
    """Per-env dicts of a batched Gymnasium info (masks honoured, nested dicts split)."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_") or key in skip or key in _FINAL:
            continue
        mask = info.get(f"_{key}")
        have = range(n) if mask is None else np.flatnonzero(host_array(mask, bool))
        if isinstance(value, dict):
            parts = _split(value, n, ())
            for i in have:
                out[i][key] = parts[i]
            continue
        arr = host_array(value)
        for i in have:
            out[i][key] = arr[i].item() if arr.ndim == 1 and arr.dtype != object else arr[i]
    return out


class SB3VecEnv(VecEnv):
    """Stable-Baselines3 ``VecEnv`` view of a ``SAME_STEP`` Gymnasium vector env.

    Args:
        env: A ``gym.vector.VectorEnv`` (or wrapper) whose ``metadata["autoreset_mode"]``
            is ``AutoresetMode.SAME_STEP``.
        skip_info: Batched info keys not copied into the per-env infos.

    Raises:
        ValueError: If the env does not autoreset in the same step.
    """

    def __init__(
        self, env: gym.vector.VectorEnv, skip_info: Sequence[str] = DEFAULT_SKIPPED_INFO
    ) -> None:
        require_same_step(env, "SB3's VecEnv")
        self.env = env  # before VecEnv.__init__, which reads render_mode through get_attr
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self.skip_info = tuple(skip_info)
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(self.num_envs, np.float64)
        self._lengths = np.zeros(self.num_envs, np.int64)
        self._t0 = time.time()

    def reset(self) -> VecEnvObs:
        """Reset every env (with the seeds of :meth:`seed` and the options, if set).

        Options set per env (``set_options``) reach the vector env as one list of N
        values per key (None where an env's dict lacks the key), as ``Go2NavVecEnv``
        takes them.
        """
        seeds = self._seeds
        seed = seeds if any(s is not None for s in seeds) else None
        # SB3 keeps options per env; the vector env takes each key as a list of N values
        keys = sorted({k for opts in self._options for k in opts})
        options = {k: [opts.get(k) for opts in self._options] for k in keys} or None
        obs, info = self.env.reset(seed=seed, options=options)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = _split(info, self.num_envs, self.skip_info)
        self._returns[:], self._lengths[:] = 0.0, 0
        return _numpy_obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the ``(N, ...)`` actions of the next :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every env; ended envs come back reset (see the module docstring)."""
        if self._actions is None:
            raise RuntimeError("step_async(actions) must come before step_wait()")
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        self._actions = None
        term, trunc = host_array(terminated, bool), host_array(truncated, bool)
        infos = _split(info, self.num_envs, self.skip_info)
        rewards = host_array(reward, np.float32)
        self._returns += rewards
        self._lengths += 1
        ended = np.flatnonzero(term | trunc)
        if ended.size:
            final = _split(info["final_info"], self.num_envs, self.skip_info)
            final_obs = _numpy_obs(info["final_obs"])
            for i in ended:
                infos[i].update(final[i])
                infos[i]["terminal_observation"] = _row(final_obs, i)
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                infos[i]["episode"] = {"r": float(self._returns[i]), "l": int(self._lengths[i]),
                                       "t": round(time.time() - self._t0, 6)}  # fmt: skip
            self._returns[ended], self._lengths[ended] = 0.0, 0
        for one in infos:
            if "success" in one:
                one["is_success"] = bool(one["success"])
        return _numpy_obs(obs), rewards, term | trunc, infos

    def close(self) -> None:
        """Close the vector env."""
        self.env.close()

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [int(indices)] if np.isscalar(indices) else [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The attribute of the (unwrapped) vector env, once per listed env.

        Raises:
            AttributeError: If the vector env has no such attribute.
        """
        value = getattr(self.env.unwrapped, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of the (unwrapped) vector env: all its envs share it.

        Raises:
            ValueError: If ``indices`` names only some envs.
        """
        require(
            len(self._indices(indices)) == self.num_envs,
            "indices",
            indices,
            "all envs: the batched env's attributes are shared by its envs",
        )
        setattr(self.env.unwrapped, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list:
        """Call a method of the vector env once; its result stands for every listed env."""
        result = getattr(self.env, method_name)(*args, **kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """False: the batched envs are not single Gymnasium envs under wrappers."""
        return [False for _ in self._indices(indices)]
