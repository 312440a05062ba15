"""Warp runtime of the CBF-QP: ``CBFQP.solve_batch`` on device arrays.

:class:`WarpQP` solves precomputed ``h`` and ``Lg h`` with ``qp_kernels.qp_kernel``;
:class:`QPSpec`, :class:`QPBuffers` and :func:`qp_params` are shared with the Vessel
runtime, whose kernel fuses the same QP (:mod:`pcbf_gym.cbf.vessel_warp`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import warp as wp

import pcbf_gym.cbf.qp_kernels as K
from pcbf_gym.cbf.box_qp import FALLBACKS
from pcbf_gym.cbf.warp_interop import SizeCache, array_kind, export, launch_stream, wrap

__all__ = ["QPBuffers", "QPSpec", "WarpQP", "qp_params"]


@dataclass(frozen=True)
class QPSpec:
    """The constants of a 3-D CBF-QP on the device (hashable: a recorded launch's key).

    Attributes:
        w_inv: ``W^-1``, row-major (9 floats).
        gamma: Class-K gain, 1/s.
        lower: ``(3,)`` lower action bounds, or None (unbounded).
        upper: ``(3,)`` upper action bounds, or None.
        fallback: Index of ``CBFQPConfig.fallback`` in ``box_qp.FALLBACKS``.
        lag_gain: The lag's mean gain over the hold (``qp.lag_row``), in ``[0, 1)``;
            0 for no lag.
    """

    w_inv: tuple[float, ...]
    gamma: float
    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None
    fallback: int = 0
    lag_gain: float = 0.0

    @classmethod
    def of(cls, qp: Any, lag_gain: float = 0.0) -> QPSpec:
        """The spec of a :class:`~pcbf_gym.cbf.CBFQP` (and a lag gain).

        Raises:
            ValueError: Unless ``qp`` is 3-D without extra rows, with a diagonal ``W``
                if bounded, and ``0 <= lag_gain < 1``.
        """
        if qp.m != 3 or qp.config.n_extra:
            raise ValueError(
                "the device CBF-QP is 3-D (vx, vy, wz) with the CBF row alone; this CBFQP "
                f"has m={qp.m}, n_extra={qp.config.n_extra}"
            )
        if qp.bounded and not qp.diagonal:
            raise ValueError(
                "the device CBF-QP within bounds needs a diagonal W (the exact box solve); "
                f"got weights={qp.config.weights}"
            )
        ok = isinstance(lag_gain, (int, float)) and not isinstance(lag_gain, bool)
        if not (ok and math.isfinite(lag_gain) and 0.0 <= lag_gain < 1.0):
            raise ValueError(f"lag_gain must be a number in [0, 1), got {lag_gain!r}")
        c = qp.config
        return cls(
            w_inv=tuple(qp.W_inv.ravel().tolist()),
            gamma=float(c.gamma),
            lower=None if c.lower is None else tuple(map(float, c.lower)),
            upper=None if c.upper is None else tuple(map(float, c.upper)),
            fallback=FALLBACKS.index(c.fallback),
            lag_gain=float(lag_gain),
        )


#: The constants of "no QP" (``solve = 0``; never read by the kernels).
_NO_QP = QPSpec(w_inv=(0.0,) * 9, gamma=0.0)


def qp_params(spec: QPSpec | None, u_ref: wp.array, v0: wp.array | None = None) -> K.QPParams:
    """The kernels' :class:`~pcbf_gym.cbf.qp_kernels.QPParams`.

    Args:
        spec: The QP's constants, or None for no QP (``solve = 0``).
        u_ref: ``(B,)`` ``wp.vec3`` reference actions (any device array when ``spec`` is
            None: it is not read).
        v0: ``(B,)`` ``wp.vec3`` start velocities for the lag row, or None (no lag row).
    """
    qp = K.QPParams()
    qp.u_ref = u_ref
    qp.v0 = u_ref if v0 is None else v0  # a placeholder the kernel never reads
    qp.solve = int(spec is not None)
    spec = _NO_QP if spec is None else spec
    qp.w_inv, qp.gamma = wp.mat33(*spec.w_inv), spec.gamma
    qp.bounded = int(spec.lower is not None)
    qp.lower = wp.vec3(*spec.lower) if spec.lower is not None else wp.vec3()
    qp.upper = wp.vec3(*spec.upper) if spec.upper is not None else wp.vec3()
    qp.fallback = spec.fallback
    with_lag = v0 is not None and spec.lag_gain > 0.0
    qp.use_v0 = int(with_lag)
    qp.lag_gain = spec.lag_gain if with_lag else 0.0
    return qp


@dataclass
class QPBuffers:
    """Device buffers of the QP's outputs for ``B`` envs (see ``qp_kernels.QPOutputs``)."""

    u: wp.array
    active: wp.array
    fallback: wp.array
    escape: wp.array

    @classmethod
    def allocate(cls, b: int, device: str) -> QPBuffers:
        """Zeroed buffers for ``b`` envs on ``device``."""
        return cls(
            u=wp.zeros(b, dtype=wp.vec3, device=device),
            active=wp.zeros(b, dtype=wp.uint8, device=device),
            fallback=wp.zeros(b, dtype=wp.uint8, device=device),
            escape=wp.zeros(b, dtype=wp.uint8, device=device),
        )

    @cached_property
    def outputs(self) -> K.QPOutputs:
        """The kernels' output struct over these buffers (built once)."""
        out = K.QPOutputs()
        out.u, out.active, out.fallback = self.u, self.active, self.fallback
        out.escape = self.escape
        return out


class WarpQP:
    """Batched CBF-QP on device arrays (``CBFQP.solve_batch`` on Warp/torch).

    Args:
        qp: The :class:`~pcbf_gym.cbf.CBFQP` to solve: 3-D, no extra rows, a diagonal
            ``W`` if bounded (the closed form, or the exact box solve).

    Raises:
        ValueError: If ``qp`` does not fit (see :meth:`QPSpec.of`).
    """

    def __init__(self, qp: Any) -> None:
        self._spec = QPSpec.of(qp)
        self._buffers: SizeCache[tuple[QPBuffers, wp.array]] = SizeCache(
            self._allocate, self._views_clear
        )
        self._views: dict[tuple[int, str], Any] = {}

    @staticmethod
    def _allocate(key: tuple[int, str]) -> tuple[QPBuffers, wp.array]:
        b, device = key
        return QPBuffers.allocate(b, device), wp.zeros(b, dtype=int, device=device)

    def _views_clear(self) -> None:
        self._views.clear()

    def __call__(self, u_ref: Any, h: Any, grad: Any) -> tuple[Any, Any, Any]:
        """Solve on ``u_ref``'s device; returns ``(u, active, fallback)`` of its kind."""
        kind = array_kind(u_ref)
        b = int(u_ref.shape[0])
        if kind == "warp":
            device = str(u_ref.device)
        else:
            device = "cpu" if u_ref.device.type == "cpu" else f"cuda:{u_ref.device.index or 0}"
        buf, status = self._buffers.get((b, device))
        qp = qp_params(self._spec, wrap(u_ref, wp.vec3, (b,), device, "u_ref", None))
        h_arr = wrap(h, wp.float32, (b,), device, "h", None)
        grad_arr = wrap(grad, wp.vec3, (b,), device, "grad", None)
        stream = launch_stream(u_ref)
        with wp.ScopedStream(stream, sync_enter=False):
            wp.launch(
                K.qp_kernel,
                dim=b,
                inputs=[h_arr, grad_arr, qp, buf.outputs, status],
                device=device,
                stream=stream,
            )
        v = self._views
        return export(buf.u, kind, v), export(buf.active, kind, v), export(buf.fallback, kind, v)
