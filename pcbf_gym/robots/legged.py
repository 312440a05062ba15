"""The legged Go2 as a :class:`~pcbf_gym.robots.base.RobotBody`, walking on a policy.

A locomotion policy turns each ``(vx, vy, wz)`` command into joint targets.

Each :meth:`LeggedBody.apply` runs the policy at its own rate (``control_dt`` of the
:class:`~pcbf_gym.robots.legged_control.LeggedControlConfig`, 50 Hz, the policy-facing
part of the locomotion task it was trained on) over MuJoCo physics steps of ``sim_dt``;
the navigation env's command is held meanwhile, and the command the policy sees ramps
toward it within the task's acceleration limits (``max_lin_accel``, ``max_yaw_accel``),
as in training. The LiDAR site is on the
trunk, so trunk roll and pitch tilt the scan. A fall (trunk below ``fall_height`` or
tilted beyond ``fall_tilt``) is reported by :meth:`fell`. Contacts with obstacles are
those of the trunk-fixed collision box (the kinematic body's standing envelope); the
feet touching the floor are not collisions.

The policy is an exported ``.npz``
(:class:`~pcbf_gym.robots.legged_policy.LocomotionPolicy`): by default the one trained by
this project and shipped with the package
(:func:`~pcbf_gym.robots.legged_policy.packaged_policy_path`; its tracking figures are in
``docs/locomotion.md``), or any file that ``policy`` names.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots import go2_mjcf, go2_model
from pcbf_gym.robots.base import BoundBody, Footprint
from pcbf_gym.robots.legged_control import LeggedControlConfig, fallen, ramp_command
from pcbf_gym.robots.legged_policy import (
    LocomotionPolicy,
    packaged_policy_path,
    policy_observation,
)
from pcbf_gym.utils.checks import ConfigError, require

__all__ = ["LeggedBody", "LeggedBodyConfig"]

_STANDING = np.asarray(C.STANDING_LEG_QPOS)
_LOW, _HIGH = np.asarray(go2_model.JOINT_RANGES).T


@dataclass(frozen=True)
class LeggedBodyConfig:
    """The legged body.

    Attributes:
        policy: Path of an exported locomotion policy (``.npz``); empty for the
            packaged one.
        control: What the policy was trained with (rates, gains, action scale, command
            acceleration limits, fall thresholds): the ``control`` of its
            :class:`~pcbf_gym.locomotion.config.LocomotionConfig`.
    """

    policy: str = ""
    control: LeggedControlConfig = field(default_factory=LeggedControlConfig)

    def __post_init__(self) -> None:
        if isinstance(self.control, Mapping):
            from pcbf_gym.config import from_dict

            object.__setattr__(
                self, "control", from_dict(LeggedControlConfig, self.control, _where="control")
            )
        require(isinstance(self.policy, str), "legged.policy", self.policy, "a path string")
        # exactly: a whole task (a subclass) would carry its sampling and rewards along
        require(type(self.control) is LeggedControlConfig, "legged.control", self.control,
                "a LeggedControlConfig or a mapping (of a task, its .control)")  # fmt: skip


class LeggedBody(BoundBody):
    """The 12-joint Go2 driven by a locomotion policy (see the module docstring).

    Raises:
        ConfigError: If the named policy file does not exist.
    """

    name = "go2"
    box_contacts_only = True  # the feet on the floor do not count

    def __init__(self, config: LeggedBodyConfig | None = None) -> None:
        self.config = config or LeggedBodyConfig()
        if self.config.policy and not Path(self.config.policy).is_file():
            raise ConfigError(f"legged.policy {self.config.policy!r} is not a file")
        self.policy = LocomotionPolicy(self.config.policy or packaged_policy_path())
        half = go2_model.COLLISION_BOX_HALF_EXTENTS
        self._footprint = Footprint((half[0], half[1]), go2_model.FOOTPRINT_OFFSET_B)
        self._action = np.zeros(12)
        self._command = np.zeros(3)  # what the policy sees, ramping to the env's command

    # -- building and binding
    def xml(self) -> str:
        """The Go2 ``<body>`` snippet in legged mode."""
        return go2_mjcf.go2_body_xml(self.name, "legged")

    def scene_extra_xml(self) -> str:
        """PD motors with the task's gains and the standing keyframe."""
        ctl = self.config.control
        gains = go2_model.PDGains(ctl.kp, ctl.kd)
        return go2_mjcf.go2_actuators_xml(self.name, gains) + go2_mjcf.go2_keyframe_xml()

    @property
    def timestep(self) -> float:
        """The task's physics step, s."""
        return self.config.control.sim_dt

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Check the model (free joint first, 12 motors) and find the robot's geoms."""
        trunk = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.name)
        if trunk < 0 or model.nu != 12 or model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError("model was not built from this body's xml() and scene_extra_xml()")
        self._trunk = int(trunk)
        self._attach(model, data, trunk)

    # -- driving
    def reset(self, pose: Sequence[float], rng: np.random.Generator | None = None) -> None:
        """Stand at planar ``pose`` (x, y, yaw; world), at rest."""
        m, d = self._bound()
        p = np.asarray(pose, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"pose must be 3 finite numbers (x, y, yaw), got {pose!r}")
        # not mj_resetDataKeyframe: it would also move the mocap obstacles of the world
        d.qpos[:], d.ctrl[:] = m.key_qpos[0], m.key_ctrl[0]
        d.qvel[:] = d.qacc_warmstart[:] = 0.0
        d.qpos[:2] = p[:2]
        d.qpos[3:7] = (math.cos(p[2] / 2.0), 0.0, 0.0, math.sin(p[2] / 2.0))
        self._action[:] = 0.0
        self._command[:] = 0.0
        mujoco.mj_forward(m, d)

    def apply(
        self, command_b: Sequence[float], duration: float, rng: np.random.Generator | None = None
    ) -> None:
        """Run the policy on ``command_b`` (vx, vy, wz) for ``duration`` s (whole policy steps)."""
        m, d = self._bound()
        cmd = np.asarray(command_b, dtype=np.float64)
        if cmd.shape != (3,) or not np.isfinite(cmd).all():
            raise ValueError(f"command_b must be 3 finite numbers, got {command_b!r}")
        ctl = self.config.control
        steps = duration / ctl.control_dt
        if not (math.isfinite(steps) and steps > 0.5 and abs(steps - round(steps)) < 1e-6):
            raise ValueError(
                f"duration must be a whole number of policy steps of {ctl.control_dt} s, "
                f"got {duration!r}"
            )
        limit = ctl.command_step_limit
        for _ in range(round(steps)):
            self._command = ramp_command(self._command, cmd, limit)
            obs = policy_observation(d, self._trunk, self._command, self._action)
            self._action = self.policy.act(obs).astype(np.float64)
            d.ctrl[:] = np.clip(_STANDING + ctl.action_scale * self._action, _LOW, _HIGH)
            for _ in range(ctl.substeps):
                mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)  # mj_step leaves positions, sites and contacts one step old

    # -- state
    @property
    def pose(self) -> np.ndarray:
        """(3,) planar pose (x m, y m, yaw rad in [-pi, pi)), world frame."""
        _, d = self._bound()
        w, x, y, z = d.qpos[3:7]
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return np.array([d.qpos[0], d.qpos[1], yaw])

    @property
    def velocity_b(self) -> np.ndarray:
        """(3,) trunk velocity (vx m/s, vy m/s, wz rad/s), trunk frame."""
        _, d = self._bound()
        rot = d.xmat[self._trunk].reshape(3, 3)
        v = rot.T @ d.qvel[:3]
        return np.array([v[0], v[1], d.qvel[5]])

    @property
    def root_body(self) -> str:
        """Name of the trunk body."""
        return self.name

    @property
    def sensor_site(self) -> str:
        """Name of the LiDAR mount site (on the trunk)."""
        return go2_model.LIDAR_SITE

    def fell(self) -> bool:
        """Trunk below ``fall_height`` or tilted beyond ``fall_tilt``."""
        _, d = self._bound()
        ctl = self.config.control
        gravity_b_z = -d.xmat[self._trunk][8]  # -(trunk z axis . world z)
        return bool(fallen(d.qpos[2], gravity_b_z, ctl.fall_height, ctl.fall_tilt))
