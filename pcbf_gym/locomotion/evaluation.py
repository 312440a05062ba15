"""How well a locomotion policy tracks a held velocity command.

:func:`track_command` runs one episode of
:class:`~pcbf_gym.locomotion.env.Go2LocomotionEnv` with the command held, no domain
randomisation and no observation noise, and returns the RMS tracking errors after a
settling time, per control step and averaged over the navigation env's 0.1 s steps.
``scripts/bench_locomotion.py`` reports it over a set of profiles; the tests check the
packaged policy with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pcbf_gym.config import replace
from pcbf_gym.locomotion.config import LocomotionConfig, RandomizationConfig
from pcbf_gym.locomotion.env import Go2LocomotionEnv
from pcbf_gym.robots.legged_policy import LocomotionPolicy

__all__ = ["TrackingResult", "track_command", "tracking_env"]

#: Issue 7's targets: RMS error of (vx, vy), m/s, and of wz, rad/s.
V_TARGET, W_TARGET = 0.1, 0.2


@dataclass(frozen=True)
class TrackingResult:
    """RMS errors of one held command (see :func:`track_command`).

    Attributes:
        rms_v: Of the planar velocity error norm ``|(vx, vy) - command|``, m/s, per
            control step (the trunk's instantaneous velocity in its own frame).
        rms_w: Of the yaw-rate error, rad/s, per control step.
        rms_v_step, rms_w_step: The same of the velocity averaged over each step of
            ``nav_dt`` (what a 10 Hz navigation controller sees).
        fell: Whether the robot fell (the episode then ends early).
    """

    rms_v: float
    rms_w: float
    rms_v_step: float
    rms_w_step: float
    fell: bool

    @property
    def meets_target(self) -> bool:
        """No fall, and the per-control-step errors within ``V_TARGET``, ``W_TARGET``."""
        return not self.fell and self.rms_v <= V_TARGET and self.rms_w <= W_TARGET


def tracking_env(seconds: float) -> Go2LocomotionEnv:
    """A nominal env (no randomisation, no noise) whose episodes last ``seconds`` + 1 s.

    Pass it to :func:`track_command` to measure several commands without rebuilding
    the MuJoCo model for each.
    """
    cfg = replace(
        LocomotionConfig(), randomization=RandomizationConfig.nominal(), episode_time=seconds + 1.0
    )
    return Go2LocomotionEnv(cfg)


def track_command(
    policy: LocomotionPolicy,
    command: Sequence[float],
    seconds: float,
    settle: float = 0.5,
    nav_dt: float = 0.1,
    env: Go2LocomotionEnv | None = None,
) -> TrackingResult:
    """Hold ``command`` (vx m/s, vy m/s, wz rad/s) for ``seconds`` and measure the errors.

    Args:
        policy: The policy under test.
        command: The command, within the task's ranges.
        seconds: Episode length, s (> ``settle`` + ``nav_dt``).
        settle: Time left out at the start, s.
        nav_dt: Averaging period of ``rms_*_step``, s (a multiple of the control period).
        env: A nominal env to reuse (:func:`tracking_env`; made if None); it is reset
            with seed 0. Its episodes must last at least ``seconds``.

    Raises:
        ValueError: Bad command, times, or an env with randomisation on or too short
            episodes.
    """
    cmd = np.asarray(command, dtype=np.float64)
    if cmd.shape != (3,) or not np.isfinite(cmd).all():
        raise ValueError(f"command must be 3 finite numbers (vx, vy, wz), got {command!r}")
    if not (settle >= 0 and nav_dt > 0 and seconds > settle + nav_dt):
        raise ValueError(
            f"need settle >= 0, nav_dt > 0 and seconds > settle + nav_dt, "
            f"got {seconds}, {settle}, {nav_dt}"
        )
    if env is None:
        env = tracking_env(seconds)
    elif env.config.randomization != RandomizationConfig.nominal():
        raise ValueError("env must have nominal randomisation (RandomizationConfig.nominal())")
    elif env.config.episode_time < seconds:
        raise ValueError(f"env episodes last {env.config.episode_time} s, shorter than {seconds} s")
    dt = env.config.control_dt
    per_nav_step = round(nav_dt / dt)
    if per_nav_step < 1 or not np.isclose(per_nav_step * dt, nav_dt):
        raise ValueError(f"nav_dt {nav_dt} is not a multiple of the control period {dt}")
    obs, _ = env.reset(seed=0, options={"command": cmd})
    vel, fell = [], False
    for k in range(round(seconds / dt)):
        obs, _, term, trunc, info = env.step(policy.act(obs))
        if k * dt >= settle:
            vel.append([*info["lin_vel_b"][:2], info["ang_vel_b"][2]])
        if term or trunc:
            fell = bool(info["fall"])
            break
    err = np.asarray(vel).reshape(-1, 3) - cmd
    n = len(err) // per_nav_step * per_nav_step
    return TrackingResult(*_rms(err), *_rms(err[:n].reshape(-1, per_nav_step, 3).mean(1)), fell)


def _rms(err: np.ndarray) -> tuple[float, float]:
    """RMS of the planar-velocity error norm and of the yaw-rate error of ``(T, 3)`` rows."""
    if len(err) == 0:
        return float("nan"), float("nan")
    return (
        float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, 1)))),
        float(np.sqrt(np.mean(err[:, 2] ** 2))),
    )
