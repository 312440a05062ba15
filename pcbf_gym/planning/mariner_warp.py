"""Warp runtime of Mariner: buffers allocated once per batch size, recorded launches.

:class:`WarpMariner` owns the output buffers for the ``(B, N)`` it has seen recently and
reuses them (at most ``warp_interop.SIZE_CACHE_CAPACITY`` sets, least recently used
first out, so a sensor whose point count varies per scan keeps memory bounded); each
call replays recorded launches (``record_cmd=True``): the needle scales
(:data:`KERNELS`; ``"window"`` presets them with ``window_init_kernel`` first) and the
choice of the subgoal (``choose_kernel``). Host (numpy) input is copied into reused
staging buffers, so after the first call of a given size a call allocates no device
memory and packs no kernel arguments, even with a fresh input array each time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

import pcbf_gym.planning.mariner_kernels as K
import pcbf_gym.planning.mariner_math as mariner_math
from pcbf_gym.cbf.vessel_kernels import make_cloud
from pcbf_gym.cbf.warp_interop import (
    SizeCache,
    array_kind,
    batch_shape,
    check_device,
    cpu_replay,
    export,
    mask_as_uint8,
    wrap,
)
from pcbf_gym.planning.mariner_types import (
    STATUS_NONFINITE_POINT,
    MarinerBatchResult,
    raise_nonfinite,
    raise_on_bad_status,
)
from pcbf_gym.utils.checks import one_of

__all__ = ["KERNELS", "WarpMariner", "WarpMarinerBuffers", "WarpSubgoalPlanner"]

#: Scale kernels: ``"tiled"`` (one block per (env, needle), threads striding over the
#: points, ``tile_min``) and ``"window"`` (one thread per (env, point) over the needles
#: of its angular window, ``atomic_min``). See ``mariner_kernels``. (A third, one thread
#: per (env, needle) looping over all points, was 10-20x slower than both on CUDA and
#: was dropped.)
KERNELS = ("tiled", "window")
#: Kernel used on the CPU: "tiled" runs a serial loop over all pairs there (Warp runs a
#: block as one thread) at ~1 ms for 100 needles x 1024 points; "window" visits ~20x
#: fewer pairs (``scripts/bench_planner.py --warp-kernel``).
CPU_KERNEL = "window"
#: Kernel and threads per (env, needle) block on CUDA.
CUDA_KERNEL = "tiled"
CUDA_BLOCK_DIM = 32
#: Recorded launch sequences kept per planner, keyed by the input arrays' addresses/layout.
_MAX_CACHED_LAUNCHES = 16


@dataclass
class WarpMarinerBuffers:
    """Device buffers for one batch shape ``(B, N)``; see :class:`MarinerBatchResult`."""

    scales: wp.array
    tips: wp.array
    valid: wp.array
    index: wp.array
    subgoal: wp.array
    valid_any: wp.array
    status: wp.array
    bad: wp.array
    points_staging: wp.array
    mask_staging: wp.array
    target_staging: dict[int, wp.array]

    @classmethod
    def allocate(cls, b: int, n_pts: int, n_needles: int, device: str) -> WarpMarinerBuffers:
        """Allocate every buffer, staging ones included (host input is copied into them)."""

        def z(shape: Any, dtype: Any) -> wp.array:
            return wp.zeros(shape, dtype=dtype, device=device)

        return cls(
            scales=z((b, n_needles), float),
            tips=z((b, n_needles), wp.vec3),
            valid=z((b, n_needles), wp.bool),
            index=z(b, int),
            subgoal=z(b, wp.vec3),
            valid_any=z(b, wp.bool),
            status=z(b, int),
            bad=z(b, int),
            points_staging=z((b, max(n_pts, 1)), wp.vec3),
            mask_staging=z((b, max(n_pts, 1)), wp.uint8),
            target_staging={k: z((b, k), float) for k in (2, 3)},
        )


def _target_as_floats(target: Any) -> Any:
    """A Warp ``(B,)`` vec2/vec3 array viewed as ``(B, 2|3)`` float32 (others unchanged)."""
    if array_kind(target) != "warp" or target.ndim != 1:
        return target
    length = getattr(target.dtype, "_length_", None)
    if target.dtype not in (wp.vec2, wp.vec3) or length is None:
        return target
    return wp.array(
        ptr=target.ptr,
        dtype=wp.float32,
        shape=(target.shape[0], length),
        strides=(target.strides[0], 4),
        device=target.device,
        copy=False,
    )


class WarpMariner:
    """Launches the Mariner kernels for a fixed configuration on one device.

    Args:
        config: The :class:`MarinerConfig`.
        needles: The :class:`~pcbf_gym.planning.mariner_math.NeedleSet`.
        device: Warp device name.
        kernel: One of :data:`KERNELS`, or None (:data:`CPU_KERNEL` / :data:`CUDA_KERNEL`).

    Attributes:
        dirs: ``(n,)`` ``wp.vec2`` needle directions ``(cos, sin)``, body frame.
        window: The :class:`~pcbf_gym.planning.mariner_kernels.Window` tables.
    """

    def __init__(self, config: Any, needles: Any, device: str, kernel: str | None = None):
        self.device = check_device(device)
        self.config = config
        self._gpu = not wp.get_device(self.device).is_cpu
        kernel = kernel or (CUDA_KERNEL if self._gpu else CPU_KERNEL)
        self.kernel = one_of("kernel", kernel, KERNELS)
        self._block_dim = CUDA_BLOCK_DIM if self._gpu else 1

        def arr(x: Any, dtype: Any) -> wp.array:
            return wp.array(np.ascontiguousarray(x), dtype=dtype, device=self.device)

        nd = needles
        self._n = nd.n
        self.dirs = arr(np.stack((nd.cos, nd.sin), axis=1).astype(np.float32), wp.vec2)
        ext_dir = np.stack((nd.rot_ext.real, -nd.rot_ext.imag), axis=1).astype(np.float32)
        win = K.Window()
        win.ext_angle = arr(nd.ext_angle.astype(np.float32), wp.float32)
        win.ext_dir = arr(ext_dir, wp.vec2)
        win.ext_needle = arr(nd.ext_needle.astype(np.int32), wp.int32)
        win.first_in_bin = arr(nd.first_in_bin.astype(np.int32), wp.int32)
        win.bin_width, win.margin = mariner_math.BIN_WIDTH, mariner_math.WINDOW_MARGIN
        a, win.b, win.c = config.needle_axes
        win.a, win.order = a, config.order
        win.kappa, win.reach = config.inflation, 2.0 * a * config.s_max
        win.prune_radius = mariner_math.prune_radius(a, win.b, config.s_max, win.kappa)
        self.window = win
        self._buffers: SizeCache[WarpMarinerBuffers] = SizeCache(
            lambda key: WarpMarinerBuffers.allocate(*key, self._n, self.device),
            self._forget_buffers,
        )
        self._views: dict[tuple[int, str], Any] = {}
        self._no_mask = wp.zeros((1, 1), dtype=wp.uint8, device=self.device)
        self._no_due = wp.zeros(1, dtype=wp.uint8, device=self.device)
        self._launches: dict[tuple, tuple[wp.Launch, ...]] = {}

    def buffers(self, b: int, n_pts: int) -> WarpMarinerBuffers:
        """The reused buffers for batch shape ``(b, n_pts)``, allocated on first use."""
        return self._buffers.get((b, n_pts))

    def _forget_buffers(self) -> None:
        """Drop what refers to the buffers about to be evicted (launches, views)."""
        self._launches.clear()
        self._views.clear()

    def launch(self, points: Any, target: Any, mask: Any | None) -> tuple[WarpMarinerBuffers, str]:
        """Wrap the inputs, replay (or record) the launches; return buffers and kind.

        Args:
            points: ``(B, N, 3)`` float32 (numpy/torch) or ``(B, N)`` ``wp.vec3``.
            target: ``(B, 2|3)`` float32, or a Warp ``(B,)`` vec2/vec3 array.
            mask: ``(B, N)`` bool/uint8 or None.
        """
        kind, b, n_pts = batch_shape(points)
        target = _target_as_floats(target)
        t_shape = tuple(target.shape)
        if len(t_shape) != 2 or t_shape[0] != b or t_shape[1] not in (2, 3):
            raise ValueError(f"target_b must have shape ({b}, 2) or ({b}, 3), got {t_shape}")
        buf = self.buffers(b, n_pts)
        if n_pts == 0:  # open field: one masked-out dummy slot per env
            pts, m, use_mask = buf.points_staging, buf.mask_staging, 1
        else:
            pts = self._input(points, wp.vec3, (b, n_pts), "points_b", buf.points_staging)
            if mask is None:
                m, use_mask = self._no_mask, 0
            else:
                m = self._input(mask_as_uint8(mask), wp.uint8, (b, n_pts), "mask", buf.mask_staging)
                use_mask = 1
        staging = buf.target_staging.get(t_shape[1])
        tgt = self._input(target, wp.float32, t_shape, "target_b", staging)
        key = (pts.ptr, pts.strides, m.ptr, m.strides, tgt.ptr, tgt.strides, t_shape, b, n_pts)
        cmds = self._launches.get(key)
        if cmds is None:
            if len(self._launches) >= _MAX_CACHED_LAUNCHES:
                self._launches.clear()
            cmds = self._record(buf, pts, m, use_mask, tgt)
            self._launches[key] = cmds
        for cmd in cmds:
            cmd.launch()
        return buf, kind

    def _input(
        self, x: Any, dtype: Any, shape: tuple[int, ...], name: str, staging: wp.array
    ) -> wp.array:
        """``x`` as a Warp array on the device; host numpy input is copied into ``staging``.

        Copying on the CPU too keeps the argument addresses fixed, so a fresh numpy array
        per call (a new scan) still replays the recorded launch.
        """
        if self._gpu or array_kind(x) != "numpy":
            return wrap(x, dtype, shape, self.device, name, staging)
        host = np.asarray(x)
        view = export(staging, "numpy", self._views)
        if host.shape != view.shape:
            raise ValueError(f"{name} must have shape {view.shape}, got {host.shape}")
        np.copyto(view, host, casting="unsafe")
        return staging

    def _record(
        self, buf: WarpMarinerBuffers, pts: wp.array, m: wp.array, use_mask: int, tgt: wp.array
    ) -> tuple[wp.Launch, ...]:
        """Pack the kernels' arguments once; replaying skips Python argument packing."""
        c = self.config
        steps = self.record_scales(pts, m, use_mask, None, buf.scales, buf.bad)
        choose = wp.launch(
            K.choose_kernel,
            dim=buf.index.shape[0],
            inputs=[buf.scales, self.dirs, tgt, c.needle_axes[0], c.s_min, buf.bad],
            outputs=[buf.tips, buf.valid, buf.index, buf.subgoal, buf.valid_any, buf.status],
            device=self.device,
            record_cmd=True,
        )
        return (*steps, choose)

    def record_scales(
        self,
        pts: wp.array,
        mask: wp.array,
        use_mask: int,
        due: wp.array | None,
        scales: wp.array,
        bad: wp.array,
    ) -> tuple[wp.Launch, ...]:
        """The recorded launches of :attr:`kernel` that write ``scales`` and ``bad``.

        Args:
            pts: ``(B, N)`` ``wp.vec3`` points, m, needle frame.
            mask: ``(B, N)`` uint8 validity (read when ``use_mask``).
            use_mask: 1 to read ``mask``, 0 for all points valid.
            due: ``(B,)`` uint8, nonzero for the envs to plan for (the others keep their
                rows of ``scales`` and ``bad``); None: every env.
            scales: ``(B, n)`` float32 output.
            bad: ``(B,)`` int32 output, 1 where a valid point is not finite.

        Raises:
            ValueError: If the arrays' shapes disagree.
        """
        c = self.config
        a, bn, cn = c.needle_axes
        b = scales.shape[0]
        ok = scales.shape == (b, self._n) and bad.shape == (b,) and pts.shape[0] == b
        ok = ok and (use_mask == 0 or mask.shape == pts.shape)
        if not ok or (due is not None and due.shape != (b,)):
            got = {"pts": pts.shape, "mask": mask.shape, "scales": scales.shape, "bad": bad.shape}
            got["due"] = None if due is None else due.shape
            raise ValueError(f"record_scales: shapes disagree with B={b}, n={self._n}: {got}")
        rows = (self._no_due, 0) if due is None else (due, 1)
        cloud = make_cloud(pts, mask, use_mask)
        if self.kernel == "window":
            init = wp.launch(
                K.window_init_kernel,
                dim=(b, self._n),
                inputs=[c.s_max, *rows],
                outputs=[scales, bad],
                device=self.device,
                record_cmd=True,
            )
            threads = pts.shape[1] if self._gpu else 1
            run = wp.launch(
                K.window_scales_kernel,
                dim=(b, threads),
                inputs=[cloud, *rows, self.window, threads],
                outputs=[scales, bad],
                device=self.device,
                record_cmd=True,
            )
            return (init, run)
        tiled = wp.launch_tiled(
            K.needle_scales_tiled_kernel,
            dim=[b, self._n],
            inputs=[cloud, *rows, self.dirs, a, bn, cn, c.order, c.s_max, c.inflation],
            outputs=[scales, bad],
            block_dim=self._block_dim,
            device=self.device,
            record_cmd=True,
        )
        return (tiled,)

    def batch(
        self, points: Any, target: Any, mask: Any | None, validate: bool | None, angles: Any
    ) -> MarinerBatchResult:
        """Batched Mariner (see :meth:`pcbf_gym.planning.Mariner.batch`); ``angles`` (n,)."""
        buf, kind = self.launch(points, target, mask)
        if validate is None:
            validate = kind == "numpy"
        if validate:
            raise_on_bad_status(buf.status.numpy())
        e = self._export
        return MarinerBatchResult(
            subgoal_b=e(buf.subgoal, kind),
            index=e(buf.index, kind),
            valid_any=e(buf.valid_any, kind),
            scales=e(buf.scales, kind),
            tips_b=e(buf.tips, kind),
            valid=e(buf.valid, kind),
            angles=angles,
            status=e(buf.status, kind),
        )

    def single(self, points: Any, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """One ``(N, 3)`` cloud through the batch kernels with ``B = 1``.

        Returns:
            ``(scales (n,) float64, valid (n,) bool, index)``; raises on non-finite points.
        """
        p = points if array_kind(points) != "numpy" else np.asarray(points)
        if len(p.shape) != 2 or p.shape[1] != 3:
            raise ValueError(f"points_b must have shape (N, 3), got {tuple(p.shape)}")
        buf, _ = self.launch(p[None], np.asarray(target)[None], None)
        e = self._export
        raise_on_bad_status(e(buf.status, "numpy"))
        return (
            e(buf.scales, "numpy")[0].astype(np.float64),
            e(buf.valid, "numpy")[0].copy(),
            int(e(buf.index, "numpy")[0]),
        )

    def _export(self, arr: wp.array, kind: str) -> Any:
        return export(arr, kind, self._views)


class WarpSubgoalPlanner:
    """``MarinerSubgoal``'s whole update on one cloud as one recorded CPU launch.

    The per-call Python work is a copy of the cloud into a reused staging buffer, two
    small parameter writes and one replayed launch of ``subgoal_kernel`` (window scales,
    ``mariner_math.candidate_goals`` and ``commit_needle`` in float32, from a float64
    staging copy of the cloud); the numpy path of the wrapper makes some 40 numpy calls
    instead. :attr:`scales_np` ``(n,)`` float32 holds the last call's needle scales (a
    view that the next call overwrites).

    Args:
        config: The :class:`MarinerConfig`.
        needles: Its :class:`~pcbf_gym.planning.mariner_math.NeedleSet`.
        center_b: ``(3,)`` m, needle origin in the cloud's frame (subtracted in the kernel).
        segment: ``selection == "segment"`` (else tips).
        switch_margin: m, the commitment margin.
    """

    def __init__(
        self, config: Any, needles: Any, center_b: Any, segment: bool, switch_margin: float
    ) -> None:
        self._mariner = WarpMariner(config, needles, "cpu", kernel="window")
        self._center = wp.vec3(*(float(v) for v in center_b))
        self._segment, self._margin = int(segment), float(switch_margin)
        self._angles = wp.array(needles.angles.astype(np.float32), dtype=float, device="cpu")
        self._ints = wp.zeros(2, dtype=int, device="cpu")
        self._floats = wp.zeros(3, dtype=float, device="cpu")
        self._ints_np, self._floats_np = self._ints.numpy(), self._floats.numpy()
        n = needles.n
        self.scales = wp.zeros((1, n), dtype=float, device="cpu")
        self._goal = wp.zeros(1, dtype=wp.vec2, device="cpu")
        self._result = wp.zeros(2, dtype=int, device="cpu")
        self.scales_np = self.scales.numpy()[0]
        self._goal_np, self._result_np = self._goal.numpy(), self._result.numpy()
        self._staging_np: np.ndarray = np.zeros((0, 3))
        self._launch: Any = None
        self._record(1024)  # set up here, not in the first (timed) plan

    def _record(self, capacity: int) -> None:
        """Staging for ``capacity`` points, and the launch that reads it."""
        staging = wp.zeros(capacity, dtype=wp.vec3d, device="cpu")
        self._staging_np = staging.numpy().view(np.float64).reshape(capacity, 3)
        c, w = self._mariner.config, self._mariner
        inputs = [staging, self._ints, self._floats, self._center, w.window, c.s_max, c.s_min]
        inputs += [w.dirs, self._angles, self._segment, self._margin]
        self._launch = cpu_replay(
            wp.launch(
                K.subgoal_kernel,
                dim=1,
                inputs=inputs,
                outputs=[self.scales, self._goal, self._result],
                device="cpu",
                record_cmd=True,
            )
        )
        self._staging = staging  # the replay binds its address

    def plan(
        self, points: np.ndarray, target_xy: np.ndarray, heading_b: float | None
    ) -> tuple[int, list[float]]:
        """The committed needle and its candidate subgoal.

        Args:
            points: ``(N, 3)`` float, m, the cloud in the frame ``center_b`` refers to.
            target_xy: ``(2,)`` finite target, m, needle frame.
            heading_b: Previous subgoal direction in the current body frame (rad) or None.

        Returns:
            ``(index, [goal_x, goal_y])`` (m, needle frame); -1 and a meaningless goal
            where no needle is valid.

        Raises:
            ValueError: On a wrong shape, a non-finite point, target or heading.
        """
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points_b must have shape (N, 3), got {points.shape}")
        if not math.isfinite(target_xy[0] + target_xy[1] + (heading_b or 0.0)):
            raise ValueError(
                f"target_xy and heading_b must be finite, got {target_xy!r}, {heading_b!r}"
            )
        count = points.shape[0]
        if count > len(self._staging_np):
            self._record(max(1024, 1 << (count - 1).bit_length()))
        self._staging_np[:count] = points
        self._ints_np[:] = (count, heading_b is not None)
        self._floats_np[:] = (target_xy[0], target_xy[1], heading_b or 0.0)
        self._launch()
        index, status = self._result_np.tolist()
        if status == STATUS_NONFINITE_POINT:
            raise_nonfinite(points)
        return index, self._goal_np[0].tolist()
