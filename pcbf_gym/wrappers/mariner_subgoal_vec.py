"""``MarinerSubgoalVec``: Mariner's preview subgoal for every env of a vector env at once.

The batched :class:`~pcbf_gym.wrappers.MarinerSubgoal`: the same config
(:class:`~pcbf_gym.wrappers.MarinerSubgoalConfig`) and, per env, the same semantics:
a replan every ``every`` steps counted from that env's reset (an autoreset restarts the
env's schedule and its commitment, as ``MarinerSubgoal.reset`` does), the subgoal held in
the world frame in between, the injected ``obs["subgoal"]`` (``mode="add"``) or
``obs["goal"]`` (``mode="replace"``), and ``info["mariner"]`` with the single wrapper's
keys batched: ``subgoal_b`` ``(B, 2)``, ``index`` ``(B,)``, ``valid_any`` ``(B,)``,
``updated`` ``(B,)``, ``scales`` / ``valid`` / ``angles`` ``(B, n)``, ``tips_b``
``(B, n, 3)`` and, on the host path unless ``timing=False``, ``plan_time`` ``(B,)`` (s:
the batched update that last planned for the env, shared by the envs it planned for).

**On the device** (``backend="warp"`` and an env of torch tensors, e.g.
``Go2NavVecEnv`` on any device): the whole step stays there, with no host round trip
(:mod:`pcbf_gym.wrappers.mariner_subgoal_device`). Every env's state (schedule, held
subgoal and heading, last needles) is a persistent tensor; the scale kernels replan
only the due envs (the others keep their scales even when their cloud changed), and
one batched kernel commits and re-expresses every subgoal in its body frame
(:class:`~pcbf_gym.planning.mariner_subgoal_warp.WarpSubgoalBatch`). ``info["mariner"]``
holds fresh device tensors (float32 ``scales``/``tips_b``, int32 ``index``, float64
``subgoal_b``/``angles``) and no ``plan_time``: timing the update would need a sync.
A non-finite valid point or target does not raise there (that would read values on the
host): the env keeps its subgoal with ``valid_any`` False and its reason in
:attr:`MarinerSubgoalVec.plan_status`.

**On the host** (a numpy vector env such as Gymnasium's ``SyncVectorEnv``, or the numpy
backend): on a step where any env is due, every env's cloud goes through one
:meth:`~pcbf_gym.planning.Mariner.batch` call and the due envs take their rows; the
commitment (:func:`~pcbf_gym.planning.mariner_math.candidate_goals`,
:func:`~pcbf_gym.planning.mariner_math.commit_needles`) runs vectorised over the
``(B, n)`` needle scales; ``info["mariner"]`` holds numpy arrays, ``plan_time`` included.

**Autoreset.** ``NEXT_STEP``: an env whose episode ended on the previous step is reset
by this step; it gets a fresh plan from its first scan. ``SAME_STEP``: the envs marked
in ``info["_final_obs"]`` are planned for from their new first observation;
``info["final_obs"]`` and ``info["final_info"]`` are left as the env gave them (no
subgoal in them).

Clouds: ``cloud_source="info"`` (``info["points_b"]`` padded with
``info["points_b_mask"]``, or per-env clouds) or ``"obs"`` (see
:mod:`pcbf_gym.wrappers.batched_cloud`); poses: ``info["pose"]`` ``(B, 3)``
``(x, y, yaw)``, world frame.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from pcbf_gym.config import coerce
from pcbf_gym.planning import Mariner, mariner_math
from pcbf_gym.planning.mariner_types import STATUS_NO_VALID_NEEDLE, STATUS_OK
from pcbf_gym.utils import checks
from pcbf_gym.utils.arrays import host_array, is_tensor
from pcbf_gym.utils.frames import to_body, to_world
from pcbf_gym.wrappers.batched_cloud import SOURCES, read_batched_cloud
from pcbf_gym.wrappers.cloud_source import cloud_origin_b
from pcbf_gym.wrappers.mariner_subgoal import MarinerSubgoalConfig, subgoal_observation_space

if TYPE_CHECKING:
    from pcbf_gym.wrappers.mariner_subgoal_device import DeviceSubgoals

__all__ = ["MarinerSubgoalVec"]

_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


def _autoreset_mode(env: gym.vector.VectorEnv) -> AutoresetMode:
    mode = AutoresetMode(env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
    checks.require(mode in _MODES, "autoreset_mode", mode, "NEXT_STEP or SAME_STEP")
    return mode


def _env_device(env: gym.vector.VectorEnv) -> str:
    """The env's ``device`` (``Go2NavVecEnv``), as Warp names it; ``"cpu"`` if none."""
    device = getattr(env.unwrapped, "device", None)
    return "cpu" if device is None else str(device)


class MarinerSubgoalVec(gym.vector.VectorWrapper, gym.utils.RecordConstructorArgs):
    """Add (or substitute) Mariner's preview subgoal in a vector env's Dict observation.

    Args:
        env: A Gymnasium ``VectorEnv`` (e.g. ``Go2NavVecEnv``) with a Dict single
            observation holding ``goal_key``, ``info["pose"]`` and batched clouds
            (module docstring), autoreset ``NEXT_STEP`` or ``SAME_STEP``.
        config: :class:`MarinerSubgoalConfig`, mapping or YAML path.
        backend: Mariner backend, ``"numpy"`` or ``"warp"`` (with a torch env: the
            device path, module docstring).
        device: Where the Warp backend runs (``"cpu"``, ``"cuda[:N]"``); None: the
            env's ``device`` for the Warp backend (``Go2NavVecEnv``), else the CPU. On
            the device path it must be the device of the env's tensors.
        **overrides: :class:`MarinerSubgoalConfig` fields.

    Raises:
        TypeError: If ``env`` is not a vector env, its single observation is not a Dict
            with ``goal_key``, or ``"add"`` mode would overwrite an existing key.
        ValueError: On an unsupported autoreset mode or cloud source; at ``reset``, if
            the env's tensors are not on ``device`` (device path).
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        config: MarinerSubgoalConfig | dict | str | None = None,
        backend: str = "numpy",
        device: str | None = None,
        **overrides: Any,
    ) -> None:
        if not isinstance(env, gym.vector.VectorEnv):
            raise TypeError(
                f"MarinerSubgoalVec wraps a gymnasium VectorEnv, got {type(env).__name__}; "
                "use MarinerSubgoal for a single env"
            )
        cfg = coerce(MarinerSubgoalConfig, config, overrides)
        checks.one_of("cloud_source", cfg.cloud_source, SOURCES)
        space = subgoal_observation_space(env.single_observation_space, cfg, "MarinerSubgoalVec")
        gym.utils.RecordConstructorArgs.__init__(
            self, config=config, backend=backend, device=device, **overrides
        )
        gym.vector.VectorWrapper.__init__(self, env)
        self.config = cfg
        self.autoreset_mode = _autoreset_mode(env)
        if device is None:
            device = _env_device(env) if backend == "warp" else "cpu"
        self.mariner = Mariner(cfg.mariner, backend=backend, device=device)
        center = cfg.center_b if cfg.center_b is not None else cloud_origin_b(env)
        self._center = np.asarray(center, dtype=np.float64)
        self._on_device: DeviceSubgoals | None = None  # the device path, chosen at reset
        self._key = cfg.subgoal_key if cfg.mode == "add" else cfg.goal_key
        if cfg.mode == "add":
            self.single_observation_space = space
            self.observation_space = batch_space(space, self.num_envs)
        self._dtype = self.single_observation_space.spaces[self._key].dtype
        n, k = self.num_envs, self.mariner.config.n_needles
        self._steps = np.zeros(n, dtype=np.int64)
        self._subgoal_w = np.zeros((n, 2))
        self._heading_w = np.full(n, np.nan)  # NaN: no previous choice
        self._index = np.full(n, -1, dtype=np.int64)
        self._scales = np.zeros((n, k))
        self._plan_time = np.zeros(n)
        self._ended = np.zeros(n, dtype=bool)
        self._started = False

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset every env and plan every env's first subgoal."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._on_device = self._device_path(obs)
        self._started = True
        if self._on_device is not None:
            return self._on_device.reset(obs, info)
        everyone = np.ones(self.num_envs, dtype=bool)
        self._ended[:] = False
        return self._update(obs, info, everyone)

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step every env; re-plan the envs that are due or that just reset."""
        if not self._started:
            raise RuntimeError("call reset() before step(): Mariner needs the first clouds")
        self._check_actions(actions)
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if self._on_device is not None:
            obs, info = self._on_device.step(obs, terminated, truncated, info)
            return obs, reward, terminated, truncated, info
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            fresh = np.zeros(self.num_envs, dtype=bool)
            if "_final_obs" in info:
                fresh = host_array(info["_final_obs"], bool)
        else:
            fresh = self._ended.copy()
            self._ended = host_array(terminated, bool) | host_array(truncated, bool)
        obs, info = self._update(obs, info, fresh)
        return obs, reward, terminated, truncated, info

    def _device_path(self, obs: Any) -> DeviceSubgoals | None:
        """The device path for a torch env on the Warp backend (built once), else None."""
        goal = obs.get(self.config.goal_key) if isinstance(obs, dict) else None
        if self.mariner.backend != "warp" or not is_tensor(goal):
            return None
        if str(goal.device) != self.mariner.device:
            raise ValueError(
                f"MarinerSubgoalVec runs on {self.mariner.device!r} but the env's tensors are "
                f"on {str(goal.device)!r}; pass device={str(goal.device)!r} (or None)"
            )
        if self._on_device is None:
            import torch  # the device path only: a numpy install has no torch

            from pcbf_gym.wrappers.mariner_subgoal_device import DeviceSubgoals

            dtype = getattr(torch, np.dtype(self._dtype).name)
            self._on_device = DeviceSubgoals(
                self.mariner, self.config, self.num_envs, self._center,
                self.autoreset_mode, self._key, dtype,
            )  # fmt: skip
        return self._on_device

    def _check_actions(self, actions: Any) -> None:
        shape = (self.num_envs, *self.single_action_space.shape)
        got = tuple(getattr(actions, "shape", np.shape(actions)))
        if got != shape:
            raise ValueError(f"actions must have shape {shape} (one per env), got {got}")

    def _update(self, obs: Any, info: dict[str, Any], fresh: np.ndarray) -> tuple[Any, dict]:
        """Restart the ``fresh`` envs' schedules, plan for the due ones, inject."""
        pose = self._pose(info)
        self._steps += 1
        self._steps[fresh] = 0
        self._subgoal_w[fresh] = pose[fresh, :2]
        self._heading_w[fresh] = np.nan
        due = fresh | (self._steps % self.config.every == 0)
        if due.any():
            self._plan(obs, info, pose, due)
        return self._inject(obs, info, pose, due)

    def _pose(self, info: dict[str, Any]) -> np.ndarray:
        if "pose" not in info:
            raise KeyError("info has no 'pose' (x, y, yaw); MarinerSubgoalVec needs the poses")
        pose = host_array(info["pose"], np.float64)
        if pose.shape != (self.num_envs, 3):
            raise ValueError(f"info['pose'] must have shape ({self.num_envs}, 3), got {pose.shape}")
        return pose

    def _plan(self, obs: Any, info: dict[str, Any], pose: np.ndarray, due: np.ndarray) -> None:
        """One batched Mariner update; the ``due`` envs take its results."""
        t0 = time.perf_counter()
        cfg = self.config
        if not isinstance(obs, dict) or cfg.goal_key not in obs:
            raise KeyError(f"observation has no {cfg.goal_key!r} entry")
        scales = self._scales_batch(obs, info)
        target = host_array(obs[cfg.goal_key], np.float64)[:, :2]
        m = self.mariner
        tips = mariner_math.needle_tips(scales, m.needles.dirs, m.config.needle_axes[0])
        goals = mariner_math.candidate_goals(tips[..., :2], target, cfg.selection == "segment")
        heading_b = self._heading_w - pose[:, 2]
        valid = scales >= m.config.s_min
        index = mariner_math.commit_needles(
            goals, valid, target, m.angles, heading_b, cfg.switch_margin
        )
        chosen = np.flatnonzero(due & (index >= 0))
        pick = index[chosen]
        self._subgoal_w[chosen] = to_world(goals[chosen, pick], pose[chosen])
        self._heading_w[chosen] = m.angles[pick] + pose[chosen, 2]
        self._index[due] = index[due]
        self._scales[due] = scales[due]
        self._plan_time[due] = time.perf_counter() - t0

    def _scales_batch(self, obs: Any, info: dict[str, Any]) -> np.ndarray:
        """``(B, n)`` float64 needle scales of every env's current cloud (one batch call)."""
        cfg = self.config
        points, mask = read_batched_cloud(cfg.cloud_source, cfg.cloud_key, cfg.mask_key, obs, info)
        points = host_array(points, np.float64) - self._center
        mask, target = host_array(mask, bool), host_array(obs[cfg.goal_key], np.float64)[:, :2]
        result = self.mariner.batch(points, target, mask, validate=True)
        return host_array(result.scales, np.float64)

    def _inject(
        self, obs: dict[str, Any], info: dict[str, Any], pose: np.ndarray, updated: np.ndarray
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        sub_b = to_body(self._subgoal_w, pose)
        obs = dict(obs)
        goal = obs[self.config.goal_key]
        value = sub_b.astype(self._dtype)
        obs[self._key] = goal.new_tensor(value) if hasattr(goal, "new_tensor") else value
        info["mariner"] = self._report(sub_b, updated)
        info["_mariner"] = np.ones(self.num_envs, dtype=bool)
        return obs, info

    def _report(self, sub_b: np.ndarray, updated: np.ndarray) -> dict[str, np.ndarray]:
        """``info["mariner"]``: fresh ``(B, ...)`` arrays (callers may keep and modify them)."""
        m = self.mariner
        scales = self._scales.copy()
        report = {
            "index": self._index.copy(),
            "valid_any": self._index >= 0,
            "scales": scales,
            "valid": scales >= m.config.s_min,
            "tips_b": mariner_math.needle_tips(scales, m.needles.dirs, m.config.needle_axes[0]),
            "angles": np.tile(m.angles, (self.num_envs, 1)),
            "subgoal_b": sub_b,
            "updated": updated.copy(),
        }
        if self.config.timing:
            report["plan_time"] = self._plan_time.copy()
        return report

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """The wrapped env's ``get_attr``: what outer wrappers read (``dt``, ``cloud_origin_b``)."""
        return self.env.get_attr(name)

    @property
    def subgoal_w(self) -> Any:
        """``(B, 2)`` float64 every env's current subgoal, m, world frame (a copy).

        A numpy array on the host path, a tensor on the env's device on the device path.
        """
        if self._on_device is not None:
            return self._on_device.plan.subgoal_w.clone()
        return self._subgoal_w.copy()

    @property
    def plan_status(self) -> Any:
        """``(B,)`` each env's last update: ``mariner_types.STATUS_*`` (a copy).

        0 ok, 1 no valid needle, and on the device path 2 / 3 for a non-finite valid
        point / target (the host path raises on those): int32 tensor on the device path,
        numpy on the host path.
        """
        if self._on_device is not None:
            return self._on_device.plan.status.clone()
        return np.where(self._index >= 0, STATUS_OK, STATUS_NO_VALID_NEEDLE).astype(np.int32)
