"""Configuration of the Go2 velocity-tracking (locomotion) task.

Timing, commands, rewards and domain randomisation; the defaults are also in
``configs/locomotion.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property

from pcbf_gym.config import Config, Finite, NonNegative, NonNegativeInt, Positive, Probability
from pcbf_gym.robots.legged_control import LeggedControlConfig
from pcbf_gym.utils.checks import (
    boolean,
    finite,
    in_range,
    interval,
    nonnegative,
    positive,
    require,
)

__all__ = ["CommandConfig", "LocomotionConfig", "RandomizationConfig", "RewardScales"]


def _range(name: str, value: tuple[float, float], *, positive_low: bool = False) -> None:
    """A finite ``(low, high)`` pair, ``low <= high`` (and ``low > 0`` if asked)."""
    lo, _ = interval(name, value)
    require(not positive_low or lo > 0, name, value, "a (low, high) pair with low > 0")


@dataclass(frozen=True)
class CommandConfig(Config):
    """Velocity commands ``(vx, vy, wz)``: body frame, m/s, m/s, rad/s.

    Attributes:
        vx, vy, wz: Uniform sampling ranges (the navigation env's action limits).
        resample_time: Seconds between new commands within an episode.
        standing_prob: Probability that a sampled command is zero (standing still).
        slow_prob: Probability that a sampled, non-zero command is drawn from the
            ranges scaled by ``slow_scale``: uniform sampling rarely asks for the slow
            speeds (|v| < 0.3 m/s) a navigation filter produces near obstacles.
        slow_scale: That factor, in (0, 1].
        curriculum_start: Training curriculum of the batched task: commands are drawn
            from the ranges scaled by a factor that starts here (1: no curriculum) ...
        curriculum_step: ... and grows by this much, up to 1, at each resample period
            in which the mean ``tracking_lin_vel`` reward reached ...
        curriculum_threshold: ... this fraction of its maximum. A small start gives
            the tracking reward a gradient (far from a large command it is flat), and
            the factor grows just past where standing still tracks well enough.
    """

    vx: tuple[float, float] = (-1.0, 1.0)
    vy: tuple[float, float] = (-1.0, 1.0)
    wz: tuple[float, float] = (-2.0, 2.0)
    resample_time: Positive = 5.0
    standing_prob: Probability = 0.1
    slow_prob: Probability = 0.0
    slow_scale: float = 0.25
    curriculum_start: float = 0.3
    curriculum_step: float = 0.05
    curriculum_threshold: float = 0.8

    def __post_init__(self) -> None:
        super().__post_init__()
        for k in ("vx", "vy", "wz"):
            _range(f"command.{k}", getattr(self, k))
        for k in ("slow_scale", "curriculum_start", "curriculum_step", "curriculum_threshold"):
            v = getattr(self, k)
            require(in_range(f"command.{k}", v, 0.0, 1.0) > 0, f"command.{k}", v, "in (0, 1]")


@dataclass(frozen=True)
class RewardScales:
    """Weights of the reward terms (:func:`~pcbf_gym.locomotion.terms.reward_terms`).

    Each is multiplied by the control period, so that returns do not depend on it.

    ``air_time_target`` (s) is the swing time at which ``feet_air_time`` turns from a
    penalty into a bonus. legged_gym's 0.5 s made every short lift of a foot cost more
    than a step of good tracking earns, which kept the Go2 standing; 0.2 s suits its
    faster gait (MuJoCo Playground's Go1 uses 0.1 s).

    ``only_positive_rewards`` clips the sum of all terms but ``termination`` at zero
    (legged_gym's rule): without it the penalties outweigh the tracking reward of a
    policy that has not learnt to move yet, and standing still is the safest basin.

    ``tracking_sigma`` (squared error scale of the tracking terms, (m/s)^2 and
    (rad/s)^2): legged_gym's 0.25 pays 85 % of the tracking reward for standing still
    under a 0.2 m/s command, and a policy trained with it stood for every command below
    about 0.3 m/s (the navigation env's slow approaches); 0.1 pays 67 %.
    """

    tracking_lin_vel: float = 1.5
    tracking_ang_vel: float = 0.75
    lin_vel_z: float = -2.0
    ang_vel_xy: float = -0.05
    orientation: float = -1.0
    torques: float = -2e-4
    joint_acc: float = -2.5e-7
    action_rate: float = -0.01
    feet_air_time: float = 1.0
    base_height: float = -1.0
    termination: float = -20.0
    tracking_sigma: float = 0.1
    air_time_target: float = 0.2
    only_positive_rewards: bool = True

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if name != "only_positive_rewards":
                finite(f"reward.{name}", getattr(self, name))
        boolean("reward.only_positive_rewards", self.only_positive_rewards)
        nonnegative("reward.air_time_target", self.air_time_target)
        positive("reward.tracking_sigma", self.tracking_sigma)


@dataclass(frozen=True)
class RandomizationConfig(Config):
    """Domain randomisation, drawn per episode unless said otherwise.

    Attributes:
        friction: Range of the floor's sliding friction (feet keep theirs; MuJoCo
            takes the larger of the two).
        payload: Added trunk mass range, kg.
        motor_strength: Range of the factor on every motor's kp and kd.
        push_interval: Seconds between pushes (0 disables them).
        push_velocity: Largest planar velocity kick of a push, m/s.
        latency_steps: Largest action delay, control steps (drawn in 0..latency_steps).
        obs_noise: Scale of uniform observation noise (1.0 = the per-term defaults).
        joint_pos_noise: Half width of the initial joint-angle perturbation, rad.
    """

    friction: tuple[float, float] = (0.4, 1.25)
    payload: tuple[float, float] = (-1.0, 2.0)
    motor_strength: tuple[float, float] = (0.9, 1.1)
    push_interval: NonNegative = 8.0
    push_velocity: NonNegative = 0.5
    latency_steps: NonNegativeInt = 1
    obs_noise: NonNegative = 1.0
    joint_pos_noise: NonNegative = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        _range("randomization.friction", self.friction, positive_low=True)
        _range("randomization.payload", self.payload)
        _range("randomization.motor_strength", self.motor_strength, positive_low=True)

    @classmethod
    def nominal(cls) -> RandomizationConfig:
        """Randomisation off (evaluation, comparing simulators).

        Friction 0.8, no payload, nominal motors; no pushes, latency or noise.
        """
        return cls(
            friction=(0.8, 0.8),
            payload=(0.0, 0.0),
            motor_strength=(1.0, 1.0),
            push_interval=0.0,
            latency_steps=0,
            obs_noise=0.0,
            joint_pos_noise=0.0,
        )


@dataclass(frozen=True)
class LocomotionConfig(LeggedControlConfig):
    """The whole task: the policy-facing fields of its base class, then the task's own.

    The inherited fields (rates, gains, action scale, fall thresholds and the command's
    acceleration limits) are what a robot needs to run the task's policy; :attr:`control`
    returns them alone, as the :class:`~pcbf_gym.robots.legged_control.LeggedControlConfig`
    of the navigation env's legged body.

    Attributes:
        control_dt: Policy period, s (50 Hz).
        sim_dt: Physics step, s (``control_dt`` must be a whole multiple of it).
        action_scale: Joint-target offset per unit action, rad.
        kp, kd: PD gains of the motors, N m/rad and N m s/rad.
        fall_height: A trunk lower than this ends the episode, m.
        fall_tilt: A trunk tilted more than this ends the episode, rad.
        max_lin_accel: The command the policy sees and is rewarded on moves toward the
            sampled (or set) target by at most this much per second in ``vx`` and in
            ``vy``, m/s^2 (0: no limit, the command jumps). Like a real robot's
            velocity interface: a 2 m/s reversal of the target in one step asks for an
            impossible acceleration, and such steps were where the policy fell.
        max_yaw_accel: The same for ``wz``, rad/s^2.
        episode_time: Episode length, s (then truncation).
        base_height_target: Trunk height the ``base_height`` term holds, m.
        command: Command sampling (a mapping is read as its YAML section).
        reward: Reward weights (likewise).
        randomization: Domain randomisation (likewise).
    """

    episode_time: Positive = 20.0
    base_height_target: Finite = 0.28
    command: CommandConfig = field(default_factory=CommandConfig)
    reward: RewardScales = field(default_factory=RewardScales)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)

    def __post_init__(self) -> None:
        from pcbf_gym.config import from_dict

        # the sections first: the field checks of the base class want instances
        for name, cls in (
            ("command", CommandConfig),
            ("reward", RewardScales),
            ("randomization", RandomizationConfig),
        ):
            value = getattr(self, name)
            if isinstance(value, Mapping):  # a YAML-like section: unknown keys raise
                object.__setattr__(self, name, from_dict(cls, value, _where=name))
            else:
                require(isinstance(value, cls), name, value, f"a {cls.__name__} or a mapping")
        super().__post_init__()

    @cached_property
    def control(self) -> LeggedControlConfig:
        """The policy-facing part: what a robot running this task's policy needs."""
        names = (f.name for f in fields(LeggedControlConfig))
        return LeggedControlConfig(**{name: getattr(self, name) for name in names})

    @property
    def max_steps(self) -> int:
        """Control steps per episode."""
        return round(self.episode_time / self.control_dt)

    @property
    def resample_steps(self) -> int:
        """Control steps between command resamples (and curriculum updates)."""
        return round(self.command.resample_time / self.control_dt)
