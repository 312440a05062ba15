"""A MuJoCo-free Gymnasium env that reports a given point cloud, for wrapper tests."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class CloudEnv(gym.Env):
    """Velocity-commanded stub: every ``info["points_b"]`` is the cloud it was given.

    Args:
        cloud: ``(K, 3)`` body-frame points, m, reported after every reset and step.
        max_cloud_points: Declared largest cloud (``None``: declare no bound).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, cloud: Any = ((1.0, 0.0, 0.0),), max_cloud_points: int | None = None):
        self.cloud = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
        if max_cloud_points is not None:
            self.max_cloud_points = max_cloud_points
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(
            np.array([-1.0, -1.0, -2.0], np.float32), np.array([1.0, 1.0, 2.0], np.float32)
        )

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {"points_b": self.cloud}

    def step(self, action: Any):
        return np.zeros(1, np.float32), 0.0, False, False, {"points_b": self.cloud}
