"""Moving obstacles: motion models, their config, and each world's drawn motion plan.

A :class:`MotionConfig` says how a world's obstacles move; :func:`plan_motion` draws one
world's :class:`MotionPlan` from it, reproducibly: the generator is seeded with
``(config.seed, world.seed)`` (a hand-made world without a seed: a CRC of its
contents), so the same world always moves the same way, in every env, whatever the
env's own random stream did. The formulas that advance a plan in time are in
:mod:`pcbf_gym.worlds.motion_math` (numpy; the batched env's Warp kernels restate them).

Models (every moving obstacle keeps its yaw; interactions use each obstacle's
bounding disc, the circumscribed circle of a box, so discs that do not overlap mean
footprints that do not overlap):

- ``static``: does not move (the obstacles the share leaves out, empty slots).
- ``bounce``: constant speed in a drawn direction; reflects off the arena's walls
  (``World.bounds``) and off every other obstacle's disc.
- ``waypoints``: a closed polyline of 2 to 8 waypoints (the first is the obstacle's
  own centre, the others drawn within ``waypoint_radius`` of it), followed at constant
  speed: periodic with period ``length / speed``.
- ``circle``: a circle of drawn radius through the obstacle's centre at constant speed
  (either sense): periodic with period ``2 pi radius / speed``.
- ``crowd``: ``crowd`` extra cylinders ("pedestrians") walking a cycle of goals under a
  social force (Helbing and Molnar's model: relaxation to the desired velocity,
  exponential repulsion from the other obstacles, the arena's walls and the robot).

The waypoint and circle paths are prescribed: drawn inside the arena and clear of the
obstacles that do not move (a path that cannot be drawn so after ``max_retries`` tries
leaves its obstacle static, labelled in :attr:`MotionPlan.unplaced`), they ignore
everything that moves. Bouncers and pedestrians never move into another disc: a step
that would overlap one (or leave the arena) is not taken; a bouncer reflects its
velocity off that contact, a pedestrian stops.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pcbf_gym.config import (
    Config,
    ConfigError,
    NonNegative,
    NonNegativeInt,
    Positive,
    PositiveInt,
    Probability,
)
from pcbf_gym.utils import checks
from pcbf_gym.utils.lru import LRUCache
from pcbf_gym.worlds.obstacles import Box, Cylinder
from pcbf_gym.worlds.world import World

__all__ = [
    "EMPTY_SEGMENT",
    "MAX_CROWD",
    "MAX_SPEED",
    "MAX_WAYPOINTS",
    "MODELS",
    "MOVING_MODELS",
    "MotionConfig",
    "MotionError",
    "MotionPlan",
    "SocialForceConfig",
    "bounding_radius",
    "plan_motion",
]

#: Model codes (``MotionPlan.model``): an empty slot of a batched env is ``none``.
MODELS = {"none": 0, "static": 1, "bounce": 2, "waypoints": 3, "circle": 4, "crowd": 5}
#: Models a moving obstacle of the world may draw (``MotionConfig.models``).
MOVING_MODELS = ("bounce", "waypoints", "circle")
#: Fastest obstacle, m/s: at the default 10 Hz a step moves it at most 0.3 m, less than
#: the thinnest obstacle (a pedestrian's 0.6 m disc), so a step never jumps over one.
MAX_SPEED = 3.0
#: Most waypoints of a loop, and most goals of a pedestrian's cycle (array width).
MAX_WAYPOINTS = 8
#: Most pedestrians of a world.
MAX_CROWD = 32
#: A segment no loop uses: ``(ax, ay, bx, by, length, end)`` that never divides by 0.
EMPTY_SEGMENT = (0.0, 0.0, 0.0, 0.0, 1.0, 2.0)
#: Points per path where :func:`plan_motion` checks a prescribed path's clearance.
_PATH_SAMPLES = 64


class MotionError(ConfigError):
    """A motion that cannot be drawn for a world (e.g. a crowd that does not fit)."""


def _range(name: str, value: tuple[float, float], low: float, high: float) -> None:
    lo, hi = value
    checks.require(lo <= hi, name, value, "a (low, high) pair with low <= high")
    checks.require(low <= lo and hi <= high, name, value, f"a range inside [{low:g}, {high:g}]")


@dataclass(frozen=True)
class SocialForceConfig(Config):
    """The pedestrians' social force (accelerations in m/s^2, lengths in m, times in s).

    ``a = (v0 e - v) / tau + sum A exp(-gap / B) n``: relaxation to the desired
    velocity (speed ``v0`` towards the current goal) plus a repulsion from every other
    obstacle's disc, the arena's walls and the robot, decaying with the surface gap.

    Attributes:
        tau: Relaxation time to the desired velocity, s.
        strength: ``A`` of the obstacle and wall repulsion, m/s^2.
        range: ``B``: decay length of the repulsion, m.
        robot_strength: ``A`` of the robot's repulsion, m/s^2 (0: pedestrians ignore it).
        robot_radius: Radius of the disc the pedestrians see as the robot, m.
        max_speed_factor: The speed is capped at this times the desired speed (>= 1).
        goal_radius: A pedestrian within this distance of its goal heads for the next, m.
    """

    tau: Positive = 0.5
    strength: NonNegative = 2.0
    range: Positive = 0.3
    robot_strength: NonNegative = 3.0
    robot_radius: Positive = 0.45
    max_speed_factor: Positive = 1.3
    goal_radius: Positive = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.require(self.max_speed_factor >= 1.0, "motion.social.max_speed_factor",
                       self.max_speed_factor, "a number >= 1")  # fmt: skip


@dataclass(frozen=True)
class MotionConfig(Config):
    """How a world's obstacles move; every range is drawn per world, uniformly.

    Attributes:
        moving_share: ``(low, high)`` share of the world's obstacles that move, in
            [0, 1]; ``round(share * n)`` of them, chosen at random.
        models: Models a moving obstacle draws from (uniformly), from
            :data:`MOVING_MODELS`.
        speed: ``(low, high)`` speed of a moving obstacle (the desired speed of a
            pedestrian), m/s, in (0, :data:`MAX_SPEED`].
        n_waypoints: ``(low, high)`` waypoints of a loop, in [2, :data:`MAX_WAYPOINTS`].
        waypoint_radius: Waypoints are drawn within this distance (per axis) of the
            obstacle's centre, m.
        circle_radius: ``(low, high)`` radius of a circle path, m.
        crowd: ``(low, high)`` number of pedestrians added to the world, in
            [0, :data:`MAX_CROWD`].
        crowd_radius: A pedestrian's radius, m.
        crowd_height: A pedestrian's height, m (above the LiDAR's plane).
        crowd_goals: Goals in a pedestrian's cycle, in [1, :data:`MAX_WAYPOINTS`].
        crowd_clearance: A pedestrian starts at least this far (surface gap) from every
            obstacle, every other pedestrian, the start and the goal, m (and its disc
            clear of every obstacle's bounding disc).
        social: The pedestrians' social force.
        seed: Mixed with each world's seed (another seed: other motions of the same
            worlds).
        max_retries: Extra draws of a path or a pedestrian's position before giving up.
    """

    moving_share: tuple[Probability, Probability] = (0.4, 0.6)
    models: tuple[str, ...] = MOVING_MODELS
    speed: tuple[Positive, Positive] = (0.2, 0.6)
    n_waypoints: tuple[PositiveInt, PositiveInt] = (2, 4)
    waypoint_radius: Positive = 2.0
    circle_radius: tuple[Positive, Positive] = (0.5, 1.5)
    crowd: tuple[NonNegativeInt, NonNegativeInt] = (2, 4)
    crowd_radius: Positive = 0.3
    crowd_height: Positive = 1.7
    crowd_goals: PositiveInt = 4
    crowd_clearance: NonNegative = 1.0
    social: SocialForceConfig = field(default_factory=SocialForceConfig)
    seed: NonNegativeInt = 0
    max_retries: NonNegativeInt = 100

    def __post_init__(self) -> None:
        super().__post_init__()
        _range("motion.moving_share", self.moving_share, 0.0, 1.0)
        for i, m in enumerate(self.models):
            checks.one_of(f"motion.models[{i}]", m, MOVING_MODELS)
        checks.require(len(self.models) > 0 or self.moving_share[1] == 0.0, "motion.models",
                       self.models, "at least one model when moving_share > 0")  # fmt: skip
        _range("motion.speed", self.speed, 0.0, MAX_SPEED)
        _range("motion.n_waypoints", self.n_waypoints, 2, MAX_WAYPOINTS)
        _range("motion.circle_radius", self.circle_radius, 0.0, math.inf)
        _range("motion.crowd", self.crowd, 0, MAX_CROWD)
        _range("motion.crowd_goals", (self.crowd_goals, self.crowd_goals), 1, MAX_WAYPOINTS)


    @property
    def speed_bound(self) -> float:
        """The fastest any obstacle of these worlds moves, m/s.

        ``speed[1]`` (bouncers, loops and circles keep their drawn speed), times
        ``social.max_speed_factor`` with pedestrians (their speed cap): what a safety
        filter may be told (``SafetyFilterConfig.obstacle_speed``).
        """
        moving = self.speed[1] if self.moving_share[1] > 0.0 else 0.0
        crowd = self.speed[1] * self.social.max_speed_factor if self.crowd[1] > 0 else 0.0
        return max(moving, crowd)


def bounding_radius(obstacle: Box | Cylinder) -> float:
    """Radius of the obstacle's bounding disc about its centre, m (what motion sees)."""
    if isinstance(obstacle, Cylinder):
        return obstacle.radius
    return math.hypot(*obstacle.half_size)


@dataclass(frozen=True, eq=False)
class MotionPlan:
    """One world's drawn motion: per-obstacle arrays (``K`` obstacles, pedestrians last).

    Loops are stored as segments: ``seg[k, j] = (ax, ay, bx, by, length, end)``,
    segment ``j`` of obstacle ``k`` runs from ``(ax, ay)`` to ``(bx, by)`` and ends at
    arc length ``end`` (unused segments: length 1, ending past the loop). A
    pedestrian's goals are ``seg[k, :n_goals[k], :2]``.

    Attributes:
        world: The world with the pedestrians appended (cylinders labelled
            ``"crowd_i"``), at time 0.
        model: ``(K,)`` int64 model codes (:data:`MODELS`).
        radius: ``(K,)`` bounding-disc radii, m.
        pos0: ``(K, 2)`` centres at time 0, m, world frame.
        vel0: ``(K, 2)`` velocities at time 0, m/s (pedestrians start at rest).
        speed: ``(K,)`` path or desired speed, m/s (0 for static obstacles).
        seg: ``(K, W, 6)`` segments (m; ``W = MAX_WAYPOINTS``), see above.
        loop: ``(K,)`` loop length, m (1 for obstacles without a loop).
        n_goals: ``(K,)`` int64 goals of a pedestrian's cycle (1 otherwise).
        center: ``(K, 2)`` circle centres, m.
        rho: ``(K,)`` circle radii, m.
        omega: ``(K,)`` angular speeds, rad/s (signed).
        phase: ``(K,)`` angle of the centre at time 0 about the circle's centre, rad.
        arena: ``(4,)`` ``(xmin, xmax, ymin, ymax)``, m: the world's bounds.
        unplaced: Labels (or indices) of obstacles whose path could not be drawn
            (left static).
    """

    world: World
    model: np.ndarray
    radius: np.ndarray
    pos0: np.ndarray
    vel0: np.ndarray
    speed: np.ndarray
    seg: np.ndarray
    loop: np.ndarray
    n_goals: np.ndarray
    center: np.ndarray
    rho: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    arena: np.ndarray
    unplaced: tuple[str, ...] = ()

    #: Per-obstacle array fields, in order (what a batched env packs).
    FIELDS = ("model", "radius", "pos0", "vel0", "speed", "seg", "loop", "n_goals", "center",
              "rho", "omega", "phase")  # fmt: skip

    @property
    def moving(self) -> np.ndarray:
        """``(K,)`` bool: which obstacles move."""
        return self.model >= MODELS["bounce"]

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-obstacle arrays by field name (:attr:`FIELDS`)."""
        return {name: getattr(self, name) for name in self.FIELDS}


def _world_key(world: World) -> int:
    if world.seed is not None:
        return world.seed
    return zlib.crc32(repr(world.to_dict()).encode())


_CACHE: LRUCache[MotionPlan] = LRUCache(16384)


def plan_motion(world: World, config: MotionConfig | None = None) -> MotionPlan:
    """Draw ``world``'s motion (cached per ``(world, config)``; see the module docstring).

    Args:
        world: The static world (obstacles at time 0).
        config: The motion; ``MotionConfig()`` if None.

    Returns:
        The plan; ``plan.world`` is ``world`` with the pedestrians appended.

    Raises:
        ValueError: If ``world`` or ``config`` has the wrong type.
        MotionError: If a pedestrian cannot be placed (the message names the world, the
            pedestrian and the settings that decide it).
    """
    checks.require(isinstance(world, World), "world", type(world).__name__, "a World")
    cfg = MotionConfig() if config is None else config
    checks.require(isinstance(cfg, MotionConfig), "config", type(cfg).__name__, "a MotionConfig")
    return _CACHE.get((world, cfg), lambda: _Planner(world, cfg).plan())


class _Planner:
    """Draws one plan (the generator's draws in a fixed order: share, movers, crowd)."""

    def __init__(self, world: World, cfg: MotionConfig) -> None:
        self.world, self.cfg = world, cfg
        self.rng = np.random.default_rng([cfg.seed, _world_key(world)])
        self.arena = np.array(world.bounds, dtype=np.float64)
        self.rows: list[dict[str, Any]] = [self._row("static", o) for o in world.obstacles]
        self.unplaced: list[str] = []
        self.failed: set[int] = set()

    @staticmethod
    def _row(model: str, obs: Box | Cylinder) -> dict[str, Any]:
        w = MAX_WAYPOINTS
        return {"model": MODELS[model], "radius": bounding_radius(obs),
                "pos0": np.array(obs.center), "vel0": np.zeros(2), "speed": 0.0,
                "seg": np.tile(EMPTY_SEGMENT, (w, 1)), "loop": 1.0,
                "n_goals": 1, "center": np.zeros(2), "rho": 0.0, "omega": 0.0,
                "phase": 0.0}  # fmt: skip

    def plan(self) -> MotionPlan:
        cfg, rng, obstacles = self.cfg, self.rng, self.world.obstacles
        share = rng.uniform(*cfg.moving_share)
        n_move = round(share * len(obstacles))
        movers = np.sort(rng.choice(len(obstacles), size=n_move, replace=False))
        chosen = {int(i): cfg.models[int(rng.integers(len(cfg.models)))] for i in movers}
        for i, model in chosen.items():
            speed = float(rng.uniform(*cfg.speed))
            row = self.rows[i]
            row["speed"] = speed
            if model == "bounce":
                angle = rng.uniform(-math.pi, math.pi)
                heading = np.array([math.cos(angle), math.sin(angle)])
                row.update(model=MODELS["bounce"], vel0=speed * heading)
            elif not self._path(i, model, chosen):
                row.update(model=MODELS["static"], speed=0.0)
                self.unplaced.append(obstacles[i].label or str(i))
        crowd = self._crowd()
        world = self.world.with_obstacles(*crowd) if crowd else self.world
        k = len(self.rows)
        arrays = {key: np.array([r[key] for r in self.rows], dtype=_DTYPES.get(key, np.float64))
                  .reshape(k, *_SHAPES[key]) for key in MotionPlan.FIELDS}  # fmt: skip
        for a in (*arrays.values(), self.arena):
            a.setflags(write=False)  # plans are cached and shared by every env
        return MotionPlan(world=world, arena=self.arena, unplaced=tuple(self.unplaced), **arrays)

    # ------------------------------------------------------------------ paths
    def _fixed_discs(self, chosen: dict[int, str]) -> tuple[np.ndarray, np.ndarray]:
        """Centres and radii of the world's obstacles that do not move (so far)."""
        obs = [o for i, o in enumerate(self.world.obstacles) if i not in chosen or i in self.failed]
        return (np.array([o.center for o in obs]).reshape(-1, 2),
                np.array([bounding_radius(o) for o in obs]))  # fmt: skip

    def _clear(self, samples: np.ndarray, r: float, chosen: dict[int, str]) -> bool:
        """Whether a disc of radius ``r`` at every sample stays in the arena, off fixed discs."""
        x0, x1, y0, y1 = self.arena
        inside = ((samples[:, 0] - r >= x0) & (samples[:, 0] + r <= x1)
                  & (samples[:, 1] - r >= y0) & (samples[:, 1] + r <= y1))  # fmt: skip
        if not inside.all():
            return False
        centers, radii = self._fixed_discs(chosen)
        if not len(radii):
            return True
        gap = np.linalg.norm(samples[:, None] - centers[None], axis=-1) - radii - r
        return bool((gap >= 0.0).all())

    def _path(self, i: int, model: str, chosen: dict[int, str]) -> bool:
        """Draw obstacle ``i``'s loop or circle; False if none fits in ``max_retries``."""
        cfg, rng, row = self.cfg, self.rng, self.rows[i]
        c, r, speed = row["pos0"], row["radius"], row["speed"]
        for _ in range(1 + cfg.max_retries):
            if model == "waypoints":
                m = int(rng.integers(cfg.n_waypoints[0], cfg.n_waypoints[1] + 1))
                pts = np.vstack([c, c + rng.uniform(-1, 1, (m - 1, 2)) * cfg.waypoint_radius])
                a, b = pts, np.roll(pts, -1, axis=0)
                length = np.linalg.norm(b - a, axis=1)
                if length.min() < 1e-6:
                    continue
                t = np.linspace(0.0, 1.0, _PATH_SAMPLES // m + 2)[:, None, None]
                samples = (a + t * (b - a)).reshape(-1, 2)
                if self._clear(samples, r, chosen):
                    seg = row["seg"]
                    seg[:m, 0:2], seg[:m, 2:4], seg[:m, 4] = a, b, length
                    seg[:m, 5] = np.cumsum(length)
                    seg[m:, 5] = 2.0 * length.sum() + 1.0  # never reached
                    row.update(model=MODELS["waypoints"], loop=float(length.sum()),
                               vel0=speed * (b[0] - a[0]) / length[0])  # fmt: skip
                    return True
            else:
                rho = float(rng.uniform(*cfg.circle_radius))
                phase = float(rng.uniform(-math.pi, math.pi))
                sense = 1.0 if rng.random() < 0.5 else -1.0
                center = c - rho * np.array([math.cos(phase), math.sin(phase)])
                ang = np.linspace(-math.pi, math.pi, _PATH_SAMPLES)
                samples = center + rho * np.column_stack([np.cos(ang), np.sin(ang)])
                if self._clear(samples, r, chosen):
                    omega = sense * speed / rho
                    vel0 = rho * omega * np.array([-math.sin(phase), math.cos(phase)])
                    row.update(model=MODELS["circle"], center=center, rho=rho, omega=omega,
                               phase=phase, vel0=vel0)  # fmt: skip
                    return True
        self.failed.add(i)
        return False

    # ------------------------------------------------------------------ crowd
    def _crowd(self) -> list[Cylinder]:
        cfg, rng = self.cfg, self.rng
        n = int(rng.integers(cfg.crowd[0], cfg.crowd[1] + 1))
        r = cfg.crowd_radius
        x0, x1, y0, y1 = self.arena
        if n and (x1 - x0 <= 2 * r or y1 - y0 <= 2 * r):
            raise MotionError(f"motion.crowd_radius {r} does not fit the arena "
                              f"{tuple(self.arena)} of world {self.world.name!r}")  # fmt: skip
        anchors = np.array([self.world.start[:2], self.world.goal])
        placed: list[Cylinder] = []
        for j in range(n):
            for _ in range(1 + cfg.max_retries):
                p = rng.uniform([x0 + r, y0 + r], [x1 - r, y1 - r])
                cand = Cylinder(tuple(p), r, height=cfg.crowd_height, label=f"crowd_{j}")
                others = (*self.world.obstacles, *placed)
                gaps = [o.signed_distance(p[None])[0] - r for o in others]
                gaps.append(np.linalg.norm(anchors - p, axis=1).min() - r)
                # the motion sees discs: a box's circumscribed one must stay clear too
                discs = [math.dist(o.center, p) - bounding_radius(o) - r for o in others]
                if min(gaps) >= cfg.crowd_clearance and min(discs, default=0.0) >= 0.0:
                    placed.append(cand)
                    break
            else:
                raise MotionError(
                    f"cannot place pedestrian {j} of {n} (motion.crowd={cfg.crowd}) in world "
                    f"{self.world.name!r}: no spot {cfg.crowd_clearance} m (motion."
                    f"crowd_clearance) clear of the obstacles, start and goal for a disc of "
                    f"motion.crowd_radius={r} m after {1 + cfg.max_retries} tries"
                )
            goals = rng.uniform([x0 + r, y0 + r], [x1 - r, y1 - r], (cfg.crowd_goals, 2))
            row = self._row("crowd", placed[-1])
            row["speed"] = float(rng.uniform(*cfg.speed))
            row["seg"][: cfg.crowd_goals, :2] = goals
            row["n_goals"] = cfg.crowd_goals
            self.rows.append(row)
        return placed


_SHAPES = {"model": (), "radius": (), "pos0": (2,), "vel0": (2,), "speed": (),
           "seg": (MAX_WAYPOINTS, 6), "loop": (), "n_goals": (), "center": (2,), "rho": (),
           "omega": (), "phase": ()}  # fmt: skip
_DTYPES = {"model": np.int64, "n_goals": np.int64}
