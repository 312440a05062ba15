"""``WorldBatch``: N worlds' obstacles, goals and starts packed into fixed-capacity arrays.

Each env owns ``capacity`` obstacle slots (the layout of
:mod:`pcbf_gym.vector.raycast_kernels`: ``kind`` (N, K) int32, ``geom`` (N, K, 8) float64,
world frame, m); unused slots have kind ``KIND_NONE``, so a world of fewer obstacles is
just a shorter list and swapping worlds rewrites a few rows, never recompiles a kernel.
A world with more obstacles than the capacity grows every env's slot count once (the
arrays are reallocated; the kernels read the slot count from the array shape).

With a :class:`~pcbf_gym.worlds.motion.MotionConfig` the batch also holds the worlds'
motion (:class:`~pcbf_gym.vector.motion.MotionBatch`, same slots): :meth:`load` draws
each world's plan (its pedestrians become slots too), :meth:`advance` moves the
obstacles and writes their centres into ``geom``, which the ray cast and the clearance
kernels read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
import warp as wp

from pcbf_gym.cbf.warp_interop import torch_stream
from pcbf_gym.utils.checks import require
from pcbf_gym.utils.warp_init import forward_only
from pcbf_gym.vector.motion import MotionBatch
from pcbf_gym.vector.raycast_kernels import KIND_BOX, KIND_CYLINDER, KIND_NONE, Obstacles
from pcbf_gym.vector.row_copy import MaskedRowCopy
from pcbf_gym.worlds import Box, Cylinder, World
from pcbf_gym.worlds.motion import MotionConfig, plan_motion

forward_only(__name__)  # no kernel here is differentiated (see MODULE_OPTIONS)

__all__ = ["GEOM_FIELDS", "WorldBatch"]

#: Floats per obstacle slot.
GEOM_FIELDS = 8


@wp.kernel
def obstacle_info_kernel(
    kind: wp.array2d(dtype=wp.int32), geom: wp.array3d(dtype=wp.float64),
    pos: wp.array3d(dtype=wp.float64), vel: wp.array3d(dtype=wp.float64),
    pose_out: wp.array3d(dtype=wp.float64), vel_out: wp.array3d(dtype=wp.float64),
    mask_out: wp.array2d(dtype=wp.bool),
):  # fmt: skip
    """Slot ``(i, k)``'s :meth:`WorldBatch.obstacle_info`.

    The pose is the motion's centre and the yaw of the slot's (cos, sin) columns; the mask
    says whether the slot holds an obstacle.
    """
    i, k = wp.tid()
    pose_out[i, k, 0] = pos[i, k, 0]
    pose_out[i, k, 1] = pos[i, k, 1]
    pose_out[i, k, 2] = wp.atan2(geom[i, k, 6], geom[i, k, 5])
    vel_out[i, k, 0] = vel[i, k, 0]
    vel_out[i, k, 1] = vel[i, k, 1]
    mask_out[i, k] = kind[i, k] != KIND_NONE


def _pack(world: World, capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """``(K,)`` int32 kinds and ``(K, 8)`` float64 slots of one world's obstacles."""
    kind = np.full(capacity, int(KIND_NONE), np.int32)
    geom = np.zeros((capacity, GEOM_FIELDS))
    for k, obs in enumerate(world.obstacles):
        if isinstance(obs, Box):
            kind[k] = int(KIND_BOX)
            yaw = obs.yaw
            bound = math.hypot(*obs.half_size)
            geom[k] = (*obs.center, *obs.half_size, obs.height, math.cos(yaw), math.sin(yaw), bound)
        else:
            kind[k] = int(KIND_CYLINDER)
            geom[k] = (*obs.center, obs.radius, 0.0, obs.height, 1.0, 0.0, obs.radius)
    return kind, geom


def _unpack(kind: np.ndarray, geom: np.ndarray) -> tuple[Box | Cylinder, ...]:
    """The obstacles in one env's slots (``_pack``'s inverse; empty slots skipped)."""
    out: list[Box | Cylinder] = []
    for k, g in zip(kind.tolist(), geom.tolist(), strict=True):
        if k == int(KIND_BOX):
            out.append(Box((g[0], g[1]), (g[2], g[3]), g[4], math.atan2(g[6], g[5])))
        elif k == int(KIND_CYLINDER):
            out.append(Cylinder((g[0], g[1]), g[2], g[4]))
    return tuple(out)


class WorldBatch:
    """The worlds of ``num_envs`` envs on one device.

    Args:
        num_envs: N, >= 1.
        capacity: Obstacle slots per env (grown on demand), >= 1.
        device: Torch device name (``"cpu"``, ``"cuda:0"``).
        motion: How the obstacles move, or None (static worlds).

    Attributes:
        kind, geom: Warp views of the slot arrays.
        obstacles: Both as the kernels read them (an ``Obstacles`` struct).
        goal: ``(N, 2)`` float64 torch tensor, m, world frame.
        start: ``(N, 3)`` float64 torch tensor (x m, y m, yaw rad), world frame.
        names: The N worlds' names (host list).
        motion: The :class:`~pcbf_gym.vector.motion.MotionBatch`, or None.
    """

    def __init__(self, num_envs: int, capacity: int, device: str,
                 motion: MotionConfig | None = None) -> None:  # fmt: skip
        self.num_envs = int(num_envs)
        self.device = torch.device(device)
        self._motion_config = motion
        self.motion = None if motion is None else MotionBatch(num_envs, capacity, device, motion)
        self.goal = torch.zeros((num_envs, 2), dtype=torch.float64, device=self.device)
        self.start = torch.zeros((num_envs, 3), dtype=torch.float64, device=self.device)
        self.names: list[str] = [""] * self.num_envs
        self._allocate(max(1, int(capacity)))
        self._row_copy: MaskedRowCopy | None = None  # take_rows' (new after a reallocation)

    @property
    def capacity(self) -> int:
        """Obstacle slots per env."""
        return int(self._kind.shape[1])

    def _allocate(self, capacity: int, keep: int = 0) -> None:
        """(Re)allocate ``capacity`` slots per env, keeping the first ``keep`` slots."""
        n, dev = self.num_envs, self.device
        kind = torch.zeros((n, capacity), dtype=torch.int32, device=dev)
        geom = torch.zeros((n, capacity, GEOM_FIELDS), dtype=torch.float64, device=dev)
        if keep:
            kind[:, :keep] = self._kind[:, :keep]
            geom[:, :keep] = self._geom[:, :keep]
        self._kind, self._geom = kind, geom
        self.kind = wp.from_torch(kind)
        self.geom = wp.from_torch(geom)
        self.obstacles = Obstacles()
        self.obstacles.kind, self.obstacles.geom = self.kind, self.geom
        self._info: wp.Launch | None = None  # obstacle_info's, recorded on its first call
        if self.motion is not None:
            self.motion.ensure_capacity(capacity)
            self.motion.follow(self.geom)  # the motion's launches move these slots

    def load(self, env_ids: Sequence[int], worlds: Sequence[World]) -> None:
        """Write ``worlds[j]`` into env ``env_ids[j]`` (one host-to-device copy per array).

        Raises:
            ValueError: On mismatched lengths, an env id out of range or a non-World.
        """
        ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        if len(ids) != len(worlds):
            raise ValueError(f"{len(ids)} env ids for {len(worlds)} worlds")
        if ids.size and (ids.min() < 0 or ids.max() >= self.num_envs):
            raise ValueError(f"env ids must lie in [0, {self.num_envs}), got {ids.tolist()}")
        for w in worlds:
            if not isinstance(w, World):
                raise ValueError(f"worlds must be World instances, got {type(w).__name__}")
        if not len(ids):
            return
        plans = None
        if self._motion_config is not None:
            plans = [plan_motion(w, self._motion_config) for w in worlds]
            worlds = [p.world for p in plans]
        need = max(len(w.obstacles) for w in worlds)
        if need > self.capacity:
            self._allocate(need, keep=self.capacity)
        packed = [_pack(w, self.capacity) for w in worlds]
        idx = torch.from_numpy(ids).to(self.device)
        host = {
            "kind": np.stack([p[0] for p in packed]),
            "geom": np.stack([p[1] for p in packed]),
            "goal": np.array([w.goal for w in worlds], dtype=np.float64),
            "start": np.array([w.start for w in worlds], dtype=np.float64),
        }
        for key, dst in (("kind", self._kind), ("geom", self._geom), ("goal", self.goal),
                         ("start", self.start)):  # fmt: skip
            dst[idx] = torch.from_numpy(host[key]).to(self.device)
        for i, w in zip(ids.tolist(), worlds, strict=True):
            self.names[i] = w.name
        if plans is not None:
            self.motion.load(ids, plans)

    def world(self, env: int) -> World:
        """Env ``env``'s world as it is now: its obstacles where they stand, goal, start.

        A host copy of one row (for rendering and analysis, not for a step's hot path),
        named ``env_<env>``: a device-side reset swaps worlds without telling the host,
        so the env's ``info["world"]`` or ``info["world_id"]`` says which world it is.

        Raises:
            ValueError: If ``env`` is not an int in ``[0, num_envs)``.
        """
        ok = isinstance(env, (int, np.integer)) and not isinstance(env, bool)
        require(ok and 0 <= env < self.num_envs, "env", env, f"an int in [0, {self.num_envs})")
        row = (self._kind[env].cpu().numpy(), self._geom[env].cpu().numpy())
        goal, start = self.goal[env].tolist(), self.start[env].tolist()
        return World(obstacles=_unpack(*row), start=tuple(start), goal=tuple(goal),
                     name=f"env_{env}")  # fmt: skip

    def take_rows(self, mask: torch.Tensor, source: WorldBatch, rows: torch.Tensor) -> None:
        """Env ``i`` gets world ``rows[i]`` of ``source`` where ``mask[i]``, in place.

        A device-side reset: no host round trip, no reallocation (both batches must have
        the same slot count; see :meth:`ensure_capacity`). With motion, the world's plan
        comes in the same row copy and its obstacles restart at time 0.

        Args:
            mask: ``(N,)`` bool tensor, the envs to overwrite.
            source: The batch to copy from (e.g. a pool of worlds), on the same device.
            rows: ``(N,)`` int64 tensor, the row of ``source`` for each env.
        """
        k = source.capacity
        require(k == self.capacity, "source", k, f"{self.capacity} obstacle slots, as this batch")
        pairs = [(self._kind, source._kind), (self._geom, source._geom),
                 (self.goal, source.goal), (self.start, source.start)]  # fmt: skip
        if self.motion is not None:  # the plans too, in the same call
            require(source.motion is not None, "source", "static worlds",
                    "moving worlds, as this batch")  # fmt: skip
            pairs += self.motion.row_pairs(source.motion)
        self._row_copy = MaskedRowCopy.reuse(self._row_copy, pairs)
        self._row_copy(mask, rows)
        self.restart(mask)

    def restart(self, mask: torch.Tensor) -> None:
        """The obstacles of envs where ``mask`` ((N,) bool) go back to time 0 (if they move)."""
        if self.motion is not None:
            self.motion.restart(mask)

    def advance(self, stepping: torch.Tensor, elapsed: torch.Tensor, dt: float,
                robot_xy: torch.Tensor) -> None:  # fmt: skip
        """Move the obstacles of the envs where ``stepping`` by ``dt`` (no-op if static).

        See :meth:`~pcbf_gym.vector.motion.MotionBatch.step` (the tensors are read in
        place: pass the same ones every step).

        Args:
            stepping: ``(N,)`` bool.
            elapsed: ``(N,)`` int64 steps taken before this one (the step ends at
                ``(elapsed + 1) dt``).
            dt: The step, s.
            robot_xy: ``(N, 2)`` float64 robot positions, m (the pedestrians avoid them).
        """
        if self.motion is not None:
            self.motion.step(stepping, elapsed, dt, robot_xy)

    def obstacle_info(self) -> dict[str, torch.Tensor]:
        """The obstacles' state for ``info`` (empty without motion).

        One recorded launch writes the three (a captured step's graph gets one node, not
        one per torch op).

        Returns:
            ``obstacle_pose`` ``(N, K, 3)`` (x m, y m, yaw rad), ``obstacle_velocity``
            ``(N, K, 2)`` m/s (world frame) and ``obstacle_mask`` ``(N, K)`` bool (the
            slot holds an obstacle), fresh tensors.
        """
        if self.motion is None:
            return {}
        m, dims = self.motion, (self.num_envs, self.capacity)
        out = {"obstacle_pose": m.pos.new_empty((*dims, 3)),
               "obstacle_velocity": m.vel.new_empty((*dims, 2)),
               "obstacle_mask": torch.empty(dims, dtype=torch.bool, device=self.device)}
        arrays = [wp.from_torch(x) for x in out.values()]
        if self._info is None:  # the motion's arrays are reallocated only with these
            self._info = wp.launch(obstacle_info_kernel, dim=dims,
                                   inputs=[self.kind, self.geom, wp.from_torch(m.pos),
                                           wp.from_torch(m.vel)],
                                   outputs=arrays, device=self.geom.device,
                                   record_cmd=True)  # fmt: skip
        for name, a in zip(("pose_out", "vel_out", "mask_out"), arrays, strict=True):
            self._info.set_param_by_name(name, a)
        self._info.launch(stream=torch_stream(self.device))
        return out

    def ensure_capacity(self, capacity: int) -> None:
        """Grow every env's slot count to at least ``capacity`` (reallocates once)."""
        if capacity > self.capacity:
            self._allocate(capacity, keep=self.capacity)
