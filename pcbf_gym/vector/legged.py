"""The legged Go2 for N navigation envs at once: the single env's policy loop, batched.

:class:`BatchLegged` runs :class:`~pcbf_gym.robots.legged.LeggedBody`'s
:meth:`~pcbf_gym.robots.legged.LeggedBody.apply` for N robots in one batch: per policy
step (``control.control_dt``) the command each robot's policy sees ramps toward the
navigation command (:func:`~pcbf_gym.robots.legged_control.ramp_command`), the policy
observation is laid out by :func:`~pcbf_gym.robots.legged_policy.observation` and the
exported policy's MLP (:func:`~pcbf_gym.robots.legged_policy.policy_forward`) runs in
torch on the env's device, then ``control.substeps`` physics steps advance every robot.
Falls are :func:`~pcbf_gym.robots.legged_control.fallen`: the same functions as the
single body, on torch tensors.

Physics (:mod:`pcbf_gym.locomotion.physics`): ``"rollout"`` (MuJoCo's threaded C
``rollout``, CPU, float64 state: the single env's MuJoCo run to float64 rounding except
the solver's warm start, which ``rollout`` does not carry from one policy step to the
next) or ``"warp"`` (MuJoCo Warp on the device, float32, CUDA graph of the substeps on a
GPU).

Obstacles enter through the batched env's ray caster and clearance kernel: the LiDAR
casts from the trunk's site with the trunk's full orientation, and the clearance is that
of :func:`upright_bounds` of the trunk-fixed collision box (the upright box aligned with
the trunk's yaw that bounds it: the tilted box's distance face-on, smaller at a
corner). The simulated model is the robot on the floor only: in the single env the only
geom of the Go2 that touches an obstacle is that collision box (the legs and feet
collide with the floor alone), so obstacles change the motion only from the box's first
contact, which the clearance kernel detects and which ends the episode under
``terminate_on_collision`` (without it, the batched robot walks through the obstacle
where the single one is pushed back).

The states MuJoCo reads mid-step are reproduced: the first policy step of a command
sees the trunk orientation of the current state (the single body ends each command with
``mj_forward``), the later ones the orientation at the start of the last physics step
(``mj_step`` leaves it one step old).

Measured on the CPU (``"rollout"``), against the single env: exactly the same world and
start; over 30 steps of random commands poses within 3.3e-6 m, velocities 2.6e-5 m/s,
scans 7.7e-4 m (floor hits at grazing angles), the same collisions, falls and
terminations. The one difference is the solver's warm start, which ``rollout`` restarts
every policy step (walking can amplify it over longer horizons); restarted the same way
in the single env, both agree to float64 rounding. Resets rewrite ``qpos``/``qvel`` in
place (:meth:`BatchLegged.reset` by index on the host, :meth:`BatchLegged.reset_where`
by a mask on the device).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch

from pcbf_gym.envs.scene_xml import scene_xml
from pcbf_gym.locomotion.physics import PHYSICS, RolloutPhysics, WarpPhysics, sensors_xml
from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.go2_model import JOINT_RANGES, collision_box_b
from pcbf_gym.robots.legged import LeggedBody
from pcbf_gym.robots.legged_control import fallen, ramp_command
from pcbf_gym.robots.legged_policy import observation, policy_forward
from pcbf_gym.utils.checks import integer, one_of, require
from pcbf_gym.utils.frames import quat_to_mat

__all__ = ["BatchLegged", "default_physics", "upright_bounds"]


def upright_bounds(
    position: torch.Tensor,
    rotation: torch.Tensor,
    yaw: torch.Tensor,
    half_b: torch.Tensor,
    center_b: torch.Tensor,
) -> torch.Tensor:
    """The box, upright and aligned with ``yaw``, that bounds a box fixed to a tilted body.

    Its faces touch the tilted box (the supporting planes along the yaw axes and z), so
    a face-on clearance is the tilted box's; at its corners it is larger by at most
    the tilt times the box's size (the clearance errs on the safe side).

    Args:
        position: ``(N, 3)`` float64 body origin, m, world frame.
        rotation: ``(N, 3, 3)`` float64 body -> world.
        yaw: ``(N,)`` float64 the body's yaw, rad.
        half_b: ``(3,)`` float64 the box's half extents, m, body frame.
        center_b: ``(3,)`` float64 its centre, m, body frame.

    Returns:
        ``(N, 6)`` float64: centre (x, y), m, world frame; half extents along the yaw
        axes, m; z span (low, high), m, world frame (the layout of
        :func:`~pcbf_gym.vector.raycast_kernels.clearance_boxes_kernel`).
    """
    n = len(position)
    for name, t, shape in (("position", position, (n, 3)), ("rotation", rotation, (n, 3, 3)),
                           ("yaw", yaw, (n,)), ("half_b", half_b, (3,)),
                           ("center_b", center_b, (3,))):  # fmt: skip
        _check_tensor(name, t, shape)
    c, s, zero = torch.cos(yaw), torch.sin(yaw), torch.zeros_like(yaw)
    unyaw = torch.stack(
        (torch.stack((c, s, zero), -1), torch.stack((-s, c, zero), -1),
         torch.stack((zero, zero, zero + 1.0), -1)), -2,
    )  # fmt: skip
    half = ((unyaw @ rotation).abs() @ half_b[:, None])[..., 0]
    center = position + (rotation @ center_b[:, None])[..., 0]
    z = center[:, 2:]
    return torch.cat((center[:, :2], half[:, :2], z - half[:, 2:], z + half[:, 2:]), 1)


def _check_tensor(name: str, t: torch.Tensor, shape: tuple[int, ...]) -> None:
    ok = torch.is_tensor(t) and tuple(t.shape) == shape and t.dtype == torch.float64
    require(ok, name, getattr(t, "shape", t), f"a float64 tensor of shape {shape}")


def default_physics(device: torch.device) -> str:
    """``"warp"`` on a CUDA device, ``"rollout"`` on the CPU."""
    return "warp" if device.type == "cuda" else "rollout"


class BatchLegged:
    """N legged Go2s walking on the locomotion policy of ``body`` (see the module docstring).

    Args:
        body: The single env's legged body (its policy, control settings and MJCF).
        num_envs: N.
        device: Torch device of the policy and of every tensor returned.
        physics: ``"rollout"`` (CPU device only) or ``"warp"``.
        threads: CPU threads of ``physics="rollout"``.

    Raises:
        ValueError: On an unknown physics, rollout on a CUDA device, or bad ``threads``.
    """

    def __init__(
        self, body: LeggedBody, num_envs: int, device: torch.device, physics: str, threads: int
    ) -> None:
        one_of("physics", physics, PHYSICS)
        integer("threads", threads, minimum=1)
        require(physics == "warp" or device.type == "cpu", "physics", physics,
                "'warp' on a CUDA device (rollout runs on the CPU)")  # fmt: skip
        ctl = body.config.control
        self.num_envs, self.device, self.control = int(num_envs), device, ctl
        extra = body.scene_extra_xml() + (sensors_xml() if physics == "rollout" else "")
        mjm = mujoco.MjModel.from_xml_string(
            scene_xml("", body.xml(), extra_xml=extra, timestep=body.timestep)
        )
        if physics == "rollout":
            self.sim = RolloutPhysics(mjm, num_envs, ctl.substeps, threads, torch.float64)
        else:
            self.sim = WarpPhysics(mjm, num_envs, ctl.substeps, str(device), graph=True)
        f64 = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64, device=device)  # noqa: E731
        pol = body.policy
        self._mean, self._std = f64(pol.mean), f64(pol.std)
        self._layers = [(f64(w), f64(b)) for w, b in pol.layers]
        self._key_qpos = f64(mjm.key_qpos[0])
        self._standing = f64(C.STANDING_LEG_QPOS)
        self._low, self._high = f64(np.asarray(JOINT_RANGES).T)
        self._limit = f64(ctl.command_step_limit)
        # the legged MJCF's box: that of the default base height, fixed to the trunk
        self._box_half, self._box_center = (f64(v) for v in collision_box_b())
        self._command = torch.zeros((num_envs, 3), dtype=torch.float64, device=device)
        self._action = torch.zeros((num_envs, 12), dtype=torch.float64, device=device)

    def reset(self, ids: torch.Tensor, start: torch.Tensor) -> None:
        """Stand robots ``ids`` at planar poses ``start``, at rest (``LeggedBody.reset``).

        Args:
            ids: ``(K,)`` int64 env indices, on the device.
            start: ``(K, 3)`` float64 (x m, y m, yaw rad), world frame, on the device.
        """
        ok = torch.is_tensor(ids) and ids.ndim == 1 and not ids.dtype.is_floating_point
        ok = ok and (not len(ids) or 0 <= int(ids.min()) <= int(ids.max()) < self.num_envs)
        require(ok, "ids", ids, f"a 1-D integer tensor of env indices in [0, {self.num_envs})")
        _check_tensor("start", start, (len(ids), 3))
        sim = self.sim
        sim.qpos[ids] = self._standing_qpos(start).to(sim.qpos.dtype)
        sim.qvel[ids] = 0.0
        sim.warm[ids] = 0.0
        self._command[ids] = 0.0
        self._action[ids] = 0.0

    def reset_where(self, mask: torch.Tensor, start: torch.Tensor) -> None:
        """:meth:`reset` of the robots where ``mask`` ((N,) bool), on the device (no sync).

        Args:
            mask: ``(N,)`` bool tensor on the device.
            start: ``(N, 3)`` float64 planar poses, world frame (rows outside ``mask``
                are not read).
        """
        require(torch.is_tensor(mask) and mask.shape == (self.num_envs,) and
                mask.dtype == torch.bool, "mask", getattr(mask, "shape", mask),
                f"a ({self.num_envs},) bool tensor")  # fmt: skip
        _check_tensor("start", start, (self.num_envs, 3))
        sim, m = self.sim, mask[:, None]
        sim.qpos.copy_(torch.where(m, self._standing_qpos(start).to(sim.qpos.dtype), sim.qpos))
        for t in (sim.qvel, sim.warm, self._command, self._action):
            t.copy_(torch.where(m, 0.0, t))

    def _standing_qpos(self, start: torch.Tensor) -> torch.Tensor:
        """``(K, nq)`` float64: the standing keyframe at planar poses ``start`` ((K, 3))."""
        q = self._key_qpos.expand(len(start), -1).clone()
        q[:, :2] = start[:, :2]
        half = 0.5 * start[:, 2]
        q[:, 3], q[:, 6] = torch.cos(half), torch.sin(half)
        return q

    def apply(self, command_b: torch.Tensor, duration: float) -> None:
        """Walk every robot on its ``(N, 3)`` float64 command for ``duration`` s.

        ``duration`` must be a whole number of policy steps, as for ``LeggedBody.apply``.
        """
        _check_tensor("command_b", command_b, (self.num_envs, 3))
        ctl = self.control
        steps = duration / ctl.control_dt
        require(math.isfinite(steps) and steps > 0.5 and abs(steps - round(steps)) < 1e-6,
                "duration", duration,
                f"a whole number of policy steps of {ctl.control_dt} s")  # fmt: skip
        sim = self.sim
        for k in range(round(steps)):
            rot = self.rotation if k == 0 else sim.trunk_rot().to(torch.float64)
            self._command.copy_(ramp_command(self._command, command_b, self._limit, xp=torch))
            qpos, qvel = self._qpos, sim.qvel.to(torch.float64)
            parts = {
                "ang_vel_b": qvel[:, 3:6],
                "gravity_b": -rot[:, 2, :],
                "command": self._command,
                "joint_pos": qpos[:, 7:19] - self._standing,
                "joint_vel": qvel[:, 6:18],
                "last_action": self._action,
            }
            # float32 round trips where the single body has them (its obs and action)
            obs = observation(parts, xp=torch).float().double()
            act = policy_forward(obs, self._mean, self._std, self._layers, xp=torch)
            self._action.copy_(act.float().double())
            target = self._standing + ctl.action_scale * self._action
            sim.ctrl[:] = torch.clamp(target, self._low, self._high).to(sim.ctrl.dtype)
            sim.step()

    @property
    def _qpos(self) -> torch.Tensor:
        return self.sim.qpos.to(torch.float64)

    @property
    def position(self) -> torch.Tensor:
        """``(N, 3)`` float64 trunk origin, m, world frame (a fresh tensor)."""
        return self._qpos[:, :3].clone()

    @property
    def rotation(self) -> torch.Tensor:
        """``(N, 3, 3)`` float64 trunk -> world rotation of the current state."""
        q = self._qpos[:, 3:7]
        return quat_to_mat(q / torch.linalg.vector_norm(q, dim=1, keepdim=True), xp=torch)

    @property
    def pose(self) -> torch.Tensor:
        """``(N, 3)`` float64 planar pose (x m, y m, yaw rad in [-pi, pi]), world frame."""
        qpos = self._qpos
        w, x, y, z = qpos[:, 3:7].unbind(1)
        yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return torch.stack((qpos[:, 0], qpos[:, 1], yaw), 1)

    @property
    def velocity_b(self) -> torch.Tensor:
        """``(N, 3)`` float64 trunk velocity (vx m/s, vy m/s, wz rad/s), trunk frame."""
        qvel = self.sim.qvel.to(torch.float64)
        v = (self.rotation.transpose(1, 2) @ qvel[:, :3, None])[..., 0]
        return torch.stack((v[:, 0], v[:, 1], qvel[:, 5]), 1)

    def collision_bounds(self, yaw: torch.Tensor) -> torch.Tensor:
        """``(N, 6)`` float64 :func:`upright_bounds` of every trunk's collision box."""
        return upright_bounds(self.position, self.rotation, yaw, self._box_half, self._box_center)

    def fell(self) -> torch.Tensor:
        """``(N,)`` bool: trunk below ``fall_height`` or tilted beyond ``fall_tilt``."""
        ctl = self.control
        return fallen(self._qpos[:, 2], -self.rotation[:, 2, 2], ctl.fall_height, ctl.fall_tilt)
