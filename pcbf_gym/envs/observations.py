"""Observation spaces and builders of the navigation task.

Every observation is a ``Dict`` with ``goal`` ((2,) float32, m, body frame: the goal as
seen from the robot) and, unless disabled, ``last_action`` ((3,) float32, the last
applied command), plus the LiDAR in one of three forms (see
:class:`~pcbf_gym.envs.config.ObservationConfig`).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.sensors.lidar import LidarScan

__all__ = ["ObservationBuilder"]


class ObservationBuilder:
    """Builds observations of one configuration; owns the observation space."""

    def __init__(self, config: Go2NavConfig, n_rays: int, azimuths_s: np.ndarray) -> None:
        self.config = config
        obs = config.observation
        rmax = float(config.lidar.range_max)
        self.range_max = rmax
        big = np.float32(1e3)
        fields: dict[str, spaces.Space] = {
            "goal": spaces.Box(-big, big, shape=(2,), dtype=np.float32),
        }
        if obs.include_last_action:
            fields["last_action"] = spaces.Box(
                np.array(config.action_low, np.float32),
                np.array(config.action_high, np.float32),
                dtype=np.float32,
            )
        if obs.mode == "cloud":
            reach = np.float32(rmax + 1.0)
            fields["points"] = spaces.Box(-reach, reach, shape=(n_rays, 3), dtype=np.float32)
            fields["mask"] = spaces.MultiBinary(n_rays)
        elif obs.mode == "ranges":
            fields["ranges"] = spaces.Box(0.0, rmax, shape=(n_rays,), dtype=np.float32)
        else:
            fields["sectors"] = spaces.Box(0.0, rmax, shape=(obs.n_sectors,), dtype=np.float32)
        edges = np.linspace(-np.pi, np.pi, obs.n_sectors + 1)
        sector = np.searchsorted(edges, azimuths_s, side="right") - 1
        #: ``(R,)`` int64: the sector of each ray (by its azimuth), for ``"sectors"`` mode.
        self.sector = np.clip(sector, 0, obs.n_sectors - 1).astype(np.int64)
        self.space = spaces.Dict(fields)

    def build(
        self, scan: LidarScan, goal_b: np.ndarray, last_action: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Observation dict for a scan, body-frame goal (2,) and last command (3,)."""
        out: dict[str, np.ndarray] = {"goal": goal_b.astype(np.float32)}
        if self.config.observation.include_last_action:
            out["last_action"] = last_action.astype(np.float32)
        mode = self.config.observation.mode
        if mode == "cloud":
            out["points"] = scan.points_b
            out["mask"] = scan.valid.astype(np.int8)
        else:
            ranges = np.where(scan.valid, scan.ranges, np.float32(self.range_max)).astype(
                np.float32
            )
            if mode == "ranges":
                out["ranges"] = ranges
            else:
                sectors = np.full(self.config.observation.n_sectors, self.range_max, np.float32)
                np.minimum.at(sectors, self.sector, ranges)
                out["sectors"] = sectors
        return out
