"""Gymnasium wrappers: the Vessel safety filter, Mariner subgoals, global waypoints."""

from pcbf_gym.wrappers.cloud_source import CloudSource
from pcbf_gym.wrappers.global_waypoints import GlobalWaypoints
from pcbf_gym.wrappers.mariner_subgoal import MarinerSubgoal, MarinerSubgoalConfig
from pcbf_gym.wrappers.safety_filter import SafetyFilterConfig, VesselSafetyFilter
from pcbf_gym.wrappers.safety_filter_vec import VesselSafetyFilterVec

__all__ = [
    "CloudSource",
    "GlobalWaypoints",
    "MarinerSubgoal",
    "MarinerSubgoalConfig",
    "SafetyFilterConfig",
    "VesselSafetyFilter",
    "VesselSafetyFilterVec",
]
