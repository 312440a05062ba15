"""Gymnasium wrappers: the Vessel safety filter, Mariner subgoals, global waypoints, CMDP steps."""

from pcbf_gym.wrappers.cloud_source import CloudSource
from pcbf_gym.wrappers.cmdp import CMDPStep, CMDPStepVec
from pcbf_gym.wrappers.global_waypoints import GlobalWaypoints
from pcbf_gym.wrappers.mariner_subgoal import MarinerSubgoal, MarinerSubgoalConfig
from pcbf_gym.wrappers.mariner_subgoal_vec import MarinerSubgoalVec
from pcbf_gym.wrappers.safety_filter import SafetyFilterConfig, VesselSafetyFilter
from pcbf_gym.wrappers.safety_filter_vec import VesselSafetyFilterVec
from pcbf_gym.wrappers.sensor_faults import FrozenScan

__all__ = [
    "CMDPStep",
    "CMDPStepVec",
    "CloudSource",
    "FrozenScan",
    "GlobalWaypoints",
    "MarinerSubgoal",
    "MarinerSubgoalConfig",
    "MarinerSubgoalVec",
    "SafetyFilterConfig",
    "VesselSafetyFilter",
    "VesselSafetyFilterVec",
]
