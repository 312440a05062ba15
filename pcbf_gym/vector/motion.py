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
from pcbf_gym.worlds.motion import MODELS, MotionConfig, MotionPlan
from pcbf_gym.worlds.motion_math import Ops, advance

__all__ = ["TORCH", "MotionBatch"]


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    axis = idx.ndim
    tail = x.shape[axis + 1 :]
    index = idx.reshape(*idx.shape, 1, *([1] * len(tail))).expand(*idx.shape, 1, *tail)
    return torch.gather(x, axis, index).squeeze(axis)


#: The torch namespace of :func:`~pcbf_gym.worlds.motion_math.advance`.
TORCH = Ops(
    where=torch.where, sqrt=torch.sqrt, exp=torch.exp, sin=torch.sin, cos=torch.cos,
    fmod=torch.fmod, stack=lambda xs, axis: torch.stack(xs, dim=axis),
    cat=lambda xs, axis: torch.cat(xs, dim=axis), sum=lambda x, axis: x.sum(dim=axis),
    any=lambda x, axis: x.any(dim=axis), argmin=lambda x, axis: x.argmin(dim=axis),
    gather=_gather, clamp_max=lambda x, c: torch.clamp(x, max=c),
    clamp_min=lambda x, c: torch.clamp(x, min=c), minimum=torch.minimum,
)  # fmt: skip

#: Shapes after ``(N, K)`` and dtypes of the plan arrays.
_W = 8
_FIELDS: dict[str, tuple[tuple[int, ...], torch.dtype]] = {
    "model": ((), torch.int64), "radius": ((), torch.float64), "pos0": ((2,), torch.float64),
    "vel0": ((2,), torch.float64), "speed": ((), torch.float64),
    "way_a": ((_W, 2), torch.float64), "way_b": ((_W, 2), torch.float64),
    "seg_len": ((_W,), torch.float64), "seg_end": ((_W,), torch.float64),
    "loop": ((), torch.float64), "n_goals": ((), torch.int64), "center": ((2,), torch.float64),
    "rho": ((), torch.float64), "omega": ((), torch.float64), "phase": ((), torch.float64),
}  # fmt: skip
#: What an empty slot holds (the rest 0): a loop and a cycle that never divide by 0.
_EMPTY = {"seg_len": 1.0, "seg_end": 2.0, "loop": 1.0, "n_goals": 1}


def _empty_host(rows: int, capacity: int) -> dict[str, np.ndarray]:
    out = {}
    for name, (shape, dtype) in _FIELDS.items():
        np_dtype = np.int64 if dtype == torch.int64 else np.float64
        out[name] = np.full((rows, capacity, *shape), _EMPTY.get(name, 0), dtype=np_dtype)
    return out


class MotionBatch:
    """The motion of ``num_envs`` worlds (see the module docstring).

    Args:
        num_envs: N, >= 1.
        capacity: Obstacle slots per env (the world batch's), >= 1.
        device: Torch device.
        config: The motion (its model list decides which parts a step computes).

    Attributes:
        plan: The plan arrays, ``(N, K, ...)`` tensors by field name, plus ``arena``.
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
        self._allocate(max(1, int(capacity)))

    @property
    def capacity(self) -> int:
        """Obstacle slots per env."""
        return int(self.pos.shape[1])

    def _allocate(self, capacity: int) -> None:
        """Fresh empty arrays of ``capacity`` slots (a reallocation keeps old rows' slots)."""
        old = getattr(self, "plan", None)
        host = _empty_host(self.num_envs, capacity)
        self.plan = {k: torch.from_numpy(v).to(self.device) for k, v in host.items()}
        self.plan["arena"] = torch.zeros((self.num_envs, 4), dtype=torch.float64,
                                         device=self.device)  # fmt: skip
        n, dev, f64 = self.num_envs, self.device, torch.float64
        pos = torch.zeros((n, capacity, 2), dtype=f64, device=dev)
        vel = torch.zeros_like(pos)
        goal = torch.zeros((n, capacity), dtype=torch.int64, device=dev)
        if old is not None:
            keep = old["model"].shape[1]
            for k, v in old.items():
                if k == "arena":
                    self.plan[k].copy_(v)
                else:
                    self.plan[k][:, :keep] = v
            pos[:, :keep], vel[:, :keep], goal[:, :keep] = self.pos, self.vel, self.goal
        self.pos, self.vel, self.goal = pos, vel, goal
        self._eye = torch.eye(capacity, dtype=torch.bool, device=dev)
        self.pairs = torch.zeros((n, capacity, capacity), dtype=torch.bool, device=dev)
        self._update_pairs()

    def _update_pairs(self) -> None:
        used = self.plan["model"] != MODELS["none"]
        self.pairs.copy_(used[:, :, None] & used[:, None, :] & ~self._eye)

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
        host = _empty_host(len(ids), self.capacity)
        arena = np.zeros((len(ids), 4))
        for j, p in enumerate(plans):
            k = len(p.model)
            require(k <= self.capacity, "plans", k, f"at most {self.capacity} obstacles")
            for name, value in p.arrays().items():
                host[name][j, :k] = value
            arena[j] = p.arena
        idx = torch.from_numpy(ids).to(self.device)
        for name, value in host.items():
            self.plan[name][idx] = torch.from_numpy(value).to(self.device)
        self.plan["arena"][idx] = torch.from_numpy(arena).to(self.device)
        self._update_pairs()
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        mask[idx] = True
        self.restart(mask)

    def take_rows(self, mask: torch.Tensor, source: MotionBatch, rows: torch.Tensor) -> None:
        """Env ``i`` gets the plan of row ``rows[i]`` of ``source`` where ``mask[i]``, at time 0.

        On the device, in place (both batches need the same slot count).
        """
        require(source.capacity == self.capacity, "source", source.capacity,
                f"{self.capacity} obstacle slots, as this batch")  # fmt: skip
        for name, dst in self.plan.items():
            src = source.plan[name][rows]
            dst.copy_(torch.where(mask.view(-1, *([1] * (dst.dim() - 1))), src, dst))
        self._update_pairs()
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
        pos, vel, goal = advance(TORCH, self.plan, self.pos, self.vel, self.goal, self.pairs,
                                 t, dt, robot_xy, self.config.social, self.parts)  # fmt: skip
        m = stepping[:, None, None]
        self.pos.copy_(torch.where(m, pos, self.pos))
        self.vel.copy_(torch.where(m, vel, self.vel))
        self.goal.copy_(torch.where(stepping[:, None], goal, self.goal))
