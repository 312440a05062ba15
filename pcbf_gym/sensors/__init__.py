"""Sensors: the ray-cast LiDAR."""

from __future__ import annotations

from pcbf_gym.sensors.lidar import Lidar, LidarConfig, LidarScan, ray_directions_s

__all__ = ["Lidar", "LidarConfig", "LidarScan", "ray_directions_s"]
