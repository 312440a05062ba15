"""Where a batched env's random draws and autoreset worlds come from: host or device.

:class:`Go2NavVecEnv` draws at three places: the world of each new episode, the command
noise of each substep and the LiDAR's range noise and dropout of each scan. Two
sources, chosen by ``Go2NavVecEnv(rng=...)``:

- :class:`HostDraws` (``rng="host"``, the default): one ``numpy.random.Generator`` per
  env, seeded and advanced exactly as the single env's ``np_random``, and worlds built
  on the host by :func:`~pcbf_gym.envs.go2_nav.choose_world`. Env ``i`` after
  ``reset(seed=s)`` is then the single env after ``reset(seed=s + i)``, draw for draw,
  across autoresets. The price: every step that autoresets an env, or that draws noise,
  goes through the host (the env reads which envs reset).
- :class:`DeviceDraws` (``rng="device"``): no step touches the host. Every world an env
  may reset to is packed once into a pool on the device (:class:`WorldPool`: the paper
  worlds of ``world.id_range``, the YAML file's worlds, or the wall / empty world), and
  episode ``e`` of an env seeded ``s`` plays pool world
  :func:`~pcbf_gym.utils.counter_rng.counter_index` ``(seed32(s), e)``: a counter-based
  draw, the same on the CPU and on a GPU, recomputable by :func:`device_world_ids`; the
  world's content, start and goal are those of the single env given that world id.
  Noise comes from one ``torch.Generator`` on the device (statistically the single
  env's noise, not its numbers).

Reset options (``world``, ``world_id``) are applied at :meth:`Go2NavVecEnv.reset` by the
host in both modes (a ``world_id`` outside the pool included); autoresets use the
source's own choice. ``highlight`` (obstacles drawn as "new") lasts the episode that
reset starts, as in the single env.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from gymnasium.utils import seeding

from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.envs.go2_nav import choose_world
from pcbf_gym.utils.checks import require
from pcbf_gym.utils.counter_rng import counter_index, index_from_key, seed32, stream_key
from pcbf_gym.vector.worlds import WorldBatch
from pcbf_gym.worlds import World, empty_world, paper_world, prefetch_paper_worlds, wall_world
from pcbf_gym.worlds.motion import MotionConfig

__all__ = [
    "DRAWS",
    "MAX_POOL_WORLDS",
    "RESET_OPTIONS",
    "DeviceDraws",
    "HostDraws",
    "WorldPool",
    "device_world_ids",
    "split_highlight",
    "split_options",
]

#: ``Go2NavVecEnv(rng=...)`` values.
DRAWS = ("host", "device")
#: The batched env's reset options.
RESET_OPTIONS = ("world", "world_id", "highlight")
#: Most worlds a device pool holds (a paper ``id_range`` wider than this is refused).
MAX_POOL_WORLDS = 1 << 16


class WorldPool:
    """Every world that autoresets may pick, packed on the device.

    Args:
        worlds: The worlds, in pool order.
        ids: ``len(worlds)`` world ids (paper world ids, YAML indices): what a
            ``world_id`` reset option names; ``info["world_id"]`` reports them.
        device: Torch device name.
        motion: How the obstacles move (each world's plan is packed too), or None.

    Attributes:
        batch: A :class:`~pcbf_gym.vector.worlds.WorldBatch` with one row per world.
        ids: ``(W,)`` int64 tensor of the world ids.
        names: The worlds' names (host list).
    """

    def __init__(self, worlds: Sequence[World], ids: Sequence[int], device: str,
                 motion: MotionConfig | None = None) -> None:  # fmt: skip
        require(len(worlds) == len(ids) and len(worlds) >= 1, "worlds/ids",
                (len(worlds), len(ids)), "as many ids as worlds, at least one")  # fmt: skip
        capacity = max(1, max(len(w.obstacles) for w in worlds))
        self.batch = WorldBatch(len(worlds), capacity, device, motion)
        self.batch.load(np.arange(len(worlds)), list(worlds))
        self.ids = torch.as_tensor(np.asarray(ids, np.int64), device=self.batch.device)
        self.names = [w.name for w in worlds]

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def from_config(cls, config: Go2NavConfig, yaml_worlds: list[World] | None,
                    device: str) -> WorldPool:  # fmt: skip
        """The pool of ``config.world``'s source (paper worlds need a finite ``id_range``).

        Raises:
            ValueError: For paper worlds without an ``id_range`` or with one wider than
                :data:`MAX_POOL_WORLDS`.
        """
        src = config.world
        if src.source == "paper":
            lo, hi = src.id_range or (0, 2**31 - 1)
            require(hi - lo <= MAX_POOL_WORLDS, "world.id_range", src.id_range,
                    f"a finite range of at most {MAX_POOL_WORLDS} paper worlds for rng='device' "
                    "(its autoresets draw from a pool of worlds on the device), e.g. "
                    "world={'id_range': [0, 4096]}")  # fmt: skip
            ids = list(range(lo, hi))
            # worker processes pay off for large pools only (and need a __main__ guard)
            prefetch_paper_worlds(ids, src.paper, workers=None if len(ids) > 512 else 1)
            return cls([paper_world(k, src.paper) for k in ids], ids, device, config.motion)
        if src.source == "yaml":
            return cls(yaml_worlds, list(range(len(yaml_worlds))), device, config.motion)
        world = wall_world(src.wall) if src.source == "wall" else empty_world()
        return cls([world], [0], device, config.motion)


def device_world_ids(config: Go2NavConfig, seed: int, episodes: Sequence[int]) -> list[int]:
    """The world ids that episodes ``episodes`` of an env seeded ``seed`` play (``rng="device"``).

    Episode 0 is the one that ``reset(seed=...)`` starts; each autoreset or unseeded
    reset starts the next. Env ``i`` of ``reset(seed=s)`` is seeded ``s + i``.
    """
    src = config.world
    lo, hi = (src.id_range or (0, 2**31 - 1)) if src.source == "paper" else (0, None)
    n = hi - lo if hi is not None else (1 if src.source in ("wall", "empty") else None)
    if n is None:
        raise ValueError("device_world_ids of a yaml source needs its pool size: use the env")
    e = np.asarray(episodes, np.int64)
    k = counter_index(np.full_like(e, seed32(seed)), e, n, "world")
    return [int(lo + v) if src.source == "paper" else int(v) for v in k]


def split_options(options: dict[str, Any] | None, n: int) -> list[dict[str, Any]]:
    """Per-env reset options of ``n`` envs: one value for all, or a list of ``n`` (None: draw).

    Raises:
        ValueError: On an unknown option or a list of the wrong length.
    """
    options = dict(options or {})
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: {RESET_OPTIONS}")
    per_env: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in options.items():
        if key == "highlight":
            values = split_highlight(value, n)
        else:
            values = list(value) if isinstance(value, (list, tuple)) else [value] * n
        require(len(values) == n, f"options[{key!r}]", value, f"one value or a list of {n}")
        for opts, v in zip(per_env, values, strict=True):
            if v is not None:
                opts[key] = v
    return per_env


def _indices(value: Any) -> tuple[int, ...] | None:
    """``value`` as obstacle indices (ints >= 0), or None if it is not a sequence of them."""
    if not isinstance(value, (list, tuple, np.ndarray)):
        return None
    ok = all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) and k >= 0
             for k in value)  # fmt: skip
    return tuple(int(k) for k in value) if ok else None


def split_highlight(value: Any, n: int) -> list[tuple[int, ...]]:
    """The ``highlight`` reset option of ``n`` envs, one tuple of obstacle indices each.

    ``value`` is one list of indices for every env, or a list of ``n`` such lists (None:
    none).

    Raises:
        ValueError: On anything else (a negative index included).
    """
    same = _indices(value)
    if same is not None and all(not isinstance(v, (list, tuple, np.ndarray)) for v in value):
        return [same] * n
    rule = f"obstacle indices (ints >= 0), or a list of {n} such lists"
    per_env = list(value) if isinstance(value, (list, tuple)) else []
    require(len(per_env) == n, "options['highlight']", value, rule)
    out = [() if v is None else _indices(v) for v in per_env]
    require(all(v is not None for v in out), "options['highlight']", value, rule)
    return out


def _seed_list(seed: int | Sequence[int | None] | None, n: int) -> list[int | None] | None:
    """Per-env seeds of a ``reset(seed=...)`` argument (None: no seed given)."""
    if seed is None:
        return None
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(n)]
    ok = isinstance(seed, (list, tuple)) and len(seed) == n
    require(ok, "seed", seed, f"an int, None or a list of {n} ints/None")
    return list(seed)


class HostDraws:
    """Per-env numpy generators: the single env's draws, exactly (module docstring)."""

    name = "host"

    def __init__(self, config: Go2NavConfig, yaml_worlds: list[World] | None, n: int,
                 device: torch.device) -> None:  # fmt: skip
        self.config, self._yaml, self.num_envs, self.device = config, yaml_worlds, n, device
        self.rngs: list[np.random.Generator] | None = None
        self._noise_std = np.asarray(config.robot.noise_std, dtype=np.float64)

    def seed(self, seed: int | Sequence[int | None] | None) -> None:
        """Seed the generators as ``reset(seed=...)`` does (None: continue each stream)."""
        seeds = _seed_list(seed, self.num_envs)
        if seeds is None:
            if self.rngs is None:
                self.rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
            return
        rngs = self.rngs or [None] * self.num_envs
        self.rngs = [
            seeding.np_random(s)[0] if s is not None or rngs[i] is None else rngs[i]
            for i, s in enumerate(seeds)
        ]

    def worlds(self, ids: np.ndarray, options: list[dict[str, Any]]) -> list[World]:
        """The worlds of envs ``ids`` for a reset with per-env ``options``."""
        return [choose_world(self.config.world, self._yaml, self.rngs[i], options[j])
                for j, i in enumerate(ids.tolist())]  # fmt: skip

    def command_noise(self, u: torch.Tensor, stepping: torch.Tensor) -> torch.Tensor:
        """``u`` plus each stepping env's command noise (one draw per env, as the body)."""
        if not np.any(self._noise_std > 0.0):
            return u
        noise = np.zeros((self.num_envs, 3))
        for i in np.flatnonzero(stepping.cpu().numpy()):
            noise[i] = self.rngs[i].normal(0.0, 1.0, 3) * self._noise_std
        return u + torch.from_numpy(noise).to(self.device)

    def lidar(self, lidar: Any, ids: np.ndarray | None) -> None:
        """Draw the LiDAR perturbations of envs ``ids`` (None: all)."""
        lidar.draw(self.rngs, ids)


class DeviceDraws:
    """Counter-based worlds from a device pool and device noise (module docstring).

    Raises:
        ValueError: For a paper source without a finite ``id_range`` (see
            :meth:`WorldPool.from_config`).
    """

    name = "device"

    def __init__(self, config: Go2NavConfig, yaml_worlds: list[World] | None, n: int,
                 device: torch.device) -> None:  # fmt: skip
        self.config, self._yaml, self.num_envs, self.device = config, yaml_worlds, n, device
        self.pool = WorldPool.from_config(config, yaml_worlds, str(device))
        self._seed = torch.zeros(n, dtype=torch.int64, device=device)
        self._world_key = stream_key(self._seed, "world")  # hashed once per seed
        self.episode = torch.zeros(n, dtype=torch.int64, device=device)
        self._seeded = False
        self.generator = torch.Generator(device=device)
        std = torch.as_tensor(config.robot.noise_std, dtype=torch.float64, device=device)
        self._noise_std = std if bool((std > 0).any()) else None
        self._noise = torch.zeros((n, 3), dtype=torch.float64, device=device)

    def seed(self, seed: int | Sequence[int | None] | None) -> None:
        """Seed the envs as ``reset(seed=...)`` does; an unseeded reset starts the next episode."""
        seeds = _seed_list(seed, self.num_envs)
        if seeds is None and self._seeded:
            self.episode += 1
            return
        if seeds is None:
            seeds = [None] * self.num_envs
        old = self._seed.cpu().tolist()
        new = [
            seed32(s)
            if s is not None
            else (old[i] if self._seeded else int(np.random.SeedSequence().entropy) & 0xFFFFFFFF)
            for i, s in enumerate(seeds)
        ]
        fresh = torch.tensor([s is not None or not self._seeded for s in seeds], device=self.device)
        self._seed.copy_(torch.tensor(new, dtype=torch.int64))
        self._world_key.copy_(stream_key(self._seed, "world"))
        self.episode.copy_(torch.where(fresh, 0, self.episode + 1))
        self.generator.manual_seed(int(np.random.SeedSequence(new).generate_state(1)[0]))
        self._seeded = True

    def pool_index(self) -> torch.Tensor:
        """``(N,)`` int64 pool row of every env's current episode."""
        return index_from_key(self._world_key, self.episode, len(self.pool))

    def worlds(self, ids: np.ndarray, options: list[dict[str, Any]]) -> list[World | None]:
        """Worlds the reset options name for envs ``ids`` (None: the env's pool draw)."""
        # no generator: choose_world draws only when no option names the world
        return [choose_world(self.config.world, self._yaml, None, opts) if opts else None
                for opts in options]  # fmt: skip

    def command_noise(self, u: torch.Tensor, stepping: torch.Tensor) -> torch.Tensor:
        """``u`` plus Gaussian command noise for the stepping envs (device draws)."""
        if self._noise_std is None:
            return u
        self._noise.normal_(generator=self.generator)  # drawn in place: no allocation
        return u + torch.where(stepping[:, None], self._noise * self._noise_std, 0.0)

    def lidar(self, lidar: Any, ids: np.ndarray | None) -> None:
        """Fresh LiDAR perturbations for every env (device draws)."""
        lidar.draw_device(self.generator)
