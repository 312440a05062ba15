"""The kinematic Go2: a rigid standing robot moved by an exact planar integrator.

Motion model (the paper's): the single integrator with orientation,
``d(px, py)/dt = R(yaw) (vx, vy)``, ``dyaw/dt = wz``, with the command
``u = (vx, vy, wz)`` in the body frame.

Exact integration (:func:`arc_step`): for a velocity held constant over ``dt`` the robot
follows a circular arc, ``yaw(t) = yaw0 + wz t`` and
``p(dt) = p0 + R(yaw0) M(wz, dt) (vx, vy)`` with

    M = [[S, -K], [K, S]],  S = sin(wz dt)/wz = dt sinc(theta),
    K = (1 - cos(wz dt))/wz = dt (theta/2) sinc(theta/2)^2,  theta = wz dt,

``sinc(x) = sin(x)/x`` evaluated by its Taylor series for ``|x| < 1e-4`` (so wz -> 0
gives the straight line, with no cancellation).

Velocity lag (``tau > 0``): the applied velocity ``v`` follows the (noisy) command ``c``
as a first-order lag, ``dv/dt = (c - v)/tau``, per axis. The control period is split into
substeps of at most ``lag_substep`` s; over each substep the pose is advanced with the
exact arc of the substep's *mean* lagged velocity,
``v_mean = c + (v0 - c) (tau/h) (1 - exp(-h/tau))``, and ``v`` is updated exactly,
``v1 = c + (v0 - c) exp(-h/tau)``. Yaw and velocity are therefore exact at every
substep boundary; position carries an O(h^2) error from the within-substep variation of
the rotation rate only.

:func:`hold_poses` predicts the same motion over one hold at ``n`` sub-times (the safety
filter's inter-sample check); the arc and the lag are stated once, here, for both.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots import go2_mjcf, go2_model
from pcbf_gym.robots.base import BoundBody, Footprint
from pcbf_gym.utils.checks import finite_vector, integer, nonnegative, positive, require
from pcbf_gym.utils.frames import wrap_angle

__all__ = [
    "SINC_SERIES_BELOW",
    "KinematicBody",
    "KinematicBodyConfig",
    "arc_end_pose",
    "arc_step",
    "hold_poses",
    "lag_gains",
    "lag_schedule",
]

#: ``|x|`` below which ``sinc(x)`` is its Taylor series ``1 - x^2/6``.
SINC_SERIES_BELOW = 1e-4


@dataclass(frozen=True)
class KinematicBodyConfig:
    """Configuration of :class:`KinematicBody` (build from a mapping with ``from_dict``).

    Attributes:
        name: Root body name and name prefix of the robot's MJCF elements.
        tau: Velocity lag time constant, s; ``0`` = no lag (velocity = command).
        lag_substep: Longest integration substep when ``tau > 0``, s (> 0).
        noise_std: Command noise std per axis (vx m/s, vy m/s, wz rad/s); zero-mean
            Gaussian, drawn once per :meth:`KinematicBody.apply` and held over the
            period. ``(0, 0, 0)`` = no noise.
        standing_height: Base origin height above the floor, m.
        lidar_pos_b: LiDAR mount (site ``lidar``) in the base frame, m.
        floor_clearance: Gap between floor and collision-box bottom, m.
    """

    name: str = "go2"
    tau: float = 0.0
    lag_substep: float = 0.01
    noise_std: tuple[float, float, float] = (0.0, 0.0, 0.0)
    standing_height: float = C.STANDING_BASE_HEIGHT
    lidar_pos_b: tuple[float, float, float] = C.LIDAR_MOUNT_POS_B
    floor_clearance: float = C.DEFAULT_FLOOR_CLEARANCE

    def __post_init__(self) -> None:
        key = "KinematicBodyConfig.{}".format
        nonnegative(key("tau"), self.tau)
        positive(key("lag_substep"), self.lag_substep)
        std = finite_vector(key("noise_std"), self.noise_std, 3)
        require(min(std) >= 0.0, key("noise_std"), self.noise_std,
                "3 stds >= 0 (vx m/s, vy m/s, wz rad/s)")  # fmt: skip
        positive(key("standing_height"), self.standing_height)
        finite_vector(key("lidar_pos_b"), self.lidar_pos_b, 3, "m")
        clearance = nonnegative(key("floor_clearance"), self.floor_clearance)
        require(clearance < self.standing_height, key("floor_clearance"), self.floor_clearance,
                "in [0, standing_height) m")  # fmt: skip
        ok = isinstance(self.name, str) and self.name.isidentifier()
        require(ok, key("name"), self.name, "an identifier")


# ----------------------------------------------------------------- integration
def _sinc(x: float) -> float:
    if abs(x) < SINC_SERIES_BELOW:
        return 1.0 - x * x / 6.0
    return math.sin(x) / x


def arc_end_pose(
    x: Any,
    y: Any,
    yaw: Any,
    vx: Any,
    vy: Any,
    wz: Any,
    dt: float,
    *,
    sinc: Callable[[Any], Any] = _sinc,
    cos: Callable[[Any], Any] = math.cos,
    sin: Callable[[Any], Any] = math.sin,
) -> tuple[Any, Any, Any]:
    """Unchecked exact arc step; returns (x, y, yaw) with yaw unwrapped.

    Floats by default; given elementwise array functions (``sinc`` with the same series
    below :data:`SINC_SERIES_BELOW`, ``cos``, ``sin``) it steps arrays of poses with the
    same formula (the batched env passes torch's).
    """
    theta = wz * dt
    s = dt * sinc(theta)
    half = sinc(0.5 * theta)
    k = dt * 0.5 * theta * half * half
    dx_r = s * vx - k * vy  # displacement in the start-of-step body frame
    dy_r = k * vx + s * vy
    c, sn = cos(yaw), sin(yaw)
    return x + c * dx_r - sn * dy_r, y + sn * dx_r + c * dy_r, yaw + theta


def _np_sinc(x: np.ndarray) -> np.ndarray:
    """``sin(x)/x`` elementwise, with the float path's series below ``SINC_SERIES_BELOW``."""
    small = np.abs(x) < SINC_SERIES_BELOW
    return np.where(small, 1.0 - x * x / 6.0, np.sin(x) / np.where(small, 1.0, x))


def _np_arc(x: Any, y: Any, yaw: Any, vx: Any, vy: Any, wz: Any, dt: Any) -> tuple[Any, Any, Any]:
    """:func:`arc_end_pose` on broadcastable numpy arrays."""
    return arc_end_pose(x, y, yaw, vx, vy, wz, dt, sinc=_np_sinc, cos=np.cos, sin=np.sin)


def arc_step(pose: Sequence[float], velocity_b: Sequence[float], dt: float) -> np.ndarray:
    """Exactly integrate the single integrator with orientation over ``dt``.

    Args:
        pose: (3,) start pose (x m, y m, yaw rad), world frame.
        velocity_b: (3,) constant velocity (vx m/s, vy m/s, wz rad/s), body frame.
        dt: Duration, s (>= 0).

    Returns:
        (3,) float64 end pose (x m, y m, yaw rad wrapped to [-pi, pi)), world frame.

    Raises:
        ValueError: On a wrong shape, a non-finite value or a negative ``dt``.
    """
    p = _vec3(pose, "pose")
    v = _vec3(velocity_b, "velocity_b")
    if not (math.isfinite(dt) and dt >= 0.0):
        raise ValueError(f"dt must be a finite duration >= 0 s, got {dt!r}")
    x, y, yaw = arc_end_pose(*p, *v, float(dt))
    return np.array([x, y, wrap_angle(yaw)])


def lag_gains(h: float, tau: float) -> tuple[float, float]:
    """``(decay, mean_gain)`` of the first-order lag over a substep of ``h`` s.

    ``v(h) = c + (v0 - c) decay`` and the substep's mean velocity is
    ``c + (v0 - c) mean_gain`` (``decay = exp(-h/tau)``,
    ``mean_gain = tau/h (1 - decay)``; ``tau = 0``: both 0, velocity = command).
    """
    if tau == 0.0:
        return 0.0, 0.0
    decay = math.exp(-h / tau)
    return decay, (tau / h * (1.0 - decay) if h > 0.0 else 1.0)


def lag_schedule(config: KinematicBodyConfig, duration: float) -> tuple[int, float, float, float]:
    """Substeps of the velocity lag over one period (``config.tau > 0``).

    Returns:
        ``(n, h, decay, mean_gain)``: ``n`` substeps of ``h`` s (at most
        ``config.lag_substep``) and :func:`lag_gains` of one.
    """
    n = max(1, math.ceil(duration / config.lag_substep - 1e-9))
    h = duration / n
    return (n, h, *lag_gains(h, config.tau))


def _lag_means(cmd: np.ndarray, v0: np.ndarray, h: float, n: int, tau: float) -> np.ndarray:
    """``(..., n, 3)`` mean lagged velocity of each of ``n`` substeps of ``h`` s."""
    decay, mean_gain = lag_gains(h, tau)
    powers = decay ** np.arange(n) * mean_gain
    cmd, v0 = cmd[..., None, :], v0[..., None, :]
    return cmd + (v0 - cmd) * powers[:, None]


def hold_poses(
    command_b: np.ndarray,
    duration: float,
    n: int,
    velocity_b: np.ndarray | None = None,
    tau: float = 0.0,
) -> np.ndarray:
    """Poses of the robot during one hold of ``command_b``, in its start-of-hold frame.

    The motion :class:`KinematicBody` integrates (exact arcs; with ``tau > 0`` the
    first-order lag from ``velocity_b``, by the same substep scheme, so with
    ``duration / n == lag_substep`` the poses are the plant's own).

    Args:
        command_b: ``(..., 3)`` held command (vx m/s, vy m/s, wz rad/s), body frame.
        duration: Hold length, s (> 0).
        n: Number of sub-times ``t_k = k duration / n``, ``k = 1..n``.
        velocity_b: ``(..., 3)`` velocity at the start of the hold (used when
            ``tau > 0``; None: at rest is *not* assumed, the command is).
        tau: Lag time constant, s (>= 0).

    Returns:
        ``(..., n, 3)`` float64 poses ``(x m, y m, yaw rad, unwrapped)`` at ``t_1..t_n``,
        in the body frame at the start of the hold.

    Raises:
        ValueError: On non-finite or wrongly shaped inputs, ``duration <= 0``, ``n < 1``
            or ``tau < 0``.
    """
    cmd = np.asarray(command_b, dtype=np.float64)
    v0 = cmd if velocity_b is None else np.asarray(velocity_b, dtype=np.float64)
    # Plain checks, raising through the toolkit only on failure: this runs every step.
    if cmd.shape[-1:] != (3,) or v0.shape != cmd.shape:
        require(False, "command_b/velocity_b", (cmd.shape, v0.shape), "two (..., 3) arrays")
    if not math.isfinite(float(cmd.sum()) + float(v0.sum())):
        require(False, "command_b/velocity_b", (cmd.tolist(), v0.tolist()), "finite")
    if not (isinstance(n, int) and n >= 1 and duration > 0.0 and tau >= 0.0):
        positive("duration", duration)
        integer("n", n, minimum=1)
        nonnegative("tau", tau)
    h = duration / n
    if tau > 0.0:
        return _arc_chain(_lag_means(cmd, v0, h, n, tau), h)
    if cmd.ndim == 1:  # arcs compose: n arcs of h at the command reach every t_k
        return _arc_chain(np.repeat(cmd[None], n, axis=0), h)
    t = h * np.arange(1, n + 1)
    x, y, yaw = _np_arc(0.0, 0.0, np.zeros(()), *(cmd[..., i, None] for i in range(3)), t)
    return np.stack(np.broadcast_arrays(x, y, yaw), axis=-1)


def _arc_chain(means: np.ndarray, h: float) -> np.ndarray:
    """``(..., n, 3)`` poses after each of ``n`` arcs of ``h`` s at velocities ``means``."""
    poses = np.empty(means.shape)
    if means.ndim == 2:  # one hold: float math, ~10x faster than 0-d arrays
        x = y = yaw = 0.0
        for k, (vx, vy, wz) in enumerate(means.tolist()):
            x, y, yaw = arc_end_pose(x, y, yaw, vx, vy, wz, h)
            poses[k] = (x, y, yaw)
        return poses
    x = y = yaw = np.zeros(means.shape[:-2])
    for k in range(means.shape[-2]):
        x, y, yaw = _np_arc(x, y, yaw, *(means[..., k, i] for i in range(3)), h)
        poses[..., k, 0], poses[..., k, 1], poses[..., k, 2] = x, y, yaw
    return poses


def _vec3(value: Sequence[float], what: str) -> np.ndarray:
    return np.array(finite_vector(what, value, 3))


# ----------------------------------------------------------------------- body
class KinematicBody(BoundBody):
    """The Go2 as a rigid standing body on planar joints, moved exactly.

    Example:
        >>> from pcbf_gym.envs.scene_xml import scene_xml
        >>> body = KinematicBody()
        >>> model = mujoco.MjModel.from_xml_string(scene_xml("", body.xml()))
        >>> data = mujoco.MjData(model)
        >>> body.bind(model, data)
        >>> body.reset((0.0, 0.0, 0.0))
        >>> body.apply((1.0, 0.0, 0.0), 0.5)
        >>> body.pose.round(6).tolist()
        [0.5, 0.0, 0.0]
    """

    def __init__(self, config: KinematicBodyConfig | None = None) -> None:
        self.config = KinematicBodyConfig() if config is None else config
        if not isinstance(self.config, KinematicBodyConfig):
            raise ValueError(f"config must be a KinematicBodyConfig, got {type(config).__name__}")
        self._noise_std = np.asarray(self.config.noise_std, dtype=np.float64)
        self._has_noise = bool(np.any(self._noise_std > 0.0))
        half, center = go2_model.collision_box_b(
            self.config.standing_height, self.config.floor_clearance
        )
        self._footprint = Footprint(
            (float(half[0]), float(half[1])), (float(center[0]), float(center[1]))
        )
        self._pose = np.zeros(3)
        self._vel = np.zeros(3)

    # -- building and binding
    def xml(self) -> str:
        """The Go2 ``<body>`` snippet in kinematic mode (see :func:`go2_mjcf.go2_body_xml`)."""
        cfg = self.config
        return go2_mjcf.go2_body_xml(
            cfg.name,
            "kinematic",
            base_height=cfg.standing_height,
            lidar_pos_b=cfg.lidar_pos_b,
            floor_clearance=cfg.floor_clearance,
        )

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Look up the planar joints' qpos/qvel addresses and the robot's geoms.

        Raises:
            ValueError: If the model lacks the robot's body or joints.
        """
        name = self.config.name
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if body < 0:
            raise ValueError(f"model has no body {name!r}; was it built from xml()?")
        adr, dof = [], []
        for suffix in ("x", "y", "yaw"):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}_{suffix}")
            if jid < 0:
                raise ValueError(f"model has no joint {name}_{suffix!s}")
            adr.append(int(model.jnt_qposadr[jid]))
            dof.append(int(model.jnt_dofadr[jid]))
        self._qadr = np.array(adr)
        self._vadr = np.array(dof)
        self._body_id = int(body)
        self._attach(model, data, body)

    # -- driving
    def reset(self, pose: Sequence[float], rng: np.random.Generator | None = None) -> None:
        """Place the robot at ``pose`` (x m, y m, yaw rad; world), at rest.

        ``rng`` is unused (the kinematic body has no reset randomness); it is accepted for
        the :class:`RobotBody` interface.

        Raises:
            ValueError: On a bad pose; RuntimeError if not bound.
        """
        p = _vec3(pose, "pose")
        self._pose[:] = (p[0], p[1], wrap_angle(p[2]))
        self._vel[:] = 0.0
        self._write()

    def apply(
        self,
        command_b: Sequence[float],
        duration: float,
        rng: np.random.Generator | None = None,
    ) -> None:
        """Advance the pose over one control period (exact arc, optional lag and noise).

        Args:
            command_b: (3,) command (vx m/s, vy m/s, wz rad/s), body frame.
            duration: Control period, s (>= 0).
            rng: Source of the command noise; required when ``noise_std`` is non-zero.

        Raises:
            ValueError: On a bad command, duration or missing rng; RuntimeError if not bound.
        """
        cmd = _vec3(command_b, "command_b")
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be a finite time >= 0 s, got {duration!r}")
        if self._has_noise:
            if not isinstance(rng, np.random.Generator):
                raise ValueError("rng (numpy.random.Generator) is required when noise_std > 0")
            cmd = cmd + rng.normal(0.0, 1.0, 3) * self._noise_std
        if self.config.tau == 0.0:
            self._pose[:] = arc_end_pose(*self._pose, *cmd, float(duration))
            self._vel[:] = cmd
        else:
            self._lagged(cmd, float(duration))
        self._pose[2] = wrap_angle(self._pose[2])
        self._write()

    def _lagged(self, cmd: np.ndarray, duration: float) -> None:
        """First-order-lag integration over ``duration`` (see the module docstring)."""
        n, h, decay, mean_gain = lag_schedule(self.config, duration)
        x, y, yaw = self._pose
        v = self._vel.copy()
        for _ in range(n):
            mean = cmd + (v - cmd) * mean_gain
            x, y, yaw = arc_end_pose(x, y, yaw, mean[0], mean[1], mean[2], h)
            v = cmd + (v - cmd) * decay
        self._pose[:] = (x, y, yaw)
        self._vel[:] = v

    def _write(self) -> None:
        """Write qpos/qvel, then update kinematics, cameras/lights and contacts.

        Runs ``mj_kinematics``, ``mj_comPos``, ``mj_camlight`` and ``mj_collision``: every
        position-dependent quantity that sensors, metrics and rendering read is current;
        no dynamics is computed.
        """
        m, d = self._bound()
        d.qpos[self._qadr] = self._pose
        c, s = math.cos(self._pose[2]), math.sin(self._pose[2])
        vx, vy, wz = self._vel
        d.qvel[self._vadr] = (c * vx - s * vy, s * vx + c * vy, wz)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)  # subtree com, for the trackcom camera
        mujoco.mj_camlight(m, d)  # camera and light poses, for rendering
        mujoco.mj_collision(m, d)

    # -- state
    @property
    def pose(self) -> np.ndarray:
        """(3,) float64 (x m, y m, yaw rad in [-pi, pi)), world frame (a copy)."""
        return self._pose.copy()

    @property
    def velocity_b(self) -> np.ndarray:
        """(3,) float64 applied velocity (vx m/s, vy m/s, wz rad/s), body frame (a copy).

        It is the velocity at the end of the last period (with lag: the lagged state).
        """
        return self._vel.copy()

    @property
    def root_body(self) -> str:
        """Name of the root (base) body."""
        return self.config.name

    @property
    def sensor_site(self) -> str:
        """Name of the LiDAR mount site."""
        return go2_model.LIDAR_SITE
