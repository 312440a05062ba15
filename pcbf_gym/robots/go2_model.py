"""MJCF for the Unitree Go2, built from primitive geoms, and the scene around it.

The robot is first described as a small tree of frozen specs (:class:`BodySpec`,
:class:`GeomSpec`, ...) by :func:`go2_tree`; :func:`go2_body_xml` writes that tree as an
MJCF ``<body>`` snippet, and :func:`standing_extents_b` runs forward kinematics on the
same tree (so the collision envelope is computed from exactly the geometry that is
rendered). :func:`scene_xml` wraps a world's obstacle geoms and a robot snippet into a
complete model.

Modes:
    ``"kinematic"``: the trunk gets three joints, ``{name}_x`` (slide along world x),
    ``{name}_y`` (slide along world y) and ``{name}_yaw`` (hinge about z), in that order,
    so qpos = (x, y, yaw) is the planar pose. The legs are rigid in the standing pose (no
    joints). The environment writes qpos and runs only ``mj_kinematics`` and
    ``mj_collision`` (plus ``mj_comPos``/``mj_camlight`` for cameras); it never
    integrates dynamics.
    ``"legged"``: the trunk gets a free joint ``{name}_root`` and every leg three hinge
    joints ``{name}_{leg}_{hip|thigh|calf}`` (:data:`~.go2_constants.JOINT_NAMES`
    order) with the Go2's ranges, damping, armature and friction loss; joint angle 0 is
    the straight leg, and the standing angles live in the keyframe
    (:func:`go2_keyframe_xml`). The feet collide with the floor; PD position
    actuators come from :func:`go2_actuators_xml`. The collision box is the same
    standing envelope as in the kinematic mode, fixed to the trunk.

Geom groups and collision bits:
    visual geoms: group 2, ``contype=0 conaffinity=0`` (never collide);
    the collision box: group 3, ``contype=2 conaffinity=1`` (collides with obstacles of
    ``contype=conaffinity=1``, not with itself and not with the floor, which has
    ``contype=conaffinity=4``). The LiDAR's default group mask excludes groups 2 and 3.
    Legged feet: group 2, ``contype=4 conaffinity=0``: they touch the floor only.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pcbf_gym.robots import go2_constants as C
from pcbf_gym.utils.frames import quat_to_mat

__all__ = [
    "COLLISION_BOX_CENTER_B",
    "COLLISION_BOX_HALF_EXTENTS",
    "FOOTPRINT_HALF_EXTENTS",
    "FOOTPRINT_OFFSET_B",
    "IMU_SITE",
    "JOINT_RANGES",
    "LIDAR_SITE",
    "MODES",
    "TORQUE_LIMITS",
    "BodySpec",
    "GeomSpec",
    "Go2Colors",
    "InertialSpec",
    "JointSpec",
    "PDGains",
    "SiteSpec",
    "collision_box_b",
    "go2_actuators_xml",
    "go2_body_xml",
    "go2_keyframe_xml",
    "go2_tree",
    "legged_standing_height",
    "scene_xml",
    "standing_extents_b",
]

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
RGBA = tuple[float, float, float, float]

MODES: tuple[str, ...] = ("kinematic", "legged")
"""Body modes the builder knows (see the module docstring)."""

LIDAR_SITE: str = "lidar"
"""Name of the LiDAR mount site (x forward, y left, z up, at the mount point)."""

IMU_SITE: str = "imu"
"""Name of the IMU site."""

VISUAL_GROUP: int = 2
COLLISION_GROUP: int = 3
SITE_GROUP: int = 4  # hidden in the default viewer/renderer options
_IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
_ROT_Y_90: Quat = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # maps the z axis to x
_ROT_X_90: Quat = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)  # maps the z axis to -y


# ------------------------------------------------------------------------- specs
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
            if len(rgba) != 4 or not all(0.0 <= float(c) <= 1.0 for c in rgba):
                raise ValueError(f"Go2Colors.{name} must be 4 values in [0, 1], got {rgba!r}")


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
    quat: Quat = _IDENTITY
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
    quat: Quat = _IDENTITY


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
        extra_xml: Raw MJCF lines placed in the body (cameras).
        children: Child bodies.
    """

    name: str
    pos: Vec3
    quat: Quat = _IDENTITY
    inertial: InertialSpec | None = None
    joints: tuple[JointSpec, ...] = ()
    geoms: tuple[GeomSpec, ...] = ()
    sites: tuple[SiteSpec, ...] = ()
    extra_xml: tuple[str, ...] = ()
    children: tuple[BodySpec, ...] = field(default_factory=tuple)


# ---------------------------------------------------------------------- rotations
def _quat_y(angle: float) -> Quat:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` rad about y."""
    return (math.cos(angle / 2.0), 0.0, math.sin(angle / 2.0), 0.0)


def _quat_to_mat(q: Sequence[float]) -> np.ndarray:
    """(3, 3) float64 rotation matrix of quaternion (w, x, y, z) (normalised here)."""
    return quat_to_mat(np.asarray(q, dtype=np.float64) / np.linalg.norm(q))


def _mirror(v: Vec3, sx: int, sy: int, flips: tuple[bool, bool, bool]) -> Vec3:
    """Mirror a front-left figure for the leg with hip signs (``sx``, ``sy``)."""
    return (
        v[0] * (sx if flips[0] else 1),
        v[1] * (sy if flips[1] else 1),
        v[2],
    )


# ------------------------------------------------------------------------- tree
def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")


def _leg_joint(prefix: str, part: str, axis: Vec3, rng: tuple[float, float]) -> JointSpec:
    return JointSpec(
        f"{prefix}_{part}",
        "hinge",
        axis,
        rng,
        damping=C.JOINT_DAMPING,
        armature=C.JOINT_ARMATURE,
        frictionloss=C.JOINT_FRICTIONLOSS,
    )


def _pose(legged: bool, angle: float) -> Quat:
    """A leg body's orientation: the standing angle baked in, or 0 behind a joint."""
    return _IDENTITY if legged else _quat_y(angle)


def _calf(prefix: str, sy: int, colors: Go2Colors, legged: bool) -> BodySpec:
    """The calf and foot; rigid at the standing knee angle unless ``legged``."""
    cyl = tuple(
        GeomSpec(None, "cylinder", (r, h), pos, rgba=colors.calf)
        for r, h, pos in C.CALF_COLLISION_CYLINDERS
    )
    foot = GeomSpec(
        f"{prefix}_foot", "sphere", (C.FOOT_RADIUS,), C.FOOT_POS, rgba=colors.foot, foot=legged
    )
    joints = (_leg_joint(prefix, "calf", (0.0, 1.0, 0.0), C.CALF_JOINT_RANGE),) if legged else ()
    return BodySpec(
        name=f"{prefix}_calf",
        pos=C.CALF_OFFSET,
        quat=_pose(legged, C.STANDING_JOINT_ANGLES[2]),
        joints=joints,
        inertial=InertialSpec(
            C.CALF_MASS, _mirror(C.CALF_COM, 1, sy, C.CALF_COM_MIRROR), C.CALF_INERTIA
        ),
        geoms=(*cyl, foot),
    )


def _thigh(prefix: str, sx: int, sy: int, colors: Go2Colors, legged: bool) -> BodySpec:
    """The thigh; rigid at the standing hip-pitch angle unless ``legged``."""
    rng = C.THIGH_JOINT_RANGE_FRONT if sx > 0 else C.THIGH_JOINT_RANGE_REAR
    joints = (_leg_joint(prefix, "thigh", (0.0, 1.0, 0.0), rng),) if legged else ()
    box = GeomSpec(
        None, "box", C.THIGH_COLLISION_BOX_HALF, C.THIGH_COLLISION_BOX_POS, rgba=colors.thigh
    )
    return BodySpec(
        name=f"{prefix}_thigh",
        pos=_mirror(C.THIGH_OFFSET, sx, sy, (False, True, False)),
        quat=_pose(legged, C.STANDING_JOINT_ANGLES[1]),
        inertial=InertialSpec(
            C.THIGH_MASS, _mirror(C.THIGH_COM, sx, sy, C.THIGH_COM_MIRROR), C.THIGH_INERTIA
        ),
        joints=joints,
        geoms=(box,),
        children=(_calf(prefix, sy, colors, legged),),
    )


def _leg(name: str, leg: str, colors: Go2Colors, legged: bool = False) -> BodySpec:
    """The hip body of one leg (with thigh and calf below it)."""
    sx, sy = C.LEG_SIGNS[leg]
    prefix = f"{name}_{leg}"
    hip_geom = GeomSpec(
        None,
        "cylinder",
        (C.HIP_COLLISION_RADIUS, C.HIP_COLLISION_HALF_LENGTH),
        _mirror(C.HIP_COLLISION_POS, sx, sy, (False, True, False)),
        quat=_ROT_X_90,
        rgba=colors.hip,
    )
    return BodySpec(
        name=f"{prefix}_hip",
        pos=_mirror(C.HIP_OFFSET, sx, sy, (True, True, False)),
        quat=_IDENTITY,  # the standing hip angle is 0
        inertial=InertialSpec(
            C.HIP_MASS, _mirror(C.HIP_COM, sx, sy, C.HIP_COM_MIRROR), C.HIP_INERTIA
        ),
        joints=(_leg_joint(prefix, "hip", (1.0, 0.0, 0.0), C.HIP_JOINT_RANGE),) if legged else (),
        geoms=(hip_geom,),
        children=(_thigh(prefix, sx, sy, colors, legged),),
    )


def _trunk_geoms(name: str, colors: Go2Colors, lidar_pos_b: Vec3) -> tuple[GeomSpec, ...]:
    """Visual trunk, head and LiDAR decoration (mast from trunk top to the mount, puck)."""
    geoms = [
        GeomSpec(f"{name}_trunk", "box", C.TRUNK_BOX_HALF, (0.0, 0.0, 0.0), rgba=colors.trunk),
        GeomSpec(
            f"{name}_head",
            "cylinder",
            (C.HEAD_CYLINDER_RADIUS, C.HEAD_CYLINDER_HALF_LENGTH),
            C.HEAD_CYLINDER_POS,
            quat=_ROT_Y_90,
            rgba=colors.head,
        ),
        GeomSpec(
            f"{name}_chin", "sphere", (C.HEAD_SPHERE_RADIUS,), C.HEAD_SPHERE_POS, rgba=colors.head
        ),
    ]
    x, y, z = lidar_pos_b
    top = C.TRUNK_BOX_HALF[2]
    if z - 0.02 > top:  # a mast from the trunk top up to the puck below the mount
        half = (z - 0.02 - top) / 2.0
        geoms.append(
            GeomSpec(
                None,
                "cylinder",
                (0.012, half),
                (x, y, top + half),
                rgba=colors.sensor,
                envelope=False,
            )
        )
    geoms.append(
        GeomSpec(
            f"{name}_lidar_puck",
            "cylinder",
            (0.035, 0.02),
            (x, y, z),
            rgba=colors.sensor,
            envelope=False,
        )
    )
    return tuple(geoms)


def _root_joints(name: str, mode: str) -> tuple[JointSpec, ...]:
    """Planar joints slide x, slide y, hinge yaw (kinematic: qpos = pose), or a free joint."""
    if mode == "legged":
        return (JointSpec(f"{name}_root", "free"),)
    return (
        JointSpec(f"{name}_x", "slide", (1.0, 0.0, 0.0)),
        JointSpec(f"{name}_y", "slide", (0.0, 1.0, 0.0)),
        JointSpec(f"{name}_yaw", "hinge", (0.0, 0.0, 1.0)),
    )


def _validate_vec3(value: Sequence[float], what: str) -> Vec3:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be 3 finite numbers, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _validate_name(name: str) -> None:
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise ValueError(f"name must be an identifier-like string, got {name!r}")


def go2_tree(
    name: str = "go2",
    mode: str = "kinematic",
    *,
    base_height: float = C.STANDING_BASE_HEIGHT,
    lidar_pos_b: Sequence[float] = C.LIDAR_MOUNT_POS_B,
    colors: Go2Colors | None = None,
    floor_clearance: float = C.DEFAULT_FLOOR_CLEARANCE,
    chase_camera: bool = True,
) -> BodySpec:
    """The Go2 as a :class:`BodySpec` tree (see :func:`go2_body_xml` for the arguments).

    Returns:
        The root (trunk) body spec; legs are its children in FR, FL, RR, RL order.

    Raises:
        ValueError: On an unknown mode, a bad name or non-finite/invalid numbers.
    """
    _check_mode(mode)
    _validate_name(name)
    colors = Go2Colors() if colors is None else colors
    lidar = _validate_vec3(lidar_pos_b, "lidar_pos_b")
    if not (math.isfinite(base_height) and base_height > 0.0):
        raise ValueError(f"base_height must be a positive finite height in m, got {base_height!r}")
    standing = tuple(_leg(name, leg, colors) for leg in C.LEG_NAMES)
    visual = BodySpec(
        name, (0.0, 0.0, 0.0), geoms=_trunk_geoms(name, colors, lidar), children=standing
    )
    half, center = _collision_box(visual, base_height, floor_clearance)
    legged = mode == "legged"
    legs = tuple(_leg(name, leg, colors, True) for leg in C.LEG_NAMES) if legged else standing
    box = GeomSpec(
        f"{name}_collision",
        "box",
        tuple(half),
        tuple(center),
        rgba=colors.collision,
        collision=True,
    )
    return BodySpec(
        name=name,
        pos=(0.0, 0.0, float(base_height)),
        inertial=InertialSpec(C.TRUNK_MASS, C.TRUNK_COM, C.TRUNK_INERTIA, C.TRUNK_INERTIA_QUAT),
        joints=_root_joints(name, mode),
        geoms=(*visual.geoms, box),
        sites=(
            SiteSpec(LIDAR_SITE, lidar, 0.01, (0.1, 0.6, 0.9, 1.0)),
            SiteSpec(IMU_SITE, C.IMU_POS, 0.01, (0.9, 0.6, 0.1, 1.0)),
        ),
        extra_xml=(_chase_camera_xml(),) if chase_camera else (),
        children=legs,
    )


# ------------------------------------------------------------ envelope (footprint)
def _geom_half_extents(g: GeomSpec, rot: np.ndarray) -> np.ndarray:
    """Exact (3,) half-extents, m, of the axis-aligned box around a rotated geom.

    ``rot`` is the (3, 3) rotation from the geom frame to the root frame.
    """
    if g.kind == "sphere":
        return np.full(3, g.size[0])
    if g.kind == "box":
        return np.abs(rot) @ np.asarray(g.size, dtype=np.float64)
    if g.kind == "cylinder":
        r, h = g.size
        axis = rot[:, 2]
        return h * np.abs(axis) + r * np.sqrt(np.clip(1.0 - axis**2, 0.0, None))
    raise ValueError(f"unknown geom kind {g.kind!r}")


def _walk(body: BodySpec, rot: np.ndarray, pos: np.ndarray, out: list[np.ndarray]) -> None:
    for g in body.geoms:
        if g.collision or not g.envelope:
            continue
        r = rot @ _quat_to_mat(g.quat)
        c = rot @ np.asarray(g.pos) + pos
        e = _geom_half_extents(g, r)
        out.append(np.stack([c - e, c + e]))
    for child in body.children:
        _walk(child, rot @ _quat_to_mat(child.quat), rot @ np.asarray(child.pos) + pos, out)


def standing_extents_b(tree: BodySpec) -> np.ndarray:
    """Axis-aligned bounds of the robot's envelope geoms in the root body frame.

    Sensor decoration (``envelope=False``) and the collision geom are left out.

    Args:
        tree: Root body spec (its own ``pos``/``quat`` are ignored: root frame).

    Returns:
        (2, 3) float64, m, root (base) frame: row 0 the minimum corner, row 1 the maximum.
    """
    boxes: list[np.ndarray] = []
    _walk(tree, np.eye(3), np.zeros(3), boxes)
    if not boxes:
        raise ValueError("tree has no envelope geoms")
    stacked = np.stack(boxes)
    return np.stack([stacked[:, 0].min(axis=0), stacked[:, 1].max(axis=0)])


def collision_box_b(
    base_height: float = C.STANDING_BASE_HEIGHT,
    floor_clearance: float = C.DEFAULT_FLOOR_CLEARANCE,
) -> tuple[np.ndarray, np.ndarray]:
    """The collision box: the standing footprint, from just above the floor to the top.

    In xy it is the exact bounding rectangle of all envelope geoms (half-extents rounded
    up to the next 0.1 mm); in z it spans from ``floor_clearance`` above the floor to the
    highest envelope geom (the trunk/head top).

    Args:
        base_height: Base height above the floor, m (> floor_clearance).
        floor_clearance: Gap between floor and box bottom, m (>= 0).

    Returns:
        ``(half_extents, center_b)``: each (3,) float64, m, base frame.

    Raises:
        ValueError: If a number is invalid or the clearance leaves no box.
    """
    tree = go2_tree(
        "go2",
        "kinematic",
        base_height=base_height,
        floor_clearance=floor_clearance,
        chase_camera=False,
    )
    box = next(g for g in tree.geoms if g.collision)
    return np.array(box.size), np.array(box.pos)


def _collision_box(
    tree: BodySpec, base_height: float, floor_clearance: float
) -> tuple[np.ndarray, np.ndarray]:
    """See :func:`collision_box_b`; ``tree`` holds the envelope geoms (root frame)."""
    if not (math.isfinite(floor_clearance) and floor_clearance >= 0.0):
        raise ValueError(f"floor_clearance must be >= 0 m, got {floor_clearance!r}")
    lo, hi = standing_extents_b(tree)
    bottom = -float(base_height) + floor_clearance
    if bottom >= hi[2]:
        raise ValueError(
            f"base_height {base_height!r} m with floor_clearance {floor_clearance!r} m leaves "
            "no collision box"
        )
    half_xy = np.ceil((hi[:2] - lo[:2]) / 2.0 * 1e4) / 1e4
    center_xy = (hi[:2] + lo[:2]) / 2.0
    half = np.array([half_xy[0], half_xy[1], (hi[2] - bottom) / 2.0])
    center = np.array([center_xy[0], center_xy[1], (hi[2] + bottom) / 2.0])
    return half, center


_DEFAULT_BOX = collision_box_b()
COLLISION_BOX_HALF_EXTENTS: tuple[float, float, float] = tuple(map(float, _DEFAULT_BOX[0]))
"""(3,) half-extents, m, of the collision box at the default base height 0.27 m."""
COLLISION_BOX_CENTER_B: tuple[float, float, float] = tuple(map(float, _DEFAULT_BOX[1]))
"""(3,) centre, m, base frame, of the collision box at the default base height."""
FOOTPRINT_HALF_EXTENTS: tuple[float, float] = COLLISION_BOX_HALF_EXTENTS[:2]
"""(2,) half-extents (x, y), m, of the footprint rectangle (independent of height)."""
FOOTPRINT_OFFSET_B: tuple[float, float] = COLLISION_BOX_CENTER_B[:2]
"""(2,) centre (x, y), m, base frame, of the footprint rectangle."""


# ------------------------------------------------------------------------- writing
def _fmt(values: Sequence[float] | float) -> str:
    if isinstance(values, (int, float)):
        values = (values,)
    return " ".join(f"{float(v):.10g}" for v in values)


def _geom_xml(g: GeomSpec) -> str:
    name = f'name="{g.name}" ' if g.name else ""
    if g.collision:
        bits = f'group="{COLLISION_GROUP}" contype="2" conaffinity="1"'
    elif g.foot:
        bits = (
            f'group="{VISUAL_GROUP}" contype="4" conaffinity="0" friction="{_fmt(C.FOOT_FRICTION)}"'
        )
    else:
        bits = f'group="{VISUAL_GROUP}" contype="0" conaffinity="0"'
    quat = "" if g.quat == _IDENTITY else f' quat="{_fmt(g.quat)}"'
    return (
        f'<geom {name}type="{g.kind}" size="{_fmt(g.size)}" pos="{_fmt(g.pos)}"{quat} '
        f'rgba="{_fmt(g.rgba)}" {bits}/>'
    )


def _joint_xml(j: JointSpec) -> str:
    if j.kind == "free":
        return f'<freejoint name="{j.name}"/>'
    rng = "" if j.range is None else f' range="{_fmt(j.range)}" limited="true"'
    dyn = "".join(
        f' {k}="{_fmt(v)}"'
        for k, v in (
            ("damping", j.damping),
            ("armature", j.armature),
            ("frictionloss", j.frictionloss),
        )
        if v
    )
    return f'<joint name="{j.name}" type="{j.kind}" axis="{_fmt(j.axis)}"{rng}{dyn}/>'


def _body_xml(b: BodySpec, indent: int) -> list[str]:
    pad = "  " * indent
    quat = "" if b.quat == _IDENTITY else f' quat="{_fmt(b.quat)}"'
    lines = [f'{pad}<body name="{b.name}" pos="{_fmt(b.pos)}"{quat}>']
    inner = pad + "  "
    if b.inertial is not None:
        i = b.inertial
        lines.append(
            f'{inner}<inertial mass="{_fmt(i.mass)}" pos="{_fmt(i.pos)}" '
            f'diaginertia="{_fmt(i.diaginertia)}" quat="{_fmt(i.quat)}"/>'
        )
    lines += [inner + _joint_xml(j) for j in b.joints]
    lines += [inner + _geom_xml(g) for g in b.geoms]
    lines += [
        f'{inner}<site name="{s.name}" pos="{_fmt(s.pos)}" size="{_fmt(s.size)}" '
        f'rgba="{_fmt(s.rgba)}" group="{SITE_GROUP}"/>'
        for s in b.sites
    ]
    lines += [inner + x for x in b.extra_xml]
    for child in b.children:
        lines += _body_xml(child, indent + 1)
    lines.append(f"{pad}</body>")
    return lines


def _look_at_xyaxes(pos: Sequence[float], target: Sequence[float]) -> tuple[float, ...]:
    """MJCF camera ``xyaxes`` for a camera at ``pos`` looking at ``target`` (z up)."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return (*right, *up)


def _chase_camera_xml() -> str:
    pos = (-1.8, -1.2, 1.1)
    xy = _look_at_xyaxes(pos, (0.3, 0.0, -0.1))
    return f'<camera name="chase" mode="trackcom" pos="{_fmt(pos)}" xyaxes="{_fmt(xy)}" fovy="50"/>'


def go2_body_xml(
    name: str = "go2",
    mode: str = "kinematic",
    *,
    base_height: float = C.STANDING_BASE_HEIGHT,
    lidar_pos_b: Sequence[float] = C.LIDAR_MOUNT_POS_B,
    colors: Go2Colors | None = None,
    floor_clearance: float = C.DEFAULT_FLOOR_CLEARANCE,
    chase_camera: bool = True,
) -> str:
    """An MJCF ``<body>`` snippet of the Go2 in the nominal standing pose.

    The snippet goes inside ``<worldbody>`` (see :func:`scene_xml`). Names: root body
    ``{name}``; joints ``{name}_x``, ``{name}_y``, ``{name}_yaw`` (kinematic mode);
    legs ``{name}_{leg}_{hip|thigh|calf}`` for leg in FR, FL, RR, RL; the collision box
    ``{name}_collision``; sites :data:`LIDAR_SITE` and :data:`IMU_SITE`; camera
    ``chase`` (``mode="trackcom"``: follows the robot, fixed world orientation).

    Args:
        name: Root body name and name prefix (identifier characters only).
        mode: ``"kinematic"`` (planar joints, rigid legs) or ``"legged"`` (free joint,
            12 leg joints; add :func:`go2_actuators_xml` and :func:`go2_keyframe_xml`).
        base_height: Base origin height above the floor, m (the body's z).
        lidar_pos_b: (3,) LiDAR mount (site ``lidar``) in the base frame, m.
        colors: Part colours; default a dark grey Go2.
        floor_clearance: Gap between the floor and the collision box bottom, m.
        chase_camera: Whether to add the tracking camera ``chase``.

    Returns:
        The MJCF text (one ``<body>`` element).

    Raises:
        ValueError: On a bad argument (message names it).
    """
    tree = go2_tree(
        name,
        mode,
        base_height=base_height,
        lidar_pos_b=lidar_pos_b,
        colors=colors,
        floor_clearance=floor_clearance,
        chase_camera=chase_camera,
    )
    return "\n".join(_body_xml(tree, 2)) + "\n"


# ------------------------------------------------------------ legged: motors, pose
@dataclass(frozen=True)
class PDGains:
    """Gains of the legged Go2's PD position actuators (one pair for all 12 joints).

    Attributes:
        kp: Stiffness, N m/rad (> 0).
        kd: Damping, N m s/rad (>= 0), on top of the joints' own damping.
    """

    kp: float = 40.0
    kd: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.kp) and self.kp > 0):
            raise ValueError(f"kp must be a finite stiffness > 0 in N m/rad, got {self.kp!r}")
        if not (math.isfinite(self.kd) and self.kd >= 0):
            raise ValueError(f"kd must be a finite damping >= 0 in N m s/rad, got {self.kd!r}")


def _joint_ranges() -> tuple[tuple[float, float], ...]:
    """(12,) joint ranges, rad, in :data:`~.go2_constants.JOINT_NAMES` order."""
    out = []
    for leg in C.LEG_NAMES:
        front = C.LEG_SIGNS[leg][0] > 0
        thigh = C.THIGH_JOINT_RANGE_FRONT if front else C.THIGH_JOINT_RANGE_REAR
        out += [C.HIP_JOINT_RANGE, thigh, C.CALF_JOINT_RANGE]
    return tuple(out)


JOINT_RANGES: tuple[tuple[float, float], ...] = _joint_ranges()
"""(12,) (min, max) joint ranges, rad, in :data:`~.go2_constants.JOINT_NAMES` order."""
TORQUE_LIMITS: tuple[float, ...] = (
    C.TORQUE_LIMIT_HIP,
    C.TORQUE_LIMIT_THIGH,
    C.TORQUE_LIMIT_CALF,
) * 4
"""(12,) motor torque limits, N m, in :data:`~.go2_constants.JOINT_NAMES` order."""


def go2_actuators_xml(name: str = "go2", gains: PDGains | None = None) -> str:
    """The ``<actuator>`` block of the legged Go2: one PD position motor per joint.

    Motor ``{name}_{joint}`` drives joint ``{name}_{joint}`` toward its control (a
    target angle in rad within the joint's range) with torque
    ``kp (target - q) - kd qdot``, clipped to the Go2's torque limits.
    """
    _validate_name(name)
    g = gains or PDGains()
    lines = ["  <actuator>"]
    for joint, rng, tau in zip(C.JOINT_NAMES, JOINT_RANGES, TORQUE_LIMITS, strict=True):
        j = f"{name}_{joint}"
        lines.append(
            f'    <position name="{j}" joint="{j}" kp="{_fmt(g.kp)}" kv="{_fmt(g.kd)}" '
            f'ctrlrange="{_fmt(rng)}" forcerange="{_fmt((-tau, tau))}"/>'
        )
    lines.append("  </actuator>")
    return "\n".join(lines) + "\n"


def legged_standing_height() -> float:
    """Trunk height, m, at which the feet of the standing legs just touch the floor.

    About 0.288 m: with the listed link lengths and foot spheres, the nominal 0.27 m of
    go2_facts.md would put the feet 1.8 cm into the floor and start a simulation with a
    jolt.
    """
    return -float(standing_extents_b(go2_tree(chase_camera=False))[0, 2])


def go2_keyframe_xml(base_height: float | None = None, extra_qpos: Sequence[float] = ()) -> str:
    """The ``<keyframe>`` block with key ``stand``: the standing pose at the origin.

    Args:
        base_height: Trunk height, m; default :func:`legged_standing_height`.
        extra_qpos: qpos of any joints the scene has before the robot's (normally none).
    """
    if base_height is None:
        base_height = legged_standing_height()
    if not (math.isfinite(base_height) and base_height > 0):
        raise ValueError(f"base_height must be a positive finite height in m, got {base_height!r}")
    qpos = (*extra_qpos, 0.0, 0.0, float(base_height), 1.0, 0.0, 0.0, 0.0, *C.STANDING_LEG_QPOS)
    return (
        f'  <keyframe>\n    <key name="stand" qpos="{_fmt(qpos)}" '
        f'ctrl="{_fmt(C.STANDING_LEG_QPOS)}"/>\n  </keyframe>\n'
    )


# --------------------------------------------------------------------------- scene
def scene_xml(
    world_geoms_xml: str,
    robot_xml: str,
    *,
    goal: Sequence[float] = (5.0, 5.0),
    goal_radius: float = 0.5,
    top_center: Sequence[float] = (0.5, 0.5),
    top_height: float = 16.0,
    timestep: float = 0.002,
    offscreen_size: tuple[int, int] = (1280, 960),
    model_name: str = "pcbf_gym_scene",
    extra_xml: str = "",
) -> str:
    """A complete MJCF model: floor, lights, sky, goal marker, cameras, world, robot.

    The floor is an infinite-looking grid plane with ``contype=conaffinity=4`` (robots'
    collision boxes and obstacles ignore it; the LiDAR sees it: group 0). Cameras:
    ``top`` (top-down over ``top_center``) and ``chase`` (from the robot snippet; if the
    snippet has none, a fixed oblique world camera of that name is added).

    Args:
        world_geoms_xml: MJCF ``<geom>`` elements (obstacles) for the world body.
        robot_xml: A robot ``<body>`` snippet, e.g. from :func:`go2_body_xml`.
        goal: (2,) goal position (x, y), m, world frame; marked by site ``goal``.
        goal_radius: Radius of the goal marker disc, m.
        top_center: (2,) world point under the ``top`` camera, m.
        top_height: Height of the ``top`` camera, m.
        timestep: Simulation timestep, s (used only if dynamics is ever stepped).
        offscreen_size: (width, height) of the offscreen buffer, pixels (>= 640 x 480).
        model_name: The MJCF model name.
        extra_xml: MJCF sections after ``<worldbody>`` (e.g. the legged robot's
            :func:`go2_actuators_xml` and :func:`go2_keyframe_xml`).

    Returns:
        The MJCF text, ready for ``mujoco.MjModel.from_xml_string``.

    Raises:
        ValueError: On non-string XML, non-finite numbers or a too small buffer.
    """
    if not all(isinstance(x, str) for x in (world_geoms_xml, robot_xml, extra_xml)):
        raise ValueError("world_geoms_xml, robot_xml and extra_xml must be strings of MJCF")
    gx, gy = _finite_pair(goal, "goal")
    tx, ty = _finite_pair(top_center, "top_center")
    for what, v in (
        ("goal_radius", goal_radius),
        ("top_height", top_height),
        ("timestep", timestep),
    ):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{what} must be a positive finite number, got {v!r}")
    w, h = offscreen_size
    if int(w) < 640 or int(h) < 480:
        raise ValueError(f"offscreen_size must be at least 640 x 480, got {offscreen_size!r}")
    chase = (
        ""
        if 'name="chase"' in robot_xml
        else (
            '    <camera name="chase" pos="-9 -9 7" xyaxes="'
            + _fmt(_look_at_xyaxes((-9, -9, 7), (tx, ty, 0)))
            + '"/>\n'
        )
    )
    top_xy = "1 0 0 0 1 0"
    return f"""<mujoco model="{model_name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_fmt(timestep)}" cone="elliptic" impratio="{_fmt(C.IMPRATIO)}"/>
  <statistic center="{_fmt((tx, ty, 0.5))}" extent="{_fmt(top_height / 2.0)}"/>
  <visual>
    <global offwidth="{int(w)}" offheight="{int(h)}" azimuth="-130" elevation="-25"/>
    <quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <rgba haze="0.15 0.25 0.35 1"/>
  </visual>
  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.4 0.6 0.8"
             rgb2="0 0 0" width="512" height="3072"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.26 0.30"
             rgb2="0.16 0.19 0.22" width="512" height="512" mark="edge"
             markrgb="0.55 0.6 0.65"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"
              reflectance="0.05"/>
  </asset>
  <worldbody>
    <light name="sun" pos="{_fmt((tx, ty, 12.0))}" dir="0 0 -1" directional="true"
           diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1" castshadow="true"/>
    <light name="key" pos="{_fmt((tx, ty, 8.0))}" dir="0.3 0.4 -0.8" directional="true"
           diffuse="0.35 0.35 0.35" specular="0.2 0.2 0.2" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"
          contype="4" conaffinity="4" group="0" friction="{_fmt(C.GROUND_FRICTION)}"/>
    <site name="goal" type="cylinder" pos="{_fmt((gx, gy, 0.003))}"
          size="{_fmt((goal_radius, 0.003))}" rgba="0.1 0.85 0.3 0.35"/>
    <site name="goal_pole" type="cylinder" pos="{_fmt((gx, gy, 0.5))}" size="0.02 0.5"
          rgba="0.1 0.85 0.3 0.9"/>
    <camera name="top" pos="{_fmt((tx, ty, top_height))}" xyaxes="{top_xy}" fovy="45"/>
{chase}{world_geoms_xml}
{robot_xml}  </worldbody>
{extra_xml}</mujoco>
"""


def _finite_pair(value: Sequence[float], what: str) -> tuple[float, float]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be 2 finite numbers (x, y) in m, got {value!r}")
    return float(arr[0]), float(arr[1])
