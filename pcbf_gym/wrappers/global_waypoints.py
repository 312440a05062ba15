"""``GlobalWaypoints``: feed an RRT* path's current waypoint to the agent as its goal.

On ``reset`` the wrapper plans a path with :class:`~pcbf_gym.planning.GlobalPlanner` on
the env's world map (the env exposes ``unwrapped.world``, a
:class:`~pcbf_gym.worlds.World`); the map may leave out obstacles (``exclude``, or
``reset(options={"map_exclude": [...]})``): the paper's "boxes added after mapping",
which only the LiDAR then sees. Each step, the observation's goal is replaced by the
current waypoint in the body frame, and the waypoint advances once the robot is within
``advance_radius`` of it (the last waypoint is the true goal). The observation space is
unchanged.

``info["waypoints"]``: ``index`` (current), ``count``, ``waypoint_w`` (2,) m world, and
``planned`` (False if RRT* failed and the goal itself is used).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from pcbf_gym.config import from_dict
from pcbf_gym.planning import GlobalPath, GlobalPlanner, GlobalPlannerConfig
from pcbf_gym.utils.frames import to_body
from pcbf_gym.wrappers.cloud_source import pose_from_info

__all__ = ["GlobalWaypoints", "to_body"]


class GlobalWaypoints(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace the observation's goal by the current global-path waypoint.

    Args:
        env: An env with a dict observation holding ``goal_key`` (body frame, m), an
            ``info["pose"]`` and an ``unwrapped.world``.
        planner: A :class:`GlobalPlanner`, its config, or a mapping of config fields.
        exclude: Obstacle indices left out of the map (overridable per reset).
        advance_radius: Distance (m) at which the next waypoint becomes current.
        goal_key: Observation key of the body-frame goal.

    Raises:
        TypeError: If the observation space is not a Dict holding ``goal_key``.
    """

    def __init__(
        self,
        env: gym.Env,
        planner: GlobalPlanner | GlobalPlannerConfig | dict | None = None,
        exclude: Sequence[int] = (),
        advance_radius: float = 1.0,
        goal_key: str = "goal",
    ) -> None:
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict) or goal_key not in space.spaces:
            raise TypeError(
                f"GlobalWaypoints requires a Dict observation with {goal_key!r}, got {space}"
            )
        if not (math.isfinite(advance_radius) and advance_radius > 0):
            raise ValueError(f"advance_radius must be a distance > 0 m, got {advance_radius!r}")
        gym.utils.RecordConstructorArgs.__init__(
            self, planner=planner, exclude=exclude, advance_radius=advance_radius, goal_key=goal_key
        )
        gym.Wrapper.__init__(self, env)
        if isinstance(planner, dict):
            planner = from_dict(GlobalPlannerConfig, planner)
        self.planner = planner if isinstance(planner, GlobalPlanner) else GlobalPlanner(planner)
        self.exclude = tuple(int(i) for i in exclude)
        self.advance_radius = float(advance_radius)
        self.goal_key = goal_key
        self.path: GlobalPath | None = None
        self._waypoints = np.zeros((0, 2))
        self._index = 0
        self._planned = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict]:
        """Reset the env, plan on its (partial) map, and show the first waypoint."""
        options = dict(options or {})
        exclude = tuple(options.pop("map_exclude", self.exclude))
        obs, info = self.env.reset(seed=seed, options=options or None)
        world = getattr(self.env.unwrapped, "world", None)
        if world is None:
            raise AttributeError("GlobalWaypoints needs env.unwrapped.world (a pcbf_gym World)")
        pose = pose_from_info(info)
        self.path = self.planner.plan(world, pose[:2], world.goal, exclude=exclude)
        self._planned = self.path.solved and self.path.exact
        goal = np.asarray(world.goal, dtype=np.float64)
        self._waypoints = (
            np.asarray(self.path.waypoints_w) if self._planned else np.stack([pose[:2], goal])
        )
        self._index = min(1, len(self._waypoints) - 1)
        return self._update(obs, info, pose)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env and advance along the path."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self._update(obs, info, pose_from_info(info))
        return obs, reward, terminated, truncated, info

    def _update(self, obs: dict, info: dict, pose: np.ndarray) -> tuple[dict, dict]:
        last = len(self._waypoints) - 1
        while (
            self._index < last
            and math.dist(pose[:2], self._waypoints[self._index]) < self.advance_radius
        ):
            self._index += 1
        wp = self._waypoints[self._index]
        obs = dict(obs)
        obs[self.goal_key] = to_body(wp, pose).astype(obs[self.goal_key].dtype)
        info["waypoints"] = {
            "index": self._index,
            "count": last + 1,
            "waypoint_w": wp.copy(),
            "planned": self._planned,
        }
        return obs, info

    @property
    def waypoints_w(self) -> np.ndarray:
        """``(K, 2)`` the current episode's waypoints, m, world frame."""
        return self._waypoints.copy()
