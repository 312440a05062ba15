"""Rendering of :class:`~pcbf_gym.envs.go2_nav.Go2NavEnv`: offscreen frames and a viewer.

Frames come from ``mujoco.Renderer`` (set ``MUJOCO_GL=egl`` on a headless machine) with
the current LiDAR hits drawn as small spheres; ``"human"`` mode opens MuJoCo's passive
viewer, which needs a display.
"""

from __future__ import annotations

import os
from typing import Any

import mujoco
import numpy as np

from pcbf_gym.utils.frames import to_world

__all__ = ["FrameRenderer", "render_frame", "update_viewer"]

_HIT_RGBA = np.array([1.0, 0.15, 0.1, 1.0], dtype=np.float32)
_HIT_RADIUS = 0.03
_MAX_GEOM = 20_000


class FrameRenderer:
    """An offscreen renderer bound to one model, with the last frame it drew."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        self.model = model
        self.renderer = mujoco.Renderer(model, height=height, width=width, max_geom=_MAX_GEOM)
        self.last_frame: np.ndarray | None = None

    def close(self) -> None:
        """Free the OpenGL context."""
        self.renderer.close()


def _hits_world(env: Any) -> np.ndarray:
    """(K, 3) LiDAR hits in the world frame, m."""
    pts = to_world(env.points_b[:: env.config.render.lidar_stride], env.robot.pose)
    pts[:, 2] += env.config.robot.standing_height
    return pts


def _draw_hits(scene: mujoco.MjvScene, hits_w: np.ndarray) -> None:
    size = np.array([_HIT_RADIUS, 0.0, 0.0])
    eye = np.eye(3).ravel()
    for p in hits_w[: scene.maxgeom - scene.ngeom]:
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, p, eye, _HIT_RGBA
        )
        scene.ngeom += 1


def render_frame(env: Any, frame_renderer: FrameRenderer | None) -> FrameRenderer:
    """Render the env's current state; returns the (possibly new) renderer."""
    cfg = env.config.render
    if frame_renderer is None or frame_renderer.model is not env.model:
        frame_renderer = FrameRenderer(env.model, cfg.width, cfg.height)
    r = frame_renderer.renderer
    r.update_scene(env.data, camera=cfg.camera)
    if cfg.show_lidar:
        _draw_hits(r.scene, _hits_world(env))
    frame_renderer.last_frame = r.render()
    return frame_renderer


def update_viewer(env: Any, viewer: Any) -> Any:
    """Open (once) and refresh MuJoCo's passive viewer.

    Raises:
        RuntimeError: If no display is available.
    """
    if viewer is None:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise RuntimeError("render_mode='human' needs a display; use 'rgb_array' headless")
        import mujoco.viewer

        viewer = mujoco.viewer.launch_passive(env.model, env.data)
    viewer.sync()
    return viewer
