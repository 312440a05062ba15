"""Frames of a batched env's envs, drawn one at a time in MuJoCo as the single env draws them.

:class:`~pcbf_gym.vector.go2_nav_vec.Go2NavVecEnv` keeps no MuJoCo scene: its worlds are
rows of device arrays. :class:`BatchFrames` holds one scene (the single env's
:class:`~pcbf_gym.envs.scene.ObstaclePool` with the robot's body) and, per frame, writes an
env's world into it as it is now (:meth:`~pcbf_gym.vector.worlds.WorldBatch.world`:
moving obstacles where they stand), poses the robot (the kinematic body's planar pose, or
the legged body's whole ``qpos``) and draws that env's latest LiDAR hits. So env ``i``'s
frame is the frame of the single env in the same state. Each frame copies the env's rows
to the host: for videos and debugging, not for a training loop.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from pcbf_gym.envs.config import Go2NavConfig
from pcbf_gym.envs.rendering import FrameRenderer, hits_world, render_frame
from pcbf_gym.envs.scene import ObstaclePool
from pcbf_gym.robots.base import RobotBody
from pcbf_gym.robots.kinematic import KinematicBody
from pcbf_gym.robots.legged import LeggedBody
from pcbf_gym.worlds import World

__all__ = ["BatchFrames"]


class BatchFrames:
    """One MuJoCo scene that draws any env of a batch (see the module docstring).

    Args:
        config: The batched env's config (body, robot, render size, camera, markers).
    """

    def __init__(self, config: Go2NavConfig) -> None:
        self.config = config
        self.body: RobotBody = (
            KinematicBody(config.robot) if config.body == "kinematic" else LeggedBody(config.legged)
        )
        self.pool = ObstaclePool(
            self.body.xml(),
            offscreen_size=(config.render.width, config.render.height),
            extra_xml=self.body.scene_extra_xml(),
            timestep=self.body.timestep,
        )
        self.body.bind(self.pool.model, self.pool.data)
        self._renderer: FrameRenderer | None = None

    def draw(
        self, world: World, pose: np.ndarray, qpos: np.ndarray | None, points_b: np.ndarray,
        highlight: Sequence[int] = (),
    ) -> np.ndarray:  # fmt: skip
        """One env's frame.

        Args:
            world: The env's world now (obstacles where they stand), world frame.
            pose: ``(3,)`` robot pose (x m, y m, yaw rad), world frame.
            qpos: The legged body's ``(nq,)`` joint positions (free joint first), or None
                for the kinematic body (placed at ``pose``).
            points_b: ``(M, 3)`` the env's valid LiDAR hits, m, body frame.
            highlight: Obstacle indices drawn in the "new obstacle" colour.

        Returns:
            ``(render.height, render.width, 3)`` uint8 image.

        Raises:
            ValueError: If ``qpos`` does not fit the scene's robot or ``highlight``
                names an obstacle the world does not have.
        """
        if self.pool.load(world, highlight):  # the pool grew: a new model for the body and renderer
            self.body.bind(self.pool.model, self.pool.data)
            self.close()
        if qpos is None:
            self.body.reset(pose)
        else:
            self._set_qpos(qpos)
        hits = hits_world(self.config, points_b, pose)
        m, d = self.pool.model, self.pool.data
        self._renderer = render_frame(m, d, self.config.render, hits, self._renderer)
        return self._renderer.last_frame

    def _set_qpos(self, qpos: np.ndarray) -> None:
        m, d = self.pool.model, self.pool.data
        q = np.asarray(qpos, dtype=np.float64)
        if q.shape != (m.nq,) or not np.isfinite(q).all():
            raise ValueError(f"qpos must be a finite ({m.nq},) array, got shape {q.shape}")
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)  # subtree com, for the tracking camera
        mujoco.mj_camlight(m, d)

    def close(self) -> None:
        """Free the OpenGL context (a later frame opens a new one)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
