"""The safety filter as a runtime for a real robot (a Unitree Go2, or any ROS 2 robot).

- :mod:`pcbf_gym.deploy.core`: :class:`FilterCore`, scans and commands in, safe
  commands and a status out; no transport.
- :mod:`pcbf_gym.deploy.config`: :class:`CoreConfig`, :class:`NodeConfig` (YAML).
- :mod:`pcbf_gym.deploy.pointcloud2`: ``sensor_msgs/PointCloud2`` buffers to points.
- :mod:`pcbf_gym.deploy.messages` and :mod:`pcbf_gym.deploy.node`: the CycloneDDS node
  (``pcbf-filter-node``), with the ``deploy`` extra.
- :mod:`pcbf_gym.deploy.policy_meta`, :mod:`pcbf_gym.deploy.onnx_export` and
  :mod:`pcbf_gym.deploy.policy_stage`: trained policies as ONNX models (normaliser
  folded in, metadata) and the optional stage that turns a goal and the cloud into the
  filter's input command (onnxruntime); with the ``deploy`` extra.
- :mod:`pcbf_gym.deploy.replay` and :mod:`pcbf_gym.deploy.recorder`: recorded bags
  through the core offline, and MCAP logs of the core's inputs, outputs and status
  (rosbags); with the ``deploy`` extra.

The names below load on first use, so that a DDS process that needs only the messages
and the codec (a LiDAR replayer, say) does not import the filter.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["CoreConfig", "CoreStatus", "FilterCore", "NodeConfig"]

_HOMES = {
    "CoreConfig": "pcbf_gym.deploy.config",
    "NodeConfig": "pcbf_gym.deploy.config",
    "CoreStatus": "pcbf_gym.deploy.core",
    "FilterCore": "pcbf_gym.deploy.core",
}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'pcbf_gym.deploy' has no attribute {name!r}")
