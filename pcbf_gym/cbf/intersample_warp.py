"""The inter-sample check on the Warp Vessel's device: clouds stay where they are.

:class:`~pcbf_gym.cbf.intersample.HoldCheck` works on host arrays; for ``B`` clouds
that live on a GPU (a device-batched env) that would copy every cloud to the host each
step. :class:`DeviceHoldCheck` runs the whole of ``HoldCheck.secure`` on the Vessel's
device instead, in one launch of
:func:`~pcbf_gym.cbf.intersample_kernels.secure_kernel` (one thread block per env: the
pass test, the projection onto the linearised sub-time rows, the push along ``Lg h``,
the retreat with its escapes, the keep-u and fallback rules; the module docstring of
:mod:`pcbf_gym.cbf.intersample_kernels` says why one block per env and why that is
correct on CUDA).

Two ways in, by the kind of ``commands``:

- **torch** (the device path): every input a torch tensor on the Vessel's device; the
  clouds are read in place (no copy), the small inputs are copied into buffers that the
  recorded launch reads, the kernel runs on torch's current stream, and the result is
  a :class:`DeviceHoldResult` of fresh tensors on that device. Nothing waits on the
  device and no value comes to the host: the step that calls it can run under
  :func:`pcbf_gym.utils.host_sync.forbid_host_sync`. It is ``HoldCheck.secure`` in
  float32, screened as a numpy-Vessel ``HoldCheck`` is (:mod:`~pcbf_gym.cbf.hold_screen`:
  an env whose lower bound of ``min h`` clears the bound passes with that bound and no
  evaluation). The statuses equal those of a Warp-Vessel ``HoldCheck`` (never
  screened) and the commands agree to about 1e-4, except where an Illinois step lands
  within float32 rounding of the bound and goes the other way (the tests measure both).
  Against a numpy-Vessel ``HoldCheck`` it agrees as well, except that a hold that
  starts (or retreats to rest) on its bound, ``h0 < margin``, passes or fails by
  rounding on either side. Memory: besides the small per-env buffers, a ``(B, N, 3)``
  float32 scratch (as large as the clouds) into which each failing env gathers the
  points its evaluations read (``hold_eval_kernels.gather_near``).
- **host arrays** (numpy ``commands``; clouds numpy, torch or Warp): the pass test on the
  device (:func:`~pcbf_gym.cbf.intersample_kernels.hold_h_kernel`), and only the
  failing envs' clouds copied to the host and tightened there by ``HoldCheck.secure``
  itself, returning a :class:`~pcbf_gym.cbf.intersample.HoldResult`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp
from numpy.typing import NDArray

import pcbf_gym.cbf.hold_qp_kernels as QK
import pcbf_gym.cbf.intersample_kernels as HK
import pcbf_gym.cbf.vessel_kernels as VK
from pcbf_gym.cbf.hold_screen_kernels import screen_params
from pcbf_gym.cbf.intersample import HoldCheck, HoldResult
from pcbf_gym.cbf.vessel import Vessel
from pcbf_gym.cbf.warp_interop import (
    SizeCache,
    array_kind,
    batch_shape,
    launch_stream,
    mask_as_uint8,
    wrap,
)
from pcbf_gym.robots.kinematic import lag_gains
from pcbf_gym.robots.kinematic_kernels import HoldMotion
from pcbf_gym.utils.arrays import host_array
from pcbf_gym.utils.checks import device_tensor, require

__all__ = ["DeviceHoldCheck", "DeviceHoldResult"]

#: Threads per env of the check on CUDA. A failing env's block runs its whole tightening
#: sequence, pass after pass, and the launch lasts as long as that block: the more
#: threads share a pass, the fewer dependent loads each waits on (256 do not launch).
HOLD_CUDA_BLOCK_DIM = 128


@dataclass(frozen=True)
class DeviceHoldResult:
    """The checked commands of ``B`` envs, as torch tensors on the clouds' device.

    Attributes:
        u: ``(B, 3)`` float32 command to apply (m/s, m/s, rad/s), body frame.
        h_hold_min: ``(B,)`` float32 min of ``h`` over the sub-times of the hold of ``u``
            (a lower bound of it where the screen passed the command).
        status: ``(B,)`` int8 index into :data:`~pcbf_gym.cbf.intersample.HOLD_STATUSES`.
        evaluations: ``(B,)`` int32 hold evaluations (one command at all ``n``
            sub-times; a projection step's gradient, three commands at one sub-time,
            counts one) the env used: 0 where the screen passed the command, 1 for an
            evaluated pass, ``1 + 2 s`` for a projection that
            passed at step ``s`` (``+ bisection_steps`` where it was refined toward the
            command); where none did, ``2 s`` (the steps taken) plus
            ``1 + bisection_steps`` for a push, at most ``2 + bisection_steps +
            len(ESCAPE_STEPS)`` more for a retreat (``+ len(ESCAPE_HEADINGS)`` among
            moving points).
    """

    u: Any
    h_hold_min: Any
    status: Any
    evaluations: Any


@dataclass
class _HoldBuffers:
    """Warp arrays of :meth:`DeviceHoldCheck.hold_h` for ``(B envs, N points)``, reused.

    The commands and start velocities (``(B,)``), ``h`` (``(B, n)``) and staging for host
    clouds (only on a GPU, where numpy clouds are copied).
    """

    commands: wp.array
    velocities: wp.array
    h: wp.array
    points_staging: wp.array | None
    mask_staging: wp.array | None

    @classmethod
    def allocate(cls, b: int, n: int, n_sub: int, device: str) -> _HoldBuffers:
        """Allocate every array."""
        gpu = not wp.get_device(device).is_cpu

        def z(shape: Any, dtype: Any) -> wp.array:
            return wp.zeros(shape, dtype=dtype, device=device)

        return cls(
            commands=z(b, wp.vec3),
            velocities=z(b, wp.vec3),
            h=z((b, n_sub), float),
            points_staging=z((b, n), wp.vec3) if gpu else None,
            mask_staging=z((b, n), wp.uint8) if gpu else None,
        )


#: The device path's per-env tensors: ``(name, shape after B, torch dtype name)``.
_SECURE_TENSORS = (
    ("commands", (3,), "float32"),
    ("velocities", (3,), "float32"),
    ("h0", (), "float32"),
    ("grad", (3,), "float32"),
    ("crit_h", (), "float32"),
    ("crit_index", (), "int32"),
    ("crit_count", (), "int32"),
    ("u", (3,), "float32"),
    ("h_hold_min", (), "float32"),
    ("status", (), "int8"),
    ("evaluations", (), "int32"),
)


@dataclass
class _SecureBuffers:
    """The device path's buffers for ``B`` envs: torch tensors, seen by Warp in place.

    Torch owns them (so that building them needs no host data, also on the CPU); the
    kernel's structs hold zero-copy Warp views, and ``launch`` is the recorded launch of
    :func:`~pcbf_gym.cbf.intersample_kernels.secure_kernel` over them, last bound to the
    cloud arrays described by ``bound_to``.
    """

    tensors: dict[str, Any]
    inputs: HK.SecureInputs
    outputs: HK.SecureOutputs
    launch: wp.Launch | None = None
    bound_to: tuple = ()

    @classmethod
    def allocate(cls, b: int, device: Any) -> _SecureBuffers:
        """Allocate the tensors on torch ``device`` and their Warp views."""
        import torch

        t = {
            name: torch.zeros((b, *shape), dtype=getattr(torch, dtype), device=device)
            for name, shape, dtype in _SECURE_TENSORS
        }
        vec = {name for name, shape, _ in _SECURE_TENSORS if shape}
        view = {k: wp.from_torch(x, dtype=wp.vec3 if k in vec else None) for k, x in t.items()}
        inputs, outputs = HK.SecureInputs(), HK.SecureOutputs()
        for name in ("commands", "velocities", "h0", "grad", "crit_h", "crit_index",
                     "crit_count"):  # fmt: skip
            setattr(inputs, name, view[name])
        inputs.use_grad = inputs.use_critical = 0
        for name in ("u", "h_hold_min", "status", "evaluations"):
            setattr(outputs, name, view[name])
        return cls(t, inputs, outputs)

    def fit_near(self, n: int) -> None:
        """Give the kernel's ``near`` scratch room for clouds of ``n`` slots.

        It grows (reallocated, so never inside a CUDA graph capture after the first call
        at the widest ``n``) and never shrinks; a new one changes the launch's inputs,
        which :meth:`DeviceHoldCheck._launch` rebinds, as for a new cloud shape.
        """
        import torch

        near = self.tensors.get("near")
        if near is None or near.shape[1] < n:
            b, dev = self.tensors["commands"].shape[0], self.tensors["commands"].device
            near = torch.empty((b, max(n, 1), 3), dtype=torch.float32, device=dev)
            self.tensors["near"] = near
            self.inputs.near = wp.from_torch(near, dtype=wp.vec3)
            self.bound_to = ()


class DeviceHoldCheck:
    """A :class:`HoldCheck` on a Warp Vessel, run on the Vessel's device (module docstring).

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
        self._gpu = not wp.get_device(self.device).is_cpu
        self._params = _hold_params(hold)
        self._no_mask = wp.zeros((1, 1), dtype=wp.uint8, device=self.device)
        self._hold_buffers: SizeCache[_HoldBuffers] = SizeCache(
            lambda key: _HoldBuffers.allocate(*key, hold.n, self.device), lambda: None
        )
        self._secure_buffers: SizeCache[_SecureBuffers] = SizeCache(
            lambda key: _SecureBuffers.allocate(*key), lambda: None
        )

    def __repr__(self) -> str:
        return f"DeviceHoldCheck({self.hold!r}, device={self.device!r})"

    def _hold_buffer(self, b: int, n: int) -> _HoldBuffers:
        # Only GPU staging depends on N; on the CPU every N of one B shares a set.
        return self._hold_buffers.get((b, n if self._gpu else 0))

    def _cloud(self, points_b: Any, mask: Any | None, buf: _HoldBuffers) -> VK.Cloud:
        """The clouds as the kernels read them, on the device (host clouds staged)."""
        _, b, n = batch_shape(points_b)
        pts = wrap(points_b, wp.vec3, (b, n), self.device, "points_b", buf.points_staging)
        if mask is None:
            return VK.make_cloud(pts, self._no_mask, 0)
        m = wrap(mask_as_uint8(mask), wp.uint8, (b, n), self.device, "mask", buf.mask_staging)
        return VK.make_cloud(pts, m, 1)

    # ------------------------------------------------------------------ evaluation
    def hold_h(
        self, points_b: Any, commands: Any, velocity_b: Any | None = None, mask: Any | None = None
    ) -> NDArray[np.float64]:
        """``(B, n)`` float64 ``h(t_k)`` over every command's hold (:meth:`HoldCheck.hold_h`).

        The poses are the kernels' (``kinematic_kernels.hold_pose``).

        Args:
            points_b: ``(B, N, 3)`` float32 clouds, m, body frame at the start of the hold:
                torch tensors or Warp arrays on the Vessel's device stay there (numpy is
                copied to it).
            commands: ``(B, 3)`` held commands (vx m/s, vy m/s, wz rad/s), host array.
            velocity_b: ``(B, 3)`` velocity at the start (lag), or None (= the command).
            mask: ``(B, N)`` bool validity of the points (same kind as ``points_b``) or None.
        """
        _, b, n = batch_shape(points_b)
        u = np.asarray(commands, dtype=np.float32)
        require(u.shape == (b, 3), "commands", u.shape, f"({b}, 3) commands")
        v0 = u if velocity_b is None else np.asarray(velocity_b, np.float32)
        require(v0.shape == (b, 3), "velocity_b", v0.shape, f"({b}, 3) velocities")
        if not (b and n):  # no env, or every cloud empty: nothing to hit
            return np.full((b, self.hold.n), np.inf)
        buf = self._hold_buffer(b, n)
        cloud = self._cloud(points_b, mask, buf)
        with wp.ScopedStream(launch_stream(points_b)):  # torch's, where the clouds are
            buf.commands.assign(u)
            buf.velocities.assign(v0)
            poses = (buf.commands, buf.velocities, self._params.motion, self._params.latency)
            wp.launch_tiled(
                HK.hold_h_kernel,
                dim=[b * self.hold.n],
                inputs=[cloud, *poses, self._runtime.params, buf.h],
                block_dim=self._runtime.block_dim,
                device=self.device,
            )
            return buf.h.numpy().astype(np.float64)

    # ------------------------------------------------------------------ tightening
    def secure(
        self,
        points_b: Any,
        commands: Any,
        h0: Any,
        velocity_b: Any | None = None,
        mask: Any | None = None,
        grad: Any | None = None,
        critical: tuple[Any, Any, Any] | None = None,
    ) -> DeviceHoldResult | HoldResult:
        """:meth:`HoldCheck.secure` of ``B`` envs on the device (module docstring).

        Args:
            points_b: ``(B, N, 3)`` float32 clouds, m, body frame. With torch
                ``commands``: a torch tensor on the Vessel's device (read in place);
                otherwise numpy, torch or Warp (numpy is copied to the device).
            commands: ``(B, 3)`` candidate commands inside the box (vx m/s, vy m/s,
                wz rad/s): a torch tensor (float) selects the device path, a host array
                the host one.
            h0: ``(B,)`` barrier value at the sample (``+inf``: empty cloud).
            velocity_b: ``(B, 3)`` velocity at the start of the hold, or None (= the
                command).
            mask: ``(B, N)`` bool point validity, or None (all valid).
            grad: ``(B, 3)`` ``Lg h`` at the sample, or None (no push, no escapes).
            critical: The device path's ``(h_min, index, n_points)``, each ``(B,)``, of the
                Warp Vessel's result on these clouds at the sample (the hard minimum
                ``h_min``, float, its point ``index`` and the valid points, integers),
                or None: the screen then takes them from one pass over the clouds. The
                host path recomputes them.

        Returns:
            torch ``commands``: a :class:`DeviceHoldResult` (fresh tensors). Host
            ``commands``: a :class:`HoldResult` (``evaluations`` counts the device pass
            test as one, plus ``HoldCheck.secure``'s of the failing envs).

        Raises:
            TypeError: On a torch call with a non-tensor or a wrong dtype.
            ValueError: On a wrong shape or device. On the device path bad values are
                no error: a NaN command, velocity or point ends in ``fallback`` with a
                finite command (the retreat's base, or the boxed zero command where
                even that is NaN).
        """
        if array_kind(commands) == "torch":
            return self._secure_torch(points_b, commands, h0, velocity_b, mask, grad, critical)
        return self._secure_host(points_b, commands, h0, velocity_b, mask, grad)

    def _secure_torch(
        self, points_b: Any, commands: Any, h0: Any, velocity_b: Any, mask: Any, grad: Any,
        critical: tuple[Any, Any, Any] | None,
    ) -> DeviceHoldResult:  # fmt: skip
        """The device path: checks metadata only, launches, returns clones."""
        import torch

        b, n = _check_points(points_b, self.device)
        dev = points_b.device
        device_tensor("commands", commands, (b, 3), dev)
        device_tensor("h0", h0, (b,), dev)
        if velocity_b is not None:
            device_tensor("velocity_b", velocity_b, (b, 3), dev)
        if grad is not None:
            device_tensor("grad", grad, (b, 3), dev)
        if mask is not None:
            device_tensor("mask", mask, (b, n), dev, (torch.bool,))
        if critical is not None:
            require(isinstance(critical, tuple) and len(critical) == 3, "critical",
                    type(critical).__name__, "a tuple (h_min, index, n_points)")  # fmt: skip
            ints = (torch.int32, torch.int64)
            device_tensor("critical h_min", critical[0], (b,), dev)
            device_tensor("critical index", critical[1], (b,), dev, ints)
            device_tensor("critical n_points", critical[2], (b,), dev, ints)
        if b == 0:
            empty = torch.empty((0,), device=dev)
            return DeviceHoldResult(torch.empty((0, 3), device=dev), empty,
                                    empty.to(torch.int8), empty.to(torch.int32))  # fmt: skip
        buf = self._secure_buffers.get((b, dev))
        buf.fit_near(n)
        views = buf.tensors
        views["commands"].copy_(commands)
        views["velocities"].copy_(commands if velocity_b is None else velocity_b)
        views["h0"].copy_(h0)
        if grad is not None:
            views["grad"].copy_(grad)
        if critical is not None:
            for name, x in zip(("crit_h", "crit_index", "crit_count"), critical, strict=True):
                views[name].copy_(x)
        pts = _from_torch(points_b, wp.vec3, "points_b")
        m = self._no_mask if mask is None else _from_torch(mask.view(torch.uint8), wp.uint8, "mask")
        cloud = VK.make_cloud(pts, m, int(mask is not None))
        flags = (int(grad is not None), int(critical is not None))
        self._launch(buf, cloud, flags, launch_stream(points_b))
        return DeviceHoldResult(
            views["u"].clone(),
            views["h_hold_min"].clone(),
            views["status"].clone(),
            views["evaluations"].clone(),
        )

    def _secure_host(
        self, points_b: Any, commands: Any, h0: Any, velocity_b: Any, mask: Any, grad: Any
    ) -> HoldResult:
        """The host path: the pass test on the device, failing envs tightened on the host.

        Kept for host commands (the float64 ``HoldCheck.secure`` of the failing rows, as
        before the device path); ``evaluations`` counts the device pass test as one.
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

    def _launch(
        self, buf: _SecureBuffers, cloud: VK.Cloud, flags: tuple[int, int],
        stream: wp.Stream | None,
    ) -> None:  # fmt: skip
        """Replay the buffers' recorded launch, rebound where the cloud arrays changed.

        ``flags``: ``(use_grad, use_critical)`` of the inputs.
        """
        pts, m = cloud.points, cloud.mask
        key = (pts.ptr, pts.shape, pts.strides, m.ptr, m.shape, m.strides, cloud.use_mask, flags)
        if buf.launch is None:
            buf.inputs.use_grad, buf.inputs.use_critical = flags
            out = buf.outputs
            buf.launch = wp.launch_tiled(
                HK.secure_kernel,
                dim=[pts.shape[0]],
                inputs=[cloud, buf.inputs, self._params, self._runtime.params, out],
                block_dim=HOLD_CUDA_BLOCK_DIM if self._gpu else self._runtime.block_dim,
                device=self.device,
                record_cmd=True,
            )
        elif key != buf.bound_to:
            buf.inputs.use_grad, buf.inputs.use_critical = flags
            for i, value in enumerate((cloud, buf.inputs)):
                buf.launch.set_param_at_index(i, value)
        buf.bound_to = key
        buf.launch.launch(stream=stream)


def _hold_params(hold: HoldCheck) -> HK.HoldParams:
    """The kernels' parameter struct of ``hold``."""
    motion = HoldMotion()
    motion.sub_dt = hold.dt / hold.n
    motion.n = hold.n
    motion.lag = int(hold.tau > 0.0)
    motion.decay, motion.mean_gain = lag_gains(motion.sub_dt, hold.tau)
    p = HK.HoldParams()
    p.motion, p.margin, p.steps = motion, hold.margin, hold.steps
    p.stop_gain = hold._stop_gain  # the HoldCheck's own stop gain (stop_command)
    box = QK.QPBox()
    box.boxed = int(hold.lower is not None)  # as HoldCheck._boxed: np.clip(u, lower, upper)
    box.sqrt_w = wp.vec3(*np.sqrt(hold.weights).tolist())
    if hold.lower is not None:
        upper = np.full(3, np.inf) if hold.upper is None else hold.upper
        box.lower, box.upper = wp.vec3(*hold.lower.tolist()), wp.vec3(*upper.tolist())
    p.box = box
    p.projection_steps, p.projection_slack = hold.projection_steps, hold.projection_slack
    p.latency = hold.scan_latency
    p.screen = screen_params(hold.screen)
    return p


def _check_points(points_b: Any, device: str) -> tuple[int, int]:
    """``(B, N)`` of a torch ``(B, N, 3)`` float32 cloud on ``device``."""
    if array_kind(points_b) != "torch":
        raise TypeError(
            f"points_b must be a torch tensor when commands is one, got {type(points_b).__name__}"
        )
    import torch

    if points_b.dtype != torch.float32:
        raise TypeError(f"points_b must be float32, got {points_b.dtype}")
    shape = tuple(points_b.shape)
    if len(shape) != 3 or shape[2] != 3:
        raise ValueError(f"points_b must have shape (B, N, 3), got {shape}")
    on = str(wp.device_from_torch(points_b.device))
    if on != device:
        raise ValueError(f"points_b is on {on}, expected the Vessel's device {device}")
    return shape[0], shape[1]


def _from_torch(x: Any, dtype: Any, name: str) -> wp.array:
    """A zero-copy Warp view of ``x`` (a clear error where its layout does not fit)."""
    try:
        return wp.from_torch(x, dtype=dtype, requires_grad=False)
    except (RuntimeError, TypeError, ValueError) as err:
        raise ValueError(f"{name}: torch tensor {x.dtype} {tuple(x.shape)} does not fit "
                         f"{dtype} without a copy: {err}") from err  # fmt: skip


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
