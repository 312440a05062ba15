"""Frozen specs of a robot body tree: bodies, joints, geoms, sites, cameras, colours.

:func:`~pcbf_gym.robots.go2_model.go2_tree` builds the Go2 from these (the kinematics of
:mod:`~pcbf_gym.robots.go2_model` and the MJCF writer of :mod:`~pcbf_gym.robots.go2_mjcf`
read the same tree). Positions in m, quaternions (w, x, y, z), colours RGBA in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pcbf_gym.utils.checks import finite_vector, require

__all__ = [
    "IDENTITY_QUAT",
    "RGBA",
    "BodySpec",
    "CameraSpec",
    "GeomSpec",
    "Go2Colors",
    "InertialSpec",
    "JointSpec",
    "Quat",
    "SiteSpec",
    "Vec3",
]

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
RGBA = tuple[float, float, float, float]

IDENTITY_QUAT: Quat = (1.0, 0.0, 0.0, 0.0)
"""The identity rotation."""


@dataclass(frozen=True)
class Go2Colors:
    """RGBA colours (each channel in [0, 1]) of the rendered Go2 parts."""

    trunk: RGBA = (0.20, 0.20, 0.22, 1.0)
    head: RGBA = (0.10, 0.10, 0.11, 1.0)
    hip: RGBA = (0.26, 0.26, 0.28, 1.0)
    thigh: RGBA = (0.22, 0.22, 0.24, 1.0)
    calf: RGBA = (0.08, 0.08, 0.09, 1.0)
    foot: RGBA = (0.03, 0.03, 0.03, 1.0)
    sensor: RGBA = (0.12, 0.12, 0.12, 1.0)
    collision: RGBA = (0.90, 0.20, 0.20, 0.25)

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            rgba = getattr(self, name)
            ok = all(0.0 <= c <= 1.0 for c in finite_vector(f"Go2Colors.{name}", rgba, 4))
            require(ok, f"Go2Colors.{name}", rgba, "4 values in [0, 1]")


@dataclass(frozen=True)
class GeomSpec:
    """One primitive geom in its parent body's frame.

    Attributes:
        name: Geom name, or None for an unnamed geom.
        kind: ``"box"`` (size = 3 half-sizes), ``"cylinder"`` (radius, half-length; axis
            = local z) or ``"sphere"`` (radius). Sizes in m.
        size: The MJCF ``size`` values, m.
        pos: Centre in the parent body frame, m.
        quat: Orientation (w, x, y, z) in the parent body frame.
        rgba: Colour.
        collision: True for the collision envelope (group 3, contype 2, conaffinity 1);
            False for a visual geom (group 2, contype 0, conaffinity 0).
        foot: True for a legged foot: visual group 2, touches the floor only
            (contype 4, conaffinity 0), with the foot friction.
        envelope: Whether the geom counts towards the standing envelope (False for
            sensor decoration such as the LiDAR mast).
    """

    name: str | None
    kind: str
    size: tuple[float, ...]
    pos: Vec3
    quat: Quat = IDENTITY_QUAT
    rgba: RGBA = (0.5, 0.5, 0.5, 1.0)
    collision: bool = False
    envelope: bool = True
    foot: bool = False


@dataclass(frozen=True)
class InertialSpec:
    """Mass properties in the body frame.

    Attributes:
        mass: Mass, kg.
        pos: (3,) centre of mass, m.
        diaginertia: (3,) principal moments of inertia, kg m^2.
        quat: Orientation (w, x, y, z) of the principal axes.
    """

    mass: float
    pos: Vec3
    diaginertia: Vec3
    quat: Quat = IDENTITY_QUAT


@dataclass(frozen=True)
class JointSpec:
    """A joint of a body.

    Attributes:
        name: Joint name.
        kind: ``"slide"``, ``"hinge"`` or ``"free"``.
        axis: (3,) axis in the body frame.
        range: Optional (min, max) limits, m (slide) or rad (hinge).
        damping: Viscous damping, N m s/rad (hinge).
        armature: Rotor inertia added to the joint, kg m^2.
        frictionloss: Dry friction, N m.
    """

    name: str
    kind: str
    axis: Vec3 = (0.0, 0.0, 1.0)
    range: tuple[float, float] | None = None
    damping: float = 0.0
    armature: float = 0.0
    frictionloss: float = 0.0


@dataclass(frozen=True)
class SiteSpec:
    """A site (sphere of radius ``size`` m) at ``pos`` in the body frame."""

    name: str
    pos: Vec3
    size: float = 0.01
    rgba: RGBA = (0.9, 0.6, 0.1, 1.0)


@dataclass(frozen=True)
class CameraSpec:
    """A camera in its body's frame.

    Attributes:
        name: Camera name.
        mode: MJCF camera mode (``"trackcom"``: follows the body, fixed orientation).
        pos: (3,) position in the body frame, m.
        xyaxes: (6,) its x and y axes (right, up) in the body frame.
        fovy: Vertical field of view, degrees.
    """

    name: str
    mode: str
    pos: Vec3
    xyaxes: tuple[float, ...]
    fovy: float


@dataclass(frozen=True)
class BodySpec:
    """A body and its subtree.

    Attributes:
        name: Body name.
        pos: (3,) origin in the parent body frame, m.
        quat: Orientation (w, x, y, z) in the parent body frame.
        inertial: Mass properties (None: MuJoCo infers them from geoms).
        joints: Joints, applied in order.
        geoms: Geoms in this body's frame.
        sites: Sites in this body's frame.
        cameras: Cameras in this body's frame.
        children: Child bodies.
    """

    name: str
    pos: Vec3
    quat: Quat = IDENTITY_QUAT
    inertial: InertialSpec | None = None
    joints: tuple[JointSpec, ...] = ()
    geoms: tuple[GeomSpec, ...] = ()
    sites: tuple[SiteSpec, ...] = ()
    cameras: tuple[CameraSpec, ...] = ()
    children: tuple[BodySpec, ...] = field(default_factory=tuple)
