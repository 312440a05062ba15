"""Warp runtime of the Vessel: buffers allocated once per batch size, one launch per call.

:class:`WarpVessel` owns the output buffers for the batch sizes it has seen recently and
reuses them, so after the first call of a given size a call allocates no device memory.
The outputs depend on ``B`` only; on a GPU the staging buffers of host input also on
``N``. At most ``warp_interop.SIZE_CACHE_CAPACITY`` buffer sets are kept (least recently
used first out), so a sensor whose point count varies per scan keeps memory bounded. The
kernel (``vessel_kernels.vessel_filter_kernel``) optionally fuses the CBF-QP (closed
form or exact box solve, with the lag row; :mod:`pcbf_gym.cbf.qp_warp`);
:class:`pcbf_gym.cbf.batch_filter.BatchSafetyFilter` uses that. Launches on torch CUDA
tensors go on torch's current stream.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import warp as wp

import pcbf_gym.cbf.vessel_kernels as K
import pcbf_gym.cbf.vessel_math as vessel_math
from pcbf_gym.cbf.qp_warp import QPBuffers, QPSpec, qp_params
from pcbf_gym.cbf.vessel_types import (
    VesselBatchResult,
    VesselResult,
    empty_result,
    raise_on_status,
    twist_to_u,
)
from pcbf_gym.cbf.warp_interop import (
    SizeCache,
    array_kind,
    batch_shape,
    check_device,
    export,
    launch_stream,
    mask_as_uint8,
    wrap,
)

__all__ = ["WarpBuffers", "WarpVessel", "host_copy", "raise_on_nonfinite"]

#: Threads per environment on CUDA (Warp runs a block as one thread on the CPU). One
#: warp per env measured fastest on an H100 (``scripts/bench_filter.py --block-dim``).
CUDA_BLOCK_DIM = 32
#: Recorded launches kept per Vessel, keyed by the input arrays' addresses and layout
#: (a device buffer reused every step hits; fresh host arrays would miss and are evicted).
_MAX_CACHED_LAUNCHES = 16
#: The kernel's outputs (``VesselOutputs`` and :class:`WarpBuffers` fields) and the
#: ``VesselBatchResult`` field each becomes.
_RESULT_FIELDS = {
    "h": "h",
    "h_min": "h_min",
    "grad": "grad",
    "twist": "grad_twist",
    "index": "index",
    "count": "n_points",
    "status": "status",
    "motion_cost": "motion_cost",
}


@dataclass
class WarpBuffers:
    """Device buffers for one batch shape ``(B, N)``; see :class:`VesselBatchResult`."""

    h: wp.array
    h_min: wp.array
    grad: wp.array
    twist: wp.array
    index: wp.array
    count: wp.array
    status: wp.array
    motion_cost: wp.array
    qp: QPBuffers
    points_staging: wp.array | None
    mask_staging: wp.array | None
    u_ref_staging: wp.array | None
    v0_staging: wp.array | None

    @cached_property
    def outputs(self) -> K.VesselOutputs:
        """The kernel's output struct over these buffers (built once)."""
        out = K.VesselOutputs()
        for name in _RESULT_FIELDS:
            setattr(out, name, getattr(self, name))
        return out

    @classmethod
    def allocate(cls, b: int, n: int, device: str) -> WarpBuffers:
        """Allocate every buffer (staging ones only for a GPU, where numpy input is copied)."""
        gpu = not wp.get_device(device).is_cpu

        def z(shape: Any, dtype: Any) -> wp.array:
            return wp.zeros(shape, dtype=dtype, device=device)

        return cls(
            h=z(b, float),
            h_min=z(b, float),
            grad=z(b, wp.vec3),
            twist=z(b, K.vec6),
            index=z(b, int),
            count=z(b, int),
            status=z(b, int),
            motion_cost=z(b, float),
            qp=QPBuffers.allocate(b, device),
            points_staging=z((b, n), wp.vec3) if gpu else None,
            mask_staging=z((b, n), wp.uint8) if gpu else None,
            u_ref_staging=z(b, wp.vec3) if gpu else None,
            v0_staging=z(b, wp.vec3) if gpu else None,
        )


class WarpVessel:
    """Launches the Vessel kernel for a fixed :class:`VesselConfig` on one device."""

    def __init__(self, config: Any, device: str) -> None:
        self.device = check_device(device)
        self.config = config
        inv = 1.0 / np.square(np.asarray(config.semi_axes))
        params = K.VesselParams()
        params.inv_axes_sq = wp.vec3(*inv.tolist())
        params.inv_axes = wp.vec3(*np.sqrt(inv).tolist())
        params.far_radius = vessel_math.far_radius(config.order)
        params.center = wp.vec3(*config.center_b)
        params.order, params.beta, params.delta = config.order, config.beta, config.delta
        params.mean_mode = int(config.softmin == "mean")
        params.obstacle_speed = config.obstacle_speed
        self._params = params
        self._gpu = not wp.get_device(self.device).is_cpu
        self._block_dim = CUDA_BLOCK_DIM if self._gpu else 1
        self._buffers: SizeCache[WarpBuffers] = SizeCache(
            lambda key: WarpBuffers.allocate(*key, self.device), self._forget_buffers
        )
        self._views: dict[tuple[int, str], Any] = {}
        self._no_mask = wp.zeros((1, 1), dtype=wp.uint8, device=self.device)
        self._no_u = wp.zeros(1, dtype=wp.vec3, device=self.device)
        self._launches: dict[tuple, wp.Launch] = {}

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle/deepcopy as config + device: buffers and launches are rebuilt on use."""
        return type(self), (self.config, self.device)

    @property
    def params(self) -> K.VesselParams:
        """The kernel's parameter struct of this Vessel (for kernels that reuse it)."""
        return self._params

    @property
    def block_dim(self) -> int:
        """Threads per environment of this device's launches (1 on the CPU)."""
        return self._block_dim

    def buffers(self, b: int, n: int) -> WarpBuffers:
        """The reused buffers for batch shape ``(b, n)``, allocated on first use."""
        # Only GPU staging depends on N; on the CPU every N of one B shares a set.
        return self._buffers.get((b, n if self._gpu else 0))

    def _forget_buffers(self) -> None:
        """Drop what refers to the buffers about to be evicted (launches, views)."""
        self._launches.clear()
        self._views.clear()

    def launch(
        self,
        points: Any,
        mask: Any | None,
        check_count: Any,
        qp: tuple[QPSpec, Any, Any | None] | None = None,
    ) -> tuple[WarpBuffers, str]:
        """Wrap the inputs, launch the kernel, and return the buffers and input kind.

        Args:
            points: ``(B, N, 3)`` float32 (numpy/torch) or ``(B, N)`` ``wp.vec3``.
            mask: ``(B, N)`` bool/uint8 or None.
            check_count: Callable raising on a point count that breaks the softmin bound.
                It is applied to the valid points per env, as on the numpy backend;
                only when the slot count ``N`` alone could break it are the kernel's
                counts read back to the host for it.
            qp: ``(spec, u_ref (B, 3), velocity (B, 3) or None)`` to fuse the CBF-QP
                (with the lag row of ``spec.lag_gain`` where a velocity is given), or None.

        The launch goes on :func:`~pcbf_gym.cbf.warp_interop.launch_stream` of
        ``points`` (torch's current stream for CUDA tensors).
        """
        kind, b, n = batch_shape(points)
        try:
            check_count(n)
            counts_ok = True
        except ValueError:
            if mask is None:
                raise
            counts_ok = False
        stream = launch_stream(points)
        # staging copies of host input go on the launch's stream too (None: a no-op)
        with wp.ScopedStream(stream, sync_enter=False):
            buf = self._launch(points, mask, b, n, qp, stream)
        if not counts_ok:
            check_count(int(host_copy(buf.count, stream).max()))
        return buf, kind

    def _launch(
        self,
        points: Any,
        mask: Any | None,
        b: int,
        n: int,
        qp: tuple[QPSpec, Any, Any | None] | None,
        stream: wp.Stream | None,
    ) -> WarpBuffers:
        """Wrap the inputs and launch on ``stream`` (recorded once per input layout)."""
        buf = self.buffers(b, n)
        pts = wrap(points, wp.vec3, (b, n), self.device, "points_b", buf.points_staging)
        if mask is None:
            m, use_mask = self._no_mask, 0
        else:
            m = wrap(mask_as_uint8(mask), wp.uint8, (b, n), self.device, "mask", buf.mask_staging)
            use_mask = 1
        spec, u_ref, v0 = None, self._no_u, None
        if qp is not None:
            spec = qp[0]
            u_ref = wrap(qp[1], wp.vec3, (b,), self.device, "u_ref", buf.u_ref_staging)
            if qp[2] is not None:
                v0 = wrap(qp[2], wp.vec3, (b,), self.device, "velocity", buf.v0_staging)
        v0_ptr = None if v0 is None else v0.ptr
        key = (pts.ptr, pts.strides, m.ptr, m.strides, u_ref.ptr, v0_ptr, b, n, spec)
        cmd = self._launches.get(key)
        if cmd is None:
            if len(self._launches) >= _MAX_CACHED_LAUNCHES:
                self._launches.clear()
            cloud = K.make_cloud(pts, m, use_mask)
            cmd = self._record_launch(buf, cloud, qp_params(spec, u_ref, v0))
            self._launches[key] = cmd
        cmd.launch(stream=stream)
        return buf

    def _record_launch(self, buf: WarpBuffers, cloud: K.Cloud, qp: K.QPParams) -> wp.Launch:
        """Pack the kernel arguments once; replaying the launch skips Python packing."""
        return wp.launch_tiled(
            K.vessel_filter_kernel,
            dim=[buf.h.shape[0]],
            inputs=[cloud, self._params, qp, buf.outputs, buf.qp.outputs],
            block_dim=self._block_dim,
            device=self.device,
            record_cmd=True,
        )

    def export(self, arr: wp.array, kind: str) -> Any:
        """``arr`` as the caller's array kind (cached zero-copy views where possible)."""
        return export(arr, kind, self._views)

    def batch(self, points: Any, mask: Any | None, validate: bool | None, check_count: Any) -> Any:
        """Batched Vessel (see :meth:`pcbf_gym.cbf.Vessel.batch`)."""
        buf, kind = self.launch(points, mask, check_count)
        if validate is None:
            validate = kind == "numpy"
        if validate:
            raise_on_nonfinite(buf.status, launch_stream(points))
        return self.result(buf, kind)

    def result(self, buf: WarpBuffers, kind: str) -> VesselBatchResult:
        """The Vessel outputs of ``buf`` as a ``VesselBatchResult`` of the caller's kind."""
        fields = {res: self.export(getattr(buf, out), kind) for out, res in _RESULT_FIELDS.items()}
        return VesselBatchResult(**fields)

    def single(self, points: Any, check_count: Any) -> VesselResult:
        """One cloud ``(N, 3)`` through the batch kernel with ``B = 1``."""
        p = np.asarray(points, dtype=np.float32) if array_kind(points) == "numpy" else points
        if len(p.shape) != 2 or p.shape[1] != 3:
            raise ValueError(f"points_b must have shape (N, 3), got {tuple(p.shape)}")
        if p.shape[0] == 0:
            return empty_result()
        buf, _ = self.launch(p[None], None, check_count)
        raise_on_nonfinite(buf.status, launch_stream(p))  # syncs the launch's stream
        twist = buf.twist.numpy()[0].astype(np.float64)
        return VesselResult(
            float(buf.h.numpy()[0]),
            float(buf.h_min.numpy()[0]),
            twist_to_u(twist),
            twist,
            int(buf.index.numpy()[0]),
            int(buf.count.numpy()[0]),
            float(buf.motion_cost.numpy()[0]),
        )


def host_copy(arr: wp.array, stream: wp.Stream | None = None) -> np.ndarray:
    """``arr`` on the host, after the work on ``stream`` (the launch's; None: Warp's).

    ``wp.array.numpy`` copies on the CUDA default stream, which does not wait for a
    non-blocking torch stream: that one is synchronised first.
    """
    if stream is not None:
        wp.synchronize_stream(stream)
    return arr.numpy()


def raise_on_nonfinite(status: wp.array, stream: wp.Stream | None = None) -> None:
    """Raise ``ValueError`` naming the envs whose valid points were not finite.

    Args:
        status: ``(B,)`` status codes on the device.
        stream: The stream the kernel that wrote them ran on (None: Warp's).
    """
    raise_on_status(host_copy(status, stream))
