"""Where a wrapper finds the body-frame point cloud of the latest observation.

The protocol (documented for any env, not only pcbf_gym's):

- ``"info"`` (default): ``info[key]`` after ``reset``/``step`` is the cloud of valid hits,
  ``(K, 3)`` m body frame, as an array or any array-like (pcbf_gym's envs put a
  :class:`~pcbf_gym.sensors.point_cloud.PointCloud` under ``"points_b"``).
- ``"obs"``: ``obs[key]`` is a fixed-size ``(N, 3)`` array and ``obs[mask_key]`` its
  ``(N,)`` validity (pcbf_gym's ``observation.mode="cloud"``).
- a callable ``f(env, obs, info) -> (K, 3)``: anything else (a ROS bridge, a simulator
  API).

Where the rays start: an env may declare ``cloud_origin_b``, ``(3,)`` m in the body
frame (Go2Nav: its LiDAR mount, 0.25 m above the base). The Vessel and Mariner wrappers
centre on it by default, so moving the sensor moves them along.

The largest cloud: an env may declare ``max_cloud_points``, the most points one
observation's cloud can hold (Go2Nav: its LiDAR's ray count). The safety filters check
the Vessel's softmin bound against it when they are built, not at the first large scan.

The pose, where a wrapper needs one (to hold a world-frame target between updates), is
read from ``info["pose"]`` = ``(x, y, yaw)`` in the world frame.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from pcbf_gym.sensors.point_cloud import as_points
from pcbf_gym.utils.checks import integer

__all__ = ["CloudSource", "cloud_origin_b", "max_cloud_points", "pose_from_info"]


class CloudSource:
    """Reads the ``(K, 3)`` body-frame cloud from an env's ``obs``/``info``.

    Args:
        source: ``"info"``, ``"obs"`` or a callable ``f(env, obs, info)``.
        key: The info/obs key of the points.
        mask_key: The obs key of the validity mask (``source="obs"``).

    Raises:
        ValueError: On an unknown source.
    """

    def __init__(
        self,
        source: str | Callable[..., Any] = "info",
        key: str = "points_b",
        mask_key: str = "mask",
    ) -> None:
        if not (callable(source) or source in ("info", "obs")):
            raise ValueError(f"cloud source must be 'info', 'obs' or a callable, got {source!r}")
        self.source, self.key, self.mask_key = source, key, mask_key

    def __call__(self, env: Any, obs: Any, info: dict[str, Any]) -> np.ndarray:
        """The cloud of this transition, ``(K, 3)``.

        Raises:
            KeyError: If the configured key is missing (the message names it).
        """
        if callable(self.source):
            return np.asarray(self.source(env, obs, info))
        if self.source == "info":
            if self.key not in info:
                raise KeyError(
                    f"info has no {self.key!r} point cloud; the env must put its body-frame "
                    f"(K, 3) cloud there, or use cloud_source='obs' or a callable"
                )
            return as_points(info[self.key])
        if not isinstance(obs, dict) or self.key not in obs or self.mask_key not in obs:
            raise KeyError(f"observation has no {self.key!r} and {self.mask_key!r} entries")
        return np.asarray(obs[self.key])[np.asarray(obs[self.mask_key]).astype(bool)]


def pose_from_info(info: dict[str, Any]) -> np.ndarray:
    """``(3,)`` world pose ``(x, y, yaw)`` from ``info["pose"]``.

    Raises:
        KeyError: If the env reports no pose.
    """
    if "pose" not in info:
        raise KeyError("info has no 'pose' (x, y, yaw); this wrapper needs the robot's world pose")
    return np.asarray(info["pose"], dtype=np.float64)


def cloud_origin_b(env: Any) -> tuple[float, float, float]:
    """The body-frame origin of ``env``'s point clouds, m.

    ``env.unwrapped.cloud_origin_b`` for a single env, the (common) value of the
    sub-envs' attribute for a vector env, and ``(0, 0, 0)`` (the body origin) for an env
    that declares none.

    Raises:
        ValueError: If the sub-envs of a vector env declare different origins.
    """
    if isinstance(env, gym.vector.VectorEnv):
        try:
            origins = {tuple(map(float, o)) for o in env.get_attr("cloud_origin_b")}
        except AttributeError:
            return (0.0, 0.0, 0.0)
        if len(origins) != 1:
            raise ValueError(f"the sub-envs declare different cloud origins: {sorted(origins)}")
        return origins.pop()  # type: ignore[return-value]
    origin = getattr(env.unwrapped, "cloud_origin_b", None)
    if origin is None:
        return (0.0, 0.0, 0.0)
    return tuple(float(v) for v in origin)  # type: ignore[return-value]


def max_cloud_points(env: Any) -> int | None:
    """The most points one of ``env``'s clouds can hold, or None if it declares no bound.

    ``env.unwrapped.max_cloud_points`` for a single env, the largest of the sub-envs'
    values for a vector env.

    Raises:
        ValueError: If a declared value is not an integer >= 0.
    """
    if isinstance(env, gym.vector.VectorEnv):
        try:
            values = list(env.get_attr("max_cloud_points"))
        except AttributeError:
            return None
    else:
        values = [getattr(env.unwrapped, "max_cloud_points", None)]
    if any(v is None for v in values):
        return None
    return max(integer("max_cloud_points", v, minimum=0) for v in values)
