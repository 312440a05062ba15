"""Vessel: the higher-order-ellipsoid point-cloud control barrier function.

The Vessel is an axis-aligned higher-order ellipsoid around the robot (body frame B:
x forward, y left, z up, origin at the base centre). Each LiDAR point ``p_j`` gives
``h_j = alpha_j - beta`` with ``alpha_j = sum_k |p_jk / ax_k|^(2d)`` (> 1 outside), and
the barrier is their softmin. Its gradient ``Lg h`` maps the body velocity command to
``dh/dt``, so a CBF-QP on it needs no state estimate (the paper's Vessel).

**Softmin bound.** With the paper's 1/N inside the log (``softmin="mean"``),
``min_j h_j <= h <= min_j h_j + delta ln N``: ``h >= 0`` proves every point outside the
Vessel only when ``beta - 1 > delta ln N``. A call whose cloud breaks that condition
raises ``ValueError``. ``N`` is the number of valid points: the cloud's rows, and in a
masked batch each env's valid slots (on both backends). ``softmin="sum"`` drops the 1/N,
which makes ``h`` a lower bound of the minimum (``min - delta ln N <= h <= min``):
conservative for any ``N``.

**Far points** are moved in to a bounded distance first (``vessel_math.pull_in``), so a
finite cloud always gives a finite ``h`` and gradient, on both backends alike.

Example:
    >>> import numpy as np
    >>> from pcbf_gym.cbf import Vessel
    >>> vessel = Vessel(semi_axes=(0.5, 0.3, 0.2), beta=1.5, delta=1e-3)
    >>> r = vessel(np.array([[1.0, 0.0, 0.0]]))   # one point 1 m ahead
    >>> round(r.h, 6), r.grad.round(3).tolist()     # alpha = 4, moving forward lowers h
    (2.5, [-8.0, -0.0, 0.0])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

import pcbf_gym.cbf.vessel_math as vessel_math
from pcbf_gym.cbf.vessel_math import SOFTMIN_MODES
from pcbf_gym.cbf.vessel_types import (
    VesselBatchResult,
    VesselResult,
    empty_result,
    raise_nonfinite,
    twist_to_u,
)
from pcbf_gym.utils.checks import (
    boolean,
    finite_vector,
    integer,
    is_real,
    nonnegative,
    one_of,
    positive,
    require,
)

if TYPE_CHECKING:
    from pcbf_gym.cbf.vessel_warp import WarpVessel

__all__ = ["BACKENDS", "Vessel", "VesselConfig"]

BACKENDS = ("numpy", "warp")


@dataclass(frozen=True)
class VesselConfig:
    """Shape and softmin of the Vessel (defaults: the paper's values).

    Attributes:
        semi_axes: ``(a, b, c)`` in m, the Vessel's half lengths along body x, y, z.
        order: Higher-order ellipsoid order ``d >= 1`` (1 = ordinary ellipsoid).
        beta: Safety margin, ``>= 1``; ``h_j = alpha_j - beta``.
        delta: Softmin temperature, ``> 0`` (smaller: closer to the hard minimum).
        softmin: ``"mean"`` (the paper's, upper bound of the min, validity checked per
            call) or ``"sum"`` (conservative lower bound).
        center_b: ``(3,)`` m, the Vessel's centre in the body frame. The body frame's
            origin stays the rotation centre of the motion model; only the ellipsoid
            moves. E.g. ``(0, 0, 0.25)`` puts it at the height of a horizontal LiDAR ring
            mounted 0.25 m above the base, so that the ring's hits (all at z = 0.25) fall
            within its vertical extent.
        obstacle_speed: m/s, a bound on how fast any world point may move (finite,
            ``>= 0``; 0, the default, is a static scene). Each result then carries the
            worst-case loss of ``dh/dt`` this motion can cause (``motion_cost``,
            ``vessel_math.point_motion_cost``), which the CBF-QP's row subtracts.
    """

    semi_axes: tuple[float, float, float] = (0.5, 0.3, 0.2)
    order: int = 1
    beta: float = 1.5
    delta: float = 1e-3
    softmin: str = "mean"
    center_b: tuple[float, float, float] = (0.0, 0.0, 0.0)
    obstacle_speed: float = 0.0

    def __post_init__(self) -> None:
        axes = self.semi_axes
        if not isinstance(axes, (tuple, list, np.ndarray)) or len(axes) != 3:
            raise ValueError(f"semi_axes must be 3 lengths (a, b, c) in m, got {axes!r}")
        for name, v in zip("abc", axes, strict=True):
            positive(f"semi_axes[{name}]", v)
        object.__setattr__(self, "semi_axes", tuple(float(v) for v in axes))
        object.__setattr__(self, "order", integer("order", self.order, minimum=1))
        beta = self.beta
        ok = is_real(beta) and math.isfinite(beta) and beta >= 1
        require(ok, "beta", beta, "a finite number >= 1 (1 = the Vessel's own surface)")
        object.__setattr__(self, "beta", float(beta))
        object.__setattr__(self, "delta", positive("delta", self.delta))
        one_of("softmin", self.softmin, SOFTMIN_MODES)
        object.__setattr__(self, "center_b", finite_vector("center_b", self.center_b, 3, "m"))
        speed = nonnegative("obstacle_speed", self.obstacle_speed)
        object.__setattr__(self, "obstacle_speed", speed)

    @property
    def max_points(self) -> float:
        """Largest cloud size N with ``beta - 1 > delta ln N`` (inf for ``softmin="sum"``)."""
        if self.softmin == "sum":
            return math.inf
        exponent = (self.beta - 1.0) / self.delta
        if exponent > 700:
            return math.inf
        n = math.exp(exponent)
        return math.ceil(n) - 1.0 if n == math.ceil(n) else math.floor(n)


class Vessel:
    """Point-cloud CBF of a higher-order ellipsoid (see the module docstring).

    Args:
        semi_axes: ``(a, b, c)`` in m.
        order: Ellipsoid order ``d``, a positive integer.
        beta: Safety margin ``>= 1``.
        delta: Softmin temperature ``> 0``.
        softmin: ``"mean"`` (paper) or ``"sum"`` (conservative).
        backend: ``"numpy"`` (float64, fastest for one cloud on a CPU) or ``"warp"``
            (float32 kernels; device-resident batches).
        device: ``"cpu"``, ``"cuda"`` or ``"cuda:N"``; only the Warp backend uses a GPU.
        center_b: ``(3,)`` Vessel centre in the body frame, m (see :class:`VesselConfig`).
        obstacle_speed: Bound on the world points' speed, m/s (see :class:`VesselConfig`).

    Raises:
        ValueError: On any invalid parameter, naming it.
    """

    def __init__(
        self,
        semi_axes: tuple[float, float, float] = (0.5, 0.3, 0.2),
        order: int = 1,
        beta: float = 1.5,
        delta: float = 1e-3,
        softmin: str = "mean",
        backend: str = "numpy",
        device: str = "cpu",
        center_b: tuple[float, float, float] = (0.0, 0.0, 0.0),
        obstacle_speed: float = 0.0,
    ) -> None:
        self.config = VesselConfig(semi_axes, order, beta, delta, softmin, center_b, obstacle_speed)
        one_of("backend", backend, BACKENDS)
        if backend == "numpy" and device != "cpu":
            raise ValueError(f"the numpy backend runs on 'cpu' only, got device={device!r}")
        self.backend = backend
        self._inv_axes_sq = 1.0 / np.square(np.asarray(self.config.semi_axes))
        self._max_points = self.config.max_points
        self._cutoff = vessel_math.WEIGHT_CUTOFF * self.config.delta
        self._coef = vessel_math.feature_coef(self._inv_axes_sq, self.config.order)
        self._center = np.asarray(self.config.center_b)
        self._offset = bool(self._center.any())
        # growth above this may come from a point beyond vessel_math.far_radius
        self._far_growth = vessel_math.FAR_GROWTH / 3.0
        self._warp: WarpVessel | None = None
        if backend == "warp":
            from pcbf_gym.cbf.vessel_warp import WarpVessel

            self._warp = WarpVessel(self.config, device)
        self.device = self._warp.device if self._warp is not None else "cpu"

    @property
    def runtime(self) -> WarpVessel | None:
        """The Warp runtime (buffers, recorded launches) of the ``"warp"`` backend, else None.

        For code that drives the kernel itself (:class:`~pcbf_gym.cbf.batch_filter.
        BatchSafetyFilter` fuses the QP into the Vessel's launch); pass
        :meth:`check_count` to its ``launch``.
        """
        return self._warp

    @classmethod
    def from_config(
        cls, config: VesselConfig, backend: str = "numpy", device: str = "cpu"
    ) -> Vessel:
        """Build a Vessel from a :class:`VesselConfig`."""
        c = config
        return cls(
            c.semi_axes, c.order, c.beta, c.delta, c.softmin, backend, device, c.center_b,
            c.obstacle_speed,
        )  # fmt: skip

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle, copy and deep-copy as config + backend + device.

        The Warp runtime holds device buffers and recorded launches (ctypes pointers,
        not picklable); the copy builds its own, so it can live in another process
        (e.g. a subprocess vector env) or be deep-copied by a wrapper's recorded
        constructor arguments.
        """
        return Vessel.from_config, (self.config, self.backend, self.device)

    def __repr__(self) -> str:
        c = self.config
        return (
            f"Vessel(semi_axes={c.semi_axes}, order={c.order}, beta={c.beta}, delta={c.delta}, "
            f"softmin={c.softmin!r}, center_b={c.center_b}, "
            f"obstacle_speed={c.obstacle_speed}, backend={self.backend!r}, "
            f"device={self.device!r})"
        )

    # ------------------------------------------------------------------ single cloud
    def __call__(
        self,
        points_b: NDArray[np.floating] | Any,
        *,
        point_velocity_b: NDArray[np.floating] | None = None,
        velocity_error: float = 0.0,
    ) -> VesselResult:
        """Evaluate the Vessel on one body-frame cloud.

        Args:
            points_b: ``(N, 3)`` float, m, body frame. ``N = 0`` is an open field.
            point_velocity_b: ``(N, 3)`` m/s, an estimate of each point's own velocity
                (its world velocity in body axes, without the motion the robot causes),
                or None: ``motion_cost`` then uses the speed bound alone. Numpy backend.
            velocity_error: m/s, bound on each estimate's error (``>= 0``).

        Returns:
            A :class:`VesselResult`.

        Raises:
            ValueError: If the shape is not ``(N, 3)``, a point is NaN/inf, or the
                softmin bound ``beta - 1 > delta ln N`` fails (``softmin="mean"``);
                on velocity estimates that do not fit the cloud.
        """
        velocity, velocity_error = self._velocities(points_b, point_velocity_b, velocity_error)
        if self._warp is not None:
            return self._warp.single(points_b, self.check_count)
        p = np.asarray(points_b, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points_b must have shape (N, 3), got {p.shape}")
        n = p.shape[0]
        if n == 0:
            return empty_result()
        self.check_count(n)
        c = self.config
        center = self._center if self._offset else None
        alpha = vessel_math.growth(p, self._inv_axes_sq, c.order, center)
        if not alpha.max() <= self._far_growth:  # NaN input, or a point to pull in
            p = self._pulled_in(p)
            alpha = vessel_math.growth(p, self._inv_axes_sq, c.order, center)
        j = int(alpha.argmin())
        a_min = alpha[j]
        # Only points with a non-zero float64 weight matter (see WEIGHT_CUTOFF).
        near = np.flatnonzero(alpha <= a_min + self._cutoff)
        w = np.exp((a_min - alpha.take(near)) * (1.0 / c.delta))
        s = w.sum()
        q = p.take(near, axis=0)
        if self._offset:
            q -= self._center
        f = vessel_math.features(q.T, self._inv_axes_sq, c.order)
        twist = f.dot(w)
        twist *= self._coef * (-1.0 / s)
        if self._offset:
            vessel_math.shift_moment(twist, self._center)
        h_min = float(a_min) - c.beta
        h = h_min + vessel_math.softmin_offset(float(s), n, c.delta, c.softmin)
        cost = 0.0
        if c.obstacle_speed > 0.0 or velocity is not None:
            g = vessel_math.grad_alpha(q, self._inv_axes_sq, c.order)
            v = None if velocity is None else velocity.take(near, axis=0)
            per_point = vessel_math.point_motion_cost(g, c.obstacle_speed, v, velocity_error)
            cost = float(per_point.dot(w)) / float(s)
        return VesselResult(h, h_min, twist_to_u(twist), twist, j, n, cost)

    def _velocities(
        self, points_b: Any, point_velocity_b: Any | None, velocity_error: float
    ) -> tuple[NDArray[np.float64] | None, float]:
        """Checked velocity estimates (float64, the cloud's shape) and their error bound."""
        if point_velocity_b is None:
            return None, 0.0
        if self._warp is not None:
            raise ValueError("point_velocity_b is supported on the numpy backend only")
        velocity = np.asarray(point_velocity_b, dtype=np.float64)
        if velocity.shape != np.shape(points_b) or not np.isfinite(velocity).all():
            raise ValueError(
                f"point_velocity_b must be finite with the cloud's shape "
                f"{np.shape(points_b)}, got {velocity.shape}"
            )
        return velocity, nonnegative("velocity_error", velocity_error)

    def _pulled_in(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """``p`` with its far points moved in (``vessel_math.pull_in``); raises on NaN/inf."""
        if not np.isfinite(p).all():
            raise_nonfinite(p)
        q = vessel_math.pull_in(p - self._center, self._inv_axes_sq, self.config.order)
        return q + self._center

    def check_count(self, n: int) -> None:
        """Check that a cloud of ``n`` points keeps the softmin bound (module docstring).

        Raises:
            ValueError: If ``n`` exceeds :attr:`VesselConfig.max_points`
                (``beta - 1 <= delta ln n`` with ``softmin="mean"``).
        """
        if n > self._max_points:
            c = self.config
            raise ValueError(
                f"softmin bound violated: beta - 1 = {c.beta - 1:g} <= delta * ln(N) = "
                f"{c.delta * math.log(n):g} for N = {n} points, so h >= 0 would not "
                f"guarantee clearance (at most {self._max_points:g} points allowed). Use "
                "softmin='sum' (conservative), a larger beta or a smaller delta."
            )

    # ------------------------------------------------------------------ batches
    def batch(
        self,
        points_b: Any,
        mask: Any | None = None,
        *,
        validate: bool | None = None,
        point_velocity_b: Any | None = None,
        velocity_error: float = 0.0,
    ) -> VesselBatchResult:
        """Evaluate the Vessel on ``B`` clouds of ``N`` slots each.

        Args:
            points_b: ``(B, N, 3)`` float32/float64, m, body frame; numpy, torch or Warp
                (``(B, N)`` of ``wp.vec3``). Entries where ``mask`` is False are ignored,
                whatever their value.
            mask: ``(B, N)`` bool/uint8 validity, or None (all valid).
            validate: Raise ``ValueError`` on non-finite valid points. Default: True
                for numpy input; for device arrays the default False avoids a host
                round-trip and reports them in ``status`` instead.
            point_velocity_b: ``(B, N, 3)`` m/s, finite (any value in masked-out slots),
                estimates of each point's own velocity (see :meth:`__call__`), or None.
                Numpy backend.
            velocity_error: m/s, bound on each estimate's error (``>= 0``).

        Returns:
            A :class:`VesselBatchResult` in the input's array kind.
        """
        if validate is not None:
            boolean("validate", validate)
        velocity, velocity_error = self._velocities(points_b, point_velocity_b, velocity_error)
        if self._warp is not None:
            return self._warp.batch(points_b, mask, validate, self.check_count)
        p, m = _host_batch(points_b, mask)
        motion = None if velocity is None else (velocity, velocity_error)
        return _numpy_batch(p, m, self._inv_axes_sq, self.config, self.check_count, motion)


def _host_batch(points_b: Any, mask: Any | None) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    p = np.asarray(points_b, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 3:
        raise ValueError(f"points_b must have shape (B, N, 3), got {p.shape}")
    if mask is None:
        m = np.ones(p.shape[:2], dtype=bool)
    else:
        m = np.asarray(mask)
        if m.shape != p.shape[:2]:
            raise ValueError(f"mask must have shape {p.shape[:2]} (B, N), got {m.shape}")
        m = m.astype(bool, copy=False)
    return p, m


def _numpy_batch(
    p: NDArray[np.float64],
    m: NDArray[np.bool_],
    inv_axes_sq: NDArray[np.float64],
    c: VesselConfig,
    check_count: Any,
    motion: tuple[NDArray[np.float64], float] | None = None,
) -> VesselBatchResult:
    if p.shape[1] == 0:  # no slots: one masked-out slot per env gives the empty results
        p, m = np.zeros((len(p), 1, 3)), np.zeros((len(p), 1), dtype=bool)
    counts = m.sum(axis=1)
    if counts.size:
        check_count(int(counts.max()))
    p = np.where(m[..., None], p - np.asarray(c.center_b), 0.0)
    if not np.isfinite(p).all():
        env, slot = np.nonzero(~np.isfinite(p).all(axis=2))
        where = list(zip(env[:5].tolist(), slot[:5].tolist(), strict=True))
        raise ValueError(f"points_b has NaN or inf at valid (env, slot) {where}")
    p = vessel_math.pull_in(p, inv_axes_sq, c.order)
    alpha = vessel_math.growth(p, inv_axes_sq, c.order)
    f = vessel_math.features(np.swapaxes(p, 1, 2), inv_axes_sq, c.order)
    coef = vessel_math.feature_coef(inv_axes_sq, c.order)
    alpha[~m] = np.inf
    index = np.argmin(alpha, axis=1)
    a_min = np.take_along_axis(alpha, index[:, None], axis=1)[:, 0]
    nonempty = counts > 0
    shift = np.where(nonempty, a_min, 0.0)
    w = np.exp((shift[:, None] - alpha) / c.delta)
    s = w.sum(axis=1)
    safe_s = np.where(nonempty, s, 1.0)
    twist = (f @ w[:, :, None])[:, :, 0] * (-coef / safe_s[:, None])
    vessel_math.shift_moment(twist, np.asarray(c.center_b))
    twist[~nonempty] = 0.0
    h_min = a_min - c.beta
    offset = vessel_math.softmin_offset(safe_s, np.maximum(counts, 1), c.delta, c.softmin)
    h = np.where(nonempty, h_min + offset, np.inf)
    index = np.where(nonempty, index, -1)
    status = np.where(nonempty, 0, 1).astype(np.int32)
    cost = np.zeros(len(p))
    if c.obstacle_speed > 0.0 or motion is not None:
        g = vessel_math.grad_alpha(p, inv_axes_sq, c.order)
        v, error = (None, 0.0) if motion is None else motion
        per_point = vessel_math.point_motion_cost(g, c.obstacle_speed, v, error)
        cost = np.where(nonempty, (per_point * w).sum(axis=1) / safe_s, 0.0)
    return VesselBatchResult(h, h_min, twist_to_u(twist), twist, index, counts, status, cost)
