"""The MuJoCo scene of a navigation task: one compiled model, worlds swapped in place.

Compiling a model takes ~20 ms, too slow for a reset. :class:`ObstaclePool` compiles the
scene once with a fixed number of box and cylinder geoms, each on its own mocap body,
and per world writes each obstacle's pose (``mocap_pos``/``mocap_quat``) and size into
the model: ``geom_size`` and the derived bounds that collision and ray casting read
(``geom_rbound``, ``geom_aabb`` and the body's bounding-volume node ``bvh_aabb``; one
geom per body keeps that node equal to the geom's box, whereas geoms of the world body
would share a bounding-volume tree frozen at compile time). Unused geoms are parked far
below the floor, out of every contact, and moved to geom group 3 (which the LiDAR's
default group mask hides, as it hides the robot): ray casting pays for every geom it
may see, so parked geoms must not be visible to it. A world with more obstacles than
the pool holds triggers one rebuild with a larger pool.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from pcbf_gym.envs.scene_xml import scene_xml
from pcbf_gym.worlds import Box, Cylinder, World

__all__ = ["ObstaclePool", "PoolSizes", "check_highlight"]

#: Where unused pool geoms wait: far below the floor (LiDAR range is ~10 m).
_PARK_Z = -1000.0
#: Geom group of parked geoms (hidden from the LiDAR) and of placed obstacles.
_PARK_GROUP, _OBSTACLE_GROUP = 3, 0
_KNOWN_RGBA = (0.62, 0.50, 0.38, 1.0)
_NEW_RGBA = (0.85, 0.35, 0.20, 1.0)


@dataclass(frozen=True)
class PoolSizes:
    """Number of box and cylinder geoms compiled into the scene."""

    boxes: int = 5
    cylinders: int = 5

    def fits(self, world: World) -> bool:
        """Whether ``world``'s obstacles fit this pool."""
        n_box = sum(isinstance(o, Box) for o in world.obstacles)
        return n_box <= self.boxes and len(world.obstacles) - n_box <= self.cylinders

    def grown_for(self, world: World) -> PoolSizes:
        """The smallest pool at least this large that fits ``world``."""
        n_box = sum(isinstance(o, Box) for o in world.obstacles)
        n_cyl = len(world.obstacles) - n_box
        return PoolSizes(max(self.boxes, n_box), max(self.cylinders, n_cyl))


def _pool_xml(sizes: PoolSizes) -> str:
    def body(kind: str, i: int, size: str) -> str:
        return (
            f'    <body name="pool_{kind}_{i}" mocap="true" pos="0 0 {_PARK_Z}">'
            f'<geom name="pool_{kind}_{i}" type="{"box" if kind == "box" else "cylinder"}" '
            f'size="{size}" contype="1" conaffinity="1" group="{_PARK_GROUP}" rgba="0 0 0 0"/>'
            "</body>"
        )

    bodies = [body("box", i, "0.5 0.5 0.5") for i in range(sizes.boxes)]
    bodies += [body("cyl", i, "0.5 0.5") for i in range(sizes.cylinders)]
    return "\n".join(bodies) + "\n"


def check_highlight(highlight: Sequence[int], world: World) -> None:
    """Raise ValueError unless every ``highlight`` index names one of ``world``'s obstacles."""
    n = len(world.obstacles)
    bad = [i for i in highlight if not (isinstance(i, (int, np.integer)) and 0 <= i < n)]
    if bad:
        raise ValueError(f"highlight indices {bad} name no obstacle of world "
                         f"{world.name!r}, which has {n}")  # fmt: skip


class ObstaclePool:
    """A compiled scene (floor, goal marker, cameras, robot) with swappable obstacles.

    Args:
        robot_xml: The robot's MJCF ``<body>`` snippet.
        sizes: Pool capacity.
        offscreen_size: (width, height) of the offscreen framebuffer, pixels.
        extra_xml: The robot's sections after ``<worldbody>`` (motors, keyframe).
        timestep: Physics step, s (None: :func:`~pcbf_gym.envs.scene_xml.scene_xml`'s).

    Attributes:
        model, data: The MuJoCo model and data (rebuilt only when a world outgrows the
            pool; compare :attr:`version` to notice).
        obstacle_geoms: ``(K,)`` int32 geom ids of the current world's obstacles, in the
            world's obstacle order.
    """

    def __init__(
        self,
        robot_xml: str,
        sizes: PoolSizes | None = None,
        offscreen_size: tuple[int, int] = (640, 480),
        extra_xml: str = "",
        timestep: float | None = None,
    ) -> None:
        self._robot_xml = robot_xml
        self._extra = {"extra_xml": extra_xml, **({"timestep": timestep} if timestep else {})}
        self._offscreen = (max(640, offscreen_size[0]), max(480, offscreen_size[1]))
        self.version = 0
        self._build(sizes or PoolSizes())

    def _build(self, sizes: PoolSizes) -> None:
        xml = scene_xml(
            _pool_xml(sizes), self._robot_xml, offscreen_size=self._offscreen, **self._extra
        )
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.sizes = sizes
        self._box_ids = self._geom_ids("box", sizes.boxes)
        self._cyl_ids = self._geom_ids("cyl", sizes.cylinders)
        self._goal_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "goal")
        self._goal_pole = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "goal_pole")
        self.obstacle_geoms = np.zeros(0, dtype=np.int32)
        self._obstacle_mocap = np.zeros(0, dtype=np.int64)
        self.version += 1

    def _geom_ids(self, kind: str, n: int) -> np.ndarray:
        geom = mujoco.mjtObj.mjOBJ_GEOM
        ids = [mujoco.mj_name2id(self.model, geom, f"pool_{kind}_{i}") for i in range(n)]
        return np.array(ids, dtype=np.int32)

    def load(self, world: World, highlight: Sequence[int] = ()) -> bool:
        """Write ``world`` into the scene; returns True if the model had to be rebuilt.

        Args:
            world: The world to show.
            highlight: Obstacle indices drawn in the "new obstacle" colour (e.g. those
                left out of the planner's map).

        Raises:
            ValueError: If ``highlight`` names an obstacle the world does not have.
        """
        check_highlight(highlight, world)
        rebuilt = not self.sizes.fits(world)
        if rebuilt:
            self._build(self.sizes.grown_for(world))
        m = self.model
        for gid in (*self._box_ids, *self._cyl_ids):
            self._park(gid)
        ids: list[int] = []
        boxes, cyls = iter(self._box_ids), iter(self._cyl_ids)
        for i, obs in enumerate(world.obstacles):
            gid = int(next(boxes) if isinstance(obs, Box) else next(cyls))
            self._place(gid, obs)
            m.geom_rgba[gid] = _NEW_RGBA if i in highlight else _KNOWN_RGBA
            ids.append(gid)
        self.obstacle_geoms = np.array(ids, dtype=np.int32)
        self._obstacle_mocap = np.array([self._mocap(g) for g in ids], dtype=np.int64)
        gx, gy = world.goal
        m.site_pos[self._goal_site, :2] = (gx, gy)
        m.site_pos[self._goal_pole, :2] = (gx, gy)
        return rebuilt

    def move(self, centers: np.ndarray) -> None:
        """Move the current world's obstacles to ``centers`` (their heights and yaws kept).

        Writes ``mocap_pos``; the positions that collision and ray casting read follow
        at the next ``mj_kinematics`` (every robot body runs it after its step).

        Args:
            centers: ``(K,)`` x 2 float (x, y) of each obstacle, m, world frame, in the
                world's obstacle order.

        Raises:
            ValueError: If ``centers`` does not hold one finite (x, y) per obstacle.
        """
        c = np.asarray(centers, dtype=np.float64)
        k = len(self._obstacle_mocap)
        if c.shape != (k, 2) or not np.isfinite(c).all():
            raise ValueError(f"centers must be a finite ({k}, 2) array, got shape {c.shape}")
        self.data.mocap_pos[self._obstacle_mocap, :2] = c

    def _mocap(self, gid: int) -> int:
        return int(self.model.body_mocapid[self.model.geom_bodyid[gid]])

    def _park(self, gid: int) -> None:
        self.data.mocap_pos[self._mocap(gid)] = (0.0, 0.0, _PARK_Z)
        self.model.geom_rgba[gid] = (0.0, 0.0, 0.0, 0.0)
        self.model.geom_group[gid] = _PARK_GROUP

    def _place(self, gid: int, obs: Box | Cylinder) -> None:
        m, d = self.model, self.data
        half_h = obs.height / 2.0
        k = self._mocap(gid)
        m.geom_group[gid] = _OBSTACLE_GROUP
        d.mocap_pos[k] = (obs.center[0], obs.center[1], half_h)
        if isinstance(obs, Box):
            hx, hy = obs.half_size
            d.mocap_quat[k] = (math.cos(obs.yaw / 2), 0.0, 0.0, math.sin(obs.yaw / 2))
            m.geom_size[gid] = (hx, hy, half_h)
            half = (hx, hy, half_h)
        else:
            d.mocap_quat[k] = (1.0, 0.0, 0.0, 0.0)
            m.geom_size[gid] = (obs.radius, half_h, 0.0)
            half = (obs.radius, obs.radius, half_h)
        m.geom_aabb[gid] = (0.0, 0.0, 0.0, *half)
        m.geom_rbound[gid] = math.sqrt(sum(h * h for h in half))
        body = m.geom_bodyid[gid]
        m.bvh_aabb[m.body_bvhadr[body]] = (0.0, 0.0, 0.0, *half)
