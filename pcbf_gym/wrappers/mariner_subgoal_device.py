"""The device path of ``MarinerSubgoalVec``: a torch vector env and the Warp backend.

:class:`DeviceSubgoals` feeds :class:`~pcbf_gym.planning.mariner_subgoal_warp.
WarpSubgoalBatch` from each step's observation and info and injects its subgoals,
without a host round trip: the restarted envs come from the previous step's
``terminated | truncated`` tensors (``NEXT_STEP``) or ``info["_final_obs"]``
(``SAME_STEP``), the planner replans the due envs on the device, and the subgoal is
injected and reported as device tensors. Inputs are checked by their metadata (type,
shape, device, dtype), never their values.

``info["_final_obs"]`` may be a device bool tensor (no copy) or, as Gymnasium's
vector envs give it today, a numpy bool array: that one is copied to the device (on
CUDA, a host-to-device copy that waits for the stream). Terminations given as numpy
arrays are accepted the same way.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from pcbf_gym.planning import Mariner
from pcbf_gym.planning.mariner_subgoal_warp import MASK_DTYPES, WarpSubgoalBatch
from pcbf_gym.utils.checks import device_tensor
from pcbf_gym.wrappers.batched_cloud import read_batched_cloud
from pcbf_gym.wrappers.mariner_subgoal import MarinerSubgoalConfig

__all__ = ["DeviceSubgoals"]


class DeviceSubgoals:
    """``MarinerSubgoalVec``'s per-step work on the device (module docstring).

    Args:
        mariner: The Warp-backend :class:`~pcbf_gym.planning.Mariner`, on the env's
            device.
        config: The wrapper's :class:`MarinerSubgoalConfig`.
        num_envs: ``B``.
        center_b: ``(3,)`` m, the needles' origin in the clouds' frame.
        autoreset_mode: ``NEXT_STEP`` or ``SAME_STEP``.
        key: The observation key that receives the subgoal.
        dtype: The torch dtype of that observation entry.
    """

    def __init__(
        self,
        mariner: Mariner,
        config: MarinerSubgoalConfig,
        num_envs: int,
        center_b: np.ndarray,
        autoreset_mode: AutoresetMode,
        key: str,
        dtype: torch.dtype,
    ) -> None:
        if mariner.runtime is None:
            raise ValueError("the device path needs a Mariner with backend='warp'")
        self.config = config
        self.plan = WarpSubgoalBatch(
            mariner.runtime,
            mariner.angles,
            num_envs,
            center_b,
            config.selection == "segment",
            config.switch_margin,
            config.every,
        )
        self.device = dev = self.plan.device
        self._s_min = mariner.config.s_min
        self._same_step = autoreset_mode is AutoresetMode.SAME_STEP
        self._key, self._dtype, self._n = key, dtype, num_envs
        self._everyone = torch.ones(num_envs, dtype=torch.bool, device=dev)
        self._no_one = torch.zeros(num_envs, dtype=torch.bool, device=dev)
        self._ended = torch.zeros(num_envs, dtype=torch.bool, device=dev)
        self._truncated = torch.zeros(num_envs, dtype=torch.bool, device=dev)

    def reset(self, obs: Any, info: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        """Every env restarts: plan every env's first subgoal."""
        obs, info = self._update(obs, info, self._everyone)
        self._ended.zero_()
        return obs, info

    def step(
        self, obs: Any, terminated: Any, truncated: Any, info: dict[str, Any]
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Restart the envs that the env reset, replan the due ones, inject."""
        if self._same_step:
            final = info.get("_final_obs")
            fresh = self._no_one if final is None else self._mask(final, "info['_final_obs']")
            return self._update(obs, info, fresh)
        ended = self._mask(terminated, "terminated")
        cut = self._mask(truncated, "truncated")
        obs, info = self._update(obs, info, self._ended)  # the envs this step reset
        self._ended.copy_(ended)
        self._truncated.copy_(cut)
        self._ended.logical_or_(self._truncated)
        return obs, info

    def _mask(self, x: Any, name: str) -> torch.Tensor:
        """A ``(B,)`` bool mask as a tensor (a numpy one wrapped, for a copy to the device)."""
        if isinstance(x, torch.Tensor):
            return device_tensor(name, x, (self._n,), None, (torch.bool,))
        arr = np.asarray(x)
        if arr.dtype != np.bool_ or arr.shape != (self._n,):
            raise ValueError(
                f"{name} must be a ({self._n},) bool tensor or array, got {arr.dtype} {arr.shape}"
            )
        return torch.from_numpy(arr)

    def _update(
        self, obs: Any, info: dict[str, Any], fresh: torch.Tensor
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        cfg, b, dev = self.config, self._n, self.device
        if not isinstance(obs, dict) or cfg.goal_key not in obs:
            raise KeyError(f"observation has no {cfg.goal_key!r} entry")
        if "pose" not in info:
            raise KeyError("info has no 'pose' (x, y, yaw); MarinerSubgoalVec needs the poses")
        goal = device_tensor(f"obs[{cfg.goal_key!r}]", obs[cfg.goal_key], (b, None), dev)
        if goal.shape[1] < 2:
            raise ValueError(f"obs[{cfg.goal_key!r}] must have shape ({b}, >= 2), got {goal.shape}")
        pose = device_tensor("info['pose']", info["pose"], (b, 3), dev)
        points, mask = read_batched_cloud(cfg.cloud_source, cfg.cloud_key, cfg.mask_key, obs, info)
        where = "info" if cfg.cloud_source == "info" else "obs"
        mask_key = f"{cfg.cloud_key}_mask" if cfg.cloud_source == "info" else cfg.mask_key
        device_tensor(f"{where}[{cfg.cloud_key!r}]", points, (b, None, 3), dev)
        device_tensor(f"{where}[{mask_key!r}]", mask, (b, points.shape[1]), dev, MASK_DTYPES)
        self.plan.update(points, mask, goal[:, :2], pose, fresh)
        p = self.plan
        obs = dict(obs)
        obs[self._key] = p.subgoal_b.to(self._dtype, copy=True)
        info["mariner"] = {
            "index": p.index.clone(),
            "valid_any": p.index >= 0,
            "scales": p.scales.clone(),
            "valid": p.scales >= self._s_min,
            "tips_b": p.tips.clone(),
            "angles": p.angles.expand(b, -1).clone(),
            "subgoal_b": p.subgoal_b.clone(),
            "updated": p.due.clone(),
        }
        info["_mariner"] = np.ones(b, dtype=bool)
        return obs, info
