"""Unitree Go2 figures: masses, inertias, joint ranges and geometry.

The numbers restate the public Go2 description (Unitree's URDF as converted for MuJoCo,
BSD-3-Clause, copyright Unitree Robotics). This module
holds data only; :mod:`pcbf_gym.robots.go2_model` builds the MJCF from it.

Units: m, kg, kg m^2, rad, N m. Frames: x forward, y left, z up. Leg-relative figures
are given for the front-left (FL) leg; :data:`LEG_SIGNS` says how they mirror. A figure
written ``+-`` in the source mirrors; a figure written without a sign does not. The
``*_MIRROR`` tuples name, per axis (x, y, z), whether a figure flips sign for rear legs
(x) and for right legs (y).

Leg order: :data:`LEG_NAMES` = ("FR", "FL", "RR", "RL"), the order most Go2 controllers
use; every 12-vector in this package (joint angles, actuators) is ordered leg-major in
this order and (hip, thigh, calf) within a leg.
"""

from __future__ import annotations

__all__ = [
    "CALF_COLLISION_CYLINDERS",
    "CALF_COM",
    "CALF_COM_MIRROR",
    "CALF_INERTIA",
    "CALF_JOINT_RANGE",
    "CALF_MASS",
    "CALF_OFFSET",
    "DEFAULT_FLOOR_CLEARANCE",
    "FOOT_FRICTION",
    "FOOT_POS",
    "FOOT_RADIUS",
    "GROUND_FRICTION",
    "HEAD_CYLINDER_HALF_LENGTH",
    "HEAD_CYLINDER_POS",
    "HEAD_CYLINDER_RADIUS",
    "HEAD_SPHERE_POS",
    "HEAD_SPHERE_RADIUS",
    "HIP_COLLISION_HALF_LENGTH",
    "HIP_COLLISION_POS",
    "HIP_COLLISION_RADIUS",
    "HIP_COM",
    "HIP_COM_MIRROR",
    "HIP_INERTIA",
    "HIP_JOINT_RANGE",
    "HIP_MASS",
    "HIP_OFFSET",
    "IMPRATIO",
    "IMU_POS",
    "JOINT_ARMATURE",
    "JOINT_DAMPING",
    "JOINT_FRICTIONLOSS",
    "JOINT_NAMES",
    "LEG_JOINTS",
    "LEG_NAMES",
    "LEG_SIGNS",
    "LIDAR_MOUNT_POS_B",
    "NOMINAL_SIZE",
    "NOMINAL_TOTAL_MASS",
    "STANDING_BASE_HEIGHT",
    "STANDING_JOINT_ANGLES",
    "STANDING_LEG_QPOS",
    "THIGH_COLLISION_BOX_HALF",
    "THIGH_COLLISION_BOX_POS",
    "THIGH_COM",
    "THIGH_COM_MIRROR",
    "THIGH_INERTIA",
    "THIGH_JOINT_RANGE_FRONT",
    "THIGH_JOINT_RANGE_REAR",
    "THIGH_MASS",
    "THIGH_OFFSET",
    "TORQUE_LIMIT_CALF",
    "TORQUE_LIMIT_HIP",
    "TORQUE_LIMIT_THIGH",
    "TRUNK_BOX_HALF",
    "TRUNK_COM",
    "TRUNK_INERTIA",
    "TRUNK_INERTIA_QUAT",
    "TRUNK_MASS",
]

Vec3 = tuple[float, float, float]

# ----------------------------------------------------------------------------- legs
LEG_NAMES: tuple[str, str, str, str] = ("FR", "FL", "RR", "RL")
"""Leg order (front-right, front-left, rear-right, rear-left)."""

LEG_SIGNS: dict[str, tuple[int, int]] = {"FR": (1, -1), "FL": (1, 1), "RR": (-1, -1), "RL": (-1, 1)}
"""Per leg: (sign of x, sign of y) of its hip relative to the base."""

LEG_JOINTS: tuple[str, str, str] = ("hip", "thigh", "calf")
"""Joint order within a leg: hip (abduction, axis x), thigh (axis y), calf/knee (axis y)."""

JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEG_NAMES for j in LEG_JOINTS)
"""The 12 leg joints, ``FR_hip, FR_thigh, FR_calf, FL_hip, ..., RL_calf``."""

# ------------------------------------------------------------------- standing pose
STANDING_BASE_HEIGHT: float = 0.27
"""Base (trunk origin) height above the floor in the nominal standing pose, m."""

STANDING_JOINT_ANGLES: Vec3 = (0.0, 0.9, -1.8)
"""Nominal standing (hip, thigh, calf) angles of every leg, rad."""

STANDING_LEG_QPOS: tuple[float, ...] = STANDING_JOINT_ANGLES * 4
"""(12,) standing joint angles, rad, in :data:`JOINT_NAMES` order."""

NOMINAL_SIZE: Vec3 = (0.70, 0.31, 0.40)
"""Approximate standing size (length, width, height), m (reference figure only)."""

NOMINAL_TOTAL_MASS: float = 15.0
"""Approximate total mass, kg (reference figure; the sum of the parts is 15.21 kg)."""

# --------------------------------------------------------------------------- trunk
TRUNK_MASS: float = 6.921
TRUNK_COM: Vec3 = (0.021112, 0.0, -0.005366)
TRUNK_INERTIA: Vec3 = (0.107027, 0.0980771, 0.0244531)
"""Principal moments of inertia of the trunk, kg m^2."""
TRUNK_INERTIA_QUAT: tuple[float, float, float, float] = (
    -0.000543471,
    0.713435,
    -0.00173769,
    0.700719,
)
"""Orientation (w, x, y, z) of the trunk's principal inertia axes in the base frame."""
TRUNK_BOX_HALF: Vec3 = (0.1881, 0.04675, 0.057)
"""Trunk box half-sizes, m, centred at the base origin."""
HEAD_CYLINDER_RADIUS: float = 0.05
HEAD_CYLINDER_HALF_LENGTH: float = 0.045
HEAD_CYLINDER_POS: Vec3 = (0.285, 0.0, 0.01)
"""Head cylinder centre in the base frame, m (our model points its axis along x)."""
HEAD_SPHERE_RADIUS: float = 0.047
HEAD_SPHERE_POS: Vec3 = (0.293, 0.0, -0.06)
IMU_POS: Vec3 = (-0.02557, 0.0, 0.04232)
"""IMU site in the base frame, m."""

# ----------------------------------------------------------------------------- hip
HIP_OFFSET: Vec3 = (0.1934, 0.0465, 0.0)
"""FL hip body origin in the base frame, m; x flips for rear legs, y for right legs."""
HIP_JOINT_RANGE: tuple[float, float] = (-1.0472, 1.0472)
HIP_MASS: float = 0.678
HIP_COM: Vec3 = (-0.0054, 0.00194, -0.000105)
"""FL hip centre of mass in the hip frame, m (mirrors per :data:`HIP_COM_MIRROR`)."""
HIP_COM_MIRROR: tuple[bool, bool, bool] = (True, True, False)
HIP_INERTIA: Vec3 = (0.00088403, 0.000596003, 0.000479967)
HIP_COLLISION_RADIUS: float = 0.046
HIP_COLLISION_HALF_LENGTH: float = 0.02
HIP_COLLISION_POS: Vec3 = (0.0, 0.08, 0.0)
"""FL hip cylinder centre in the hip frame, m (axis along y; y flips for right legs)."""

# --------------------------------------------------------------------------- thigh
THIGH_OFFSET: Vec3 = (0.0, 0.0955, 0.0)
"""FL thigh body origin in the hip frame, m (y flips for right legs)."""
THIGH_JOINT_RANGE_FRONT: tuple[float, float] = (-1.5708, 3.4907)
THIGH_JOINT_RANGE_REAR: tuple[float, float] = (-0.5236, 4.5379)
THIGH_MASS: float = 1.152
THIGH_COM: Vec3 = (-0.00374, -0.0223, -0.0327)
THIGH_COM_MIRROR: tuple[bool, bool, bool] = (False, True, False)
THIGH_INERTIA: Vec3 = (0.00594973, 0.00584149, 0.000878787)
THIGH_COLLISION_BOX_HALF: Vec3 = (0.017, 0.01225, 0.1065)
THIGH_COLLISION_BOX_POS: Vec3 = (0.0, 0.0, -0.1065)

# ---------------------------------------------------------------------------- calf
CALF_OFFSET: Vec3 = (0.0, 0.0, -0.213)
"""Calf body origin in the thigh frame, m."""
CALF_JOINT_RANGE: tuple[float, float] = (-2.7227, -0.83776)
CALF_MASS: float = 0.241352
CALF_COM: Vec3 = (0.00629595, -0.000622121, -0.141417)
CALF_COM_MIRROR: tuple[bool, bool, bool] = (False, True, False)
CALF_INERTIA: Vec3 = (0.0014901, 0.00146356, 5.31397e-05)
CALF_COLLISION_CYLINDERS: tuple[tuple[float, float, Vec3], ...] = (
    (0.012, 0.06, (0.008, 0.0, -0.06)),
    (0.011, 0.0325, (0.02, 0.0, -0.148)),
)
"""Calf cylinders as (radius, half-length, centre in the calf frame), m; axes along z."""
FOOT_RADIUS: float = 0.022
FOOT_POS: Vec3 = (-0.002, 0.0, -0.213)
"""Foot sphere centre in the calf frame, m."""

# ------------------------------------------------------------ actuation and contact
TORQUE_LIMIT_HIP: float = 23.7
TORQUE_LIMIT_THIGH: float = 23.7
TORQUE_LIMIT_CALF: float = 45.43
JOINT_DAMPING: float = 2.0
JOINT_ARMATURE: float = 0.01
JOINT_FRICTIONLOSS: float = 0.2
FOOT_FRICTION: float = 0.8
GROUND_FRICTION: float = 0.6
IMPRATIO: float = 100.0
"""Impedance ratio (with an elliptic friction cone) that reduces foot slip in MuJoCo."""

# ---------------------------------------------------------------- sensors, envelope
LIDAR_MOUNT_POS_B: Vec3 = (0.0, 0.0, 0.25)
"""Default LiDAR origin in the base frame, m (the paper's simulation: 0.25 m above)."""
DEFAULT_FLOOR_CLEARANCE: float = 0.01
"""Gap between the floor and the bottom of the robot's collision box, m."""
