"""Robot models and bodies: the Go2 model and MJCF writer and the pluggable :class:`RobotBody`."""

from __future__ import annotations

from pcbf_gym.robots.base import Footprint, RobotBody, in_collision
from pcbf_gym.robots.go2_mjcf import go2_body_xml
from pcbf_gym.robots.go2_model import (
    COLLISION_BOX_CENTER_B,
    COLLISION_BOX_HALF_EXTENTS,
    FOOTPRINT_HALF_EXTENTS,
    FOOTPRINT_OFFSET_B,
)
from pcbf_gym.robots.kinematic import KinematicBody, KinematicBodyConfig, arc_step

__all__ = [
    "COLLISION_BOX_CENTER_B",
    "COLLISION_BOX_HALF_EXTENTS",
    "FOOTPRINT_HALF_EXTENTS",
    "FOOTPRINT_OFFSET_B",
    "Footprint",
    "KinematicBody",
    "KinematicBodyConfig",
    "RobotBody",
    "arc_step",
    "go2_body_xml",
    "in_collision",
]
