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

The pose, where a wrapper needs one (to hold a world-frame target between updates), is
read from ``info["pose"]`` = ``(x, y, yaw)`` in the world frame.

The hold, for the safety filter's inter-sample check: an env may declare ``control_dt``
(s, how long each action is held) and ``command_lag_tau`` (s, the first-order lag from
command to velocity; Go2Nav: ``robot.tau``), and report the velocity at the start of the
next hold as ``info["velocity_b"]`` ``(vx, vy, wz)``, body frame.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from pcbf_gym.sensors.point_cloud import as_points

__all__ = ["CloudSource", "cloud_origin_b", "declared", "pose_from_info", "velocity_from_info"]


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


def declared(env: Any, name: str) -> Any:
    """The value of attribute ``name`` that ``env`` declares, or None if it declares none.

    ``env.unwrapped.<name>`` for a single env; for a vector env the sub-envs' common
    value.

    Raises:
        ValueError: If the sub-envs of a vector env declare different values.
    """
    if isinstance(env, gym.vector.VectorEnv):
        try:
            values = set(env.get_attr(name))
        except AttributeError:
            return None
        if len(values) != 1:
            raise ValueError(f"the sub-envs declare different {name}: {sorted(values)}")
        return values.pop()
    return getattr(env.unwrapped, name, None)


def velocity_from_info(info: dict[str, Any]) -> np.ndarray | None:
    """``(3,)`` or ``(B, 3)`` float64 velocity ``info["velocity_b"]``, or None if absent."""
    if "velocity_b" not in info:
        return None
    return np.asarray(info["velocity_b"], dtype=np.float64)
