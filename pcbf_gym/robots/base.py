"""The pluggable robot part of an environment: :class:`RobotBody`.

An environment owns the MuJoCo model and data; a robot body contributes its MJCF
snippet (:meth:`RobotBody.xml`), binds to the compiled model (:meth:`RobotBody.bind`),
and turns a body-frame velocity command into motion over one control period
(:meth:`RobotBody.apply`). The kinematic Go2 (:class:`~pcbf_gym.robots.kinematic.KinematicBody`)
is one implementation; a legged body with a locomotion policy can replace it.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["BoundBody", "Footprint", "RobotBody", "in_collision"]


@dataclass(frozen=True)
class Footprint:
    """The robot's footprint rectangle in the body frame.

    Attributes:
        half_extents: (hx, hy), m: half length and half width of the rectangle.
        offset_b: (ox, oy), m, body frame: centre of the rectangle.
    """

    half_extents: tuple[float, float]
    offset_b: tuple[float, float]

    def __post_init__(self) -> None:
        if len(self.half_extents) != 2 or not all(float(h) > 0 for h in self.half_extents):
            raise ValueError(f"half_extents must be 2 positive lengths, got {self.half_extents!r}")
        if len(self.offset_b) != 2 or not np.all(np.isfinite(self.offset_b)):
            raise ValueError(f"offset_b must be 2 finite numbers, got {self.offset_b!r}")


def in_collision(model: mujoco.MjModel, data: mujoco.MjData, robot_geom_ids: Sequence[int]) -> bool:
    """Whether a robot geom touches or penetrates a non-robot geom.

    Reads the contacts of the last ``mujoco.mj_collision`` (or ``mj_forward``/``mj_step``).
    A contact counts when exactly one of its two geoms is a robot geom and its signed
    distance is ``<= 0`` (touching or penetrating). Contacts the model generates inside a
    positive geom margin (``dist > 0``) do not count.

    Args:
        model: The compiled model.
        data: Its data, after collision detection.
        robot_geom_ids: (G,) int geom ids of the robot.

    Returns:
        True iff at least one such contact exists.

    Raises:
        ValueError: If a geom id is out of range.
    """
    ids = np.asarray(robot_geom_ids, dtype=np.int64).reshape(-1)
    if ids.size and (ids.min() < 0 or ids.max() >= model.ngeom):
        raise ValueError(f"robot_geom_ids must lie in [0, {model.ngeom}), got {ids.tolist()}")
    mask = np.zeros(model.ngeom, dtype=bool)
    mask[ids] = True
    return _in_collision_mask(data, mask)


def _in_collision_mask(data: mujoco.MjData, robot_mask: np.ndarray) -> bool:
    """:func:`in_collision` with a precomputed (ngeom,) bool robot mask."""
    if data.ncon == 0:
        return False
    contact = data.contact
    cross = robot_mask[contact.geom1] != robot_mask[contact.geom2]
    return bool(np.any(cross & (contact.dist <= 0.0)))


class RobotBody(abc.ABC):
    """A robot that an environment can build, pose and drive with (vx, vy, wz) commands.

    Lifecycle: ``xml()`` -> compile the scene -> ``bind(model, data)`` ->
    ``reset(pose, rng)`` -> ``apply(command_b, duration, rng)`` each control period.
    After ``reset`` and ``apply`` the data's kinematics and contacts are current.
    """

    @abc.abstractmethod
    def xml(self) -> str:
        """The robot's MJCF ``<body>`` snippet (goes inside ``<worldbody>``)."""

    @abc.abstractmethod
    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Look up the robot's joints, geoms and sites in a compiled model, once."""

    @abc.abstractmethod
    def reset(self, pose: Sequence[float], rng: np.random.Generator | None = None) -> None:
        """Place the robot at planar ``pose`` (x m, y m, yaw rad; world), at rest."""

    @abc.abstractmethod
    def apply(
        self,
        command_b: Sequence[float],
        duration: float,
        rng: np.random.Generator | None = None,
    ) -> None:
        """Drive with ``command_b`` (vx m/s, vy m/s, wz rad/s; body frame) for ``duration`` s."""

    @property
    @abc.abstractmethod
    def pose(self) -> np.ndarray:
        """(3,) float64 planar pose (x m, y m, yaw rad in [-pi, pi)), world frame."""

    @property
    @abc.abstractmethod
    def velocity_b(self) -> np.ndarray:
        """(3,) float64 current velocity (vx m/s, vy m/s, wz rad/s), body frame."""

    @property
    @abc.abstractmethod
    def geom_ids(self) -> np.ndarray:
        """(G,) int32 ids of all the robot's geoms (visual and collision)."""

    @property
    @abc.abstractmethod
    def root_body(self) -> str:
        """Name of the robot's root (base) body: the body frame of sensors."""

    @property
    @abc.abstractmethod
    def sensor_site(self) -> str:
        """Name of the LiDAR mount site."""

    @property
    @abc.abstractmethod
    def footprint(self) -> Footprint:
        """The footprint rectangle (body frame) used for collision and clearance."""

    @abc.abstractmethod
    def in_collision(self) -> bool:
        """Whether the robot currently touches an obstacle (see :func:`in_collision`)."""

    def scene_extra_xml(self) -> str:
        """MJCF sections the robot needs after ``<worldbody>`` (motors, keyframes)."""
        return ""

    @property
    def timestep(self) -> float | None:
        """Physics step the robot needs, s (None: the scene's default)."""
        return None

    def fell(self) -> bool:
        """Whether the robot has fallen (a body that cannot fall: never)."""
        return False


class BoundBody(RobotBody):
    """A :class:`RobotBody` that keeps the model and data it was bound to.

    Subclasses set ``_footprint`` in ``__init__`` and end ``bind`` with :meth:`_attach`.
    The robot's collision box is the geom ``{root_body}_collision``; contacts of the box
    (``box_contacts_only``) or of any of the robot's geoms count as collisions.
    """

    _model: mujoco.MjModel | None = None
    _data: mujoco.MjData | None = None
    _footprint: Footprint
    box_contacts_only: bool = False

    @staticmethod
    def _root_geoms(model: mujoco.MjModel, body: int) -> np.ndarray:
        """(G,) int32 ids of the geoms of ``body``'s kinematic tree."""
        return np.flatnonzero(model.body_rootid[model.geom_bodyid] == body).astype(np.int32)

    def _attach(self, model: mujoco.MjModel, data: mujoco.MjData, body: int) -> None:
        """Keep ``model`` and ``data``; find the geoms of root ``body`` and the box."""
        self._geom_ids = self._root_geoms(model, body)
        name = f"{self.root_body}_collision"
        self._box = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name))
        counted = [self._box] if self.box_contacts_only else self._geom_ids
        self._mask = np.zeros(model.ngeom, dtype=bool)
        self._mask[np.asarray(counted, dtype=np.int64)] = True
        self._model, self._data = model, data

    def _bound(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if self._model is None or self._data is None:
            raise RuntimeError(f"{type(self).__name__} is not bound; call bind(model, data) first")
        return self._model, self._data

    @property
    def footprint(self) -> Footprint:
        """The footprint rectangle, body frame."""
        return self._footprint

    @property
    def geom_ids(self) -> np.ndarray:
        """(G,) int32 ids of every geom of the robot (after ``bind``)."""
        self._bound()
        return self._geom_ids.copy()

    @property
    def collision_geom_id(self) -> int:
        """Id of the collision box geom (after ``bind``)."""
        self._bound()
        return self._box

    def in_collision(self) -> bool:
        """Whether a collision geom touches or penetrates another geom (dist <= 0)."""
        _, d = self._bound()
        return _in_collision_mask(d, self._mask)
