"""Mariner: needle-based preview control (picks a local subgoal from the point cloud).

``n`` needles fan out from the robot centre in the body frame B (x forward, y left,
z up). Needle ``i`` at yaw ``theta_i`` is an order-``d`` ellipsoid with semi-axes
``(s_i a_n, b_n, c_n)`` centred at ``(s_i a_n, 0, 0)`` of its own frame, so it starts at
the robot and only its length ``2 a_n s_i`` scales: each needle grows until the first
cloud point touches it, capped at ``s_max`` (the paper's Mariner, with its
sign typo fixed: ``m^d = 1 - |y'/b|^d - |z'/c|^d``). A needle is valid when
``s_i >= s_min``; the valid needle whose tip ``t_i = 2 a_n s_i (cos theta_i,
sin theta_i, 0)`` is closest to the target becomes the subgoal.

**Distance to the target** is measured in the xy plane (tips lie at z = 0; a 3-D
target's z is ignored). Ties go to the lowest needle index.

**No valid needle** (the robot is boxed in closer than ``2 a_n s_min``): the call does
not raise; it reports ``valid_any=False``, ``index=-1`` and ``subgoal_b=None`` (NaN rows
in a batch). The caller decides the fallback; holding position (zero command) is the
safe one.

**Empty cloud** (no returns): open field, every needle at ``s_max``.

**Height.** A point constrains a needle only if ``|z| < c_n`` (0.2 m), measured from the
needles' plane: give the cloud relative to it. The Go2's LiDAR ring lies at
``z_b = 0.25`` m in the base frame, so a base-frame ring is invisible to Mariner unless
shifted (``MarinerSubgoal`` does this with its ``center_b``).

Example:
    >>> import numpy as np
    >>> from pcbf_gym.planning import Mariner
    >>> mariner = Mariner(n_needles=4, distribution="paper")   # yaws -pi, -pi/2, 0, pi/2
    >>> r = mariner(np.array([[1.6, 0.0, 0.0]]), np.array([5.0, 0.0]))  # a point 1.6 m ahead
    >>> r.scales.round(6).tolist()            # s_2 = 1.6 / (2 * 0.8) = 1: needle 2 stops there
    [2.0, 2.0, 1.0, 2.0]
    >>> r.index, r.subgoal_b.round(6).tolist()
    (2, [1.6, 0.0, 0.0])
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

import pcbf_gym.planning.mariner_math as mariner_math
from pcbf_gym.planning.mariner_math import DISTRIBUTIONS
from pcbf_gym.planning.mariner_types import MarinerBatchResult, MarinerResult, raise_nonfinite
from pcbf_gym.utils.checks import (
    boolean,
    in_range,
    integer,
    is_real,
    nonnegative,
    one_of,
    positive,
    require,
)

if TYPE_CHECKING:
    from pcbf_gym.planning.mariner_warp import WarpMariner

__all__ = ["BACKENDS", "Mariner", "MarinerConfig"]

BACKENDS = ("numpy", "warp")


@dataclass(frozen=True)
class MarinerConfig:
    """Needle shape, count, directions and scale limits (defaults: the paper's values).

    Build from a mapping with ``pcbf_gym.config.from_dict(MarinerConfig, {...})``.

    Attributes:
        needle_axes: ``(a_n, b_n, c_n)`` in m: half length per unit scale, half width,
            half height. A needle of scale ``s`` reaches ``2 a_n s`` from the centre.
        order: Needle order ``dbar``, a positive integer (2 = paper, 4 = authors'
            release).
        n_needles: Number of needles ``n``, >= 1.
        distribution: Needle yaws: ``"paper"`` (``2 pi i / n - pi``), ``"release"``
            (``n`` angles evenly over ``[-7 pi / 8, 7 pi / 8]``, both ends), a callable
            ``dist(i, n) -> yaw`` (rad), or ``"custom"`` (set by ``Mariner(angles=...)``).
        s_min: Smallest scale of a valid needle, >= 0.
        s_max: Largest scale (an unobstructed needle), > 0 and >= ``s_min``.
        obstacle_speed: m/s, a bound on how fast any world point may move (0: a static
            scene, today's needles). Each needle is then checked against where its
            points can be when the robot, travelling it at ``preview_speed``, could
            first meet them: a point is moved by the distance it may cover until
            then, in any planar direction (``mariner_motion.pair_inflate``), so the
            needles stop short of gaps that are closing.
        preview_speed: m/s, the speed the robot travels a needle at (the performance
            controller's top speed, 1 m/s by default); must exceed ``obstacle_speed``.
    """

    needle_axes: tuple[float, float, float] = (0.8, 0.1, 0.2)
    order: int = 2
    n_needles: int = 100
    distribution: str | Callable[[int, int], float] = "paper"
    s_min: float = 0.5
    s_max: float = 2.0
    obstacle_speed: float = 0.0
    preview_speed: float = 1.0

    def __post_init__(self) -> None:
        axes = self.needle_axes
        if not isinstance(axes, (tuple, list, np.ndarray)) or len(axes) != 3:
            raise ValueError(f"needle_axes must be 3 lengths (a_n, b_n, c_n) in m, got {axes!r}")
        for name, v in zip(("a_n", "b_n", "c_n"), axes, strict=True):
            positive(f"needle_axes[{name}]", v)
        object.__setattr__(self, "needle_axes", tuple(float(v) for v in axes))
        object.__setattr__(self, "order", integer("order", self.order, minimum=1))
        object.__setattr__(self, "n_needles", integer("n_needles", self.n_needles, minimum=1))
        d = self.distribution
        ok = callable(d) or (isinstance(d, str) and d in DISTRIBUTIONS)
        require(ok, "distribution", d, f"one of {DISTRIBUTIONS} or a callable dist(i, n)")
        s_max = positive("s_max", self.s_max)
        object.__setattr__(self, "s_max", s_max)
        object.__setattr__(self, "s_min", in_range("s_min", self.s_min, 0.0, s_max))
        speed = nonnegative("obstacle_speed", self.obstacle_speed)
        object.__setattr__(self, "obstacle_speed", speed)
        preview = positive("preview_speed", self.preview_speed)
        object.__setattr__(self, "preview_speed", preview)
        require(speed < preview, "obstacle_speed", speed,
                f"below preview_speed={preview:g} m/s: a point as fast as the robot can "
                "close every needle")  # fmt: skip

    @property
    def inflation(self) -> float:
        """``kappa = obstacle_speed / preview_speed`` in ``[0, 1)`` (``pair_inflate``)."""
        return self.obstacle_speed / self.preview_speed


def _resolve_angles(
    config: MarinerConfig, angles: Any | None, overrides: dict[str, Any]
) -> tuple[MarinerConfig, NDArray[np.float64]]:
    """The needle yaws, and the config with ``n_needles``/``distribution`` made to match."""
    from pcbf_gym.config import replace

    if angles is not None:
        if "distribution" in overrides and overrides["distribution"] != "custom":
            raise ValueError("give either angles= or distribution=, not both")
        th = np.array(angles, dtype=np.float64)
        if th.ndim != 1 or th.size == 0:
            raise ValueError(f"angles must be a non-empty 1-D array of yaws, got shape {th.shape}")
        if not np.isfinite(th).all():
            raise ValueError("angles must be finite")
        if "n_needles" in overrides and overrides["n_needles"] != th.size:
            raise ValueError(
                f"n_needles={overrides['n_needles']} disagrees with len(angles)={th.size}"
            )
        config = replace(config, distribution="custom", n_needles=int(th.size))
    else:
        d, n = config.distribution, config.n_needles
        if d == "custom":
            raise ValueError("distribution='custom' needs the angles= argument")
        if callable(d):
            th = np.empty(n)
            for i in range(n):
                v = d(i, n)
                ok = is_real(v) and math.isfinite(v)
                require(ok, f"distribution({i}, {n})", v, "a finite real yaw (rad)")
                th[i] = v
        else:
            th = mariner_math.needle_angles(d, n)
    th.flags.writeable = False
    return config, th


def _check_target(target: Any, shape_hint: str) -> NDArray[np.float64]:
    t = np.asarray(target, dtype=np.float64)
    if t.shape not in ((2,), (3,)):
        raise ValueError(f"target_b must have shape {shape_hint}, got {t.shape}")
    if not math.isfinite(t.dot(t)) and not np.isfinite(t).all():
        raise ValueError(f"target_b must be finite, got {t.tolist()}")
    return t


class Mariner:
    """Needle preview planner (see the module docstring).

    Args:
        config: A :class:`MarinerConfig`, or None for defaults; keyword arguments
            override its fields (``Mariner(order=4, distribution="release")``).
        backend: ``"numpy"`` (the windowed evaluation of :mod:`mariner_math` in float32,
            relative error ~1e-7, up to ~1e-5 at a needle's lateral edge; fastest for one
            cloud on a CPU, ~60-100 us for 100 needles x 1024 points) or ``"warp"``
            (float32 kernels; device-resident batches). Results are float64 numpy.
        device: ``"cpu"``, ``"cuda"`` or ``"cuda:N"``; only the Warp backend uses a GPU.
        angles: ``(n,)`` explicit needle yaws (rad); sets ``n_needles = len(angles)`` and
            ``distribution = "custom"``.
        warp_kernel: The Warp backend's scale kernel, one of
            :data:`~pcbf_gym.planning.mariner_warp.KERNELS` (``"tiled"``, ``"window"``),
            or None for the device's default (``CPU_KERNEL`` / ``CUDA_KERNEL`` there);
            the kernels agree to float32 rounding, only their speed differs.
        **overrides: :class:`MarinerConfig` fields; ``distribution`` may be a callable
            ``dist(i, n) -> yaw``.

    Raises:
        ValueError: On any invalid parameter, naming it (``ConfigError``, a
            ``ValueError``, for an unknown keyword).
    """

    def __init__(
        self,
        config: MarinerConfig | None = None,
        backend: str = "numpy",
        device: str = "cpu",
        angles: Any | None = None,
        warp_kernel: str | None = None,
        **overrides: Any,
    ) -> None:
        from pcbf_gym.config import replace

        cfg = config if config is not None else MarinerConfig()
        if overrides:
            cfg = replace(cfg, **overrides)
        one_of("backend", backend, BACKENDS)
        if backend == "numpy" and device != "cpu":
            raise ValueError(f"the numpy backend runs on 'cpu' only, got device={device!r}")
        self.config, self.angles = _resolve_angles(cfg, angles, overrides)
        self.backend = backend
        self.needles = mariner_math.NeedleSet.build(self.angles)
        self._ones: dict[int, NDArray[np.float32]] = {}
        self._warp: WarpMariner | None = None
        if backend == "warp":
            from pcbf_gym.planning.mariner_warp import WarpMariner

            self._warp = WarpMariner(self.config, self.needles, device, kernel=warp_kernel)
        elif warp_kernel is not None:
            raise ValueError(f"warp_kernel needs backend='warp', got {warp_kernel!r}")
        self.device = self._warp.device if self._warp is not None else "cpu"
        self._warp_kernel = warp_kernel

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle, copy and deep-copy as config + backend + device (+ custom angles).

        The Warp runtime holds device buffers and recorded launches (ctypes pointers,
        not picklable); the copy builds its own. A callable ``distribution`` must itself
        be picklable (a module-level function, not a lambda).
        """
        custom = self.config.distribution == "custom"
        angles = self.angles.copy() if custom else None
        return _rebuild, (self.config, self.backend, self.device, angles, self._warp_kernel)

    @property
    def runtime(self) -> WarpMariner | None:
        """The Warp runtime (buffers, recorded launches) of the ``"warp"`` backend, else None.

        Its ``kernel`` attribute names the scale kernel in use
        (``mariner_warp.KERNELS``).
        """
        return self._warp

    def __repr__(self) -> str:
        c = self.config
        return (
            f"Mariner(needle_axes={c.needle_axes}, order={c.order}, n_needles={c.n_needles}, "
            f"distribution={c.distribution!r}, s_min={c.s_min}, s_max={c.s_max}, "
            f"backend={self.backend!r}, device={self.device!r})"
        )

    # ------------------------------------------------------------------ single cloud
    def __call__(self, points_b: Any, target_b: Any) -> MarinerResult:
        """Plan on one body-frame cloud.

        Args:
            points_b: ``(N, 3)`` float, m, body frame. ``N = 0`` is an open field.
            target_b: ``(2,)`` or ``(3,)`` target, m, body frame (xy distance is used).

        Returns:
            A :class:`MarinerResult`.

        Raises:
            ValueError: If a shape is wrong, a point is NaN/inf, or the target is not
                finite.
        """
        t = _check_target(target_b, "(2,) or (3,)")
        c = self.config
        nd = self.needles
        if self._warp is not None:
            scales, valid, index = self._warp.single(points_b, t)
            return self._result(scales, valid, index)
        p = np.asarray(points_b)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points_b must have shape (N, 3), got {p.shape}")
        if p.shape[0] == 0:
            scales = np.full(nd.n, c.s_max)
        else:
            p32 = np.ascontiguousarray(p, dtype=np.float32)
            if not math.isfinite(p32.ravel().dot(self._ones_of(p32.size))):
                raise_nonfinite(p)  # (else: float32 overflow, pruned like any far point)
            scales = mariner_math.needle_scales(
                p32, nd, c.needle_axes, c.order, c.s_max, c.inflation
            )
        valid = scales >= c.s_min
        tips = mariner_math.needle_tips(scales, nd.dirs, c.needle_axes[0])
        index = int(mariner_math.choose_needle(tips, valid, t[:2]))
        subgoal = tips[index].copy() if index >= 0 else None
        return MarinerResult(subgoal, index, index >= 0, scales, tips, valid, self.angles)

    def _ones_of(self, size: int) -> NDArray[np.float32]:
        ones = self._ones.get(size)
        if ones is None:
            if len(self._ones) > 8:
                self._ones.clear()
            ones = self._ones[size] = np.ones(size, dtype=np.float32)
        return ones

    def _result(
        self, scales: NDArray[np.float64], valid: NDArray[np.bool_], index: int
    ) -> MarinerResult:
        tips = mariner_math.needle_tips(scales, self.needles.dirs, self.config.needle_axes[0])
        subgoal = tips[index].copy() if index >= 0 else None
        return MarinerResult(subgoal, index, index >= 0, scales, tips, valid, self.angles)

    # ------------------------------------------------------------------ batches
    def batch(
        self, points_b: Any, target_b: Any, mask: Any | None = None, *, validate: bool | None = None
    ) -> MarinerBatchResult:
        """Plan on ``B`` clouds of ``N`` slots each.

        Args:
            points_b: ``(B, N, 3)`` float32/float64, m, body frame; numpy, torch or Warp
                (``(B, N)`` of ``wp.vec3``). Slots where ``mask`` is False are ignored,
                whatever their value.
            target_b: ``(B, 2)`` or ``(B, 3)`` targets, m, body frame (Warp: also a
                ``(B,)`` vec2/vec3 array).
            mask: ``(B, N)`` bool/uint8 validity, or None (all valid).
            validate: Raise ``ValueError`` on non-finite valid points or targets.
                Default: True for numpy input; for device arrays the default False
                avoids a host round-trip and reports them in ``status`` instead. The
                numpy backend always validates.

        Returns:
            A :class:`MarinerBatchResult` in the input's array kind.
        """
        if validate is not None:
            boolean("validate", validate)
        if self._warp is not None:
            return self._warp.batch(points_b, target_b, mask, validate, self.angles)
        p, m, t = _host_batch(points_b, target_b, mask)
        c, nd = self.config, self.needles
        a = c.needle_axes[0]
        scales = mariner_math.needle_scales_batch(
            p, m, nd, c.needle_axes, c.order, c.s_max, dtype=np.float32, kappa=c.inflation
        )
        valid = scales >= c.s_min
        tips = mariner_math.needle_tips(scales, nd.dirs, a)
        index = mariner_math.choose_needle(tips, valid, t[:, :2])
        ok = index >= 0
        subgoal = np.full((len(p), 3), np.nan)
        rows = np.flatnonzero(ok)
        subgoal[rows] = tips[rows, index[rows]]
        status = np.where(ok, 0, 1).astype(np.int32)
        return MarinerBatchResult(subgoal, index, ok, scales, tips, valid, self.angles, status)


def _rebuild(
    config: MarinerConfig, backend: str, device: str, angles: Any, warp_kernel: str | None
) -> Mariner:
    """A :class:`Mariner` from the arguments :meth:`Mariner.__reduce__` saved."""
    return Mariner(config, backend, device, angles=angles, warp_kernel=warp_kernel)


def _host_batch(
    points_b: Any, target_b: Any, mask: Any | None
) -> tuple[NDArray[np.floating], NDArray[np.bool_] | None, NDArray[np.float64]]:
    p = np.asarray(points_b)
    if p.ndim != 3 or p.shape[2] != 3:
        raise ValueError(f"points_b must have shape (B, N, 3), got {p.shape}")
    b = p.shape[0]
    t = np.asarray(target_b, dtype=np.float64)
    if t.ndim != 2 or t.shape[0] != b or t.shape[1] not in (2, 3):
        raise ValueError(f"target_b must have shape ({b}, 2) or ({b}, 3), got {t.shape}")
    if not np.isfinite(t).all():
        rows = np.flatnonzero(~np.isfinite(t).all(axis=1))
        raise ValueError(f"target_b has NaN or inf entries in envs {rows[:10].tolist()}")
    m = None
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != p.shape[:2]:
            raise ValueError(f"mask must have shape {p.shape[:2]} (B, N), got {m.shape}")
        m = m.astype(bool, copy=False)
    finite = np.isfinite(p).all(axis=2)
    bad = ~finite if m is None else m & ~finite
    if bad.any():
        env, slot = np.nonzero(bad)
        where = list(zip(env[:5].tolist(), slot[:5].tolist(), strict=True))
        raise ValueError(f"points_b has NaN or inf at valid (env, slot) {where}")
    return p, m, t
