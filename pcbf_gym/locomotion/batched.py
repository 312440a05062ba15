"""The locomotion task for thousands of robots at once: MuJoCo Warp (or MuJoCo) + torch.

:class:`BatchedLocomotion` steps ``num_envs`` copies of the legged Go2 (the MJCF of
:func:`~pcbf_gym.locomotion.env.locomotion_model`) with one of the simulators of
:mod:`~pcbf_gym.locomotion.physics` (``mujoco_warp`` on a CUDA device, or MuJoCo's
threaded ``rollout`` on CPU cores), and computes observations and rewards with the same
terms as :class:`~pcbf_gym.locomotion.env.Go2LocomotionEnv`
(:mod:`~pcbf_gym.locomotion.terms`, ``xp=torch``), on torch tensors (views of the
simulator's arrays with MuJoCo Warp: no host copies). Domain randomisation draws per
world, at each world's reset, the floor friction, the payload, the motor strength (kp
and kd of the per-world model fields) and the action latency (0 or 1 control step);
pushes and observation noise as in the single env.

Difference from the single env (a documented choice): ended worlds are reset in place
at the end of the step that ended them (their returned observation is the first of the
new episode; ``terminated``/``truncated`` tell the learner).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pcbf_gym.locomotion.config import LocomotionConfig
from pcbf_gym.locomotion.physics import PHYSICS, RolloutPhysics, WarpPhysics, sensors_xml
from pcbf_gym.locomotion.symmetry import GO2_MIRROR
from pcbf_gym.locomotion.terms import (
    critic_observation,
    feet_air_time,
    reward_terms,
    total_reward,
)
from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.go2_model import JOINT_RANGES
from pcbf_gym.robots.legged_control import fallen, ramp_command
from pcbf_gym.robots.legged_policy import OBS_NOISE, observation

__all__ = ["BatchedLocomotion"]


class BatchedLocomotion:
    """``num_envs`` Go2 robots tracking velocity commands (see the module docstring).

    Args:
        num_envs: Number of worlds (>= 1).
        config: The task (defaults if None).
        device: Warp device, ``"cuda:0"`` or ``"cpu"`` (``physics="warp"``).
        seed: Seed of the torch generator that draws commands, noise and randomisation.
        graph: On CUDA, record the ``substeps`` physics steps once as a CUDA graph and
            replay it each control step (hundreds of kernel launches become one).
            Ignored on the CPU. On by default: it matches plain launches (the
            ``cuda``-marked test) and stepped 5.3x faster at 4096 worlds on an H200
            (``docs/locomotion.md``).
        physics: ``"warp"`` (MuJoCo Warp on ``device``) or ``"rollout"`` (MuJoCo's C
            rollout on ``threads`` CPU threads; ``device`` is ignored).
        threads: CPU threads of ``physics="rollout"``.

    Attributes:
        obs: ``(num_envs, 45)`` current observations (torch, on ``device``).
        critic_obs: ``(num_envs, 49)`` observations of the PPO critic
            (:data:`~pcbf_gym.locomotion.terms.CRITIC_LAYOUT`): ``obs`` followed by
            what only the simulator knows.
        mirror: The left-right mirror maps of ``obs``, ``critic_obs`` and actions
            (:data:`~pcbf_gym.locomotion.symmetry.GO2_MIRROR`).
        command: ``(num_envs, 3)`` current commands (observed and rewarded), ramping
            toward ...
        command_target: ``(num_envs, 3)`` ... the sampled ones (see
            :class:`~pcbf_gym.locomotion.env.Go2LocomotionEnv`).
        command_scale: Factor of the curriculum on the command ranges (see
            :class:`~pcbf_gym.locomotion.config.CommandConfig`); saved by
            :meth:`state_dict`.
    """

    def __init__(
        self,
        num_envs: int,
        config: LocomotionConfig | None = None,
        device: str = "cuda:0",
        seed: int = 0,
        graph: bool = True,
        physics: str = "warp",
        threads: int = 1,
    ) -> None:
        import torch

        from pcbf_gym.locomotion.env import locomotion_model

        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.config = cfg = config or LocomotionConfig()
        if cfg.randomization.latency_steps > 1:
            raise ValueError(
                "BatchedLocomotion delays actions by 0 or 1 control step: "
                f"randomization.latency_steps must be <= 1, got {cfg.randomization.latency_steps}"
            )
        if physics not in PHYSICS:
            raise ValueError(f"physics must be one of {PHYSICS}, got {physics!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
        self.num_envs, self.device = num_envs, device
        self._torch = torch
        self.mirror = GO2_MIRROR
        if physics == "rollout":
            mjm = locomotion_model(cfg, extra_xml=sensors_xml())
            self.sim: Any = RolloutPhysics(mjm, num_envs, cfg.substeps, threads)
            self.device = "cpu"
        else:
            mjm = locomotion_model(cfg)
            self.sim = WarpPhysics(mjm, num_envs, cfg.substeps, device, graph)
        sim = self.sim
        self.tdev = sim.tdev
        self.gen = torch.Generator(device=self.tdev).manual_seed(seed)
        self.qpos, self.qvel, self.ctrl, self.warm = sim.qpos, sim.qvel, sim.ctrl, sim.warm
        self.friction, self.mass, self.gain, self.bias = sim.friction, sim.mass, sim.gain, sim.bias
        f = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32, device=self.tdev)  # noqa: E731
        self.key_qpos = f(mjm.key_qpos[0])
        self.standing = f(C.STANDING_LEG_QPOS)
        self.low, self.high = f(np.asarray(JOINT_RANGES)[:, 0]), f(np.asarray(JOINT_RANGES)[:, 1])
        self._floor, self._trunk = mjm.geom("floor").id, mjm.body("go2").id
        self._trunk_mass = float(mjm.body_mass[self._trunk])
        z = lambda *s: torch.zeros(*s, device=self.tdev)  # noqa: E731
        n = num_envs
        self.command, self.action_prev, self.action_delayed = z(n, 3), z(n, 12), z(n, 12)
        self.command_target = z(n, 3)
        self._step_limit = f(cfg.command_step_limit)
        self.joint_vel_prev, self.air, self.delay = z(n, 12), z(n, 4), z(n, 1)
        self.steps = torch.zeros(n, dtype=torch.long, device=self.tdev)
        self.command_scale = cfg.command.curriculum_start
        self._track_sum, self._global_step = z(()), 0
        self._reset(torch.ones(n, dtype=torch.bool, device=self.tdev))
        self._ramp()
        self.obs, self.critic_obs = self._observe()

    # ----------------------------------------------------------------- sampling
    def _uniform(self, shape: tuple[int, ...], lo_hi: tuple[float, float]) -> Any:
        lo, hi = lo_hi
        return lo + (hi - lo) * self._torch.rand(shape, generator=self.gen, device=self.tdev)

    def _sample_commands(self, mask: Any) -> None:
        """New command targets for the worlds where ``mask`` ``(n,)`` is true."""
        torch, c, n, k = self._torch, self.config.command, self.num_envs, self.command_scale
        cmd = torch.stack(
            [self._uniform((n,), (k * lo, k * hi)) for lo, hi in (c.vx, c.vy, c.wz)], 1
        )
        u = self._uniform((2, n, 1), (0.0, 1.0))
        cmd = torch.where(u[1] < c.slow_prob, c.slow_scale * cmd, cmd)
        cmd = torch.where(u[0] < c.standing_prob, 0.0, cmd)
        self.command_target = torch.where(mask[:, None], cmd, self.command_target)

    def _ramp(self) -> None:
        self.command = ramp_command(
            self.command, self.command_target, self._step_limit, xp=self._torch
        )

    def reset_envs(self, idx: Any) -> None:
        """Restart the worlds ``idx`` (1-D long tensor): pose, state and randomisation."""
        torch = self._torch
        if not (torch.is_tensor(idx) and idx.ndim == 1 and not idx.dtype.is_floating_point):
            raise ValueError("idx must be a 1-D integer tensor of world indices")
        if len(idx) and (int(idx.min()) < 0 or int(idx.max()) >= self.num_envs):
            raise ValueError(f"idx must lie in [0, {self.num_envs}), got {idx.tolist()[:10]}")
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.tdev)
        mask[idx] = True
        self._reset(mask)

    def _reset(self, mask: Any) -> None:
        """:meth:`reset_envs` for a ``(n,)`` bool mask, without a host sync.

        Every draw is made for all worlds and kept where ``mask`` is true; the
        simulator's arrays are written in place, so the torch views stay attached.
        """
        torch, cfg, rnd, n = self._torch, self.config, self.config.randomization, self.num_envs
        m1 = mask[:, None]
        q = self.key_qpos.expand(n, -1).clone()
        q[:, 7:] += self._uniform((n, 12), (-rnd.joint_pos_noise, rnd.joint_pos_noise))
        q[:, 7:] = torch.clamp(q[:, 7:], self.low, self.high)
        self.qpos[:] = torch.where(m1, q, self.qpos)
        self.qvel[:] = torch.where(m1, 0.0, self.qvel)
        self.warm[:] = torch.where(m1, 0.0, self.warm)
        fl, tr = self._floor, self._trunk
        self.friction[:, fl, 0] = torch.where(
            mask, self._uniform((n,), rnd.friction), self.friction[:, fl, 0]
        )
        self.mass[:, tr] = torch.where(
            mask, self._trunk_mass + self._uniform((n,), rnd.payload), self.mass[:, tr]
        )
        k = self._uniform((n, 1), rnd.motor_strength)
        for arr, col, value in (
            (self.gain, 0, cfg.kp * k),
            (self.bias, 1, -cfg.kp * k),
            (self.bias, 2, -cfg.kd * k),
        ):
            arr[:, :, col] = torch.where(m1, value, arr[:, :, col])
        delay = torch.randint(
            0, rnd.latency_steps + 1, (n, 1), generator=self.gen, device=self.tdev
        )
        self.delay = torch.where(m1, delay.float(), self.delay)
        self.action_prev, self.action_delayed, self.joint_vel_prev, self.air, self.command = (
            torch.where(m1, 0.0, b)
            for b in (
                self.action_prev,
                self.action_delayed,
                self.joint_vel_prev,
                self.air,
                self.command,
            )
        )
        self.steps = torch.where(mask, 0, self.steps)
        self.sim.commit(mask)
        self._sample_commands(mask)

    # --------------------------------------------------------------------- step
    def step(self, action: Any, validate: bool = True) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """One control step for every world.

        Args:
            action: ``(num_envs, 12)`` torch tensor in ``[-1, 1]`` (clipped).
            validate: Check that ``action`` is finite. The check waits for the device;
                a trainer whose actions come from its own network may skip it.

        Returns:
            ``obs (n, 45)``, ``reward (n,)``, ``terminated (n,)`` bool, ``truncated (n,)``
            bool, and ``info`` with ``reward_terms`` (name -> ``(n,)``) and ``fall``.
        """
        torch, cfg = self._torch, self.config
        if tuple(action.shape) != (self.num_envs, 12) or (
            validate and not torch.isfinite(action).all()
        ):
            raise ValueError(
                f"action must be a finite ({self.num_envs}, 12) tensor, got {tuple(action.shape)}"
            )
        a = torch.clamp(action, -1.0, 1.0)
        applied = torch.where(self.delay > 0, self.action_delayed, a)
        self.action_delayed = a.clone()
        self.ctrl[:] = torch.clamp(self.standing + cfg.action_scale * applied, self.low, self.high)
        self.sim.step()
        self.steps += 1
        self._push()
        s = self._state()
        touchdown, air_time, self.air = feet_air_time(
            self.sim.foot_z(), self.air, cfg.control_dt, xp=torch
        )
        fell = fallen(s["height"], s["gravity_b"][:, 2], cfg.fall_height, cfg.fall_tilt)
        terms = reward_terms(
            {
                **s,
                "command": self.command,
                "joint_vel_prev": self.joint_vel_prev,
                "action": a,
                "action_prev": self.action_prev,
                "air_time": air_time,
                "touchdown": touchdown.float(),
                "fell": fell.float(),
                "base_height_target": cfg.base_height_target,
            },
            cfg.reward,
            cfg.control_dt,
            xp=torch,
        )
        reward = total_reward(terms, cfg.reward, xp=torch)
        self._advance_curriculum(terms["tracking_lin_vel"])
        self.action_prev, self.joint_vel_prev = a, s["joint_vel"].clone()
        truncated = self.steps >= cfg.max_steps
        resample = (self.steps % cfg.resample_steps) == 0
        self._sample_commands(resample & ~truncated)
        self._reset(fell | truncated)
        self._ramp()
        self.obs, self.critic_obs = self._observe()
        return self.obs, reward, fell, truncated & ~fell, {"reward_terms": terms, "fall": fell}

    def _advance_curriculum(self, tracking: Any) -> None:
        """Grow :attr:`command_scale` once per resample period if tracking was good.

        Reads one number from the device per period (not per step).
        """
        cfg, c = self.config, self.config.command
        self._track_sum += tracking.mean()
        self._global_step += 1
        if self._global_step % cfg.resample_steps:
            return
        mean = float(self._track_sum) / cfg.resample_steps
        if mean >= c.curriculum_threshold * cfg.reward.tracking_lin_vel * cfg.control_dt:
            self.command_scale = min(1.0, self.command_scale + c.curriculum_step)
        self._track_sum.zero_()

    def state_dict(self) -> dict[str, Any]:
        """What a resumed training run needs of the task: the curriculum's state."""
        return {"command_scale": self.command_scale}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        scale = float(state["command_scale"])
        if not 0.0 < scale <= 1.0:
            raise ValueError(f"command_scale must be in (0, 1], got {scale}")
        self.command_scale = scale

    def _push(self) -> None:
        rnd = self.config.randomization
        period = round(rnd.push_interval / self.config.control_dt) if rnd.push_interval > 0 else 0
        if not period or rnd.push_velocity <= 0:
            return
        v = rnd.push_velocity
        due = (self.steps % period == 0)[:, None]
        self.qvel[:, :2] += self._torch.where(due, self._uniform((self.num_envs, 2), (-v, v)), 0.0)

    def _state(self) -> dict[str, Any]:
        rot = self.sim.trunk_rot()  # (n, 3, 3), B -> world
        rt = rot.transpose(1, 2)
        return {
            "lin_vel_b": (rt @ self.qvel[:, :3, None])[..., 0],
            "ang_vel_b": self.qvel[:, 3:6],
            "gravity_b": -rt[:, :, 2],
            "height": self.qpos[:, 2],
            "torques": self.sim.force(),
            "joint_vel": self.qvel[:, 6:],
        }

    def _observe(self) -> tuple[Any, Any]:
        """The actor's and the critic's observations (see the class docstring)."""
        s = self._state()
        parts = {
            "ang_vel_b": s["ang_vel_b"],
            "gravity_b": s["gravity_b"],
            "command": self.command,
            "joint_pos": self.qpos[:, 7:] - self.standing,
            "joint_vel": s["joint_vel"],
            "last_action": self.action_prev,
        }
        noise = self.config.randomization.obs_noise
        if noise > 0:
            for k, h in OBS_NOISE.items():
                parts[k] = parts[k] + self._uniform(tuple(parts[k].shape), (-h * noise, h * noise))
        obs = observation(parts, xp=self._torch)
        height_err = s["height"][:, None] - self.config.base_height_target
        return obs, critic_observation(obs, s["lin_vel_b"], height_err, xp=self._torch)
