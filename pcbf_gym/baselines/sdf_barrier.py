"""Baseline B's barrier: the smoothed signed distance of a rectangular footprint.

Unlu et al. (ICRA 2024) model the robot as a rectangle of length ``L`` and half-width
``r`` in the body frame B (x forward, y left, z up). For a point
with footprint coordinates ``(xi, eta) = (x - c_x, y - c_y)`` (``c = center_b``):

    A = eta^2 - r^2,   B = xi^2 - (L/2)^2                       (m^2)
    s = k^2 ln((exp(A/k^2) + exp(B/k^2)) / 2)                   (smooth max of A, B)
      = max(A, B) + k^2 (ln(1 + exp(-|A - B|/k^2)) - ln 2)      (the form computed here)
    grad_q s = 2 (w_A (0, eta) + w_B (xi, 0)),  w_A = sigmoid((A - B)/k^2) = 1 - w_B

``max(A, B) > 0`` exactly when the point lies outside the sharp rectangle, and
``max(A, B) - k^2 ln 2 <= s <= max(A, B)``. The squared lengths make the naive
``exp(A/k^2)`` overflow for points only ~13 m away (``A/k^2 > 709`` with ``k = 0.5``);
the factored form above never exponentiates a positive number, and the softmin over
points is shifted by its minimum like the Vessel's:

    H = softmin_delta(s_j) - offset,
    softmin_delta = s_min - delta ln((1/N) sum_j exp(-(s_j - s_min)/delta))

(``softmin="sum"`` drops the 1/N). Softmin bound: ``s_min <= softmin <= s_min + delta ln N``
for ``"mean"``; with ``delta = 0.15`` a ring of ``N = 1000`` points gives a slack of
1.04 m^2 > ``offset = 0.4``, so ``H >= 0`` alone does not prove clearance in the
``"consistent"`` mode (``s_min`` and ``distance`` of the result do).

**Value modes.** The baseline's released code uses the hard minimum of the exact signed
distances to the sharp rectangle as the barrier value and the smoothed gradient as its
direction.

- ``"faithful"`` (default): ``h = min_j sd_j - distance_offset`` in m, with ``sd_j`` the
  exact signed distance of point ``j`` to the sharp rectangle (negative inside), and
  ``distance_offset = 0.4`` m: our reading of "H = softmin - 0.4" carried over to the
  distance value (the release's margin; set 0 for the bare distance). The gradient is
  the softmin gradient of ``s``, by default (``gradient="unit"``) scaled so its planar
  translation part ``(dh/dvx, dh/dvy)`` has unit norm, as the gradient of a distance
  has ("its direction"); the yaw entry is scaled by the same factor, so ``grad`` is the
  Lie derivative of a function whose position gradient is a unit vector.
  ``gradient="raw"`` keeps the softmin gradient of ``s`` unscaled (m^2 per m).
- ``"consistent"``: ``h = H`` (m^2) and ``grad = Lg H`` exactly.

**Lie derivative.** A static point moves in B as ``dp/dt = -v - w x p`` (the paper's
control model; rotation about the body origin, not about ``center_b``),
so for ``u = (vx, vy, wz)`` and ``g = grad_q s``:
``Lg s = (-g_x, -g_y, y g_x - x g_y)``, and for the 6-D twist
``(vx, vy, vz, wx, wy, wz)``: ``(-g_x, -g_y, 0, z g_y, -z g_x, y g_x - x g_y)`` (roll and
pitch rates move a point's x, y when ``z != 0``; for the ground robot they are zero).

**2D barrier.** Only x and y enter the value; ``center_b[2]`` and the points' z are
ignored except in the roll/pitch entries of ``grad_twist``. ``center_b`` is ``(3,)`` like
the Vessel's so configs are interchangeable (e.g. ``(0, 0, 0.25)``, the height of the
Go2Nav ring LiDAR, whose hits all lie at z = 0.25 in the base frame).

Example:
    >>> import numpy as np
    >>> from pcbf_gym.baselines import SDFBarrier
    >>> r = SDFBarrier()(np.array([[1.5, 0.0, 0.25]]))  # 1 m ahead of the 1.0 m footprint
    >>> round(r.distance, 6), round(r.h, 6), (r.grad.round(6) + 0.0).tolist()
    (1.0, 0.6, [-1.0, 0.0, 0.0])
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from pcbf_gym.cbf.vessel_math import softmin_offset
from pcbf_gym.config import Config, Finite, Positive, coerce

__all__ = [
    "GRADIENT_MODES",
    "RELEASE_FOOTPRINT",
    "VALUE_MODES",
    "SDFBarrier",
    "SDFBarrierConfig",
    "SDFBarrierResult",
    "rectangle_distance",
    "smooth_max_terms",
]

#: ``"faithful"``: hard-min exact signed distance as value; ``"consistent"``: H for both.
ValueMode = Literal["faithful", "consistent"]
VALUE_MODES: tuple[str, ...] = typing.get_args(ValueMode)
#: Faithful-mode gradient: ``"unit"`` planar norm (a distance's) or ``"raw"`` (of s).
GradientMode = Literal["unit", "raw"]
GRADIENT_MODES: tuple[str, ...] = typing.get_args(GradientMode)
#: ``(L, r)`` of the authors' release, m (the default is the like-for-like (1.0, 0.3)).
RELEASE_FOOTPRINT = (1.25, 0.25)

_LN2 = math.log(2.0)
#: A planar gradient norm below this cannot be scaled to unit length (left raw).
_TINY_NORM = 1e-12


@dataclass(frozen=True)
class SDFBarrierConfig(Config):
    """Footprint, smoothing and value mode of the signed-distance barrier.

    Attributes:
        length: Footprint length ``L`` along body x, m (> 0). Default 1.0 m (choice:
            like-for-like with the Vessel's 0.5 m semi-axis); the release uses 1.25 m
            (:data:`RELEASE_FOOTPRINT`, :meth:`release`).
        half_width: Footprint half-width ``r`` along body y, m (> 0). Default 0.3 m
            (choice, the Vessel's 0.3 m); the release uses 0.25 m.
        k: Smooth-max temperature ``k`` of ``s`` in m (> 0): ``k^2`` scales ``A, B``.
        delta: Softmin temperature over points, m^2 (> 0).
        offset: Subtracted from the softmin of ``s``: ``H = softmin - offset``, m^2.
        distance_offset: Subtracted from the hard-min signed distance in the
            ``"faithful"`` mode, m (our reading of the same 0.4 margin; see the module).
        mode: One of :data:`VALUE_MODES`.
        gradient: One of :data:`GRADIENT_MODES` (``"faithful"`` mode only; the
            ``"consistent"`` mode always returns the exact ``Lg H``).
        softmin: ``"mean"`` (with 1/N, as the Vessel and the spec) or ``"sum"``.
        center_b: ``(3,)`` footprint centre in the body frame, m; z is ignored (2D).
    """

    length: Positive = 1.0
    half_width: Positive = 0.3
    k: Positive = 0.5
    delta: Positive = 0.15
    offset: Finite = 0.4
    distance_offset: Finite = 0.4
    mode: ValueMode = "faithful"
    gradient: GradientMode = "unit"
    softmin: Literal["mean", "sum"] = "mean"
    center_b: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)

    @classmethod
    def release(cls, **overrides: Any) -> SDFBarrierConfig:
        """The authors' footprint ``(L, r) = (1.25, 0.25)`` m; other fields as given."""
        length, half_width = RELEASE_FOOTPRINT
        return cls(**{"length": length, "half_width": half_width, **overrides})


@dataclass(frozen=True)
class SDFBarrierResult:
    """The barrier on one cloud (satisfies :class:`~pcbf_gym.cbf.BarrierResult`).

    Attributes:
        h: Barrier value: ``min_j sd_j - distance_offset`` (m, ``"faithful"``) or
            ``H`` (m^2, ``"consistent"``); ``+inf`` for an empty cloud.
        grad: ``(3,)`` Lg h for ``u = (vx, vy, wz)``, per (m/s, m/s, rad/s).
        grad_twist: ``(6,)`` Lg h for the body twist ``(vx, vy, vz, wx, wy, wz)``.
        h_min: Hard-minimum counterpart of ``h``: ``h`` itself (``"faithful"``) or
            ``s_min - offset`` (``"consistent"``).
        h_smooth: ``H = softmin_delta(s_j) - offset``, m^2, in both modes.
        s_min: ``min_j s_j``, m^2 (> 0 proves every point outside the sharp rectangle).
        distance: ``min_j sd_j``, the exact clearance to the sharp rectangle, m.
        index: Row of the critical point (of ``sd`` when faithful, of ``s`` when
            consistent); ``-1`` if empty.
        n_points: Number of points ``N``.
    """

    h: float
    grad: NDArray[np.float64]
    grad_twist: NDArray[np.float64]
    h_min: float
    h_smooth: float
    s_min: float
    distance: float
    index: int
    n_points: int


def smooth_max_terms(
    q: NDArray[np.float64], length: float, half_width: float, k: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Per-point ``s`` and its gradient in footprint coordinates, overflow-safe.

    Args:
        q: ``(N, 2)`` float64 footprint coordinates ``(xi, eta)``, m.
        length: ``L``, m.
        half_width: ``r``, m.
        k: Smooth-max temperature, m.

    Returns:
        ``s`` ``(N,)`` m^2, ``ds/dxi`` ``(N,)`` and ``ds/deta`` ``(N,)``, m.
    """
    xi, eta = q[:, 0], q[:, 1]
    k2 = k * k
    a = eta * eta - half_width * half_width
    b = xi * xi - 0.25 * length * length
    e = np.exp(-np.abs(a - b) / k2)  # in (0, 1]: never overflows
    s = np.maximum(a, b) + k2 * (np.log1p(e) - _LN2)
    w_a = np.where(a >= b, 1.0, e) / (1.0 + e)
    return s, 2.0 * (1.0 - w_a) * xi, 2.0 * w_a * eta


def rectangle_distance(
    q: NDArray[np.float64], length: float, half_width: float
) -> NDArray[np.float64]:
    """Exact signed distance of points to the sharp rectangle (negative inside).

    Args:
        q: ``(N, 2)`` float64 footprint coordinates, m.
        length: ``L``, m.
        half_width: ``r``, m.

    Returns:
        ``(N,)`` signed distances, m.
    """
    d = np.abs(q) - (0.5 * length, half_width)
    outside = np.hypot(np.maximum(d[:, 0], 0.0), np.maximum(d[:, 1], 0.0))
    return outside + np.minimum(d.max(axis=1), 0.0)


class SDFBarrier:
    """Point-cloud CBF of a smoothed rectangular footprint (see the module docstring).

    Implements the :class:`~pcbf_gym.cbf.Barrier` protocol, so it plugs into
    :class:`~pcbf_gym.wrappers.VesselSafetyFilter` (``barrier=SDFBarrier()``) and the
    CBF-QP ("Mariner + baseline B").

    Args:
        config: An :class:`SDFBarrierConfig`, or None for the defaults; keyword
            arguments override its fields (``SDFBarrier(mode="consistent")``).

    Raises:
        ValueError: On any invalid parameter, naming it.
    """

    def __init__(self, config: SDFBarrierConfig | None = None, **overrides: Any) -> None:
        self.config = coerce(SDFBarrierConfig, config, overrides)
        self._center = np.asarray(self.config.center_b[:2])

    def __repr__(self) -> str:
        return f"SDFBarrier({self.config})"

    def __call__(self, points_b: NDArray[np.floating] | Any) -> SDFBarrierResult:
        """Evaluate the barrier on one body-frame cloud.

        Args:
            points_b: ``(N, 3)`` float, m, body frame. ``N = 0`` is an open field
                (``h = +inf``, zero gradients).

        Returns:
            An :class:`SDFBarrierResult`.

        Raises:
            ValueError: If the shape is not ``(N, 3)``, a point is NaN/inf, or a point is
                so far away (> ~1e150 m) that its squared length overflows.
        """
        p = np.asarray(points_b, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points_b must have shape (N, 3), got {p.shape}")
        n = p.shape[0]
        if n == 0:
            return SDFBarrierResult(
                math.inf, np.zeros(3), np.zeros(6), math.inf, math.inf, math.inf, math.inf, -1, 0
            )
        if not np.isfinite(p).all():
            bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
            raise ValueError(f"points_b has NaN or inf coordinates in rows {bad[:10].tolist()}")
        c = self.config
        q = p[:, :2] - self._center
        s, gx, gy = smooth_max_terms(q, c.length, c.half_width, c.k)
        j_s = int(s.argmin())
        s_min = float(s[j_s])
        if not math.isfinite(float(s.max())):
            raise ValueError("points_b coordinates overflow the barrier's squared lengths")
        w = np.exp((s_min - s) * (1.0 / c.delta))  # shifted: every exponent <= 0
        weight_sum = float(w.sum())  # >= 1 (the minimum's own weight)
        w /= weight_sum  # d softmin / d s_j, for "mean" and "sum" alike
        gx_w, gy_w = gx * w, gy * w
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        twist = np.array(
            [
                -gx_w.sum(),
                -gy_w.sum(),
                0.0,
                z.dot(gy_w),
                -z.dot(gx_w),
                y.dot(gx_w) - x.dot(gy_w),
            ]
        )
        h_smooth = s_min + float(softmin_offset(weight_sum, n, c.delta, c.softmin)) - c.offset
        sd = rectangle_distance(q, c.length, c.half_width)
        j_d = int(sd.argmin())
        distance = float(sd[j_d])
        if c.mode == "consistent":
            h, h_min, index = h_smooth, s_min - c.offset, j_s
        else:
            h = h_min = distance - c.distance_offset
            index = j_d
            if c.gradient == "unit":
                norm = math.hypot(twist[0], twist[1])
                if norm > _TINY_NORM:
                    twist /= norm
        return SDFBarrierResult(
            h, twist[[0, 1, 5]], twist, h_min, h_smooth, s_min, distance, index, n
        )
