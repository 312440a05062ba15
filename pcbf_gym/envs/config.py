"""Configuration of the Go2 navigation task (dataclasses; YAML and kwargs override).

Defaults reproduce the paper's simulation: 1024-ray ring LiDAR at 10 Hz, 0.25 m above
the base, 10 m range; action limits ``|vx|, |vy| <= 1 m/s``, ``|wz| <= 2 rad/s``; success
within 0.5 m of the goal. ``configs/go2nav.yaml`` restates these defaults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pcbf_gym.config import Config, Finite, NonNegativeInt, Positive, PositiveInt, require
from pcbf_gym.robots.kinematic import KinematicBodyConfig
from pcbf_gym.robots.legged import LeggedBodyConfig
from pcbf_gym.sensors.lidar import LidarConfig
from pcbf_gym.utils import checks
from pcbf_gym.worlds import PaperWorldConfig, WallWorldConfig
from pcbf_gym.worlds.motion import MotionConfig

__all__ = [
    "OBS_MODES",
    "WORLD_SOURCES",
    "Go2NavConfig",
    "ObservationConfig",
    "RenderConfig",
    "RewardConfig",
    "WorldSourceConfig",
]

OBS_MODES = ("cloud", "ranges", "sectors")
WORLD_SOURCES = ("paper", "wall", "empty", "yaml")
ACTION_MODES = ("clip", "raise")
#: Robot bodies of the env.
BODIES = ("kinematic", "legged")


@dataclass(frozen=True)
class WorldSourceConfig(Config):
    """Where episodes' worlds come from.

    Attributes:
        source: ``"paper"`` (a new random paper world per episode, or world ``k`` of the
            benchmark with ``reset(options={"world_id": k})``), ``"wall"`` (the ablation
            wall), ``"empty"`` (open field) or ``"yaml"`` (worlds listed in ``path``).
        path: YAML file of worlds for ``source="yaml"``.
        paper: Generator parameters for ``source="paper"``.
        wall: Wall scenario parameters for ``source="wall"``.
        id_range: ``(lo, hi)``: a reset that names no world draws the paper world id
            uniformly from ``lo <= k < hi`` (e.g. ``(0, 100000)`` keeps training off
            held-out worlds ``100000..``, also through a vector env's autoresets);
            None: from ``0 <= k < 2**31 - 1``. Only for ``source="paper"``.
    """

    source: str = "paper"
    path: str | None = None
    paper: PaperWorldConfig = field(default_factory=PaperWorldConfig)
    wall: WallWorldConfig = field(default_factory=WallWorldConfig)
    id_range: tuple[NonNegativeInt, NonNegativeInt] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.one_of("world.source", self.source, WORLD_SOURCES)
        require(
            self.source != "yaml" or bool(self.path),
            "world.path",
            self.path,
            "a YAML file when source='yaml'",
        )
        if self.id_range is not None:
            lo, hi = self.id_range
            require(lo < hi, "world.id_range", self.id_range, "(lo, hi) with lo < hi")
            require(self.source == "paper", "world.id_range", self.id_range, "source='paper'")


@dataclass(frozen=True)
class ObservationConfig(Config):
    """What the agent observes (every mode also has ``goal`` and ``last_action``).

    Attributes:
        mode: ``"cloud"``: ``points`` ``(R, 3)`` float32 body-frame LiDAR points (m; 0 for
            invalid rays) with ``mask`` ``(R,)`` (1 = valid); ``"ranges"``: ``ranges``
            ``(R,)`` m, ``range_max`` for a miss; ``"sectors"``: ``sectors`` ``(K,)`` m,
            minimum range in each of ``n_sectors`` equal azimuth sectors (``range_max``
            if empty), sector 0 starting at -180 deg.
        n_sectors: Number of sectors for ``mode="sectors"``.
        include_last_action: Add the last applied command ``last_action`` (3,).
    """

    mode: str = "cloud"
    n_sectors: PositiveInt = 36
    include_last_action: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.one_of("observation.mode", self.mode, OBS_MODES)


@dataclass(frozen=True)
class RewardConfig(Config):
    """Reward weights; the reward is the sum of the terms, each logged in ``info``.

    Attributes:
        progress: Per metre of distance to the goal reduced in the step.
        success: Bonus on reaching the goal.
        collision: Penalty (subtracted) on a step that ends in contact.
        time: Penalty (subtracted) per step.
    """

    progress: Finite = 1.0
    success: Finite = 10.0
    collision: Finite = 10.0
    time: Finite = 0.01


@dataclass(frozen=True)
class RenderConfig(Config):
    """Rendering options.

    Attributes:
        width, height: Image size, pixels.
        camera: ``"chase"`` (follows the robot) or ``"top"`` (top-down over the arena).
        show_lidar: Draw the current LiDAR hits.
        lidar_stride: Draw every k-th hit (rendering thousands of markers is slow).
    """

    width: PositiveInt = 640
    height: PositiveInt = 480
    camera: str = "chase"
    show_lidar: bool = True
    lidar_stride: PositiveInt = 4

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.one_of("render.camera", self.camera, ("chase", "top"))


@dataclass(frozen=True)
class Go2NavConfig(Config):
    """The whole task.

    Attributes:
        body: ``"kinematic"`` (the exact single integrator, default) or ``"legged"``
            (the 12-joint Go2 walking on a locomotion policy; needs ``legged.policy``).
        robot: The kinematic Go2 (lag, command noise, mount).
        legged: The legged Go2 (policy file, its control settings); used when
            ``body="legged"``. A fall then ends the episode (``info["fall"]``).
        lidar: The LiDAR.
        world: World source.
        motion: How the obstacles move (:mod:`pcbf_gym.worlds.motion`); None: they
            stand still. Each episode's world draws its motion from its own seed.
        observation: Observation mode.
        reward: Reward weights.
        render: Rendering.
        action_low: ``(vx, vy, wz)`` lower limits, m/s, m/s, rad/s.
        action_high: Upper limits.
        action_mode: Out-of-range actions: ``"clip"`` into the box (``info["action_clipped"]``
            says so) or ``"raise"`` a ``ValueError``. NaN/inf always raise.
        control_dt: Control period, s (10 Hz: the LiDAR rate).
        substeps: Pose updates per control period; contact is checked after each (the
            pose itself is integrated exactly either way).
        success_radius: Distance to the goal that counts as reached, m.
        terminate_on_collision: End the episode on contact.
        max_episode_steps: Truncation horizon used at registration (``TimeLimit``).
    """

    body: str = "kinematic"
    robot: KinematicBodyConfig = field(default_factory=KinematicBodyConfig)
    legged: LeggedBodyConfig = field(default_factory=LeggedBodyConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    world: WorldSourceConfig = field(default_factory=WorldSourceConfig)
    motion: MotionConfig | None = None
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    action_low: tuple[float, float, float] = (-1.0, -1.0, -2.0)
    action_high: tuple[float, float, float] = (1.0, 1.0, 2.0)
    action_mode: str = "clip"
    control_dt: Positive = 0.1
    substeps: PositiveInt = 1
    success_radius: Positive = 0.5
    terminate_on_collision: bool = True
    max_episode_steps: PositiveInt = 600

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.one_of("body", self.body, BODIES)
        lo, hi = self.action_low, self.action_high
        require(
            all(math.isfinite(v) for v in (*lo, *hi))
            and all(a < b for a, b in zip(lo, hi, strict=True)),
            "action_low/action_high",
            (lo, hi),
            "3 finite limits each with low < high",
        )
        checks.one_of("action_mode", self.action_mode, ACTION_MODES)
