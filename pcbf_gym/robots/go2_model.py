"""The Unitree Go2 as primitive geoms: body specs, kinematics, collision envelope.

The robot is described as a small tree of frozen specs (:class:`BodySpec`,
:class:`GeomSpec`, ... of :mod:`~pcbf_gym.robots.go2_specs`) by
:func:`go2_tree`; :func:`standing_extents_b` runs forward
kinematics on that tree and :func:`collision_box_b` derives the collision box from it,
and :func:`~pcbf_gym.robots.go2_mjcf.go2_body_xml` writes the same tree as an MJCF
``<body>`` snippet (so the collision envelope is computed from exactly the geometry that
is rendered). The task scene around the robot is
:func:`~pcbf_gym.envs.scene_xml.scene_xml`.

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
    (:func:`~.go2_mjcf.go2_keyframe_xml`). The feet collide with the floor; PD position
    actuators come from :func:`~.go2_mjcf.go2_actuators_xml`. The collision box is the same
    standing envelope as in the kinematic mode, fixed to the trunk.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.go2_specs import (
    IDENTITY_QUAT,
    BodySpec,
    CameraSpec,
    GeomSpec,
    Go2Colors,
    InertialSpec,
    JointSpec,
    Quat,
    SiteSpec,
    Vec3,
)
from pcbf_gym.utils.checks import finite_vector, nonnegative, one_of, positive, require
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
    "PDGains",
    "check_name",
    "collision_box_b",
    "go2_tree",
    "legged_standing_height",
    "look_at_xyaxes",
    "standing_extents_b",
]

MODES: tuple[str, ...] = ("kinematic", "legged")
"""Body modes the builder knows (see the module docstring)."""

LIDAR_SITE: str = "lidar"
"""Name of the LiDAR mount site (x forward, y left, z up, at the mount point)."""

IMU_SITE: str = "imu"
"""Name of the IMU site."""

_ROT_Y_90: Quat = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # maps the z axis to x
_ROT_X_90: Quat = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)  # maps the z axis to -y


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


def look_at_xyaxes(pos: Sequence[float], target: Sequence[float]) -> tuple[float, ...]:
    """MJCF camera ``xyaxes`` (6,) for a camera at ``pos`` looking at ``target`` (z up)."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return (*right, *up)


# ------------------------------------------------------------------------- tree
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
    return IDENTITY_QUAT if legged else _quat_y(angle)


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
        quat=IDENTITY_QUAT,  # the standing hip angle is 0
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


def _chase_camera() -> CameraSpec:
    pos = (-1.8, -1.2, 1.1)
    return CameraSpec("chase", "trackcom", pos, look_at_xyaxes(pos, (0.3, 0.0, -0.1)), 50.0)


def check_name(name: str) -> str:
    """``name`` if it can prefix MJCF element names (identifier characters only)."""
    ok = isinstance(name, str) and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) is not None
    require(ok, "name", name, "an identifier-like string")
    return name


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
    """The Go2 as a :class:`BodySpec` tree (arguments: :func:`~.go2_mjcf.go2_body_xml`).

    Returns:
        The root (trunk) body spec; legs are its children in FR, FL, RR, RL order.

    Raises:
        ValueError: On an unknown mode, a bad name or non-finite/invalid numbers.
    """
    one_of("mode", mode, MODES)
    check_name(name)
    colors = Go2Colors() if colors is None else colors
    lidar = finite_vector("lidar_pos_b", lidar_pos_b, 3, "m")
    positive("base_height", base_height)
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
        cameras=(_chase_camera(),) if chase_camera else (),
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
    nonnegative("floor_clearance", floor_clearance)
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
        positive("kp", self.kp)
        nonnegative("kd", self.kd)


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


def legged_standing_height() -> float:
    """Trunk height, m, at which the feet of the standing legs just touch the floor.

    About 0.288 m: with the listed link lengths and foot spheres, the nominal 0.27 m of
    Unitree's description would put the feet 1.8 cm into the floor and start a simulation with a
    jolt.
    """
    return -float(standing_extents_b(go2_tree(chase_camera=False))[0, 2])
