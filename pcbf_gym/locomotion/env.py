"""``Go2LocomotionEnv``: the 12-joint Go2 on flat ground tracking velocity commands.

The task a locomotion policy is trained on: MuJoCo, one robot, the legged
model of :mod:`pcbf_gym.robots.go2_model` with PD position motors
(:mod:`pcbf_gym.robots.go2_mjcf`).

## Action
``Box(-1, 1, (12,), float32)``: joint-target offsets from the standing pose, times
``action_scale`` rad, in :data:`~pcbf_gym.robots.go2_constants.JOINT_NAMES` order,
held for ``control_dt`` (0.02 s = ``substeps`` physics steps). Targets are clipped to
the joint ranges. With latency randomisation, the action applied is the one of
``k`` control steps earlier (``k`` drawn per episode).

## Observation
``Box(-inf, inf, (45,), float32)``, what the robot can measure
(:data:`~pcbf_gym.robots.legged_policy.OBS_LAYOUT`): base angular velocity (B), gravity
in B, the command, joint angles minus the standing pose, joint velocities, the last
action; with uniform noise.

## Command
A target ``(vx, vy, wz)`` drawn every ``resample_time`` s (or fixed by
``reset(options={"command": ...})`` / :meth:`Go2LocomotionEnv.set_command`). The
command observed and rewarded, ``info["command"]``, starts at zero and moves toward
``info["command_target"]`` within ``max_lin_accel`` / ``max_yaw_accel``
(:func:`~pcbf_gym.robots.legged_control.ramp_command`).

## Reward, episode end
:func:`~pcbf_gym.locomotion.terms.reward_terms` (terms in ``info["reward_terms"]``).
Terminated on a fall (trunk below ``fall_height`` or tilted beyond ``fall_tilt``:
``info["fall"]``); truncated after ``episode_time``.

## Randomisation (per episode)
Floor friction, payload on the trunk, motor strength (kp and kd), action latency, and
pushes (planar velocity kicks every ``push_interval`` s); observation noise every step
(:class:`~pcbf_gym.locomotion.config.RandomizationConfig`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from pcbf_gym.config import coerce, from_dict
from pcbf_gym.envs.scene_xml import scene_xml
from pcbf_gym.locomotion.config import LocomotionConfig
from pcbf_gym.locomotion.terms import feet_air_time, reward_terms, total_reward
from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.go2_mjcf import go2_actuators_xml, go2_body_xml, go2_keyframe_xml
from pcbf_gym.robots.go2_model import JOINT_RANGES, PDGains
from pcbf_gym.robots.legged_control import fallen, ramp_command
from pcbf_gym.robots.legged_policy import OBS_SIZE, policy_observation, trunk_state

__all__ = ["Go2LocomotionEnv", "locomotion_model"]

_STANDING = np.asarray(C.STANDING_LEG_QPOS)
_LOW, _HIGH = np.asarray(JOINT_RANGES).T


def locomotion_model(cfg: LocomotionConfig, extra_xml: str = "") -> mujoco.MjModel:
    """The legged Go2 on an empty floor, with motors and the ``stand`` keyframe.

    ``extra_xml`` is appended inside ``<mujoco>`` (e.g. a ``<sensor>`` block).
    """
    xml = scene_xml(
        "",
        go2_body_xml(mode="legged"),
        extra_xml=go2_actuators_xml(gains=PDGains(cfg.kp, cfg.kd)) + go2_keyframe_xml() + extra_xml,
        timestep=cfg.sim_dt,
        offscreen_size=(640, 480),
    )
    return mujoco.MjModel.from_xml_string(xml)


class Go2LocomotionEnv(gym.Env[np.ndarray, np.ndarray]):
    """Velocity tracking with the legged Go2 (see the module docstring).

    Args:
        config: A :class:`LocomotionConfig`, or None for the defaults.
        render_mode: ``None`` or ``"rgb_array"``.
        **overrides: Any :class:`LocomotionConfig` field (nested ones take mappings).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        config: LocomotionConfig | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        self.config = coerce(LocomotionConfig, config, overrides)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.config.control_dt)}
        self.model = locomotion_model(self.config)
        self.data = mujoco.MjData(self.model)
        self.action_space = spaces.Box(-1.0, 1.0, (12,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)
        m = self.model
        self._floor = m.geom("floor").id
        self._trunk = m.body("go2").id
        self._feet = np.array([m.geom(f"go2_{leg}_foot").id for leg in C.LEG_NAMES])
        self._trunk_mass = float(m.body_mass[self._trunk])
        self._renderer: mujoco.Renderer | None = None
        self.command = np.zeros(3)
        self.command_target = np.zeros(3)
        self._step_limit = self.config.command_step_limit

    @classmethod
    def from_dict(cls, data: dict[str, Any], render_mode: str | None = None) -> Go2LocomotionEnv:
        """Build from a config mapping (e.g. a YAML section); unknown keys raise."""
        return cls(from_dict(LocomotionConfig, data), render_mode=render_mode)

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Stand the robot up (perturbed) and draw this episode's randomisation.

        Options: ``command`` (3,) fixes the command for the episode (no resampling).
        """
        super().reset(seed=seed)
        m, d, cfg, rnd = self.model, self.data, self.config, self.config.randomization
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.qpos[7:] += self.np_random.uniform(-rnd.joint_pos_noise, rnd.joint_pos_noise, 12)
        d.qpos[7:] = np.clip(d.qpos[7:], _LOW, _HIGH)
        m.geom_friction[self._floor, 0] = self.np_random.uniform(*rnd.friction)
        m.body_mass[self._trunk] = self._trunk_mass + self.np_random.uniform(*rnd.payload)
        k = self.np_random.uniform(*rnd.motor_strength)
        m.actuator_gainprm[:, 0] = cfg.kp * k
        m.actuator_biasprm[:, 1] = -cfg.kp * k
        m.actuator_biasprm[:, 2] = -cfg.kd * k
        mujoco.mj_forward(m, d)
        self._delay = int(self.np_random.integers(0, rnd.latency_steps + 1))
        self._queue = [np.zeros(12)] * self._delay  # actions still to be applied
        self._action_prev = np.zeros(12)
        self._joint_vel_prev = np.zeros(12)
        self._air = np.zeros(4)
        self._step = 0
        self._fixed_command = None
        if options and "command" in options:
            self._fixed_command = self._check_command(options["command"])
        self.command_target = (
            self._fixed_command if self._fixed_command is not None else self._sample_command()
        )
        self.command = np.zeros(3)  # at rest, ramping to the target
        self._ramp()
        info = {"command": self.command.copy(), "command_target": self.command_target.copy()}
        return self._observe(), info | {"latency_steps": self._delay}

    def set_command(self, command: Any) -> None:
        """Make ``(vx, vy, wz)`` (m/s, m/s, rad/s) the target from now on (no resampling).

        The command the policy sees ramps to it within the task's acceleration limits.
        """
        self._fixed_command = self._check_command(command)
        self.command_target = self._fixed_command

    def _ramp(self) -> None:
        self.command = ramp_command(self.command, self.command_target, self._step_limit)

    def _check_command(self, command: Any) -> np.ndarray:
        c = np.asarray(command, dtype=np.float64)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise ValueError(f"command must be 3 finite numbers (vx, vy, wz), got {command!r}")
        return c.copy()

    def _sample_command(self) -> np.ndarray:
        cc, rng = self.config.command, self.np_random
        if rng.random() < cc.standing_prob:
            return np.zeros(3)
        cmd = np.array([rng.uniform(*cc.vx), rng.uniform(*cc.vy), rng.uniform(*cc.wz)])
        # drawn only when used, so that slow_prob = 0 keeps the old random stream
        if cc.slow_prob > 0 and rng.random() < cc.slow_prob:
            cmd *= cc.slow_scale
        return cmd

    # --------------------------------------------------------------------- step
    def step(self, action: np.ndarray):
        """Apply joint targets for one control period (see the module docstring)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (12,) or not np.isfinite(a).all():
            raise ValueError(f"action must be 12 finite numbers, got shape {a.shape}")
        a = np.clip(a, -1.0, 1.0)
        cfg, m, d = self.config, self.model, self.data
        self._queue.append(a)
        applied = self._queue.pop(0)
        d.ctrl[:] = np.clip(_STANDING + cfg.action_scale * applied, _LOW, _HIGH)
        for _ in range(cfg.substeps):
            mujoco.mj_step(m, d)
        self._step += 1
        self._maybe_push()
        touchdown, air_time, self._air = feet_air_time(
            d.geom_xpos[self._feet, 2], self._air, cfg.control_dt
        )
        s = self._state()
        fell = bool(fallen(s["height"], s["gravity_b"][2], cfg.fall_height, cfg.fall_tilt))
        terms = reward_terms(
            {
                **s,
                "command": self.command,
                "joint_vel_prev": self._joint_vel_prev,
                "action": a,
                "action_prev": self._action_prev,
                "air_time": air_time,
                "touchdown": touchdown * 1.0,
                "fell": float(fell),
                "base_height_target": cfg.base_height_target,
            },
            cfg.reward,
            cfg.control_dt,
        )
        self._action_prev, self._joint_vel_prev = a, s["joint_vel"].copy()
        if self._fixed_command is None and self._step % cfg.resample_steps == 0:
            self.command_target = self._sample_command()
        self._ramp()
        info = {
            "fall": fell,
            "command": self.command.copy(),
            "command_target": self.command_target.copy(),
            "lin_vel_b": s["lin_vel_b"],
            "ang_vel_b": s["ang_vel_b"],
            "reward_terms": {k: float(v) for k, v in terms.items()},
        }
        truncated = self._step >= cfg.max_steps
        return self._observe(), float(total_reward(terms, cfg.reward)), fell, truncated, info

    def _maybe_push(self) -> None:
        rnd = self.config.randomization
        period = round(rnd.push_interval / self.config.control_dt) if rnd.push_interval > 0 else 0
        if period and self._step % period == 0 and rnd.push_velocity > 0:
            self.data.qvel[:2] += self.np_random.uniform(-rnd.push_velocity, rnd.push_velocity, 2)

    def _state(self) -> dict[str, np.ndarray]:
        return trunk_state(self.data, self._trunk)

    def _observe(self) -> np.ndarray:
        noise = self.config.randomization.obs_noise
        rng = self.np_random if noise > 0 else None
        return policy_observation(
            self.data, self._trunk, self.command, self._action_prev, noise, rng
        )

    # ------------------------------------------------------------------- render
    def render(self) -> np.ndarray | None:
        """An RGB frame from the ``chase`` camera (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, 480, 640)
        self._renderer.update_scene(self.data, camera="chase")
        return self._renderer.render()

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
