"""The safety filter as a runtime for a real robot (a Unitree Go2, or any ROS 2 robot).

- :mod:`pcbf_gym.deploy.core`: :class:`FilterCore`, scans and commands in, safe
  commands and a status out; no transport.
- :mod:`pcbf_gym.deploy.config`: :class:`CoreConfig`, :class:`NodeConfig` (YAML).
- :mod:`pcbf_gym.deploy.pointcloud2`: ``sensor_msgs/PointCloud2`` buffers to points.
- :mod:`pcbf_gym.deploy.messages` and :mod:`pcbf_gym.deploy.node`: the CycloneDDS node
  (``pcbf-filter-node``), with the ``deploy`` extra; imported only when used.
"""

from pcbf_gym.deploy.config import CoreConfig, NodeConfig
from pcbf_gym.deploy.core import CoreStatus, FilterCore

__all__ = ["CoreConfig", "CoreStatus", "FilterCore", "NodeConfig"]
