"""Warp runtime of the closed-form CBF-QP: ``CBFQP.solve_batch`` on device arrays.

:class:`WarpQP` solves precomputed ``h`` and ``Lg h`` with ``qp_closed_form_kernel``;
:class:`QPBuffers` and :func:`qp_struct` are shared with the Vessel runtime, whose
kernel can fuse the same QP (:mod:`pcbf_gym.cbf.vessel_warp`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import warp as wp

import pcbf_gym.cbf.qp_kernels as K
from pcbf_gym.cbf.warp_interop import SizeCache, array_kind, export, wrap

__all__ = ["QPBuffers", "WarpQP", "qp_struct"]


@dataclass
class QPBuffers:
    """Device buffers of the QP's outputs for ``B`` envs (see ``qp_kernels.QPOutputs``)."""

    u: wp.array
    active: wp.array
    fallback: wp.array

    @classmethod
    def allocate(cls, b: int, device: str) -> QPBuffers:
        """Zeroed buffers for ``b`` envs on ``device``."""
        return cls(
            u=wp.zeros(b, dtype=wp.vec3, device=device),
            active=wp.zeros(b, dtype=wp.uint8, device=device),
            fallback=wp.zeros(b, dtype=wp.uint8, device=device),
        )

    @cached_property
    def outputs(self) -> K.QPOutputs:
        """The kernels' output struct over these buffers (built once)."""
        out = K.QPOutputs()
        out.u, out.active, out.fallback = self.u, self.active, self.fallback
        return out


def qp_struct(u_ref: wp.array, w_inv: wp.mat33, gamma: float, solve: int = 1) -> K.QPParams:
    """The kernels' :class:`~pcbf_gym.cbf.qp_kernels.QPParams` (``solve = 0``: no QP)."""
    qp = K.QPParams()
    qp.solve, qp.u_ref, qp.w_inv, qp.gamma = solve, u_ref, w_inv, gamma
    return qp


class WarpQP:
    """Closed-form batched CBF-QP on device arrays (``CBFQP.solve_batch`` on Warp/torch).

    Args:
        qp: The :class:`~pcbf_gym.cbf.CBFQP` (``m = 3``, closed form) to solve.

    Raises:
        ValueError: If ``qp`` is not 3-D.
    """

    def __init__(self, qp: Any) -> None:
        if qp.m != 3:
            raise ValueError(f"the Warp batched QP is 3-D (vx, vy, wz); this CBFQP has m={qp.m}")
        self._w_inv = wp.mat33(*qp.W_inv.ravel().tolist())
        self._gamma = float(qp.config.gamma)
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
        qp = qp_struct(wrap(u_ref, wp.vec3, (b,), device, "u_ref", None), self._w_inv, self._gamma)
        h_arr = wrap(h, wp.float32, (b,), device, "h", None)
        grad_arr = wrap(grad, wp.vec3, (b,), device, "grad", None)
        wp.launch(
            K.qp_closed_form_kernel,
            dim=b,
            inputs=[h_arr, grad_arr, qp, buf.outputs, status],
            device=device,
        )
        v = self._views
        return export(buf.u, kind, v), export(buf.active, kind, v), export(buf.fallback, kind, v)
