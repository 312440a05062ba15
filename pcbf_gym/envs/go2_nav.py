"""``Go2NavEnv``: a Unitree Go2 navigating among obstacles, observing LiDAR point clouds.

The robot is a kinematic Go2 (``pcbf_gym.robots``; with ``body="legged"`` the 12-joint
Go2 on a locomotion policy, :class:`~pcbf_gym.robots.legged.LeggedBody`) in a scene whose obstacles
come from ``pcbf_gym.worlds``; the LiDAR (``pcbf_gym.sensors``) casts rays with
``mj_multiRay``. The task logic here only ties them together.

## Action
``Box(action_low, action_high, (3,), float32)``: body-frame command
``(vx [m/s], vy [m/s], wz [rad/s])``, held for ``control_dt`` (0.1 s). Out-of-range
commands are clipped (default; ``info["action_clipped"]``) or rejected
(``action_mode="raise"``); NaN/inf or a wrong shape raise ``ValueError``.

## Observation
``Dict`` (see :mod:`pcbf_gym.envs.observations`): ``goal`` (2,) m body frame,
``last_action`` (3,), and the LiDAR as ``points`` (R, 3) m body frame + ``mask`` (R,),
or ``ranges`` (R,) m, or ``sectors`` (K,) m.

## Reward
``progress * (d_prev - d) + success * [reached] - collision * [contact] - time``
(weights in :class:`~pcbf_gym.envs.config.RewardConfig`; terms in ``info["reward_*"]``).

## Episode end
Terminated on success (within ``success_radius`` of the goal), on a fall of the
legged body (``info["fall"]``) or, if ``terminate_on_collision``, on contact.
Truncation is left to ``TimeLimit`` (``max_episode_steps`` at registration).

## Info
``cost`` (1.0 on contact, Safety-Gymnasium's convention), ``collision``, ``success``,
``fall`` (the legged body fell; always False for the kinematic one),
``distance_to_goal`` (m), ``min_obstacle_distance`` (m, exact distance from the robot's
collision box to the nearest obstacle, capped at ``DISTANCE_CAP``), ``pose`` (3,) world
``(x, y, yaw)``, ``velocity_b`` (3,) the robot's velocity ``(vx, vy, wz)`` at the end of
the step (m/s, m/s, rad/s, body frame; with a lag, the lagged state), ``points_b``:
the valid LiDAR hits as a
:class:`~pcbf_gym.sensors.point_cloud.PointCloud` (array-like, ``np.asarray`` gives
``(K, 3)`` float32, m, body frame: what a safety filter consumes; its ``stamp`` and
``invalid_fraction`` are those below), ``action_applied`` (3,), ``action_clipped``,
``world`` (its name), the reward terms, and the scan's health: ``sim_time`` (s, the
env's simulated time, 0 at reset, ``control_dt`` per step), ``scan_time`` (s, when the
scan in ``points_b`` was taken: this env scans at the end of every step, so it equals
``sim_time``) and ``scan_invalid_fraction`` (invalid rays / all rays, in [0, 1]: rays
that told nothing, see :class:`~pcbf_gym.sensors.lidar.LidarScan`; 1.0 for a blind
LiDAR, e.g. ``lidar={"dropout_prob": 1.0}``).

## Moving obstacles
With ``motion`` set (:class:`~pcbf_gym.worlds.motion.MotionConfig`; the
``pcbf_gym/Go2NavDynamic*`` ids), each episode's world draws its motion from its own
seed (:func:`~pcbf_gym.worlds.motion.plan_motion`: the pedestrians join the world's
obstacles), and every step first moves the obstacles by ``control_dt`` (their MuJoCo
mocap bodies, moved by the kernels of :mod:`pcbf_gym.worlds.motion_kernels` on the
CPU, as the batched env runs them), then the robot, so contacts,
``min_obstacle_distance``, the scan and rendering see them where they are; the
pedestrians avoid the robot's position at the start of the step. Info then adds
``obstacle_pose`` ``(K, 3)`` (x m, y m, yaw rad) and ``obstacle_velocity`` ``(K, 2)``
(m/s), world frame, in the world's obstacle order: ground truth for analysis and plots.
A safety filter must not read them (the filter wrappers read only the cloud,
``points_b``); the obstacles' speed is a bound a filter may be told, not a measurement
it gets.

## Version history
- v0: initial release (kinematic Go2, paper worlds, ring LiDAR).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from pcbf_gym.config import coerce
from pcbf_gym.envs.config import Go2NavConfig, WorldSourceConfig
from pcbf_gym.envs.observations import ObservationBuilder
from pcbf_gym.envs.rewards import reward_terms
from pcbf_gym.envs.scene import ObstaclePool
from pcbf_gym.robots.base import RobotBody
from pcbf_gym.robots.kinematic import KinematicBody
from pcbf_gym.robots.legged import LeggedBody
from pcbf_gym.sensors.lidar import Lidar, LidarScan
from pcbf_gym.sensors.point_cloud import PointCloud
from pcbf_gym.utils.frames import to_body
from pcbf_gym.worlds import World, empty_world, load_worlds_yaml, paper_world, wall_world
from pcbf_gym.worlds.motion import plan_motion
from pcbf_gym.worlds.motion_kernels import KernelMotion

__all__ = ["DISTANCE_CAP", "Go2NavEnv", "choose_world"]

#: ``min_obstacle_distance`` saturates here (m); nothing farther matters for safety.
DISTANCE_CAP = 10.0


class Go2NavEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """Go2 LiDAR navigation (see the module docstring for spaces, reward and info).

    Args:
        config: A :class:`Go2NavConfig`, or None for the defaults.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (needs a display).
        **overrides: Any :class:`Go2NavConfig` field; nested configs take mappings that
            override only the keys they name, e.g. ``lidar={"n_rays": 512}``. Unknown
            keys raise :class:`~pcbf_gym.config.ConfigError`.

    Example:
        >>> import gymnasium as gym, pcbf_gym  # doctest: +SKIP
        >>> env = gym.make("pcbf_gym/Go2Nav-v0", observation={"mode": "sectors"})  # doctest: +SKIP
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        config: Go2NavConfig | dict | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        self.config = cfg = coerce(Go2NavConfig, config, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.control_dt)}
        self.robot: RobotBody = (
            KinematicBody(cfg.robot) if cfg.body == "kinematic" else LeggedBody(cfg.legged)
        )
        self.lidar = Lidar(cfg.lidar)
        self._renderer: Any = None
        self._viewer: Any = None
        self._pool = ObstaclePool(
            self.robot.xml(),
            offscreen_size=(cfg.render.width, cfg.render.height),
            extra_xml=self.robot.scene_extra_xml(),
            timestep=self.robot.timestep,
        )
        self._bind()
        azimuths = np.arctan2(self.lidar.dirs_s[:, 1], self.lidar.dirs_s[:, 0])
        self._obs = ObservationBuilder(cfg, self.lidar.num_rays, azimuths)
        self.observation_space = self._obs.space
        self.action_space = spaces.Box(
            np.array(cfg.action_low, np.float32),
            np.array(cfg.action_high, np.float32),
            dtype=np.float32,
        )
        self._low = np.array(cfg.action_low)
        self._high = np.array(cfg.action_high)
        self._yaml_worlds = load_worlds_yaml(cfg.world.path) if cfg.world.source == "yaml" else None
        self.world: World | None = None
        self.motion: KernelMotion | None = None
        self._scan: LidarScan | None = None
        self._last_action = np.zeros(3)
        self._distance = math.inf
        self._pose = np.zeros(3)
        self._steps = 0

    @property
    def dt(self) -> float:
        """The control period, s (``config.control_dt``): one step's simulated time."""
        return self.config.control_dt

    @property
    def sim_time(self) -> float:
        """The env's simulated time, s: 0 at reset, ``config.control_dt`` per step."""
        return self._steps * self.config.control_dt

    @property
    def cloud_origin_b(self) -> np.ndarray:
        """``(3,)`` float64, m: where the LiDAR's rays start, in the body frame.

        The frame of ``points_b``; the safety filter and Mariner centre on it.
        """
        return self.lidar.pos_bs.copy()

    @property
    def max_cloud_points(self) -> int:
        """Most points ``info["points_b"]`` can hold: the LiDAR's ray count.

        A wrapper checks settings that depend on the cloud size against it when it is
        built (e.g. the Vessel's softmin bound ``beta - 1 > delta ln N``).
        """
        return int(self.lidar.num_rays)

    @property
    def range_noise_std(self) -> float:
        """Std of the LiDAR's range noise, m (``lidar.range_noise_std``; 0 = exact ranges).

        The safety filter's ``range_margin="auto"`` shortens every ray by a multiple of it.
        """
        return self.config.lidar.range_noise_std

    @property
    def command_lag_tau(self) -> float | None:
        """First-order lag from command to velocity, s (``robot.tau``; 0 = none).

        None for the legged body, whose response is no first-order lag.
        """
        return self.config.robot.tau if self.config.body == "kinematic" else None

    def _bind(self) -> None:
        self.model, self.data = self._pool.model, self._pool.data
        self.robot.bind(self.model, self.data)
        self.lidar.bind(self.model, self.data, body=self.robot.root_body)
        self._robot_geom = int(self.robot.collision_geom_id)
        self.close()  # a renderer or viewer of the old model cannot draw the new one

    # ------------------------------------------------------------------ episodes
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode in a new world.

        Args:
            seed: Seeds ``np_random`` (world choice, sensor and command noise).
            options: ``{"world": World | dict}`` for a given world, ``{"world_id": k}``
                for world ``k`` of the source (paper: generator seed ``k``; yaml: index),
                and ``{"highlight": [indices]}`` for obstacles drawn as "new".

        Returns:
            ``(observation, info)``.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"world", "world_id", "highlight"}
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; valid: world, world_id, highlight"
            )
        self.world = self._choose_world(options)
        if cfg_motion := self.config.motion:
            plan = plan_motion(self.world, cfg_motion)
            self.world, self.motion = plan.world, KernelMotion(plan, cfg_motion.social)
            yaw = np.array([getattr(o, "yaw", 0.0) for o in self.world.obstacles])
            self._obstacle_yaw = np.arctan2(np.sin(yaw), np.cos(yaw))
        if self._pool.load(self.world, highlight=tuple(options.get("highlight", ()))):
            self._bind()
        self.robot.reset(self.world.start)
        self._pose = self.robot.pose
        self._last_action = np.zeros(3)
        self._steps = 0
        self._scan = self.lidar.scan(self.np_random)
        self._distance = self._goal_distance()
        obs = self._obs.build(self._scan, self._goal_b(), self._last_action)
        info = self._info(collision=self.robot.in_collision(), success=False)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _choose_world(self, options: dict[str, Any]) -> World:
        return choose_world(self.config.world, self._yaml_worlds, self.np_random, options)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Apply one body-frame velocity command for ``control_dt``."""
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        u, clipped = self._check_action(action)
        cfg = self.config
        collision = False
        if self.motion is not None:  # the obstacles first: the robot's step sees them moved
            self.motion.step(self._steps, cfg.control_dt, self._pose[:2])
            self._pool.move(self.motion.pos)
        dt = cfg.control_dt / cfg.substeps
        for _ in range(cfg.substeps):
            self.robot.apply(u, dt, self.np_random)
            collision = collision or self.robot.in_collision()
        self._last_action = u
        self._pose = self.robot.pose
        self._steps += 1
        self._scan = self.lidar.scan(self.np_random)
        prev, self._distance = self._distance, self._goal_distance()
        success = self._distance <= cfg.success_radius and not collision
        terms = reward_terms(cfg.reward, prev, self._distance, success, collision)
        info = self._info(collision, success, clipped)
        info.update({f"reward_{k}": v for k, v in terms.items()})
        obs = self._obs.build(self._scan, self._goal_b(), u)
        terminated = success or info["fall"] or (collision and cfg.terminate_on_collision)
        if self.render_mode == "human":
            self.render()
        return obs, float(sum(terms.values())), bool(terminated), False, info

    def _check_action(self, action: Any) -> tuple[np.ndarray, bool]:
        u = np.asarray(action, dtype=np.float64)
        if u.shape != (3,):
            raise ValueError(f"action must have shape (3,) (vx, vy, wz), got {u.shape}")
        if not np.isfinite(u).all():
            raise ValueError(f"action must be finite, got {u.tolist()}")
        inside = bool((u >= self._low).all() and (u <= self._high).all())
        if inside:
            return u, False
        if self.config.action_mode == "raise":
            raise ValueError(
                f"action {u.tolist()} outside the limits "
                f"{self._low.tolist()}..{self._high.tolist()}"
            )
        return np.clip(u, self._low, self._high), True

    # ------------------------------------------------------------------ quantities
    def _goal_distance(self) -> float:
        x, y, _ = self._pose
        gx, gy = self.world.goal
        return math.hypot(gx - x, gy - y)

    def _goal_b(self) -> np.ndarray:
        return to_body(self.world.goal, self._pose)

    def min_obstacle_distance(self) -> float:
        """Exact distance (m) from the robot's collision box to the nearest obstacle.

        Negative when penetrating; ``DISTANCE_CAP`` if nothing is nearer (or no obstacle).
        """
        best = DISTANCE_CAP
        m, d, g = self.model, self.data, self._robot_geom
        for gid in self._pool.obstacle_geoms:
            best = min(best, mujoco.mj_geomDistance(m, d, g, int(gid), DISTANCE_CAP, None))
        return float(best)

    @property
    def points_b(self) -> np.ndarray:
        """(K, 3) float32, m, body frame: the valid hits of the latest scan."""
        if self._scan is None:
            raise RuntimeError("call reset() first")
        return self._scan.hits_b()

    def _info(self, collision: bool, success: bool, clipped: bool = False) -> dict[str, Any]:
        now, invalid = self.sim_time, self._scan.invalid_fraction
        moving = {} if self.motion is None else {
            "obstacle_pose": np.column_stack([self.motion.pos, self._obstacle_yaw]),
            "obstacle_velocity": self.motion.vel.copy(),
        }  # fmt: skip
        return moving | {
            "cost": float(collision),
            "collision": bool(collision),
            "success": bool(success),
            "fall": self.robot.fell(),
            "distance_to_goal": self._distance,
            "min_obstacle_distance": self.min_obstacle_distance(),
            "pose": self._pose,
            "velocity_b": self.robot.velocity_b,
            "points_b": PointCloud(self._scan.hits_b(), stamp=now, invalid_fraction=invalid),
            "action_applied": self._last_action.astype(np.float32),
            "action_clipped": clipped,
            "world": self.world.name,
            "sim_time": now,
            "scan_time": now,
            "scan_invalid_fraction": invalid,
        }

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """``rgb_array``: an ``(H, W, 3)`` uint8 image; ``human``: update the viewer."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make()")
            return None
        from pcbf_gym.envs.rendering import hits_world, render_frame, update_viewer

        if self.render_mode == "rgb_array":
            hits = hits_world(self.config, self.points_b, self.robot.pose)
            self._renderer = render_frame(self.model, self.data, self.config.render, hits,
                                          self._renderer)  # fmt: skip
            return self._renderer.last_frame
        self._viewer = update_viewer(self, self._viewer)
        return None

    def close(self) -> None:
        """Release the renderer and viewer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def choose_world(
    source: WorldSourceConfig,
    yaml_worlds: list[World] | None,
    rng: np.random.Generator,
    options: dict[str, Any],
) -> World:
    """The world of an episode, as ``Go2NavEnv.reset`` picks it (the batched env too).

    Args:
        source: Where worlds come from.
        yaml_worlds: The worlds of ``source.path`` (``source="yaml"``), else None.
        rng: The env's generator; one draw when no world is given (paper, yaml).
        options: Reset options: ``world`` (World or dict) or ``world_id`` (int >= 0).

    Raises:
        ValueError: On a malformed ``world``/``world_id`` or an id out of range.
    """
    if "world" in options:
        w = options["world"]
        if isinstance(w, dict):
            return World.from_dict(w)
        if not isinstance(w, World):
            raise ValueError(f"options['world'] must be a World or a dict, got {type(w).__name__}")
        return w
    wid = options.get("world_id")
    if wid is not None and (
        isinstance(wid, bool) or not isinstance(wid, (int, np.integer)) or wid < 0
    ):
        raise ValueError(f"options['world_id'] must be an integer >= 0, got {wid!r}")
    if source.source == "paper":
        lo, hi = source.id_range or (0, 2**31 - 1)
        k = int(wid) if wid is not None else int(rng.integers(lo, hi))
        return paper_world(k, source.paper)
    if source.source == "wall":
        return wall_world(source.wall)
    if source.source == "empty":
        return empty_world()
    k = int(wid) if wid is not None else int(rng.integers(len(yaml_worlds)))
    if k >= len(yaml_worlds):
        raise ValueError(
            f"world_id {k} out of range: {source.path} lists {len(yaml_worlds)} worlds"
        )
    return yaml_worlds[k]
