"""``BatchLidar``: the single env's LiDAR, cast for N envs in one Warp launch.

The ray pattern, mount and frames are the single env's: :class:`BatchLidar` compiles the
robot's scene once (the kinematic or the legged Go2) and binds a
:class:`~pcbf_gym.sensors.lidar.Lidar` to it to read the body-frame ray directions
``dirs_b`` and origin ``pos_bs``, so both envs cast the same rays by construction. Per
scan the rays of every env are intersected with its floor and obstacle slots, then the
single env's post-processing runs in the same order: range window, range noise
(clipped), dropout, ground removal. :meth:`BatchLidar.cast` takes planar poses (the
kinematic body stands level at its base height,
:func:`~pcbf_gym.vector.raycast_kernels.scan_kernel`); :meth:`BatchLidar.cast_posed`
takes each body's 3-D position and rotation (the legged trunk, whose roll and pitch tilt
the rays, :func:`~pcbf_gym.vector.raycast_kernels.scan_posed_kernel`). Points are in
the body frame either way, as the single env reports them (for the legged body: the
tilted trunk frame).

Noise and dropout draws come from each env's own ``numpy.random.Generator`` (the same
calls, in the same order, as :meth:`Lidar.scan`), so a batched env reproduces the single
env's noisy scans exactly; they are drawn on the host and copied to the device only when
the perturbation is on (the defaults have none).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
import torch
import warp as wp

from pcbf_gym.cbf.warp_interop import check_device
from pcbf_gym.envs.scene_xml import scene_xml
from pcbf_gym.robots import go2_model
from pcbf_gym.robots.base import RobotBody
from pcbf_gym.robots.kinematic import KinematicBody, KinematicBodyConfig
from pcbf_gym.sensors.lidar import Lidar, LidarConfig
from pcbf_gym.vector.raycast_kernels import (
    Footprint,
    ScanOutputs,
    ScanParams,
    scan_kernel,
    scan_posed_kernel,
)
from pcbf_gym.vector.worlds import WorldBatch

__all__ = ["BatchLidar", "BatchScan", "kinematic_footprint"]


def kinematic_footprint(robot: KinematicBodyConfig, base_z: float, cap: float) -> Footprint:
    """The clearance kernel's footprint of the kinematic body.

    Args:
        robot: The body's config (footprint, standing height, floor clearance).
        base_z: The base's height above the floor, m (the LiDAR's ``base_z``).
        cap: The distance reported when nothing is near, m.
    """
    foot = KinematicBody(robot).footprint
    half, center = go2_model.collision_box_b(robot.standing_height, robot.floor_clearance)
    f = Footprint()
    f.half = wp.vec2d(*foot.half_extents)
    f.offset = wp.vec2d(*foot.offset_b)
    f.z_low = wp.float64(base_z + center[2] - half[2])
    f.z_high = wp.float64(base_z + center[2] + half[2])
    f.cap = wp.float64(cap)
    return f


class BatchScan:
    """One batched scan (torch tensors on the env's device, freshly allocated).

    Attributes:
        ranges: ``(N, R)`` float32, m; -1 where invalid.
        points_b: ``(N, R, 3)`` float32, m, body frame; 0 where invalid.
        mask: ``(N, R)`` int8, 1 = valid return.
        invalid: ``(N, R)`` int8, 1 = the ray tells nothing (dropped, or a return
            nearer than ``range_min``); a miss is neither valid nor invalid.
    """

    __slots__ = ("invalid", "mask", "points_b", "ranges")

    def __init__(
        self, ranges: torch.Tensor, points_b: torch.Tensor, mask: torch.Tensor,
        invalid: torch.Tensor,
    ) -> None:  # fmt: skip
        self.ranges, self.points_b, self.mask, self.invalid = ranges, points_b, mask, invalid

    def where(self, take: torch.Tensor, other: BatchScan) -> BatchScan:
        """Env ``i``'s scan from ``other`` where ``take[i]`` ((N,) bool), else from this one."""
        return BatchScan(*(
            torch.where(take.view(-1, *([1] * (a.dim() - 1))), b, a)
            for a, b in zip(
                (self.ranges, self.points_b, self.mask, self.invalid),
                (other.ranges, other.points_b, other.mask, other.invalid),
                strict=True,
            )
        ))  # fmt: skip

    @property
    def invalid_fraction(self) -> torch.Tensor:
        """``(N,)`` float64 invalid rays / all rays, per env."""
        return self.invalid.to(torch.float64).mean(dim=1)


def _mount(lidar: Lidar, body: RobotBody) -> float:
    """Bind ``lidar`` to ``body``'s scene (binding ``body``); return its standing base height."""
    xml = scene_xml("", body.xml(), extra_xml=body.scene_extra_xml())
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    body.bind(model, data)
    body.reset((0.0, 0.0, 0.0))
    lidar.bind(model, data, body=body.root_body)
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body.root_body)
    if not np.allclose(data.xmat[base], np.eye(3).ravel(), atol=1e-12):
        raise ValueError(f"the {body.root_body} body's base frame is not level at yaw 0")
    return float(data.xpos[base][2])


class BatchLidar:
    """The LiDAR of :class:`~pcbf_gym.sensors.lidar.LidarConfig` for N robots.

    Args:
        config: The LiDAR (ring or multi-channel pattern, noise, dropout, ground removal).
        body: An unbound robot body of the single env (a
            :class:`~pcbf_gym.robots.kinematic.KinematicBody` or
            :class:`~pcbf_gym.robots.legged.LeggedBody`): its mount and standing height;
            it is bound to a scene of its own here.
        num_envs: N.
        device: Torch device name.

    Attributes:
        num_rays: R.
        dirs_s: ``(R, 3)`` float64 unit directions, sensor frame (the single env's).
        pos_bs: ``(3,)`` float64 ray origin, m, body frame.
        base_z: The body's standing base height above the floor, m.
    """

    def __init__(self, config: LidarConfig, body: RobotBody, num_envs: int, device: str) -> None:
        lidar = Lidar(config)
        self.base_z = _mount(lidar, body)
        self.config = config
        self.num_envs = int(num_envs)
        self.num_rays = lidar.num_rays
        self.dirs_s = lidar.dirs_s
        self.pos_bs = np.asarray(lidar.pos_bs, dtype=np.float64)
        # indexed ("cuda:0" where asked "cuda"): Warp has no device for a bare "cuda"
        self.device = torch.device(check_device(str(device)))
        self._wp_device = wp.device_from_torch(self.device)
        n, r = self.num_envs, self.num_rays
        perturbed = config.range_noise_std > 0.0 or config.dropout_prob > 0.0
        shape = (n, r) if perturbed else (1, 1)
        self._host_draws = np.zeros((2, *shape))
        self._draws = torch.zeros((2, *shape), dtype=torch.float64, device=self.device)
        self._params = self._scan_params(lidar.dirs_b)

    def _scan_params(self, dirs_b: np.ndarray) -> ScanParams:
        """The kernels' struct: ``dirs_b`` ``(R, 3)`` body-frame rays, the draw buffers."""
        cfg = self.config
        p = ScanParams()
        p.pos_bs = wp.vec3d(*self.pos_bs.tolist())
        p.dirs_b = wp.array(dirs_b, dtype=wp.vec3d, device=self._wp_device)
        p.noise, p.uniform = (wp.from_torch(t) for t in self._draws)
        p.base_z = wp.float64(self.base_z)
        p.range_min = wp.float64(cfg.range_min)
        p.range_max = wp.float64(cfg.range_max)
        p.noise_std = wp.float64(cfg.range_noise_std)
        p.dropout = wp.float64(cfg.dropout_prob)
        # Always on with a z_min_b: the single env skips it only where it removes nothing.
        p.ground_check = wp.int32(int(cfg.z_min_b is not None))
        p.z_min_b = wp.float64(cfg.z_min_b if cfg.z_min_b is not None else 0.0)
        return p

    def draw(self, rngs: Sequence[np.random.Generator], ids: np.ndarray | None = None) -> None:
        """Draw the range noise and dropout uniforms of envs ``ids`` (no-op without either).

        Args:
            rngs: The N envs' generators, advanced exactly as :meth:`Lidar.scan` does.
            ids: Which envs draw (None: all); the others keep their last draws.
        """
        cfg = self.config
        if cfg.range_noise_std == 0.0 and cfg.dropout_prob == 0.0:
            return
        noise, uniform = self._host_draws
        for i in range(len(rngs)) if ids is None else ids.tolist():
            rng = rngs[i]
            if cfg.range_noise_std > 0.0:
                rng.standard_normal(out=noise[i])
            if cfg.dropout_prob > 0.0:
                rng.random(out=uniform[i])
        self._draws.copy_(torch.from_numpy(self._host_draws))

    def draw_device(self, generator: torch.Generator) -> None:
        """Fresh range noise and dropout uniforms for every env, drawn on the device.

        Standard normals and uniforms from ``generator`` (no-op without either
        perturbation); statistically :meth:`draw`'s, not its numbers.
        """
        cfg = self.config
        if cfg.range_noise_std > 0.0:
            self._draws[0].normal_(generator=generator)
        if cfg.dropout_prob > 0.0:
            self._draws[1].uniform_(generator=generator)

    def cast(self, pose: wp.array, worlds: WorldBatch, stream: wp.Stream | None) -> BatchScan:
        """Scan every env from ``pose`` ((N, 3) float64 world (x, y, yaw), Warp view).

        The bodies stand level at :attr:`base_z`. Uses the perturbation draws of the last
        :meth:`draw`.
        """
        return self._launch(scan_kernel, [pose], worlds, stream)

    def cast_posed(
        self,
        position: torch.Tensor,
        rotation: torch.Tensor,
        worlds: WorldBatch,
        stream: wp.Stream | None,
    ) -> BatchScan:
        """Scan every env from a full body pose (uses the draws of the last :meth:`draw`).

        Args:
            position: ``(N, 3)`` float64 body origin, m, world frame, on the device.
            rotation: ``(N, 3, 3)`` float64 body -> world rotation, on the device.
            worlds: The envs' worlds.
            stream: Warp stream of the env's device (None on the CPU).
        """
        n = self.num_envs
        ok = position.shape == (n, 3) and rotation.shape == (n, 3, 3)
        ok = ok and position.dtype == rotation.dtype == torch.float64
        if not ok:
            raise ValueError(
                f"position must be ({n}, 3) and rotation ({n}, 3, 3) float64 tensors, got "
                f"{tuple(position.shape)} {position.dtype} and {tuple(rotation.shape)} "
                f"{rotation.dtype}"
            )
        head = [
            wp.from_torch(position.contiguous(), dtype=wp.vec3d),
            wp.from_torch(rotation.contiguous(), dtype=wp.mat33d),
        ]
        return self._launch(scan_posed_kernel, head, worlds, stream)

    def _launch(
        self, kernel: wp.Kernel, head: list[wp.array], worlds: WorldBatch,
        stream: wp.Stream | None,
    ) -> BatchScan:  # fmt: skip
        """Run ``kernel`` with the pose arrays ``head`` first, into fresh output tensors."""
        n, r, dev = self.num_envs, self.num_rays, self.device
        ranges = torch.empty((n, r), dtype=torch.float32, device=dev)
        points = torch.empty((n, r, 3), dtype=torch.float32, device=dev)
        mask = torch.empty((n, r), dtype=torch.int8, device=dev)
        invalid = torch.empty((n, r), dtype=torch.int8, device=dev)
        out = ScanOutputs()
        out.ranges, out.mask, out.invalid = map(wp.from_torch, (ranges, mask, invalid))
        out.points_b = wp.from_torch(points, dtype=wp.vec3f)
        wp.launch(
            kernel,
            dim=(n, r),
            inputs=[*head, worlds.obstacles, self._params],
            outputs=[out],
            device=self._wp_device,
            stream=stream,
        )
        return BatchScan(ranges, points, mask, invalid)
