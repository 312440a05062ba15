"""``VesselSafetyFilter``: make any policy's velocity command safe with the Vessel CBF-QP.

The wrapper keeps the body-frame cloud of the latest observation (see
:mod:`pcbf_gym.wrappers.cloud_source` for where it looks) and replaces each action
``u_ref`` by the CBF-QP solution ``u`` before the env sees it. The action space is
unchanged; by default the QP's box bounds are the action space's, so the filtered
command is always a valid action (OSQP handles the bounded case; see
:class:`~pcbf_gym.cbf.CBFQP`).

``info["safety"]`` after every step: ``h``, ``h_min``, ``intervened``, ``u_ref`` (the
policy's action), ``u_safe`` (the applied one), ``intervention`` (``|u - u_ref|``),
``margin`` (CBF slack), ``status``, ``fallback``, ``fault`` (the scan watchdog's verdict
on the cloud the command was computed from: ``"stale"``, ``"degraded"`` or ``""`` (falsy)
when sound; ``u_safe`` is then the command after the ``fault.policy``, see
:mod:`pcbf_gym.wrappers.scan_watchdog`), and (unless ``timing=False``) ``solve_time``
and ``filter_time`` (s). With the inter-sample check on (default) also ``h_hold_min``
(min of ``h`` over the hold's sub-times) and ``hold_status`` (``"pass"``,
``"tightened"`` or ``"fallback"``; ``fallback`` is then True too). With
``config.obstacle_speed > 0`` also ``escape`` (no command keeps the worst case safe:
the robust row was infeasible within the bounds, the command then the box corner that
raises ``h`` fastest, or no command passed the hold check, the command then its best
escape; the core's ``escapes`` counts them) and ``motion_cost`` (1/s, the worst-case
loss of ``dh/dt``).

**Moving points** (``config.obstacle_speed``): see :class:`SafetyFilterConfig`.

**Range noise** (``config.range_margin``): before the barrier sees the cloud, every
point is moved toward the sensor (``cloud_origin_b``) along its ray by the margin
(default ``"auto"``: 3 std of the env's declared ``range_noise_std``, 0 for exact
ranges), so ranges that read up to that much too long still keep the true surface safe.

**Inter-sample safety** (``config.intersample``, :mod:`pcbf_gym.cbf.intersample`): the
QP's command is checked over the whole hold, not only at the sample: the filter's cloud
is moved by the predicted motion of the command (exact arcs; the env's first-order lag
``command_lag_tau`` from ``info["velocity_b"]``) to ``substeps`` sub-times of
``control_dt``, and a command whose ``h`` would fall below ``min(h0, margin)`` is projected
onto the linearised sub-time constraints (else pushed along ``Lg h``, else scaled toward
the stop command) until it is verified. With a lag the
QP's row bounds the hold's mean velocity (``margin`` in ``info["safety"]`` is that row's
slack). Guarantee: for static
obstacles, a rigid cloud and a plant moving as predicted, a command not flagged
``fallback`` keeps the filter's cloud at ``h >= min(h0, margin)`` at every sub-time (see
that module for the gaps between sub-times, noise and the fallback).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pcbf_gym.cbf import CBFQP, Barrier, CBFQPConfig, Vessel, VesselConfig
from pcbf_gym.cbf.intersample import HoldCheck, IntersampleConfig
from pcbf_gym.cbf.moving import check_escape, estimate_point_velocities
from pcbf_gym.cbf.qp import robust_row
from pcbf_gym.cbf.vessel_types import VesselResult
from pcbf_gym.config import (
    Config,
    ConfigError,
    NonNegative,
    Positive,
    coerce,
    replace,
    require,
)
from pcbf_gym.sensors.point_cloud import shorten_rays
from pcbf_gym.utils import checks
from pcbf_gym.wrappers.cloud_source import (
    CloudSource,
    cloud_origin_b,
    control_period,
    declared,
    max_cloud_points,
    pose_from_info,
    range_noise_std,
    velocity_from_info,
)
from pcbf_gym.wrappers.scan_watchdog import FaultConfig, ScanWatchdog

__all__ = [
    "SafetyFilterConfig",
    "SafetyFilterCore",
    "VesselSafetyFilter",
    "check_cloud_size",
    "hold_check_for",
]


@dataclass(frozen=True)
class SafetyFilterConfig(Config):
    """The filter: Vessel shape, CBF-QP and where the cloud comes from.

    Attributes:
        vessel: Vessel parameters (the paper's defaults). Its centre is set by
            ``center_b``, not here: ``vessel.center_b`` must stay ``(0, 0, 0)``.
        center_b: ``(3,)`` m, the Vessel's centre in the body frame. ``None``
            (default): the env's ``cloud_origin_b``, where its LiDAR's rays start (the
            Go2Nav ring, 0.25 m above the base; its hits all lie at that height, outside
            a base-centred Vessel's vertical semi-axis of 0.2 m, which would then never
            see them), or the body origin for an env that declares none.
        qp: CBF-QP parameters; ``lower``/``upper`` given here override the action bounds.
        use_action_bounds: Bound ``u`` by the action space (when ``qp`` gives none).
        cloud_source: ``"info"`` or ``"obs"`` (a callable can be passed to the wrapper).
        cloud_key: Key of the points in ``info``/``obs``.
        mask_key: Key of the mask in ``obs`` (``cloud_source="obs"``).
        timing: Report ``solve_time``/``filter_time`` (s) in ``info["safety"]``. Wall
            times differ between identical runs; turn off for bit-identical infos (e.g.
            Gymnasium's determinism check).
        fault: What to do with a stale or degraded scan (default: stop).
        intersample: The check over the whole hold (on by default; see the module
            docstring). It predicts planar motion, so it applies to ``(vx, vy, wz)``
            actions; a 6-D twist action is filtered at the samples only.
        range_margin: m, how far every cloud point is moved toward the sensor along its
            ray before the barrier (and the inter-sample check) sees it: ``p`` becomes
            ``o + (p - o) max(0, 1 - range_margin / |p - o|)`` with ``o`` the env's
            ``cloud_origin_b`` (body frame; see
            :func:`~pcbf_gym.sensors.point_cloud.shorten_rays`). A range that errs by at
            most the margin is then never farther than the true surface.
            ``"auto"`` (default): ``range_margin_k`` times the env's declared
            ``range_noise_std`` (0 for an env with exact ranges, or one that declares
            none, which leaves the filter exactly as without a margin). A number >= 0
            sets it directly (0: off).
        range_margin_k: The multiple of the range-noise std that ``"auto"`` uses
            (default 3: a Gaussian range reads more than 3 std too long, the side
            that hides an obstacle, on 0.13 % of the rays).
        obstacle_speed: m/s, a bound on how fast any world point may move (0, the
            default: a static scene, the filter exactly as without it). The CBF row
            then subtracts the worst case of that motion (the Vessel's
            ``motion_cost``; docs: "Moving points"), the inter-sample check evaluates
            every point at its worst after moving ``obstacle_speed (scan_latency + t)``
            (where no check runs, the rays are shortened by a further
            ``obstacle_speed * (control_dt + scan_latency)`` instead: the distance a
            point covers between the scan and the end of the hold), and where no
            command keeps the worst case safe the filter escapes
            (``info["safety"]["escape"]``). Needs the Vessel barrier and the
            ``"max_ascent"`` fallback. Sets the Vessel's ``obstacle_speed``
            (``vessel.obstacle_speed`` must stay 0).
        scan_latency: s, how old a scan is when the command computed from it starts
            (>= 0); only read with ``obstacle_speed > 0``.
        obstacle_velocity: ``"bound"`` (default: every point may move at up to
            ``obstacle_speed`` in any direction) or ``"estimate"`` (each point's
            velocity estimated from the previous scan, ``info["pose"]`` and the
            control period, trusted to within ``velocity_error``; single-env filter
            only).
        velocity_error: m/s, the bound on each velocity estimate's error
            (``obstacle_velocity="estimate"``).
    """

    vessel: VesselConfig = field(default_factory=VesselConfig)
    center_b: tuple[float, float, float] | None = None
    qp: CBFQPConfig = field(default_factory=CBFQPConfig)
    use_action_bounds: bool = True
    cloud_source: str = "info"
    cloud_key: str = "points_b"
    mask_key: str = "mask"
    timing: bool = True
    fault: FaultConfig = field(default_factory=FaultConfig)
    intersample: IntersampleConfig = field(default_factory=IntersampleConfig)
    range_margin: float | Literal["auto"] = "auto"
    range_margin_k: Positive = 3.0
    obstacle_speed: NonNegative = 0.0
    scan_latency: NonNegative = 0.0
    obstacle_velocity: Literal["bound", "estimate"] = "bound"
    velocity_error: NonNegative = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        require(
            self.vessel.obstacle_speed == 0.0,
            "vessel.obstacle_speed",
            self.vessel.obstacle_speed,
            "0: the filter sets the Vessel's from SafetyFilterConfig.obstacle_speed",
        )
        moving = self.obstacle_speed > 0.0
        if moving:
            require(self.qp.fallback == "max_ascent", "qp.fallback", self.qp.fallback,
                    "'max_ascent' (the escape) when obstacle_speed > 0: stopping is no "
                    "refuge from a moving point")  # fmt: skip
        if self.obstacle_velocity == "estimate":
            rule = "'bound' unless obstacle_speed > 0 (the estimates are capped by it)"
            require(moving, "obstacle_velocity", self.obstacle_velocity, rule)
        m = self.range_margin
        if not (isinstance(m, str) and m == "auto"):
            name = "SafetyFilterConfig.range_margin"
            ok = checks.is_real(m) and math.isfinite(m) and m >= 0
            require(ok, name, m, "'auto' or a finite number >= 0 (m)")
            object.__setattr__(self, "range_margin", float(m))
        require(
            self.vessel.center_b == (0.0, 0.0, 0.0),
            "vessel.center_b",
            self.vessel.center_b,
            "(0, 0, 0): the filter places the Vessel at SafetyFilterConfig.center_b",
        )
        if self.center_b is not None:
            checks.finite_vector("center_b", self.center_b, 3, "m")
        checks.one_of("cloud_source", self.cloud_source, ("info", "obs"))

    def vessel_for(self, env: Any) -> VesselConfig:
        """The Vessel config centred for ``env`` (``center_b``, else its cloud origin)."""
        center = self.center_b if self.center_b is not None else cloud_origin_b(env)
        return replace(self.vessel, center_b=center, obstacle_speed=self.obstacle_speed)

    def range_margin_for(self, env: Any) -> float:
        """The range margin for ``env``, m (``"auto"``: k times its declared noise std)."""
        if isinstance(self.range_margin, str):  # "auto", the only string allowed
            return self.range_margin_k * range_noise_std(env)
        return self.range_margin

    def motion_margin_for(self, env: Any) -> float:
        """m, the distance a point covers from the scan to the end of the hold.

        ``obstacle_speed * (control_dt + scan_latency)`` (``control_dt`` from
        ``intersample.control_dt``, else the env's control period); 0 for a static scene.
        The rays are shortened by it only where no inter-sample check runs
        (:meth:`cloud_margin_for`); the check bounds each point's motion itself.

        Raises:
            ConfigError: With ``obstacle_speed > 0`` and no known control period.
        """
        if self.obstacle_speed == 0.0:
            return 0.0
        dt = self.intersample.control_dt
        dt = dt if dt is not None else control_period(env)
        require(dt is not None, "intersample.control_dt", dt,
                "the hold length (s): the env declares no control period and "
                "obstacle_speed > 0 needs it")  # fmt: skip
        return self.obstacle_speed * (float(dt) + self.scan_latency)

    def cloud_margin_for(self, env: Any, held: bool = False) -> float:
        """m, the rays' whole shortening: the range margin, plus the motion margin.

        The motion margin is left out when ``held``: an inter-sample check runs and
        bounds the points' motion over the hold in every direction, where shortening a
        ray covers motion along it only.
        """
        motion = 0.0 if held else self.motion_margin_for(env)
        return self.range_margin_for(env) + motion


def hold_check_for(
    env: Any,
    config: IntersampleConfig,
    barrier: Barrier,
    lower: Any,
    upper: Any,
    weights: Any | None = None,
    scan_latency: float = 0.0,
    velocity_error: float = 0.0,
) -> HoldCheck | None:
    """The inter-sample check of ``config`` for ``env`` (None when disabled or not applied).

    ``control_dt`` and ``lag_tau`` left as None are read from the env: its control period
    (:func:`~pcbf_gym.wrappers.cloud_source.control_period`) and declared
    ``command_lag_tau`` (a missing lag counts as none). An env that declares no control
    period, with ``control_dt`` unset, gets no check (filtered at the samples only) and a
    warning saying how to turn it on. ``weights``: the CBF-QP's ``W`` (its diagonal is
    the metric of the check's projection; a full matrix or None: ones).
    ``scan_latency``: s, the clouds' age at the start of a hold (read among moving points);
    ``velocity_error``: m/s, the error bound of point-velocity estimates.
    """
    if not config.enabled or (config.applies_to == "vessel" and not isinstance(barrier, Vessel)):
        return None
    dt = config.control_dt if config.control_dt is not None else control_period(env)
    if dt is None:
        warnings.warn(
            "the env declares no control period (env.unwrapped.dt): the safety filter checks "
            "its commands at the samples only; set intersample.control_dt to the hold length "
            "(s) to check the whole hold",
            stacklevel=3,
        )
        return None
    tau = config.lag_tau if config.lag_tau is not None else declared(env, "command_lag_tau")
    w = None if weights is None or np.ndim(weights) != 1 or len(weights) != 3 else weights
    return HoldCheck(barrier, float(dt), config.substeps, float(tau or 0.0), config.margin,
                     config.bisection_steps, lower, upper, config.projection_steps,
                     config.projection_slack, w, scan_latency, velocity_error)  # fmt: skip


class VesselSafetyFilter(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Filter a velocity-commanded env's actions through the Vessel CBF-QP.

    Args:
        env: An env with a ``Box`` action space whose first components are the
            body-frame command the Vessel's gradient refers to (``(vx, vy, wz)``, or the
            6-D twist ``(vx, vy, vz, wx, wy, wz)``), and a point cloud per observation.
        config: A :class:`SafetyFilterConfig`, a mapping, or a YAML file path.
        cloud_source: Optional callable ``f(env, obs, info) -> (K, 3)`` overriding the
            configured source.
        barrier: Optional :class:`~pcbf_gym.cbf.Barrier` used instead of the Vessel of
            ``config`` (any point-cloud CBF: ``barrier(points_b) -> (h, grad, grad_twist)``).
        **overrides: Fields of :class:`SafetyFilterConfig` (nested mappings allowed,
            e.g. ``qp={"gamma": 1.0}``).

    Raises:
        TypeError: If the action space is not a 3-D or 6-D ``Box``.
        ConfigError: If a setting is invalid, e.g. a Vessel softmin that breaks
            ``beta - 1 > delta ln N`` for the env's largest cloud (``max_cloud_points``).

    Example:
        >>> import gymnasium as gym, pcbf_gym                        # doctest: +SKIP
        >>> env = VesselSafetyFilter(gym.make("pcbf_gym/Go2Nav-v0"))  # doctest: +SKIP

    Change logs:
        v0.1.0: initial version.
    """

    def __init__(
        self,
        env: gym.Env,
        config: SafetyFilterConfig | dict | str | None = None,
        cloud_source: Callable[..., Any] | None = None,
        barrier: Barrier | None = None,
        **overrides: Any,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, config=config, cloud_source=cloud_source, barrier=barrier, **overrides
        )
        gym.ActionWrapper.__init__(self, env)
        self.config = coerce(SafetyFilterConfig, config, overrides)
        self.core = SafetyFilterCore(env, self.config, cloud_source, barrier)

    @property
    def barrier(self) -> Barrier:
        """The point-cloud CBF (the Vessel of the config, or the one passed in)."""
        return self.core.barrier

    @property
    def qp(self) -> CBFQP:
        """The CBF-QP (bounded by the action space unless configured otherwise)."""
        return self.core.qp

    @property
    def hold(self) -> HoldCheck | None:
        """The inter-sample check, or None where it is off or does not apply."""
        return self.core.hold

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict]:
        """Reset the env and read its first cloud."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.core.observe(self.env, obs, info, reset=True)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Filter ``action``, step the env, report ``info["safety"]``."""
        safe = self.action(action)
        obs, reward, terminated, truncated, info = self.env.step(safe)
        info["safety"] = self.core.last
        self.core.observe(self.env, obs, info)
        return obs, reward, terminated, truncated, info

    def action(self, action: Any) -> np.ndarray:
        """The safe action for the latest cloud (``reset`` must have been called).

        Raises:
            RuntimeError: Before ``reset``. ValueError: On NaN or wrongly shaped actions.
        """
        return self.core.filter(action)

    @property
    def last_safety_info(self) -> dict[str, Any] | None:
        """``info["safety"]`` of the latest filtered action."""
        return self.core.last


class SafetyFilterCore:
    """One env's filter: barrier, QP, inter-sample check and watchdog, wrapper-free.

    :class:`VesselSafetyFilter` is this core behind Gymnasium's wrapper interface; other
    interfaces (e.g. an SB3 ``VecEnvWrapper``, one core per sub-env) reuse it so that
    every interface filters alike and reports the same ``info["safety"]``.

    Args:
        env: What the core reads of the env: ``action_space`` (a ``(3,)`` or ``(6,)``
            Box) and the attributes ``env.unwrapped`` declares (``cloud_origin_b``,
            ``dt``, ``command_lag_tau``, ``max_cloud_points``; see
            :mod:`pcbf_gym.wrappers.cloud_source`).
        config: The filter's settings.
        cloud_source: Optional callable ``f(env, obs, info) -> (K, 3)`` overriding
            ``config.cloud_source``.
        barrier: Optional point-cloud CBF instead of the config's Vessel.

    Raises:
        TypeError: On another action space or a barrier that is not a ``Barrier``.
        ConfigError: If a setting does not fit the env (see :class:`VesselSafetyFilter`).
    """

    def __init__(
        self,
        env: Any,
        config: SafetyFilterConfig,
        cloud_source: Callable[..., Any] | None = None,
        barrier: Barrier | None = None,
    ) -> None:
        box = env.action_space
        if not isinstance(box, spaces.Box) or box.shape not in ((3,), (6,)):
            raise TypeError(
                "VesselSafetyFilter requires a Box action space of shape (3,) (vx, vy, wz) or "
                f"(6,) (body twist), got {box}"
            )
        if barrier is not None and not isinstance(barrier, Barrier):
            raise TypeError(f"barrier must be callable as barrier(points_b), got {barrier!r}")
        self.config = cfg = config
        self.action_space = box
        self.barrier = barrier if barrier is not None else Vessel.from_config(cfg.vessel_for(env))
        check_cloud_size(self.barrier, env)
        qp_cfg = cfg.qp
        if box.shape == (6,) and len(qp_cfg.weights) == 3:
            qp_cfg = replace(qp_cfg, weights=(1.0,) * 6)
        if cfg.use_action_bounds and qp_cfg.lower is None:
            qp_cfg = replace(
                qp_cfg, lower=tuple(map(float, box.low)), upper=tuple(map(float, box.high))
            )
        self.qp = CBFQP(qp_cfg)
        self._twist = box.shape == (6,)
        self._moving = cfg.obstacle_speed > 0.0
        if self._moving:
            if not isinstance(self.barrier, Vessel):
                raise ConfigError(
                    "obstacle_speed > 0 needs the Vessel barrier (its motion_cost), got "
                    f"{type(self.barrier).__name__}"
                )
            if not self._twist:
                check_escape(cfg.obstacle_speed, qp_cfg.lower, qp_cfg.upper)
        self._estimate = cfg.obstacle_velocity == "estimate"
        self._scan_dt = control_period(env) if self._estimate else None
        if self._estimate and self._scan_dt is None:
            raise ConfigError("obstacle_velocity='estimate' needs the env's control period")
        self._previous: tuple[np.ndarray, np.ndarray] | None = None
        self._point_velocity: np.ndarray | None = None
        self.escapes = 0
        """Steps on which no command kept the worst case safe, so the filter escaped."""
        # the hold is predicted for planar (vx, vy, wz) commands
        ic = cfg.intersample
        box = (qp_cfg.lower, qp_cfg.upper, qp_cfg.weights)
        self.hold = None if self._twist else hold_check_for(
            env, ic, self.barrier, *box, cfg.scan_latency, cfg.velocity_error)  # fmt: skip
        src = cloud_source if cloud_source is not None else cfg.cloud_source
        self._cloud_source = CloudSource(src, cfg.cloud_key, cfg.mask_key)
        self._watchdog = ScanWatchdog(cfg.fault, control_period(env), cfg.cloud_key)
        self.range_margin = cfg.cloud_margin_for(env, held=self.hold is not None)
        """m, how far every point is moved toward the sensor (``config.range_margin``
        plus, among moving points where no inter-sample check runs,
        ``config.motion_margin_for``)."""
        self._ray_origin = cloud_origin_b(env)
        self._velocity: np.ndarray | None = None
        self._cloud: np.ndarray | None = None
        self.last: dict[str, Any] | None = None
        """``info["safety"]`` of the latest filtered action (None before one)."""

    def observe(self, env: Any, obs: Any, info: dict[str, Any], reset: bool = False) -> None:
        """Read the cloud, scan health and velocity of a transition (``reset``: a new one)."""
        raw = self._cloud_source(env, obs, info)
        self._cloud = shorten_rays(raw, self._ray_origin, self.range_margin)
        if self._estimate:
            self._observe_motion(np.asarray(raw, dtype=np.float64), info, reset)
        self._watchdog.observe(info, reset=reset)
        self._velocity = velocity_from_info(info)
        if reset:
            self.last = None

    def _observe_motion(self, raw: np.ndarray, info: dict[str, Any], reset: bool) -> None:
        """Estimate the new cloud's point velocities from the previous scan (``"estimate"``).

        The first scan of an episode has none to compare with: its points get the
        bound alone (no estimate).
        """
        pose = pose_from_info(info)
        previous = None if reset else self._previous
        self._point_velocity = None
        if previous is not None:
            self._point_velocity = estimate_point_velocities(
                raw, pose, previous[0], previous[1], self._scan_dt, self.config.obstacle_speed
            )
        self._previous = (raw, pose)

    @property
    def cloud(self) -> np.ndarray | None:
        """``(K, 3)`` m, body frame: the latest cloud as the barrier sees it.

        The env's cloud with its rays shortened by ``range_margin``; None before the first
        :meth:`observe`.
        """
        return self._cloud

    def filter(self, action: Any) -> np.ndarray:
        """The safe action for the latest cloud (:meth:`observe` must have been called).

        Raises:
            RuntimeError: Before the first :meth:`observe`. ValueError: On NaN or
                wrongly shaped actions.
        """
        if self._cloud is None:
            raise RuntimeError("call reset() before step(): the filter needs the first cloud")
        t0 = time.perf_counter()
        u_ref = np.asarray(action, dtype=np.float64)
        if u_ref.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {u_ref.shape}")
        if self._point_velocity is not None:
            r = self.barrier(self._cloud, point_velocity_b=self._point_velocity,
                             velocity_error=self.config.velocity_error)  # fmt: skip
        else:
            r = self.barrier(self._cloud)
        h, grad = r.h, r.grad_twist if self._twist else r.grad
        if self._moving:
            h = robust_row(h, r.motion_cost, self.qp.config.gamma)
        if self.hold is not None:
            h, grad = self.hold.lag_constraint(h, grad, self._velocity, self.qp.config.gamma)
        u, info = self.qp.solve(u_ref, h, grad)
        self.last = {
            "h": r.h,
            "h_min": getattr(r, "h_min", r.h),
            "intervened": info.active,
            "u_ref": u_ref.astype(np.float32),
            "u_safe": u.astype(np.float32),
            "intervention": info.intervention,
            "margin": info.margin,
            "status": info.status,
            "fallback": info.fallback,
        }
        if self.hold is not None:
            u = self._checked_hold(u, r)
        if self._moving:  # no command keeps the worst case: the row or the hold
            escape = info.status == "infeasible" or self.last.get("hold_status") == "fallback"
            self.escapes += escape
            self.last.update(escape=escape, motion_cost=r.motion_cost)
        # the watchdog has the last word: a stale or degraded scan overrides the filter
        u, fault = self._watchdog.guard(u)
        self.last.update(u_safe=u.astype(np.float32), fault=fault)
        if self.config.timing:
            self.last["solve_time"] = info.solve_time
            self.last["filter_time"] = time.perf_counter() - t0
        return u.astype(self.action_space.dtype)

    def _checked_hold(self, u: np.ndarray, r: Any) -> np.ndarray:
        """``u`` checked (and tightened) over its hold; records it in ``info["safety"]``."""
        v0 = None if self._velocity is None else self._velocity[None]
        cloud = np.asarray(self._cloud)[None]
        crit = ([r.h_min], [r.index]) if isinstance(r, VesselResult) else None
        pv = None if self._point_velocity is None else self._point_velocity[None]
        res = self.hold.secure(cloud, u[None], [r.h], v0, grad=r.grad[None], critical=crit,
                               point_velocity=pv)  # fmt: skip
        u, status = res.u[0], str(res.status[0])
        last = self.last
        if status != "pass":
            d = u - last["u_ref"].astype(np.float64)
            last.update(u_safe=u.astype(np.float32), intervened=True,
                        intervention=float(np.sqrt(d.dot(d))))  # fmt: skip
        last.update(h_hold_min=float(res.h_hold_min[0]), hold_status=status,
                    fallback=last["fallback"] or status == "fallback")  # fmt: skip
        return u


def check_cloud_size(barrier: Any, env: Any) -> None:
    """Check a :class:`~pcbf_gym.cbf.Vessel` barrier against the env's largest cloud.

    The softmin bound ``beta - 1 > delta ln N`` (``softmin="mean"``) must hold for every
    cloud the env can produce; checking it for ``N = max_cloud_points`` (see
    :func:`~pcbf_gym.wrappers.cloud_source.max_cloud_points`) when a wrapper is built
    turns a mid-episode failure into a configuration error. Other barriers, and envs
    that declare no bound, are not checked.

    Raises:
        ConfigError: Naming the Vessel settings to change.
    """
    n = max_cloud_points(env)
    if n is None or not isinstance(barrier, Vessel) or n <= barrier.config.max_points:
        return
    c = barrier.config
    ln_n = math.log(n)
    raise ConfigError(
        f"vessel: beta={c.beta:g}, delta={c.delta:g} with softmin='mean' allow clouds of at "
        f"most {c.max_points:g} points (beta - 1 > delta ln N), but the env's clouds hold up "
        f"to max_cloud_points={n}: set vessel.delta below {(c.beta - 1.0) / ln_n:.4g}, "
        f"vessel.beta above {1.0 + c.delta * ln_n:.4g}, or vessel.softmin='sum'"
    )
