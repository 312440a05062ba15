"""The inter-sample check on the Warp Vessel's device: clouds stay where they are.

:class:`~pcbf_gym.cbf.intersample.HoldCheck` works on host arrays; for ``B`` clouds
that live on a GPU (a device-batched env) that would copy every cloud to the host each
step. :class:`DeviceHoldCheck` splits the check instead:

1. **the pass test on the device**: one launch of :func:`hold_h_kernel` evaluates the
   Vessel of every cloud at every sub-time of its command's hold (the cloud moved by the
   inverse of the predicted arc, :func:`~pcbf_gym.robots.kinematic.hold_poses`, as
   :meth:`HoldCheck.hold_h` does), and only the ``(B, n)`` values come back;
2. **the tightening on the host**: the envs whose command fails (``min h < min(h0,
   margin)``; few, next to obstacles) are copied to the host and tightened by the
   :class:`HoldCheck` itself, so the result equals ``HoldCheck.secure`` row by row (to
   float32 rounding of the device's pass test).

The kernel uses the Vessel kernel's own functions (:mod:`pcbf_gym.cbf.vessel_kernels`:
``pull_in``, ``vessel_alpha``, ``softmin_step``, ``merge``, ``softmin_h``), with the planar
transform of :func:`pcbf_gym.utils.frames.to_body_poses` applied to each point first.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp
from numpy.typing import NDArray

import pcbf_gym.cbf.vessel_kernels as K
from pcbf_gym.cbf.intersample import HoldCheck, HoldResult
from pcbf_gym.cbf.vessel import Vessel
from pcbf_gym.cbf.warp_interop import SizeCache, array_kind, batch_shape, mask_as_uint8, wrap
from pcbf_gym.utils.arrays import host_array
from pcbf_gym.utils.checks import require

__all__ = ["DeviceHoldCheck", "hold_h_kernel"]


@wp.kernel
def hold_h_kernel(
    points: wp.array2d(dtype=wp.vec3),
    mask: wp.array2d(dtype=wp.uint8),
    use_mask: int,
    poses: wp.array2d(dtype=wp.vec3),
    v: K.VesselParams,
    h: wp.array2d(dtype=float),
):
    """``h[b, k]``: the Vessel of cloud ``b`` seen from planar pose ``poses[b, k]``.

    One block per ``(b, k)``; each thread strides over the points with an online
    softmin of the value only (no gradient), then one tile reduction. ``+inf`` for an
    empty cloud, NaN where a valid point is not finite.
    """
    r, t = wp.tid()
    n_sub = poses.shape[1]
    b = r // n_sub
    k = r - b * n_sub
    pose = poses[b, k]
    c = wp.cos(pose[2])
    s = wp.sin(pose[2])
    inv_delta = 1.0 / v.delta
    m = float(K.RUNNING_MIN_START)
    w_sum = float(0.0)
    count = float(0.0)
    bad = float(0.0)
    for j in range(t, points.shape[1], wp.block_dim()):
        if K.point_valid(mask, use_mask, b, j):
            p = points[b, j]
            dx = p[0] - pose[0]
            dy = p[1] - pose[1]
            q = wp.vec3(c * dx + s * dy, c * dy - s * dx, p[2]) - v.center
            bad = wp.max(bad, wp.where(K.all_finite(q), 0.0, 1.0))
            a = K.vessel_alpha(K.pull_in(q, v.inv_axes, v.far_radius), v.inv_axes_sq, v.order)
            count += 1.0
            step = K.softmin_step(m, a, inv_delta)
            w_sum = w_sum * step[1] + step[2]
            m = step[0]
    if count == 0.0:
        m = float(wp.inf)
    acc = K.acc12(m, w_sum, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, count, 0.0, inv_delta, bad)
    tot = wp.tile_reduce(K.merge, wp.tile(acc, preserve_type=True))[0]
    if t == 0:
        value = float(wp.inf)
        if tot[11] != 0.0:
            value = wp.nan
        elif tot[0] < wp.inf:
            value = K.softmin_h(tot[0], tot[1], tot[8], v)
        h[b, k] = value


@dataclass
class _HoldBuffers:
    """Device arrays of one shape ``(B clouds, N points, n sub-times)``, reused per call."""

    poses: wp.array
    h: wp.array
    points_staging: wp.array | None
    mask_staging: wp.array | None

    @classmethod
    def allocate(cls, b: int, n: int, n_sub: int, device: str) -> _HoldBuffers:
        """The arrays (staging for host clouds only on a GPU, as the Vessel's)."""
        gpu = not wp.get_device(device).is_cpu
        return cls(
            poses=wp.zeros((b, n_sub), dtype=wp.vec3, device=device),
            h=wp.zeros((b, n_sub), dtype=float, device=device),
            points_staging=wp.zeros((b, n), dtype=wp.vec3, device=device) if gpu else None,
            mask_staging=wp.zeros((b, n), dtype=wp.uint8, device=device) if gpu else None,
        )


class DeviceHoldCheck:
    """A :class:`HoldCheck` on a Warp Vessel whose pass test runs on the Vessel's device.

    Args:
        hold: The check (its barrier must be a Warp-backed :class:`Vessel`).

    Raises:
        TypeError: If ``hold.barrier`` is not a Warp-backed Vessel.
    """

    def __init__(self, hold: HoldCheck) -> None:
        barrier = hold.barrier
        if not isinstance(barrier, Vessel) or barrier.runtime is None:
            raise TypeError(f"DeviceHoldCheck needs a HoldCheck on a Warp Vessel, got {barrier!r}")
        self.hold = hold
        self._runtime = barrier.runtime
        self.device = self._runtime.device
        self._no_mask = wp.zeros((1, 1), dtype=wp.uint8, device=self.device)
        self._buffers: SizeCache[_HoldBuffers] = SizeCache(
            lambda key: _HoldBuffers.allocate(*key, self.device), lambda: None
        )

    def __repr__(self) -> str:
        return f"DeviceHoldCheck({self.hold!r}, device={self.device!r})"

    def hold_h(
        self, points_b: Any, commands: Any, velocity_b: Any | None = None, mask: Any | None = None
    ) -> NDArray[np.float64]:
        """``(B, n)`` float64 ``h(t_k)`` over every command's hold (:meth:`HoldCheck.hold_h`).

        Args:
            points_b: ``(B, N, 3)`` float32 clouds, m, body frame at the start of the hold:
                torch tensors or Warp arrays on the Vessel's device stay there (numpy is
                copied to it).
            commands: ``(B, 3)`` held commands (vx m/s, vy m/s, wz rad/s), host array.
            velocity_b: ``(B, 3)`` velocity at the start (lag), or None (= the command).
            mask: ``(B, N)`` bool validity of the points (same kind as ``points_b``) or None.
        """
        _, b, n = batch_shape(points_b)
        u = np.asarray(commands, dtype=np.float64)
        require(u.shape == (b, 3), "commands", u.shape, f"({b}, 3) commands")
        v0 = u if velocity_b is None else np.asarray(velocity_b, np.float64)
        poses = self.hold.poses(u, v0).astype(np.float32)
        if not (b and n):  # no env, or every cloud empty: nothing to hit
            return np.full(poses.shape[:2], np.inf)
        buf = self._buffers.get((b, n, poses.shape[1]))
        dev = self.device
        pts = wrap(points_b, wp.vec3, (b, n), dev, "points_b", buf.points_staging)
        if mask is None:
            m, use_mask = self._no_mask, 0
        else:
            m = wrap(mask_as_uint8(mask), wp.uint8, (b, n), dev, "mask", buf.mask_staging)
            use_mask = 1
        buf.poses.assign(poses)
        wp.launch_tiled(
            hold_h_kernel,
            dim=[b * poses.shape[1]],
            inputs=[pts, m, use_mask, buf.poses, self._runtime.params, buf.h],
            block_dim=self._runtime.block_dim,
            device=dev,
        )
        return buf.h.numpy().astype(np.float64)

    def secure(
        self,
        points_b: Any,
        commands: Any,
        h0: Any,
        velocity_b: Any | None = None,
        mask: Any | None = None,
        grad: Any | None = None,
    ) -> HoldResult:
        """:meth:`HoldCheck.secure` with the pass test on the device (module docstring).

        Args:
            points_b: ``(B, N, 3)`` clouds, as in :meth:`hold_h`.
            commands: ``(B, 3)`` candidate commands, inside the box (host array).
            h0: ``(B,)`` barrier value at the sample.
            velocity_b: ``(B, 3)`` start velocity or None.
            mask: ``(B, N)`` validity or None, as in :meth:`hold_h`.
            grad: ``(B, 3)`` ``Lg h`` at the sample or None.

        Returns:
            A :class:`HoldResult`; ``evaluations`` counts the device pass test as one.
        """
        u = np.array(commands, dtype=np.float64)
        v0 = u.copy() if velocity_b is None else np.asarray(velocity_b, np.float64)
        h_min = self.hold_h(points_b, u, v0, mask).min(axis=1, initial=np.inf)
        status = np.full(u.shape[0], "pass", dtype="<U9")
        bad = np.flatnonzero(~(h_min >= self.hold.bound(h0)))
        if bad.size == 0:
            return HoldResult(u, h_min, status, 1)
        p_bad, m_bad = _rows(points_b, bad), None if mask is None else _rows(mask, bad)
        g_bad = None if grad is None else np.asarray(grad, np.float64)[bad]
        h0_bad = np.asarray(h0, np.float64)[bad]
        res = self.hold.secure(p_bad, u[bad], h0_bad, v0[bad], m_bad, g_bad)
        u[bad], h_min[bad], status[bad] = res.u, res.h_hold_min, res.status
        return HoldResult(u, h_min, status, 1 + res.evaluations)


def _rows(x: Any, rows: NDArray[np.intp]) -> np.ndarray:
    """Rows ``rows`` of a numpy array, torch tensor or Warp array, on the host."""
    kind = array_kind(x)
    if kind == "warp":
        x = wp.to_torch(x)
        kind = "torch"
    if kind == "torch":
        import torch

        return host_array(x[torch.as_tensor(rows, device=x.device)])
    return np.asarray(x)[rows]
