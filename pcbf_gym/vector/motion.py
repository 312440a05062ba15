"""``MotionBatch``: the moving obstacles of N worlds, advanced on the env's device.

The same formulas as the single env (:func:`pcbf_gym.worlds.motion_math.advance`, run
here on :data:`TORCH`, float64), over fixed-capacity slot arrays that mirror a
:class:`~pcbf_gym.vector.worlds.WorldBatch`'s (slot ``k`` of env ``i`` is the same
obstacle in both; empty slots have model ``none``). A step is torch operations on
device tensors with masks: no host round trip; resets are masked copies
(:meth:`restart`, :meth:`take_rows`). Loading a world (:meth:`load`) draws its plan on
the host (:func:`~pcbf_gym.worlds.motion.plan_motion`, cached per world).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from pcbf_gym.utils.checks import require
from pcbf_gym.worlds.motion import EMPTY_SEGMENT, MotionConfig, MotionPlan
from pcbf_gym.worlds.motion_math import DERIVED, WALL_NORMALS, Ops, advance, derived

__all__ = ["TORCH", "MotionBatch"]


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    axis = idx.ndim
    tail = x.shape[axis + 1 :]
    index = idx.reshape(*idx.shape, 1, *([1] * len(tail))).expand(*idx.shape, 1, *tail)
    return torch.gather(x, axis, index).squeeze(axis)


#: The torch namespace of :func:`~pcbf_gym.worlds.motion_math.advance`.
TORCH = Ops(
    where=torch.where, hypot=torch.hypot, exp=torch.exp, sin=torch.sin, cos=torch.cos,
    fmod=torch.fmod, stack=lambda xs, axis: torch.stack(xs, dim=axis),
    cat=lambda xs, axis: torch.cat(xs, dim=axis), sum=lambda x, axis: x.sum(dim=axis),
    any=lambda x, axis: x.any(dim=axis), argmin=lambda x, axis: x.argmin(dim=axis),
    gather=_gather, clamp_max=lambda x, c: torch.clamp(x, max=c),
    clamp_min=lambda x, c: torch.clamp(x, min=c),
)  # fmt: skip

#: Shapes after ``(N, K)`` of the plan arrays; ``model`` and ``n_goals`` are int64.
_W = 8
_SHAPES: dict[str, tuple[int, ...]] = {
    "model": (), "n_goals": (), "radius": (), "pos0": (2,), "vel0": (2,), "speed": (),
    "seg": (_W, 6), "loop": (), "center": (2,), "rho": (), "omega": (), "phase": (),
}  # fmt: skip
_INTS = ("model", "n_goals")
#: What an empty slot holds (the rest 0): a loop and a cycle that never divide by 0.
_EMPTY = {"seg": EMPTY_SEGMENT, "loop": 1.0, "n_goals": 1}


def _layout(names: Sequence[str]) -> tuple[dict[str, tuple[int, int]], int]:
    """Each field's ``(start, stop)`` in a packed last axis, and the packed width."""
    out, at = {}, 0
    for name in names:
        width = int(np.prod(_SHAPES[name], dtype=np.int64))
        out[name], at = (at, at + width), at + width
    return out, at


_INT_LAYOUT, _INT_WIDTH = _layout(_INTS)
_FLOAT_LAYOUT, _FLOAT_WIDTH = _layout([k for k in _SHAPES if k not in _INTS])


def _pack_host(plans: Sequence[MotionPlan], capacity: int,
               rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``(P, K, F)`` float64 and ``(P, K, 2)`` int64 packed plans (empty slots filled).

    ``rows``: P (default ``len(plans)``); rows past the plans are empty.
    """
    packed, rows = [], len(plans) if rows is None else rows
    for layout, width, dtype in ((_FLOAT_LAYOUT, _FLOAT_WIDTH, np.float64),
                                 (_INT_LAYOUT, _INT_WIDTH, np.int64)):  # fmt: skip
        out = np.zeros((rows, capacity, width), dtype=dtype)
        for name, (a, b) in layout.items():
            out[..., a:b] = np.resize(np.ravel(_EMPTY.get(name, 0)), b - a)  # tiled per row
            for j, p in enumerate(plans):
                value = getattr(p, name)
                out[j, : len(value), a:b] = value.reshape(len(value), b - a)
        packed.append(out)
    return packed[0], packed[1]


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
        plan: ``(N, K, ...)`` views by field name, plus ``arena`` ``(N, 4)``, the wall
            normals and the :func:`~pcbf_gym.worlds.motion_math.derived` arrays.
        pos: ``(N, K, 2)`` float64 centres now, m, world frame.
        vel: ``(N, K, 2)`` float64 velocities now, m/s.
        goal: ``(N, K)`` int64 each pedestrian's current goal.
    """

    def __init__(self, num_envs: int, capacity: int, device: torch.device,
                 config: MotionConfig) -> None:  # fmt: skip
        require(isinstance(config, MotionConfig), "config", type(config).__name__,
                "a MotionConfig")  # fmt: skip
        self.num_envs, self.device, self.config = int(num_envs), torch.device(device), config
        moving = config.moving_share[1] > 0.0
        paths = moving and bool({"waypoints", "circle"} & set(config.models))
        crowd = config.crowd[1] > 0
        self.parts = (paths, crowd, crowd or (moving and "bounce" in config.models))
        self._walls = torch.tensor(WALL_NORMALS, dtype=torch.float64, device=self.device)
        self._allocate(max(1, int(capacity)))

    @property
    def capacity(self) -> int:
        """Obstacle slots per env."""
        return int(self.pos.shape[1])

    def _allocate(self, capacity: int) -> None:
        """Fresh empty arrays of ``capacity`` slots (a reallocation keeps the old slots)."""
        n, dev, f64 = self.num_envs, self.device, torch.float64
        floats, ints = (torch.from_numpy(a).to(dev) for a in _pack_host([], capacity, n))
        pos = torch.zeros((n, capacity, 2), dtype=f64, device=dev)
        vel, goal = torch.zeros_like(pos), torch.zeros((n, capacity), dtype=torch.int64, device=dev)
        arena = torch.zeros((n, 4), dtype=f64, device=dev)
        if hasattr(self, "_floats"):
            keep = self.capacity
            floats[:, :keep], ints[:, :keep], arena[:] = self._floats, self._ints, self._arena
            pos[:, :keep], vel[:, :keep], goal[:, :keep] = self.pos, self.vel, self.goal
        self._floats, self._ints, self._arena = floats, ints, arena
        self.pos, self.vel, self.goal = pos, vel, goal
        self._eye = torch.eye(capacity, dtype=torch.bool, device=dev)
        self.plan = {"arena": arena, "walls": self._walls}
        for layout, packed in ((_FLOAT_LAYOUT, floats), (_INT_LAYOUT, ints)):
            for name, (a, b) in layout.items():
                self.plan[name] = packed[..., a:b].view(n, capacity, *_SHAPES[name])
        fresh = derived(self.plan["model"], self.plan["radius"], self._eye)
        self.plan |= {k: v.clone() for k, v in fresh.items()}

    def _update_derived(self) -> None:
        fresh = derived(self.plan["model"], self.plan["radius"], self._eye)
        for k in DERIVED:
            self.plan[k].copy_(fresh[k])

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
        floats, ints = _pack_host(plans, self.capacity)
        idx = torch.from_numpy(ids).to(self.device)
        self._floats[idx] = torch.from_numpy(floats).to(self.device)
        self._ints[idx] = torch.from_numpy(ints).to(self.device)
        self._arena[idx] = torch.from_numpy(np.stack([p.arena for p in plans])).to(self.device)
        self._update_derived()
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        mask[idx] = True
        self.restart(mask)

    def take_rows(self, mask: torch.Tensor, source: MotionBatch, rows: torch.Tensor) -> None:
        """Env ``i`` gets the plan of row ``rows[i]`` of ``source`` where ``mask[i]``, at time 0.

        On the device, in place (both batches need the same slot count).
        """
        require(source.capacity == self.capacity, "source", source.capacity,
                f"{self.capacity} obstacle slots, as this batch")  # fmt: skip
        m = mask[:, None, None]
        self._floats.copy_(torch.where(m, source._floats[rows], self._floats))
        self._ints.copy_(torch.where(m, source._ints[rows], self._ints))
        self._arena.copy_(torch.where(mask[:, None], source._arena[rows], self._arena))
        self._update_derived()
        self.restart(mask)

    def restart(self, mask: torch.Tensor) -> None:
        """Envs where ``mask`` ((N,) bool) go back to time 0."""
        m = mask[:, None, None]
        self.pos.copy_(torch.where(m, self.plan["pos0"], self.pos))
        self.vel.copy_(torch.where(m, self.plan["vel0"], self.vel))
        self.goal.copy_(torch.where(mask[:, None], 0, self.goal))

    def step(self, stepping: torch.Tensor, t: torch.Tensor, dt: float,
             robot_xy: torch.Tensor) -> None:  # fmt: skip
        """Advance the envs where ``stepping`` to time ``t`` from ``t - dt``, in place.

        Args:
            stepping: ``(N,)`` bool, the envs that step (the others keep their state).
            t: ``(N,)`` float64 time at the end of the step, s.
            dt: The step, s.
            robot_xy: ``(N, 2)`` float64 robot positions (the pedestrians avoid them), m.
        """
        pos, vel, goal = advance(TORCH, self.plan, self.pos, self.vel, self.goal, t, dt,
                                 robot_xy, self.config.social, self.parts)  # fmt: skip
        m = stepping[:, None, None]
        self.pos.copy_(torch.where(m, pos, self.pos))
        self.vel.copy_(torch.where(m, vel, self.vel))
        self.goal.copy_(torch.where(stepping[:, None], goal, self.goal))
