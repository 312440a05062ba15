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

The range noise: an env may declare ``range_noise_std``, m, the standard deviation of
its LiDAR's range errors (Go2Nav: ``lidar.range_noise_std``; :func:`range_noise_std`).
The safety filter's ``range_margin="auto"`` shortens every ray by a multiple of it.

The pose, where a wrapper needs one (to hold a world-frame target between updates), is
read from ``info["pose"]`` = ``(x, y, yaw)`` in the world frame.

The scan's health, for the safety filter's scan watchdog (:func:`scan_health`; each item
optional, a missing one is simply not checked):

- when the scan was taken, s: ``info[key].stamp`` of a
  :class:`~pcbf_gym.sensors.point_cloud.PointCloud`, else ``info["scan_time"]``;
- invalid rays / all rays: ``info[key].invalid_fraction``, else
  ``info["scan_invalid_fraction"]``;
- the env's time now, s: ``info["sim_time"]``, on the same clock as the stamp;
- the control period, s (:func:`control_period`): ``env.unwrapped.dt`` (Gymnasium's
  convention), else ``env.unwrapped.config.control_dt``.

Go2Nav reports all four.

The hold, for the safety filter's inter-sample check: the control period (above), the
env's ``command_lag_tau`` (s, the first-order lag from command to velocity; Go2Nav:
``robot.tau``) and the velocity at the start of the next hold, ``info["velocity_b"]``
``(vx, vy, wz)``, body frame.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from pcbf_gym.sensors.point_cloud import PointCloud, as_points
from pcbf_gym.utils.arrays import is_tensor
from pcbf_gym.utils.checks import integer, nonnegative

__all__ = [
    "CloudSource",
    "cloud_origin_b",
    "control_period",
    "declared",
    "max_cloud_points",
    "pose_from_info",
    "range_noise_std",
    "scan_health",
    "velocity_from_info",
]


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


def control_period(env: Any) -> float | None:
    """The control period of ``env``, s, or ``None`` if it declares none.

    ``env.unwrapped.dt``, else ``env.unwrapped.config.control_dt``; for a vector env the
    (common) value of the sub-envs' ``dt``.

    Raises:
        ValueError: If the declared period is not a finite number > 0, or the sub-envs
            of a vector env declare different ones.
    """
    dt = declared(env, "dt")
    if dt is None and not isinstance(env, gym.vector.VectorEnv):
        dt = getattr(getattr(env.unwrapped, "config", None), "control_dt", None)
    if dt is None:
        return None
    if not (isinstance(dt, (int, float, np.floating)) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"the env's control period must be a finite number > 0 s, got {dt!r}")
    return float(dt)


def scan_health(
    info: dict[str, Any], key: str = "points_b"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scan's stamp, invalid fraction and the env's time now, from ``info``.

    Works on the info of one env and on a Gymnasium vector env's batched info (where
    ``info[key]`` is an object array of clouds and ``info["_name"]`` marks the envs
    that reported ``name``).

    Args:
        info: ``info`` of ``reset``/``step``.
        key: Key of the cloud in ``info``.

    Returns:
        ``(stamp, invalid_fraction, now)``: float64 arrays, shape ``()`` for one env or
        ``(B,)`` for a batched info; s, [0, 1], s; NaN where the env reports nothing.
    """
    cloud = info.get(key)
    return (
        _cloud_field(cloud, "stamp", info, "scan_time"),
        _cloud_field(cloud, "invalid_fraction", info, "scan_invalid_fraction"),
        _info_field(info, "sim_time"),
    )


def _cloud_field(cloud: Any, attr: str, info: dict[str, Any], fallback: str) -> np.ndarray:
    """``cloud.<attr>`` per cloud, where unknown ``info[fallback]``, NaN where neither."""
    clouds = cloud if isinstance(cloud, np.ndarray) and cloud.dtype == object else None
    if clouds is None:
        value = getattr(cloud, attr) if isinstance(cloud, PointCloud) else None
        return _info_field(info, fallback) if value is None else np.asarray(value, np.float64)
    values = [getattr(c, attr) if isinstance(c, PointCloud) else None for c in clouds]
    known = np.array([v is not None for v in values])
    out = np.array([np.nan if v is None else v for v in values], np.float64)
    return out if known.all() else np.where(known, out, _info_field(info, fallback))


def _info_field(info: dict[str, Any], name: str) -> np.ndarray:
    """``info[name]`` as float64, NaN where missing (or masked out by ``info["_name"]``)."""
    if name not in info:
        return np.asarray(np.nan)
    value = np.asarray(info[name], np.float64)
    mask = info.get("_" + name)
    return value if mask is None else np.where(np.asarray(mask, bool), value, np.nan)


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


def range_noise_std(env: Any) -> float:
    """The std of ``env``'s LiDAR range errors, m: its declared ``range_noise_std``.

    ``env.unwrapped.range_noise_std`` for a single env, the sub-envs' common value for a
    vector env; 0 for an env that declares none (its ranges are taken as exact).

    Raises:
        ValueError: If the declared value is not a finite number >= 0, or the sub-envs of
            a vector env declare different ones.
    """
    std = declared(env, "range_noise_std")
    return 0.0 if std is None else nonnegative("range_noise_std", std)


def velocity_from_info(info: dict[str, Any]) -> Any:
    """``(3,)`` or ``(B, 3)`` velocity ``info["velocity_b"]``, or None if absent.

    float64 numpy, or the tensor itself (on its device) when the env reports a tensor.
    """
    if "velocity_b" not in info:
        return None
    v = info["velocity_b"]
    return v if is_tensor(v) else np.asarray(v, dtype=np.float64)
