"""``MarinerSubgoal``: inject Mariner's preview subgoal into the observation.

Every ``every`` env steps (default 5: 2 Hz at the 10 Hz control rate, the paper's
rates) the wrapper runs :class:`~pcbf_gym.planning.Mariner` on the latest body-frame
cloud toward the current target (the observation's ``goal``, e.g. a
:class:`~pcbf_gym.wrappers.GlobalWaypoints` waypoint) and stores the chosen tip in the
world frame (through ``info["pose"]``); in between it re-expresses that world point in
the body frame each step, so the subgoal stays put while the robot moves (the paper's
"preview control target").

**Commitment** (``switch_margin``, our addition): Mariner's rule, the valid tip closest
to the target, is memoryless; in front of an obstacle symmetric about the line to the
target the left and right needles tie and the choice can flip at every update, so the
robot dithers in place. The wrapper keeps the needle pointing where the previous
subgoal pointed (in the world frame) unless the best tip is more than ``switch_margin``
closer to the target. ``switch_margin=0`` is the paper's rule.

**Selection** (``selection``): the paper takes the valid *tip* closest to the target
(``"tip"``). Near the target that rule misleads: free needles all reach ``2 a_n s_max``
(3.2 m), past a target 1 m away, so a needle blocked by an obstacle whose tip happens to
lie nearer the target wins, and the robot parks at that obstacle. ``"segment"``
(default) scores each valid needle by the point of its segment (robot to tip) closest
to the target and uses that point: the same choice as ``"tip"`` while the target is
beyond every tip, and the target itself once a free needle reaches it. A needle that
points away from the target offers its tip (its segment's closest point would be the
robot itself): where only such needles are free, the robot moves off along the best of
them instead of standing still.

The subgoal goes into ``obs["subgoal"]`` (``mode="add"``, a new ``(2,)`` Box, m body
frame) or replaces ``obs["goal"]`` (``mode="replace"``, space unchanged). When no needle
is valid, the previous subgoal is held (at the first update: the robot's own position,
i.e. stop) and ``info["mariner"]["valid_any"]`` is False.

``info["mariner"]``: ``subgoal_b`` (2,), ``index``, ``valid_any``, ``updated`` (this
step), and the needle data of the last update: ``scales`` (n,), ``valid`` (n,),
``tips_b`` (n, 3), ``angles`` (n,) and (unless ``timing=False``) ``plan_time`` (s).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from pcbf_gym.config import Config, coerce
from pcbf_gym.planning import Mariner, MarinerConfig, mariner_math
from pcbf_gym.utils import checks
from pcbf_gym.utils.frames import to_body, to_world
from pcbf_gym.wrappers.cloud_source import CloudSource, cloud_origin_b, pose_from_info

__all__ = ["MarinerSubgoal", "MarinerSubgoalConfig", "subgoal_observation_space"]

MODES = ("add", "replace")


@dataclass(frozen=True)
class MarinerSubgoalConfig(Config):
    """Mariner wrapper settings.

    Attributes:
        mariner: Needle parameters (defaults: the paper's values).
        every: Env steps between Mariner updates (>= 1).
        mode: ``"add"`` (``obs[subgoal_key]``) or ``"replace"`` (``obs[goal_key]``).
        goal_key: Observation key of the body-frame target.
        subgoal_key: Observation key added in ``"add"`` mode.
        center_b: ``(3,)`` m, needle origin in the body frame: the cloud is shifted by
            it first. ``None`` (default): the env's ``cloud_origin_b`` (where its
            LiDAR's rays start, e.g. ``(0, 0, 0.25)`` on Go2Nav), or the body origin for
            an env that declares none.
        cloud_source: ``"info"`` or ``"obs"``; ``cloud_key``/``mask_key`` as for the
            safety filter.
        cloud_key: Key of the points.
        mask_key: Key of the mask (``cloud_source="obs"``).
        switch_margin: m; leave the previous direction only for a tip at least this
            much closer to the target (0 = the paper's memoryless choice).
        selection: ``"segment"`` (closest point of each needle) or ``"tip"`` (paper).
        timing: Report ``plan_time`` (s); off for bit-identical infos. (The device
            path of ``MarinerSubgoalVec`` never reports it: timing needs a sync.)
    """

    mariner: MarinerConfig = field(default_factory=MarinerConfig)
    every: int = 5
    mode: str = "add"
    goal_key: str = "goal"
    subgoal_key: str = "subgoal"
    center_b: tuple[float, float, float] | None = None
    cloud_source: str = "info"
    cloud_key: str = "points_b"
    mask_key: str = "mask"
    switch_margin: float = 0.5
    selection: str = "segment"
    timing: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.one_of("selection", self.selection, ("segment", "tip"))
        checks.nonnegative("switch_margin", self.switch_margin)
        checks.integer("every", self.every, minimum=1)
        checks.one_of("mode", self.mode, MODES)
        if self.center_b is not None:
            checks.finite_vector("center_b", self.center_b, 3, "m")


def subgoal_observation_space(
    space: gym.Space, config: MarinerSubgoalConfig, wrapper: str
) -> gym.spaces.Dict:
    """The observation space of a Mariner wrapper around an env whose space is ``space``.

    ``space`` itself in ``"replace"`` mode; with the ``subgoal_key`` entry (the goal's
    Box) added in ``"add"`` mode. For a vector env, pass its single observation space.

    Raises:
        TypeError: If ``space`` is not a Dict with ``goal_key``, or ``"add"`` mode would
            overwrite an existing key (``wrapper`` names the wrapper in the message).
    """
    if not isinstance(space, gym.spaces.Dict) or config.goal_key not in space.spaces:
        raise TypeError(
            f"{wrapper} requires a Dict observation with {config.goal_key!r}, got {space}"
        )
    if config.mode != "add":
        return space
    if config.subgoal_key in space.spaces:
        raise TypeError(
            f"observation already has a {config.subgoal_key!r} key; choose another subgoal_key"
        )
    return gym.spaces.Dict({**space.spaces, config.subgoal_key: space.spaces[config.goal_key]})


class MarinerSubgoal(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Add (or substitute) Mariner's preview subgoal in a Dict observation.

    Args:
        env: An env with a Dict observation holding ``goal_key`` and an
            ``info["pose"]`` and point cloud (see :mod:`pcbf_gym.wrappers.cloud_source`).
        config: :class:`MarinerSubgoalConfig`, mapping or YAML path.
        backend: Mariner backend (``"numpy"`` or ``"warp"``) and ``device``. With
            ``"warp"`` on the CPU the whole update (scales, selection, commitment) is one
            recorded kernel launch (:class:`~pcbf_gym.planning.mariner_warp.
            WarpSubgoalPlanner`), several times faster than the numpy path; on CUDA the
            batch kernels run with ``B = 1``.
        **overrides: :class:`MarinerSubgoalConfig` fields.

    Raises:
        TypeError: If the observation is not a Dict with ``goal_key``, or ``"add"`` mode
            would overwrite an existing key.
    """

    def __init__(
        self,
        env: gym.Env,
        config: MarinerSubgoalConfig | dict | str | None = None,
        backend: str = "numpy",
        device: str = "cpu",
        **overrides: Any,
    ) -> None:
        cfg = coerce(MarinerSubgoalConfig, config, overrides)
        space = subgoal_observation_space(env.observation_space, cfg, "MarinerSubgoal")
        gym.utils.RecordConstructorArgs.__init__(
            self, config=config, backend=backend, device=device, **overrides
        )
        gym.Wrapper.__init__(self, env)
        self.config = cfg
        self.mariner = Mariner(cfg.mariner, backend=backend, device=device)
        self._fused: Any = None
        center = cfg.center_b if cfg.center_b is not None else cloud_origin_b(env)
        if backend == "warp" and self.mariner.device == "cpu":
            from pcbf_gym.planning.mariner_warp import WarpSubgoalPlanner

            self._fused = WarpSubgoalPlanner(
                self.mariner.config,
                self.mariner.needles,
                center,
                cfg.selection == "segment",
                cfg.switch_margin,
            )
        self.observation_space = space
        self._center = np.asarray(center, dtype=np.float64)
        self._cloud = CloudSource(cfg.cloud_source, cfg.cloud_key, cfg.mask_key)
        self._subgoal_w = np.zeros(2)
        self._heading_w: float | None = None
        self._steps = 0
        self._last: dict[str, Any] = {}
        self._needles: dict[str, np.ndarray] | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict]:
        """Reset the env and plan the first subgoal."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._steps = 0
        pose = pose_from_info(info)
        self._subgoal_w = pose[:2].copy()
        self._heading_w = None
        self._plan(obs, info, pose)
        return self._inject(obs, info, pose, updated=True)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env; re-plan every ``every`` steps."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        pose = pose_from_info(info)
        updated = self._steps % self.config.every == 0
        if updated:
            self._plan(obs, info, pose)
        obs, info = self._inject(obs, info, pose, updated)
        return obs, reward, terminated, truncated, info

    def _plan(self, obs: dict, info: dict, pose: np.ndarray) -> None:
        t0 = time.perf_counter()
        points = np.asarray(self._cloud(self.env, obs, info))
        target = np.asarray(obs[self.config.goal_key], dtype=np.float64)[:2]
        if not math.isfinite(target.sum()):
            raise ValueError(f"obs[{self.config.goal_key!r}] must be finite, got {target}")
        heading_b = None if self._heading_w is None else self._heading_w - pose[2]
        if self._fused is not None:
            index, goal = self._fused.plan(points, target, heading_b)
            scales = self._fused.scales_np  # a view: converted after the timing
        else:
            index, goal, scales = self._plan_numpy(points, target, heading_b)
        if index >= 0:
            self._subgoal_w = to_world(np.asarray(goal[:2], np.float64), pose)
            self._heading_w = float(self.mariner.angles[index] + pose[2])
        self._last = {"index": index, "valid_any": index >= 0, "scales": scales}
        if self.config.timing:
            self._last["plan_time"] = time.perf_counter() - t0
        self._needles: dict[str, np.ndarray] | None = None

    def _plan_numpy(
        self, points: np.ndarray, target: np.ndarray, heading_b: float | None
    ) -> tuple[int, np.ndarray, np.ndarray]:
        """``(index, goal_xy, scales)`` by the numpy Mariner and ``mariner_math``."""
        r = self.mariner(np.asarray(points, dtype=np.float64) - self._center, target)
        goals_b = mariner_math.candidate_goals(
            r.tips_b[:, :2], target, self.config.selection == "segment"
        )
        index = mariner_math.commit_needle(
            goals_b, r.valid, target, r.angles, heading_b, self.config.switch_margin
        )
        return index, goals_b[index], r.scales

    def _needle_info(self) -> dict[str, np.ndarray]:
        """Scales, validity, tips and yaws of the last update (derived once, untimed)."""
        if self._needles is None:
            m = self.mariner
            scales = np.array(self._last["scales"], dtype=np.float64)
            tips = mariner_math.needle_tips(scales, m.needles.dirs, m.config.needle_axes[0])
            self._needles = {"scales": scales, "valid": scales >= m.config.s_min, "tips_b": tips}
        return {**self._needles, "angles": self.mariner.angles}

    def _inject(self, obs: dict, info: dict, pose: np.ndarray, updated: bool) -> tuple[dict, dict]:
        cfg = self.config
        sub_b = to_body(self._subgoal_w, pose)
        obs = dict(obs)
        key = cfg.subgoal_key if cfg.mode == "add" else cfg.goal_key
        obs[key] = sub_b.astype(self.observation_space.spaces[key].dtype)
        # fresh arrays every call: callers may keep (and modify) what they are given
        last = {**self._last, **self._needle_info()}
        last = {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in last.items()}
        info["mariner"] = {**last, "subgoal_b": sub_b, "updated": updated}
        return obs, info

    @property
    def subgoal_w(self) -> np.ndarray:
        """``(2,)`` the current subgoal, m, world frame."""
        return self._subgoal_w.copy()
