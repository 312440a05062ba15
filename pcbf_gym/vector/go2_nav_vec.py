"""``Go2NavVecEnv``: N Go2 navigation worlds stepped in one call, on a CPU or CUDA device.

``gym.make_vec("pcbf_gym/Go2Nav-v0", num_envs=N, vectorization_mode="vector_entry_point",
device="cpu", **config)`` builds it (any ``Go2NavConfig`` override of the single env;
Gymnasium also picks it when no mode is given, ``vectorization_mode="sync"`` gives N
single envs instead).
Every env has its own world (its obstacles packed into fixed-capacity device arrays,
:class:`~pcbf_gym.vector.worlds.WorldBatch`), its Go2 (kinematic: the single env's exact
arc integration, batched in torch float64, :mod:`pcbf_gym.vector.kinematics`; or legged,
``body="legged"``, see below), its LiDAR (one Warp launch casts all N x R rays against
the floor, rotated boxes and cylinders, :class:`~pcbf_gym.vector.raycast.BatchLidar`)
and its collision test (the exact distance of the robot's collision box to the
obstacles, one Warp launch).

## The contract (``rng="host"``, the default)
Env ``i`` after ``reset(seed=s)`` is ``gym.make(id)`` after ``reset(seed=s + i)``: the
same world, start, scans (float32; 1e-4 m), collisions, successes, rewards and info,
under the same actions (``min_obstacle_distance`` is exact here; the single env's
MuJoCo distance agrees within 1e-3 m). Each env keeps a ``numpy.random.Generator``
seeded like the single env's ``np_random`` and draws from it exactly as the single env
does (world choice, command noise, range noise, dropout), so after an autoreset env
``i`` continues as the single env does after a ``reset()`` without a seed. A later
``reset(seed=None)`` also continues every stream. Options: ``{"world_id": k}`` or
``{"world": w}`` applies to every env, a length-N list gives one per env (``None``
entries draw as usual); autoresets use the world source's default choice, like
``reset()`` of the single env. Steps that autoreset or draw noise read back to the host.

## No host round trip (``rng="device"``)
Worlds come from a pool on the device and every draw is made there
(:mod:`pcbf_gym.vector.draws`): env ``i``'s episode ``e`` plays world ``info["world_id"]``,
a counter-based draw from its seed, and equals the single env reset with that
``world_id`` (noise aside: the defaults have none). Autoresets are masked gathers, and
no step makes a host round trip: actions, observations and every info entry stay on
``device`` (``_key`` masks included); a non-finite action row stops its env (zero
command) and is flagged in ``info["action_nonfinite"]``.

## The legged body (``body="legged"``, ``pcbf_gym/Go2NavLegged-v0``)
:class:`~pcbf_gym.vector.legged.BatchLegged` (its docstring has the details and the
measured agreement with the single env) runs the single legged body's policy loop for
all N robots at once, on MuJoCo's C rollout (CPU) or MuJoCo Warp (CUDA); only the
trunk-fixed collision box can touch an obstacle, and the clearance kernel's first
contact ends the episode (keep ``terminate_on_collision`` on). The LiDAR starts at the
trunk's site with its full orientation; a fall terminates, as in the single env.

## Autoreset: ``NEXT_STEP`` (default) or ``SAME_STEP``
``autoreset_mode=AutoresetMode.NEXT_STEP`` (or ``"NextStep"``): the step after an env's
episode ends (terminated or truncated) resets that env instead of stepping it: its
action is ignored, its reward is 0, terminated and truncated are False, and its
observation and info are the new episode's first. ``AutoresetMode.SAME_STEP`` (or
``"SameStep"``, what Stable-Baselines3's ``VecEnv`` semantics need): an env whose episode
ends is reset within that step; the returned observation and info are the new
episode's first (no ``reward_*`` terms), while ``info["final_obs"]`` and
``info["final_info"]`` hold the whole batch's pre-reset observation and info, with the
masks ``info["_final_obs"]`` / ``info["_final_info"]`` ((N,) numpy bool; device
tensors with ``rng="device"``) marking the envs that ended. Truncation happens at
``max_episode_steps`` (the config field; ``make_vec`` passes the id's 600).

## Returned types
Observations, rewards (float32), terminated, truncated and numeric info entries are
torch tensors on ``device``, the single env's keys with a leading batch axis (spaces:
``single_observation_space``/``single_action_space`` equal the single env's). Info also
holds Gymnasium's ``_key`` masks ((N,) numpy bool, tensors with ``rng="device"``: which
envs have the key; the ``reward_*`` terms are absent for envs that just reset),
``world`` ((N,) numpy object: names; ``rng="device"``: ``world_id`` instead), and
``points_b`` as the padded ``(N, R, 3)`` float32 cloud with ``points_b_mask`` ``(N, R)``
bool. Observation tensors are fresh every step.

## Moving obstacles (``motion``, e.g. ``pcbf_gym/Go2NavDynamic-v0``)
Each step first moves the obstacles on the device, with the single env's formulas
(:class:`~pcbf_gym.vector.motion.MotionBatch`), then the robots, contacts and scans
see them moved; info adds ``obstacle_pose``/``obstacle_velocity`` ``(N, K, ...)`` and
``obstacle_mask`` ``(N, K)`` (used slots), the single env's rows first.

## Rendering and what is not batched yet
``render_mode="rgb_array"``: :meth:`~Go2NavVecEnv.render` gives one frame per env (as
Gymnasium's vector ``RecordVideo`` expects), :meth:`~Go2NavVecEnv.render_env` one env's,
the single env's frame of that state (:mod:`pcbf_gym.vector.rendering`), ``highlight``
included. Not batched: global planning (RRT* waypoints).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
import warp as wp
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from pcbf_gym.cbf.warp_interop import check_device, torch_stream
from pcbf_gym.config import coerce
from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.envs.go2_nav import DISTANCE_CAP
from pcbf_gym.envs.observations import ObservationBuilder
from pcbf_gym.envs.scene import check_highlight
from pcbf_gym.robots.kinematic import KinematicBody
from pcbf_gym.robots.legged import LeggedBody
from pcbf_gym.utils.checks import one_of, require
from pcbf_gym.utils.frames import wrap_angle
from pcbf_gym.vector.actions import ActionCheck
from pcbf_gym.vector.draws import DRAWS, DeviceDraws, HostDraws, WorldPool, split_options
from pcbf_gym.vector.kinematics import apply_batch
from pcbf_gym.vector.legged import BatchLegged, default_physics
from pcbf_gym.vector.raycast import BatchLidar, BatchScan, kinematic_footprint
from pcbf_gym.vector.raycast_kernels import clearance_boxes_kernel, clearance_kernel
from pcbf_gym.vector.rendering import BatchFrames
from pcbf_gym.vector.rewards import reward_terms_batch
from pcbf_gym.vector.worlds import WorldBatch
from pcbf_gym.worlds import load_worlds_yaml

__all__ = ["Go2NavVecEnv"]

StepResult = tuple[
    dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]
]
"""``(observations, rewards, terminated, truncated, info)`` of one batched step."""


def _autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
    try:
        parsed = AutoresetMode(mode)
    except ValueError:
        parsed = None
    require(parsed in modes, "autoreset_mode", mode, "AutoresetMode.NEXT_STEP or SAME_STEP")
    return parsed


class Go2NavVecEnv(gym.vector.VectorEnv):
    """N Go2 navigation envs stepped together (see the module docstring).

    Args:
        num_envs: N, >= 1.
        config: A :class:`Go2NavConfig`, a mapping, or None for the defaults.
        device: ``"cpu"``, ``"cuda"`` or ``"cuda:K"``: where state, kernels and the
            returned tensors live.
        autoreset_mode: ``NEXT_STEP`` or ``SAME_STEP`` (an ``AutoresetMode`` or its
            value), see the module docstring.
        render_mode: None or ``"rgb_array"`` (see the module docstring).
        physics: The legged body's simulator: ``"rollout"`` (MuJoCo's threaded C
            ``rollout``, CPU device only, float64) or ``"warp"`` (MuJoCo Warp on
            ``device``, float32); None picks ``"warp"`` on CUDA, ``"rollout"`` on the
            CPU. Not read for the kinematic body.
        threads: CPU threads of ``physics="rollout"`` (>= 1).
        rng: ``"host"`` (per-env numpy generators: the single env's draws exactly, at the
            cost of host work on steps that autoreset or draw noise) or ``"device"``
            (worlds from a pool on the device, counter-based world draws, device noise:
            no step touches the host). See :mod:`pcbf_gym.vector.draws`.
        **overrides: :class:`Go2NavConfig` fields, as for the single env.

    Raises:
        ValueError: On a bad ``num_envs``, device, render mode, physics, ``rng`` (e.g.
            ``"device"`` over paper worlds without a finite ``world.id_range``) or an
            unbatched option.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": ["rgb_array"],
    }

    def __init__(
        self,
        num_envs: int = 1,
        config: Go2NavConfig | dict | None = None,
        device: str = "cpu",
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        physics: str | None = None,
        threads: int = 1,
        rng: str = "host",
        **overrides: Any,
    ) -> None:
        one_of("rng", rng, DRAWS)
        ok = isinstance(num_envs, (int, np.integer)) and not isinstance(num_envs, bool)
        require(ok and num_envs >= 1, "num_envs", num_envs, "an integer >= 1")
        require(render_mode in (None, "rgb_array"), "render_mode", render_mode, "None, rgb_array")
        self.config = cfg = coerce(Go2NavConfig, config, overrides)
        self.num_envs = n = int(num_envs)
        self.device = torch.device(check_device(device))
        self.render_mode = render_mode
        self._frames: BatchFrames | None = None
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        fps = round(1.0 / cfg.control_dt)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode, "render_fps": fps}
        legged = cfg.body == "legged"
        body = LeggedBody(cfg.legged) if legged else KinematicBody(cfg.robot)
        self._legged = (
            BatchLegged(body, n, self.device, physics or default_physics(self.device), threads)
            if legged
            else None
        )
        self.lidar = BatchLidar(cfg.lidar, body, n, str(self.device))
        azimuths = np.arctan2(self.lidar.dirs_s[:, 1], self.lidar.dirs_s[:, 0])
        self._obs = ObservationBuilder(cfg, self.lidar.num_rays, azimuths)
        self._sector = torch.as_tensor(self._obs.sector, device=self.device)
        self.single_observation_space = self._obs.space
        self.single_action_space = gym.spaces.Box(
            np.array(cfg.action_low, np.float32), np.array(cfg.action_high, np.float32)
        )
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._yaml_worlds = load_worlds_yaml(cfg.world.path) if cfg.world.source == "yaml" else None
        paper = cfg.world.paper
        crowd = cfg.motion.crowd[1] if cfg.motion else 0
        self.worlds = WorldBatch(n, paper.n_vertical + paper.n_horizontal + crowd,
                                 str(self.device), cfg.motion)  # fmt: skip
        self._foot = None if legged else kinematic_footprint(
            cfg.robot, self.lidar.base_z, DISTANCE_CAP)
        draws = DeviceDraws if rng == "device" else HostDraws
        self._draws = draws(cfg, self._yaml_worlds, n, self.device)
        strict = cfg.action_mode == "raise"
        self._actions = ActionCheck(n, cfg.action_low, cfg.action_high, self.device, strict,
                                    raise_nonfinite=strict or rng == "host")  # fmt: skip
        if rng == "device":  # one slot count for the pool and the envs: resets are gathers
            cap = max(self.worlds.capacity, self._draws.pool.batch.capacity)
            self.worlds.ensure_capacity(cap)
            self._draws.pool.batch.ensure_capacity(cap)
        self._init_state()

    def _init_state(self) -> None:
        n, dev, f64 = self.num_envs, self.device, torch.float64
        self._pose = torch.zeros((n, 3), dtype=f64, device=dev)
        self._pose_wp = wp.from_torch(self._pose)
        self._vel = torch.zeros((n, 3), dtype=f64, device=dev)
        self._last_action = torch.zeros((n, 3), dtype=f64, device=dev)
        self._distance = torch.zeros(n, dtype=f64, device=dev)
        self._clearance = torch.zeros(n, dtype=f64, device=dev)
        self._clearance_wp = wp.from_torch(self._clearance)
        self._elapsed = torch.zeros(n, dtype=torch.int64, device=dev)
        self._autoreset = torch.zeros(n, dtype=torch.bool, device=dev)
        self._stepping = torch.zeros_like(self._autoreset)  # the obstacles' launches read it
        self._world_id = torch.full((n,), -1, dtype=torch.int64, device=dev)
        self._everyone = torch.ones(n, dtype=torch.bool, device=dev)
        self._scan: BatchScan | None = None
        self._highlight: list[tuple[int, ...]] = [()] * n
        self._highlight_episode: torch.Tensor | None = None  # rng="device": reset's episodes

    @property
    def dt(self) -> float:
        """The control period, s (``config.control_dt``): one step's simulated time."""
        return self.config.control_dt

    @property
    def sim_time(self) -> torch.Tensor:
        """``(N,)`` float64 simulated time of each env's episode, s (0 at its reset)."""
        return self._elapsed * self.config.control_dt

    @property
    def rng(self) -> str:
        """Where the random draws and autoreset worlds come from: ``"host"`` or ``"device"``."""
        return self._draws.name

    @property
    def world_pool(self) -> WorldPool | None:
        """The worlds that autoresets pick from (``rng="device"``), else None."""
        return getattr(self._draws, "pool", None)

    @property
    def command_lag_tau(self) -> float | None:
        """First-order lag from command to velocity, s (``robot.tau``; 0 = none).

        None for the legged body, whose response is no first-order lag.
        """
        return None if self._legged else self.config.robot.tau

    @property
    def range_noise_std(self) -> float:
        """Std of the LiDAR's range noise, m (``lidar.range_noise_std``; 0 = exact ranges)."""
        return self.config.lidar.range_noise_std

    @property
    def max_cloud_points(self) -> int:
        """Most points one env's cloud can hold: the LiDAR's ray count."""
        return int(self.lidar.num_rays)

    @property
    def cloud_origin_b(self) -> np.ndarray:
        """``(3,)`` float64, m: where the LiDAR's rays start, body frame (the clouds' frame)."""
        return self.lidar.pos_bs.copy()

    # ------------------------------------------------------------------ episodes
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """Reset every env.

        Args:
            seed: None (continue each env's stream; fresh entropy on the first reset),
                an int ``s`` (env ``i`` gets ``s + i``) or N ints/None.
            options: ``world_id`` / ``world``: one value for every env or a list of N;
                ``highlight``: obstacle indices drawn as "new" (rendering), one list for
                every env or a list of N lists, for the episodes this reset starts.

        Returns:
            ``(observations, info)``, batched.
        """
        self._draws.seed(seed)
        per_env = split_options(options, self.num_envs)
        self._reset_envs(np.arange(self.num_envs), per_env)
        for i in np.flatnonzero([bool(h) for h in self._highlight]).tolist():
            check_highlight(self._highlight[i], self.worlds.world(i))
        if self._draws.name == "device":  # a device autoreset ends the highlight's episode
            self._highlight_episode = self._draws.episode.clone()
        self._autoreset.zero_()
        self._update_clearance()
        collision = self._clearance <= 0.0
        self._scan = self._cast()
        self._distance.copy_(self._goal_distance())
        no = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        info = self._info(collision, no, no, None, ~no)
        return self._observe(), info

    def _reset_envs(self, ids: np.ndarray, options: list[dict[str, Any]]) -> None:
        """Choose and load the worlds of envs ``ids`` (host) and place their robots."""
        for i, opts in zip(ids.tolist(), options, strict=True):  # lasts this episode
            self._highlight[i] = opts.pop("highlight", ())
        worlds = self._draws.worlds(ids, options)
        named = [(i, w) for i, w in zip(ids.tolist(), worlds, strict=True) if w is not None]
        mask = torch.zeros(self.num_envs, dtype=torch.bool)
        mask[ids] = True
        mask = mask.to(self.device)
        if len(named) < len(ids):  # rng="device": the others play their pool draw
            pooled = mask.clone()
            pooled[[i for i, _ in named]] = False
            self._take_pool(pooled)
        if named:
            self.worlds.load([i for i, _ in named], [w for _, w in named])
            wid = [int(o.get("world_id", -1)) if "world" not in o else -1
                   for o, w in zip(options, worlds, strict=True) if w is not None]  # fmt: skip
            self._world_id[[i for i, _ in named]] = torch.tensor(wid, device=self.device)
        self._place(mask)

    def _take_pool(self, mask: torch.Tensor) -> None:
        """Envs where ``mask`` load their current episode's pool world (on the device)."""
        pool = self._draws.pool
        rows = self._draws.pool_index()
        self.worlds.take_rows(mask, pool.batch, rows)
        self._world_id.copy_(torch.where(mask, pool.ids[rows], self._world_id))

    def _place(self, mask: torch.Tensor) -> None:
        """Robots where ``mask`` ((N,) bool) stand at their just loaded world's start, at rest."""
        start = self.worlds.start
        if self._legged:
            self._legged.reset_where(mask, start)
            start = self._legged.pose
        else:
            start = torch.stack((start[:, 0], start[:, 1], wrap_angle(start[:, 2])), 1)
        m = mask[:, None]
        self._pose.copy_(torch.where(m, start, self._pose))
        self._vel.copy_(torch.where(m, 0.0, self._vel))
        self._last_action.copy_(torch.where(m, 0.0, self._last_action))
        self._elapsed.copy_(torch.where(mask, 0, self._elapsed))  # (their worlds restarted)

    def step(self, actions: Any) -> StepResult:
        """Step every env by one control period (autoresetting those that ended last step).

        Args:
            actions: ``(N, 3)`` body-frame commands (vx m/s, vy m/s, wz rad/s); numpy,
                torch (a float64 tensor on ``device`` is used without a copy) or nested
                lists. Clipped into the action box (``action_clipped``) or rejected
                (``action_mode="raise"``, which reads the actions on the host). A
                non-finite row raises with ``rng="host"``; with ``rng="device"`` that env
                stops (zero command) and ``info["action_nonfinite"]`` flags it, unless
                ``action_mode="raise"``.

        Returns:
            ``(observations, rewards, terminated, truncated, info)``, batched.
        """
        if self._scan is None:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        resetting = self._autoreset
        stepping = torch.logical_not(resetting, out=self._stepping)
        u, clipped, nonfinite = self._actions(actions, stepping)
        collision = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        self.worlds.advance(stepping, self._elapsed, cfg.control_dt, self._pose[:, :2])  # first
        dt = cfg.control_dt / cfg.substeps
        for _ in range(cfg.substeps):
            self._move(u, stepping, dt)
            self._update_clearance()
            collision |= self._clearance <= 0.0
        if self._legged:
            self._vel.copy_(self._legged.velocity_b)
        self._last_action.copy_(u)
        self._elapsed += stepping
        if self._reset_where(resetting):
            collision = torch.where(stepping, collision, self._clearance <= 0.0)
        self._scan = self._cast()
        prev = self._distance.clone()
        self._distance.copy_(self._goal_distance())
        success = (self._distance <= cfg.success_radius) & ~collision & stepping
        terms = reward_terms_batch(cfg.reward, prev, self._distance, success, collision)
        terms = {k: torch.where(stepping, v, 0.0) for k, v in terms.items()}
        reward = sum(terms.values()).to(torch.float32)
        fall = self._legged.fell() if self._legged else torch.zeros_like(success)
        terminated = (success | fall | (collision & cfg.terminate_on_collision)) & stepping
        truncated = (self._elapsed >= cfg.max_episode_steps) & stepping
        done = terminated | truncated
        info = self._info(collision, success, clipped & stepping, terms, resetting,
                          nonfinite & stepping)  # fmt: skip
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            return self._reset_finished(done, reward, terminated, truncated, info)
        self._autoreset.copy_(done)
        return self._observe(), reward, terminated, truncated, info

    def _reset_where(self, mask: torch.Tensor, ids: np.ndarray | None = None) -> bool:
        """Autoreset the envs where ``mask``; whether any may have reset.

        ``rng="device"``: always, on the device (the next episode's pool world). ``"host"``:
        reads ``mask`` and resets those envs' worlds there (``ids``, if known, saves the
        read).
        """
        if self._draws.name == "device":
            self._draws.episode += mask
            self._take_pool(mask)
            self._place(mask)
        else:
            ids = np.flatnonzero(mask.cpu().numpy()) if ids is None else ids
            if not len(ids):
                return False
            self._reset_envs(ids, [{} for _ in ids])
        self._update_clearance()
        return True

    def _reset_finished(
        self, done: torch.Tensor, reward: torch.Tensor, terminated: torch.Tensor,
        truncated: torch.Tensor, info: dict[str, Any],
    ) -> StepResult:  # fmt: skip
        """``SAME_STEP``: reset the envs that ended (``done`` (N,) bool) within this step."""
        obs = self._observe()
        host = self._draws.name == "host"
        ids = np.flatnonzero(done.cpu().numpy()) if host else None
        if host and not len(ids):
            return obs, reward, terminated, truncated, info
        self._reset_where(done, ids)
        # with rng="host" only the reset envs draw scan noise, as each single env does
        self._scan = self._scan.where(done, self._cast(ids))
        self._distance.copy_(self._goal_distance())
        collision = torch.where(done, self._clearance <= 0.0, info["collision"])
        success, clipped = info["success"] & ~done, info["action_clipped"] & ~done
        terms = {k[len("reward_") :]: v for k, v in info.items() if k.startswith("reward_")}
        fresh = self._info(collision, success, clipped, terms, done,
                           info["action_nonfinite"] & ~done)  # fmt: skip
        mask = done.cpu().numpy() if host else done
        fresh.update(final_obs=obs, _final_obs=mask, final_info=info, _final_info=mask)
        return self._observe(), reward, terminated, truncated, fresh

    def _move(self, u: torch.Tensor, stepping: torch.Tensor, dt: float) -> None:
        """Drive every robot on ``u`` ((N, 3) float64) for ``dt`` s; update ``_pose``."""
        if self._legged:  # the legged body has no command noise, as in the single env
            self._legged.apply(u, dt)
            self._pose.copy_(self._legged.pose)
            return
        noisy = self._draws.command_noise(u, stepping)
        apply_batch(self.config.robot, self._pose, self._vel, noisy, dt)

    # ------------------------------------------------------------------ quantities
    def _update_clearance(self) -> None:
        obstacles = self.worlds.obstacles
        if self._legged:
            bounds = wp.from_torch(self._legged.collision_bounds(self._pose[:, 2]))
            kernel = clearance_boxes_kernel
            inputs = [self._pose_wp, bounds, obstacles, wp.float64(DISTANCE_CAP)]
        else:
            kernel, inputs = clearance_kernel, [self._pose_wp, obstacles, self._foot]
        wp.launch(
            kernel,
            dim=self.num_envs,
            inputs=inputs,
            outputs=[self._clearance_wp],
            device=wp.device_from_torch(self.device),
            stream=torch_stream(self.device),
        )

    def _cast(self, ids: np.ndarray | None = None) -> BatchScan:
        """Scan every env (range noise/dropout drawn for envs ``ids``, None: all)."""
        self._draws.lidar(self.lidar, ids)
        if self._legged:
            body = self._legged
            stream = torch_stream(self.device)
            return self.lidar.cast_posed(body.position, body.rotation, self.worlds, stream)
        return self.lidar.cast(self._pose_wp, self.worlds, torch_stream(self.device))

    def _goal_distance(self) -> torch.Tensor:
        d = self.worlds.goal - self._pose[:, :2]
        return torch.hypot(d[:, 0], d[:, 1])

    def _goal_b(self) -> torch.Tensor:
        d = self.worlds.goal - self._pose[:, :2]
        c, s = torch.cos(self._pose[:, 2]), torch.sin(self._pose[:, 2])
        return torch.stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]), -1)

    def _observe(self) -> dict[str, torch.Tensor]:
        scan, cfg = self._scan, self.config.observation
        out = {"goal": self._goal_b().to(torch.float32)}
        if cfg.include_last_action:
            out["last_action"] = self._last_action.to(torch.float32)
        if cfg.mode == "cloud":
            out["points"], out["mask"] = scan.points_b, scan.mask
            return out
        rmax = float(self.config.lidar.range_max)
        ranges = torch.where(scan.mask.view(torch.bool), scan.ranges, rmax)
        if cfg.mode == "ranges":
            out["ranges"] = ranges
            return out
        sectors = torch.full((self.num_envs, cfg.n_sectors), rmax, device=self.device)
        index = self._sector.expand(self.num_envs, -1)
        out["sectors"] = sectors.scatter_reduce(1, index, ranges, reduce="amin")
        return out

    def _info(
        self,
        collision: torch.Tensor,
        success: torch.Tensor,
        clipped: torch.Tensor,
        terms: dict[str, torch.Tensor] | None,
        fresh: torch.Tensor,
        nonfinite: torch.Tensor | None = None,
    ) -> dict[str, Any]:
        """Batched info; ``fresh`` (N,) marks envs that just reset (no reward terms)."""
        scan = self._scan
        device_rng = self._draws.name == "device"
        info: dict[str, Any] = {
            "cost": collision.to(torch.float32),
            "collision": collision,
            "success": success,
            "fall": self._legged.fell() if self._legged else torch.zeros_like(collision),
            "distance_to_goal": self._distance.clone(),
            "min_obstacle_distance": self._clearance.clone(),
            "pose": self._pose.clone(),
            "velocity_b": self._vel.clone(),
            "points_b": scan.points_b,
            "points_b_mask": scan.mask.view(torch.bool),
            "action_applied": self._last_action.to(torch.float32),
            "action_clipped": clipped,
            "action_nonfinite": torch.zeros_like(clipped) if nonfinite is None else nonfinite,
            # the scan is taken at the end of every step, so its stamp is the time now
            "sim_time": self.sim_time,
            "scan_time": self.sim_time,
            "scan_invalid_fraction": scan.invalid_fraction,
        } | self.worlds.obstacle_info()
        if device_rng:  # names live on the host: the pool's ids say which world
            info["world_id"] = self._world_id.clone()
            everyone, not_fresh = torch.ones_like(fresh), ~fresh
        else:
            info["world"] = np.array(self.worlds.names, dtype=object)
            everyone, not_fresh = np.ones(self.num_envs, bool), ~fresh.cpu().numpy()
        masks = {f"_{k}": everyone for k in info}
        for name, value in (terms or {}).items():
            info[f"reward_{name}"] = value
            masks[f"_reward_{name}"] = not_fresh
        return info | masks

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """``getattr(self, name)`` once per env (as ``SyncVectorEnv.get_attr`` returns).

        For attributes the N envs share (``cloud_origin_b``, ``config``), which wrappers
        read through the vector-env interface.
        """
        return (getattr(self, name),) * self.num_envs

    def render(self) -> tuple[np.ndarray, ...] | None:
        """``rgb_array``: one ``(H, W, 3)`` uint8 frame per env (:meth:`render_env`)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make_vec()")
            return None
        return tuple(self.render_env(i) for i in range(self.num_envs))

    def render_env(self, index: int) -> np.ndarray:
        """Env ``index``'s ``(render.height, render.width, 3)`` uint8 frame now (host copies).

        Raises ValueError on a bad ``index`` and RuntimeError before :meth:`reset`.
        """
        if self._scan is None:
            raise RuntimeError("call reset() before render()")
        world, scan = self.worlds.world(index), self._scan
        points = scan.points_b[index][scan.mask[index].bool()].cpu().numpy()
        qpos = self._legged.sim.qpos[index].cpu().numpy() if self._legged else None
        mark = self._highlight_episode
        same = mark is None or bool(self._draws.episode[index] == mark[index])
        highlight = self._highlight[index] if same else ()
        self._frames = self._frames or BatchFrames(self.config)
        return self._frames.draw(world, self._pose[index].cpu().numpy(), qpos, points, highlight)

    def close_extras(self, **kwargs: Any) -> None:
        """Free the renderer's OpenGL context, if one was opened."""
        if self._frames is not None:
            self._frames.close()
