"""An exported policy on the robot: a goal and a LiDAR cloud to the filter's input command.

:class:`PolicyStage` is the optional stage before the safety filter. Each call

1. resamples the sensor-frame cloud onto the LiDAR pattern the policy was trained
   with (the env's :func:`~pcbf_gym.sensors.lidar.ray_directions_s`): every point goes
   to the ray nearest its direction (within ``max_ray_angle_deg``), each ray keeps its
   nearest point; ranges outside ``[range_min, range_max]`` and body-frame points below
   ``z_min_b`` are dropped as the env's LiDAR drops them;
2. builds the env's observation from that scan with the env's own builder
   (:class:`~pcbf_gym.envs.observations.ObservationBuilder`, from the env config stored
   in the model), the body-frame goal and the last applied command;
3. flattens it in the model's layout, runs the ONNX model (onnxruntime, CPU, one
   thread) and maps the action to the physical box
   (:meth:`~pcbf_gym.deploy.policy_meta.PolicyMetadata.scale_action`).

Frames: the cloud is in its sensor frame S; ``sensor_to_body`` (the core's
:class:`~pcbf_gym.deploy.config.TransformConfig`) moves it to the body frame B (x
forward, y left, z up), where it is seen from the trained LiDAR's mount (the env's
``robot.lidar_pos_b``, axes along B's as on the simulated Go2): the scan the policy
gets is the cloud as that LiDAR would have sampled it.
The goal is 2-D, in B (``frame="body"``, m) or in the world (``frame="world"``, with
the robot's planar pose ``(x, y, yaw)``). Commands are ``(vx, vy, yaw_rate)``, m/s, m/s,
rad/s, body frame.

The env feeds back the command it applied (``last_action``): behind the filter that
is the *safe* command, so pass the filter's output as ``last_action``; without it the
stage feeds back its own previous command.

This module needs onnxruntime (the ``deploy`` extra), not PyTorch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pcbf_gym.config import from_dict
from pcbf_gym.deploy.config import TransformConfig
from pcbf_gym.deploy.policy_meta import INPUT_NAME, PolicyMetadata
from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.envs.observations import ObservationBuilder
from pcbf_gym.robots.go2_constants import LIDAR_MOUNT_POS_B
from pcbf_gym.sensors.lidar import MISS, LidarConfig, LidarScan, ray_directions_s
from pcbf_gym.utils.checks import finite_vector, one_of, require
from pcbf_gym.utils.frames import to_body
from pcbf_gym.utils.optional import missing_extra

try:
    import onnxruntime as ort
except ImportError as err:
    raise missing_extra(err, extra="deploy", user="pcbf_gym.deploy.policy_stage") from err

__all__ = ["GOAL_FRAMES", "PolicyStage", "cloud_to_scan"]

GOAL_FRAMES = ("body", "world")
"""Frames a goal may be given in."""


def cloud_to_scan(
    points_b: Any,
    dirs_b: np.ndarray,
    origin_b: Sequence[float],
    range_min: float,
    range_max: float,
    z_min_b: float | None,
    max_ray_angle_deg: float,
) -> LidarScan:
    """A body-frame cloud resampled onto a LiDAR pattern, as that LiDAR's scan of it.

    Args:
        points_b: ``(N, 3)`` points, m, body frame; rows with a non-finite entry
            (organised clouds' "no return") are dropped. ``(0, 3)`` for none.
        dirs_b: ``(R, 3)`` unit ray directions of the pattern, body frame.
        origin_b: The pattern's origin (the trained LiDAR mount) in the body frame, m.
        range_min: Points nearer the origin are in the blind zone (their ray is
            invalid), m.
        range_max: Farther points are dropped, m.
        z_min_b: Points with body-frame z below this are ground (dropped); None: kept.
        max_ray_angle_deg: A point farther than this from every ray is dropped, deg.

    Returns:
        A :class:`~pcbf_gym.sensors.lidar.LidarScan` with one entry per ray: the ray's
        nearest point (``geom_id`` -1 throughout).

    Raises:
        ValueError: If ``points_b`` is not ``(N, 3)`` or the pattern is malformed.
    """
    cloud_b = np.asarray(points_b, dtype=np.float64)
    require(
        cloud_b.ndim == 2 and cloud_b.shape[1] == 3, "cloud.shape", cloud_b.shape, "(N, 3) points"
    )
    dirs = np.asarray(dirs_b, dtype=np.float64)
    require(dirs.ndim == 2 and dirs.shape[1] == 3, "dirs_b.shape", dirs.shape, "(R, 3)")
    origin = np.array(finite_vector("origin_b", origin_b, 3, "m"))
    n_rays = dirs.shape[0]
    cloud_b = cloud_b[np.isfinite(cloud_b).all(axis=1)]
    cloud = cloud_b - origin
    dist = np.linalg.norm(cloud, axis=1)
    cloud, dist = cloud[dist > 0.0], dist[dist > 0.0]
    cos = (cloud / dist[:, None]) @ dirs.T if cloud.size else np.zeros((0, n_rays))
    ray = np.argmax(cos, axis=1) if cloud.size else np.zeros(0, np.int64)
    near = cos[np.arange(ray.size), ray] >= math.cos(math.radians(max_ray_angle_deg))
    points_b = cloud + origin
    ground = points_b[:, 2] < z_min_b if z_min_b is not None else np.zeros(dist.size, dtype=bool)
    keep = near & (dist <= range_max) & ~ground
    ray, dist, points_b = ray[keep], dist[keep], points_b[keep]
    # the nearest point of each ray: sort by (ray, range), take each ray's first
    order = np.lexsort((dist, ray))
    first = np.unique(ray[order], return_index=True)[1]
    pick = order[first]
    ranges = np.full(n_rays, MISS, np.float32)
    pts = np.zeros((n_rays, 3), np.float32)
    valid = np.zeros(n_rays, bool)
    invalid = np.zeros(n_rays, bool)
    hit, r = ray[pick], dist[pick]
    blind = r < range_min
    invalid[hit[blind]] = True
    seen = hit[~blind]
    valid[seen] = True
    ranges[seen] = r[~blind]
    pts[seen] = points_b[pick[~blind]]
    return LidarScan(
        ranges=ranges,
        points_b=pts,
        valid=valid,
        geom_id=np.full(n_rays, -1, np.int32),
        invalid=invalid,
    )


def _ray_step_deg(lidar: LidarConfig) -> float:
    """The pattern's largest angular step between neighbouring rays, deg."""
    lo, hi = lidar.horizontal_fov
    full = math.isclose(hi - lo, 360.0)
    step = (hi - lo) / max(1, lidar.n_rays - (0 if full else 1))
    if lidar.mode == "multi" and lidar.channels > 1:
        vlo, vhi = lidar.vertical_fov
        step = max(step, (vhi - vlo) / (lidar.channels - 1))
    return float(min(step, 180.0))


class PolicyStage:
    """An exported policy that turns a goal and a cloud into ``(vx, vy, yaw_rate)``.

    Args:
        model: The ``.onnx`` file of :func:`pcbf_gym.deploy.onnx_export.export_onnx`
            (or its bytes).
        sensor_to_body: The cloud's sensor-to-body transform (``p_B = R p_S + t``; the
            core's ``CoreConfig.sensor_to_body``); None: the cloud is in the trained
            env's sensor frame (axes along the body's, origin at the env's LiDAR mount:
            ``robot.lidar_pos_b`` for the kinematic body, the default mount for the
            legged one).
        max_ray_angle_deg: Points farther than this from every ray of the trained
            pattern are dropped, deg; None: the pattern's azimuth step (360 deg /
            ``n_rays`` for a full ring).

    Raises:
        FileNotFoundError: If ``model`` is a path that does not exist.
        ValueError: If the model lacks the metadata, its input disagrees with it, or
            its env is not a Go2 navigation env.
    """

    def __init__(
        self,
        model: str | Path | bytes,
        *,
        sensor_to_body: TransformConfig | None = None,
        max_ray_angle_deg: float | None = None,
    ) -> None:
        if isinstance(model, (str, Path)):
            if not Path(model).is_file():
                raise FileNotFoundError(f"no ONNX model {model}")
            model = str(model)
        else:
            require(isinstance(model, bytes), "model", type(model).__name__, "a path or bytes")
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(
            model, sess_options=options, providers=["CPUExecutionProvider"]
        )
        self.meta = PolicyMetadata.from_props(self.session.get_modelmeta().custom_metadata_map)
        inputs = self.session.get_inputs()
        require(
            len(inputs) == 1
            and inputs[0].name == INPUT_NAME
            and inputs[0].shape[-1] == self.meta.observation_size,
            "model input",
            [(i.name, i.shape) for i in inputs],
            f"one input {INPUT_NAME!r} of shape (batch, {self.meta.observation_size})",
        )
        try:
            self.env_config = from_dict(Go2NavConfig, self.meta.env_kwargs)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"the model's env {self.meta.env_id!r} is not a Go2 navigation env: {err}"
            ) from err
        lidar = self.env_config.lidar
        self.dirs_s = ray_directions_s(lidar)
        azimuths = np.arctan2(self.dirs_s[:, 1], self.dirs_s[:, 0])
        self.builder = ObservationBuilder(self.env_config, lidar.num_rays, azimuths)
        have = {k: s.shape for k, s in self.builder.space.spaces.items()}
        require(
            have == dict(self.meta.layout),
            "model layout",
            dict(self.meta.layout),
            f"the env's observation {have}",
        )
        # the trained LiDAR's origin in the body frame, m, where the scan is resampled
        # from (the legged Go2's LiDAR sits at the default mount; the kinematic one's is set)
        mount = (
            self.env_config.robot.lidar_pos_b
            if self.env_config.body == "kinematic"
            else LIDAR_MOUNT_POS_B
        )
        self.origin_b = np.array(mount, np.float64)
        if sensor_to_body is None:
            sensor_to_body = TransformConfig(translation=tuple(self.origin_b))
        require(
            isinstance(sensor_to_body, TransformConfig),
            "sensor_to_body",
            type(sensor_to_body).__name__,
            "a TransformConfig or None",
        )
        self.rotation = sensor_to_body.rotation()
        self.translation = np.array(sensor_to_body.translation, np.float64)
        if max_ray_angle_deg is None:
            max_ray_angle_deg = _ray_step_deg(lidar)
        require(
            math.isfinite(max_ray_angle_deg) and 0.0 < max_ray_angle_deg <= 180.0,
            "max_ray_angle_deg",
            max_ray_angle_deg,
            "an angle in (0, 180] deg",
        )
        self.max_ray_angle_deg = float(max_ray_angle_deg)
        self._last = np.zeros(self.meta.action_size)

    def reset(self) -> None:
        """Forget the previous command (the next fed-back ``last_action`` is zero)."""
        self._last = np.zeros(self.meta.action_size)

    def body_goal(
        self, goal: Any, frame: str = "body", pose: Sequence[float] | None = None
    ) -> np.ndarray:
        """``(2,)`` float64 goal in the body frame.

        Args:
            goal: ``(2,)`` goal, m, in ``frame``.
            frame: ``"body"`` or ``"world"``.
            pose: The robot's planar pose ``(x, y, yaw)`` (m, m, rad) in the world;
                needed for ``frame="world"``, refused for ``"body"``.

        Raises:
            ValueError: On a goal or pose that is not finite, a missing or needless
                pose, or an unknown frame.
        """
        one_of("frame", frame, GOAL_FRAMES)
        g = np.array(finite_vector("goal", goal, 2, "m"))
        if frame == "body":
            require(pose is None, "pose", pose, "None for a body-frame goal")
            return g
        require(pose is not None, "pose", pose, "the robot's (x, y, yaw) for a world goal")
        p = np.array(finite_vector("pose", pose, 3, "m, m, rad"))
        return to_body(g, p)

    def observation(
        self, cloud_s: Any, goal_b: Any, last_action: Any | None = None
    ) -> dict[str, np.ndarray]:
        """The env's observation dict for a cloud, body-frame goal and last command.

        Args:
            cloud_s: ``(N, 3)`` sensor-frame points, m (see :func:`cloud_to_scan`).
            goal_b: ``(2,)`` body-frame goal, m.
            last_action: ``(3,)`` last applied command; None: the stage's own last one.
        """
        g = np.array(finite_vector("goal_b", goal_b, 2, "m"))
        last = (
            self._last
            if last_action is None
            else np.array(finite_vector("last_action", last_action, self.meta.action_size))
        )
        lidar = self.env_config.lidar
        cloud = np.asarray(cloud_s, dtype=np.float64)
        require(
            cloud.ndim == 2 and cloud.shape[1] == 3, "cloud.shape", cloud.shape, "(N, 3) points"
        )
        scan = cloud_to_scan(
            cloud @ self.rotation.T + self.translation,
            self.dirs_s,
            self.origin_b,
            lidar.range_min,
            lidar.range_max,
            lidar.z_min_b,
            self.max_ray_angle_deg,
        )
        return self.builder.build(scan, g, last)

    def act(self, flat_obs: Any) -> np.ndarray:
        """``(A,)`` float32 raw model output for one ``(D,)`` flat observation.

        Raises:
            ValueError: If ``flat_obs`` is not ``(D,)`` finite, or the model's output is
                not finite.
        """
        x = np.asarray(flat_obs, dtype=np.float32)
        d = self.meta.observation_size
        require(x.shape == (d,), "flat_obs.shape", x.shape, f"({d},) (the model's layout)")
        require(bool(np.isfinite(x).all()), "flat_obs", "non-finite", "finite values")
        out = self.session.run(None, {INPUT_NAME: x[None]})[0][0]
        require(bool(np.isfinite(out).all()), "model output", out.tolist(), "finite actions")
        return out

    def command(
        self,
        cloud_s: Any,
        goal: Any,
        *,
        frame: str = "body",
        pose: Sequence[float] | None = None,
        last_action: Any | None = None,
    ) -> tuple[float, float, float]:
        """The policy's command ``(vx, vy, yaw_rate)`` (m/s, m/s, rad/s, body frame).

        Args:
            cloud_s: ``(N, 3)`` sensor-frame points, m; None or ``(0, 3)``: no return.
            goal: ``(2,)`` goal, m, in ``frame``.
            frame: ``"body"`` or ``"world"`` (see :meth:`body_goal`).
            pose: The robot's ``(x, y, yaw)`` for a world-frame goal.
            last_action: The command applied last (the filter's output); None: this
                stage's previous command.

        Returns:
            The command in the trained env's action box.

        Raises:
            ValueError: On malformed or non-finite inputs.
        """
        goal_b = self.body_goal(goal, frame, pose)
        cloud = np.zeros((0, 3)) if cloud_s is None else cloud_s
        obs = self.observation(cloud, goal_b, last_action)
        u = self.meta.scale_action(self.act(self.meta.flatten(obs)))
        self._last = u
        return float(u[0]), float(u[1]), float(u[2])
