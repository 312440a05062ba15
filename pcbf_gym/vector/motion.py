"""``MotionBatch``: the moving obstacles of N worlds, advanced on the env's device.

The two Warp kernels of :mod:`pcbf_gym.worlds.motion_kernels` (float64; the single env
runs them too, and they restate :func:`pcbf_gym.worlds.motion_math.advance`), over
fixed-capacity slot arrays that mirror a :class:`~pcbf_gym.vector.worlds.WorldBatch`'s
(slot ``k`` of env ``i`` is the same obstacle in both; empty slots have model
``none``). A step replays two recorded launches (the candidates, then the resolve,
which writes the state and, where :meth:`follow` names them, the world slots' centres
in place), which read the caller's input tensors where they are (recorded again only
when a tensor moves): no copy, no host round trip; a restart is one recorded launch
(``restart_kernel``), and a device reset copies only the masked rows of the plans
(:meth:`row_pairs`, in the world batch's
:class:`~pcbf_gym.vector.row_copy.MaskedRowCopy`). Loading a world
(:meth:`load`) draws its plan on the host (:func:`~pcbf_gym.worlds.motion.plan_motion`,
cached per world).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import warp as wp

from pcbf_gym.cbf.warp_interop import check_device, torch_stream
from pcbf_gym.utils.checks import device_tensor, require
from pcbf_gym.worlds.motion import MotionConfig, MotionPlan
from pcbf_gym.worlds.motion_kernels import (
    FLOAT_LAYOUT,
    INT_LAYOUT,
    SHAPES,
    candidate_kernel,
    motion_params,
    pack_plans,
    resolve_kernel,
    restart_kernel,
)

__all__ = ["MotionBatch"]

class MotionBatch:
    """The motion of ``num_envs`` worlds (see the module docstring).

    The plans live in two packed tensors (floats, ints; one row per slot), so a reset
    copies two tensors whatever the number of fields; :attr:`plan` holds views of them.

    Args:
        num_envs: N, >= 1.
        capacity: Obstacle slots per env (the world batch's), >= 1.
        device: Torch device.
        config: The motion (its model list decides which parts a step computes).

    Attributes:
        plan: ``(N, K, ...)`` views of the packed plans by field name, plus ``arena``
            ``(N, 4)``.
        pos: ``(N, K, 2)`` float64 centres now, m, world frame.
        vel: ``(N, K, 2)`` float64 velocities now, m/s.
        goal: ``(N, K)`` int64 each pedestrian's current goal.
    """

    def __init__(self, num_envs: int, capacity: int, device: torch.device,
                 config: MotionConfig) -> None:  # fmt: skip
        require(isinstance(config, MotionConfig), "config", type(config).__name__,
                "a MotionConfig")  # fmt: skip
        self.num_envs, self.config = int(num_envs), config
        # indexed ("cuda:0" where asked "cuda"): Warp has no device for a bare "cuda"
        self.device = torch.device(check_device(str(device)))
        moving = config.moving_share[1] > 0.0
        paths = moving and bool({"waypoints", "circle"} & set(config.models))
        crowd = config.crowd[1] > 0
        movers = crowd or (moving and "bounce" in config.models)
        self.parts = (paths, crowd, movers)
        self._params = motion_params(config.social, self.parts)
        self._follow: wp.array | None = None  # the world slots whose centres follow (follow)
        self._allocate(max(1, int(capacity)))
        self._wp_device = wp.device_from_torch(self.device)

    @property
    def capacity(self) -> int:
        """Obstacle slots per env."""
        return int(self.pos.shape[1])

    def _allocate(self, capacity: int) -> None:
        """Fresh empty arrays of ``capacity`` slots (a reallocation keeps the old slots).

        Followed world slots (:meth:`follow`) fewer than ``capacity`` are no longer
        followed: their owner follows its new ones.
        """
        if self._follow is not None and self._follow.shape[1] < capacity:
            self._follow = None
        n, dev, f64 = self.num_envs, self.device, torch.float64
        floats, ints = (torch.from_numpy(a).to(dev) for a in pack_plans([], capacity, n))
        pos = torch.zeros((n, capacity, 2), dtype=f64, device=dev)
        vel, goal = torch.zeros_like(pos), torch.zeros((n, capacity), dtype=torch.int64, device=dev)
        arena = torch.zeros((n, 4), dtype=f64, device=dev)
        if hasattr(self, "_floats"):
            keep = self.capacity
            floats[:, :keep], ints[:, :keep], arena[:] = self._floats, self._ints, self._arena
            pos[:, :keep], vel[:, :keep], goal[:, :keep] = self.pos, self.vel, self.goal
        self._floats, self._ints, self._arena = floats, ints, arena
        self.pos, self.vel, self.goal = pos, vel, goal
        self.plan = {"arena": arena}
        for layout, packed in ((FLOAT_LAYOUT, floats), (INT_LAYOUT, ints)):
            for name, (a, b) in layout.items():
                self.plan[name] = packed[..., a:b].view(n, capacity, *SHAPES[name])
        # the kernels' scratch and outputs, and Warp views of everything they read
        scratch = {name: torch.zeros_like(pos) for name in ("cand", "v_try", "prev")}
        arrays = {"floats": floats, "ints": ints, "arena": arena, "pos": pos, "vel": vel,
                  "goal": goal} | scratch  # fmt: skip
        self._mask = torch.zeros(n, dtype=torch.bool, device=dev)
        self._wp = {k: wp.from_torch(v) for k, v in (arrays | {"mask": self._mask}).items()}
        # (dt, the inputs' memory), the launches recorded for them
        self._launches: tuple[tuple[Any, ...], tuple[wp.Launch, ...]] | None = None
        self._restart: wp.Launch | None = None

    def follow(self, geom: wp.array | None) -> None:
        """Keep world slots' centres at the obstacles' centres (None: stop).

        ``geom``: ``(N, >= K, >= 2)`` float64 Warp array (a
        :class:`~pcbf_gym.vector.worlds.WorldBatch`'s slots): the step and the restarts
        write ``geom[:, :K, 0:2]`` in their own launches.
        """
        if geom is not None:
            require(geom.dtype == wp.float64 and geom.ndim == 3 and geom.shape[0] == self.num_envs
                    and geom.shape[1] >= self.capacity and geom.shape[2] >= 2, "geom",
                    f"{geom.dtype.__name__} {geom.shape}",
                    f"float64 ({self.num_envs}, >= {self.capacity}, >= 2) slots")  # fmt: skip
        self._follow = geom
        self._launches = self._restart = None

    def _geom_args(self) -> list[Any]:
        """``[geom, follow]`` of the resolve and restart kernels."""
        if self._follow is None:
            return [self._wp["pos"], 0]  # never written: follow is 0
        return [self._follow, 1]

    def _recorded(self, dt: float, inputs: tuple[torch.Tensor, ...]) -> tuple[wp.Launch, ...]:
        """The step's two launches for ``dt`` and ``inputs``, recorded as needed.

        ``inputs``: ``(stepping, elapsed, robot_xy)``, read where they are; the launches
        are recorded again only when ``dt`` changes or an input moves or changes its
        dtype or device, and the inputs are checked only then (the same memory, shape,
        strides, dtype and device passed the checks when it was recorded).
        """
        key = (dt, *((x.data_ptr(), x.shape, x.stride(), x.dtype, x.device) for x in inputs))
        if self._launches is None or self._launches[0] != key:
            self._check_inputs(dt, *inputs)
            a, dims = self._wp, (self.num_envs, self.capacity)
            stepping, elapsed, robot = (wp.from_torch(x) for x in inputs)
            self._params.dt = wp.float64(dt)
            plans = [a["floats"], a["ints"], a["arena"]]
            state = [a["pos"], a["vel"], a["goal"]]
            scratch = [a["cand"], a["v_try"], a["prev"]]
            first = wp.launch(candidate_kernel, dim=dims,
                              inputs=[*plans, *state, elapsed, robot, self._params],
                              outputs=scratch, device=self._wp_device,
                              record_cmd=True)  # fmt: skip
            geom, follow = self._geom_args()
            second = wp.launch(resolve_kernel, dim=dims,
                               inputs=[*plans, *scratch, stepping, self._params, follow],
                               outputs=[*state, geom], device=self._wp_device,
                               record_cmd=True)  # fmt: skip
            self._launches = (key, (first, second))
        return self._launches[1]

    def _check_inputs(self, dt: float, stepping: torch.Tensor, elapsed: torch.Tensor,
                      robot_xy: torch.Tensor) -> None:  # fmt: skip
        """:meth:`step`'s checks (see its Raises)."""
        n, dev = self.num_envs, self.device
        device_tensor("stepping", stepping, (n,), dev, (torch.bool,))
        device_tensor("elapsed", elapsed, (n,), dev, (torch.int64,))
        device_tensor("robot_xy", robot_xy, (n, 2), dev, (torch.float64,))
        require(math.isfinite(dt) and dt > 0.0, "dt", dt, "a finite step > 0 s")

    def ensure_capacity(self, capacity: int) -> None:
        """Grow every env's slot count to at least ``capacity`` (reallocates once)."""
        if capacity > self.capacity:
            self._allocate(capacity)

    def load(self, env_ids: Sequence[int], plans: Sequence[MotionPlan]) -> None:
        """Write ``plans[j]`` into env ``env_ids[j]`` (at time 0); one copy per array.

        Raises:
            ValueError: On mismatched lengths or a plan with more obstacles than slots.
        """
        ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        require(len(ids) == len(plans), "plans", len(plans), f"one per env id ({len(ids)})")
        if not len(ids):
            return
        most = max(len(p.model) for p in plans)
        require(most <= self.capacity, "plans", most, f"at most {self.capacity} obstacles")
        floats, ints = pack_plans(plans, self.capacity)
        idx = torch.from_numpy(ids).to(self.device)
        self._floats[idx] = torch.from_numpy(floats).to(self.device)
        self._ints[idx] = torch.from_numpy(ints).to(self.device)
        self._arena[idx] = torch.from_numpy(np.stack([p.arena for p in plans])).to(self.device)
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        mask[idx] = True
        self.restart(mask)

    def row_pairs(self, source: MotionBatch) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The ``(dst, src)`` tensors that give an env a plan of ``source`` (its packed rows).

        For the owner's :class:`~pcbf_gym.vector.row_copy.MaskedRowCopy`, which copies
        them with its own rows in one call; then :meth:`restart` the envs it wrote.

        Raises:
            ValueError: Where ``source`` has another slot count.
        """
        require(source.capacity == self.capacity, "source", source.capacity,
                f"{self.capacity} obstacle slots, as this batch")  # fmt: skip
        return [(self._floats, source._floats), (self._ints, source._ints),
                (self._arena, source._arena)]  # fmt: skip

    def restart(self, mask: torch.Tensor) -> None:
        """Envs where ``mask`` ((N,) bool) go back to time 0 (one recorded launch)."""
        self._mask.copy_(mask)
        if self._restart is None:
            a = self._wp
            self._restart = wp.launch(restart_kernel, dim=(self.num_envs, self.capacity),
                                      inputs=[a["mask"], a["floats"], a["pos"], a["vel"],
                                              a["goal"], *self._geom_args()],
                                      device=self._wp_device, record_cmd=True)  # fmt: skip
        self._restart.launch(stream=torch_stream(self.device))

    def step(self, stepping: torch.Tensor, elapsed: torch.Tensor, dt: float,
             robot_xy: torch.Tensor) -> None:  # fmt: skip
        """Advance the envs where ``stepping`` by ``dt``, to ``t = (elapsed + 1) dt``, in place.

        The launches read the three tensors where they are: a caller that passes the
        same tensors every step (its own buffers) costs no copy and no new recording.

        Args:
            stepping: ``(N,)`` bool, the envs that step (the others keep their state).
            elapsed: ``(N,)`` int64 steps each env had taken before this one.
            dt: The step, s, > 0.
            robot_xy: ``(N, 2)`` float64 robot positions (the pedestrians avoid them), m
                (any strides, e.g. a pose tensor's first two columns).

        Raises:
            TypeError: On a non-tensor or a tensor of another dtype.
            ValueError: On a tensor of another shape or device, or a bad ``dt``.
        """
        inputs = (stepping, elapsed, robot_xy)
        if not all(isinstance(x, torch.Tensor) for x in inputs):
            self._check_inputs(dt, *inputs)  # names the one that is not (no key without)
        stream = torch_stream(self.device)
        for cmd in self._recorded(float(dt), inputs):
            cmd.launch(stream=stream)
