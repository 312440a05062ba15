"""``WarpSubgoalBatch``: ``MarinerSubgoal``'s update for ``B`` envs on one torch device.

The state of every env lives in persistent torch tensors on the device, allocated once
and written in place: the step counter of its replan schedule, the world-frame subgoal
and heading it holds, and its last update's needle index, status, scales and tips. An
:meth:`WarpSubgoalBatch.update` copies the step's inputs into fixed buffers (so the
recorded Warp launches replay over addresses that never move), computes the ``due``
mask with torch (``fresh``, or ``every`` steps since the env's reset) and replays the
scale kernels, told which rows are due (the others exit at once and keep their
scales), and ``subgoal_batch_kernel`` over every env
(:mod:`pcbf_gym.planning.mariner_batch_kernels`). Nothing is read back on the host; on
CUDA every launch goes on torch's current stream, after the copies that feed it.

Bad values do not raise (that would need their values on the host): an env whose due
update sees a non-finite valid point or target keeps its subgoal, with ``index = -1``
and the status code (:mod:`pcbf_gym.planning.mariner_types`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import warp as wp

from pcbf_gym.cbf.warp_interop import cpu_replay, torch_stream
from pcbf_gym.planning.mariner_batch_kernels import (
    SubgoalRule,
    SubgoalState,
    subgoal_batch_kernel,
)
from pcbf_gym.planning.mariner_warp import WarpMariner
from pcbf_gym.utils.checks import device_tensor, integer

__all__ = ["MASK_DTYPES", "WarpSubgoalBatch"]

#: Dtypes of a cloud's validity mask (nonzero: valid); ``Go2NavVecEnv``'s ``obs["mask"]``
#: is int8, its ``info["points_b_mask"]`` bool.
MASK_DTYPES = (torch.bool, torch.uint8, torch.int8)


class WarpSubgoalBatch:
    """The batched, device-resident update of ``MarinerSubgoal`` (module docstring).

    Args:
        runtime: The :class:`~pcbf_gym.planning.mariner_warp.WarpMariner` whose
            needles, scale kernel and device (CPU or CUDA) it uses.
        angles: ``(n,)`` float64 needle yaws, rad, body frame (``Mariner.angles``).
        num_envs: ``B``, >= 1.
        center_b: ``(3,)`` m, the needles' origin in the clouds' frame (subtracted).
        segment: ``selection == "segment"`` (else the paper's tips).
        switch_margin: m, >= 0, the commitment margin (0: memoryless).
        every: Steps between an env's updates, >= 1.

    Attributes (the live buffers, overwritten by the next update: clone what you keep):
        steps: ``(B,)`` int64 steps since each env's reset.
        fresh: ``(B,)`` bool, the envs that restarted this update.
        due: ``(B,)`` bool, the envs planned for this update.
        scales: ``(B, n)`` float32 needle scales of each env's last update.
        tips: ``(B, n, 3)`` float32 needle tips of each env's last update, m, body frame.
        index: ``(B,)`` int32 needle chosen at each env's last update, -1 where none.
        status: ``(B,)`` int32 ``mariner_types.STATUS_*`` of each env's last update.
        subgoal_w: ``(B, 2)`` float64 held subgoals, m, world frame.
        heading_w: ``(B,)`` float64 their needles' yaws, rad, world frame (NaN: none yet).
        subgoal_b: ``(B, 2)`` float64 this update's subgoals, m, body frame.
        angles: ``(n,)`` float64 needle yaws, rad, body frame.
    """

    def __init__(
        self,
        runtime: WarpMariner,
        angles: np.ndarray,
        num_envs: int,
        center_b: Any,
        segment: bool,
        switch_margin: float,
        every: int,
    ) -> None:
        if not isinstance(runtime, WarpMariner):
            raise TypeError(f"runtime must be a WarpMariner, got {type(runtime).__name__}")
        b = integer("num_envs", num_envs, minimum=1)
        self.every = integer("every", every, minimum=1)
        th = np.asarray(angles, dtype=np.float64)
        n = runtime.config.n_needles
        if th.shape != (n,):
            raise ValueError(f"angles must have shape ({n},), got {th.shape}")
        center = np.asarray(center_b, dtype=np.float32)
        if center.shape != (3,) or not np.isfinite(center).all():
            raise ValueError(f"center_b must be 3 finite lengths (m), got {center_b!r}")
        if not (math.isfinite(switch_margin) and switch_margin >= 0.0):
            raise ValueError(f"switch_margin must be finite and >= 0 (m), got {switch_margin!r}")
        self._runtime = runtime
        self.num_envs = b
        self.device = dev = torch.device(runtime.device)
        n = th.size

        def zeros(*shape: int, dtype: torch.dtype) -> torch.Tensor:
            return torch.zeros(shape, dtype=dtype, device=dev)

        f32, f64 = torch.float32, torch.float64
        self.steps = zeros(b, dtype=torch.int64)
        self.fresh = zeros(b, dtype=torch.bool)
        self.due = zeros(b, dtype=torch.bool)
        self.scales = zeros(b, n, dtype=f32)
        self.tips = zeros(b, n, 3, dtype=f32)
        self.index = torch.full((b,), -1, dtype=torch.int32, device=dev)
        self.status = zeros(b, dtype=torch.int32)
        self.subgoal_w = zeros(b, 2, dtype=f64)
        self.heading_w = torch.full((b,), math.nan, dtype=f64, device=dev)
        self.subgoal_b = zeros(b, 2, dtype=f64)
        self.angles = torch.tensor(th, dtype=f64, device=dev)
        self._phase = zeros(b, dtype=torch.int64)
        self._target = zeros(b, 2, dtype=f32)
        self._pose = zeros(b, 3, dtype=f64)
        self._bad = zeros(b, dtype=torch.int32)
        self._center = torch.tensor(center, device=dev)
        self._points = zeros(b, 1, 3, dtype=f32)
        self._mask = zeros(b, 1, dtype=torch.uint8)
        self._rule = self._make_rule(th, segment, switch_margin)
        self._state = self._make_state()
        self._n_pts: int | None = None
        self._launches: tuple[wp.Launch, ...] = ()
        self._replays: tuple[Any, ...] = ()

    def _make_rule(self, angles: np.ndarray, segment: bool, switch_margin: float) -> SubgoalRule:
        c = self._runtime.config
        rule = SubgoalRule()
        rule.dirs = self._runtime.dirs
        rule.angles = wp.array(angles.astype(np.float32), dtype=float, device=self._runtime.device)
        rule.angles64 = wp.from_torch(self.angles)
        rule.a, rule.s_min = c.needle_axes[0], c.s_min
        rule.segment, rule.switch_margin = int(bool(segment)), float(switch_margin)
        return rule

    def _make_state(self) -> SubgoalState:
        state = SubgoalState()
        state.subgoal_w = wp.from_torch(self.subgoal_w, dtype=wp.vec2d)
        state.heading_w = wp.from_torch(self.heading_w)
        state.index = wp.from_torch(self.index)
        state.status = wp.from_torch(self.status)
        state.tips = wp.from_torch(self.tips, dtype=wp.vec3)
        state.subgoal_b = wp.from_torch(self.subgoal_b, dtype=wp.vec2d)
        return state

    def _record(self, n_pts: int) -> None:
        """Input buffers for clouds of ``n_pts`` slots and the launches that read them.

        Runs before the step's schedule with ``due`` and ``fresh`` cleared: recording on
        the CPU runs each launch once (``cpu_replay``), which must change nothing.
        """
        b, dev = self.num_envs, self.device
        self.due.zero_()
        self.fresh.zero_()
        slots = max(n_pts, 1)  # an empty cloud: one masked-out slot per env
        self._points = torch.zeros((b, slots, 3), dtype=torch.float32, device=dev)
        self._mask = torch.zeros((b, slots), dtype=torch.uint8, device=dev)
        due = wp.from_torch(self.due.view(torch.uint8))
        scales, bad = wp.from_torch(self.scales), wp.from_torch(self._bad)
        pts = wp.from_torch(self._points, dtype=wp.vec3)
        steps = self._runtime.record_scales(pts, wp.from_torch(self._mask), 1, due, scales, bad)
        commit = wp.launch(
            subgoal_batch_kernel,
            dim=b,
            inputs=[
                scales,
                bad,
                wp.from_torch(self._target),
                wp.from_torch(self._pose, dtype=wp.vec3d),
                wp.from_torch(self.fresh.view(torch.uint8)),
                due,
                self._rule,
                self._state,
            ],
            device=self._runtime.device,
            record_cmd=True,
        )
        self._launches = (*steps, commit)
        self._replays = tuple(cpu_replay(c) for c in self._launches) if dev.type == "cpu" else ()
        self._n_pts = n_pts

    def update(
        self,
        points: torch.Tensor,
        mask: torch.Tensor,
        target: torch.Tensor,
        pose: torch.Tensor,
        fresh: torch.Tensor,
    ) -> None:
        """One step: restart the ``fresh`` envs, plan for the due ones, view all in B.

        Args:
            points: ``(B, N, 3)`` float, m, the clouds in the frame ``center_b`` refers to.
            mask: ``(B, N)`` bool/uint8/int8 validity of the slots (nonzero: valid).
            target: ``(B, 2)`` float, m, each env's target, body frame.
            pose: ``(B, 3)`` float ``(x, y, yaw)``, m, m, rad, world frame.
            fresh: ``(B,)`` bool, the envs that were just reset (any device; a host
                tensor is one host-to-device copy on CUDA).

        Raises:
            TypeError: If an input is not a torch tensor or has the wrong dtype.
            ValueError: If an input has the wrong shape or lives on another device.
        """
        b = self.num_envs
        device_tensor("points", points, (b, None, 3), self.device)
        n_pts = points.shape[1]
        device_tensor("mask", mask, (b, n_pts), self.device, MASK_DTYPES)
        device_tensor("target", target, (b, 2), self.device)
        device_tensor("pose", pose, (b, 3), self.device)
        device_tensor("fresh", fresh, (b,), None, (torch.bool,))
        if n_pts != self._n_pts:
            self._record(n_pts)
        if n_pts:
            self._points.copy_(points).sub_(self._center)
            self._mask.copy_(mask)
        self._target.copy_(target)
        self._pose.copy_(pose)
        self.fresh.copy_(fresh)
        self.steps.add_(1).masked_fill_(self.fresh, 0)
        torch.remainder(self.steps, self.every, out=self._phase)
        torch.eq(self._phase, 0, out=self.due).logical_or_(self.fresh)
        if self._replays:
            for replay in self._replays:
                replay()
            return
        stream = torch_stream(self.device)
        for launch in self._launches:
            launch.launch(stream=stream)
