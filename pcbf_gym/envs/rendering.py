"""Rendering of the navigation scene: offscreen frames and a viewer.

:class:`~pcbf_gym.envs.go2_nav.Go2NavEnv` draws its own model;
:mod:`pcbf_gym.vector.rendering` draws a batched env's envs through the same functions.

Frames come from ``mujoco.Renderer`` (set ``MUJOCO_GL=egl`` on a headless machine) with
the current LiDAR hits drawn as small spheres; ``"human"`` mode opens MuJoCo's passive
viewer, which needs a display.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from pcbf_gym.utils.frames import to_world

if TYPE_CHECKING:
    from pcbf_gym.envs.config import Go2NavConfig, RenderConfig

__all__ = ["FrameRenderer", "hits_world", "render_frame", "update_viewer"]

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


def hits_world(config: Go2NavConfig, points_b: np.ndarray, pose: np.ndarray) -> np.ndarray | None:
    """The LiDAR hits to draw, ``(K, 3)`` float64, m, world frame; None if they are not drawn.

    Every ``render.lidar_stride``-th hit (drawing thousands of markers is slow), lifted by
    the base's standing height (the body frame's z starts at its floor point).

    Args:
        config: The env's config (``render.show_lidar``, ``render.lidar_stride``, the
            robot's standing height).
        points_b: ``(M, 3)`` the scan's valid hits, m, body frame.
        pose: ``(3,)`` robot pose (x m, y m, yaw rad), world frame.
    """
    if not config.render.show_lidar:
        return None
    pts = to_world(np.asarray(points_b, dtype=np.float64)[:: config.render.lidar_stride], pose)
    pts[:, 2] += config.robot.standing_height
    return pts


def _draw_hits(scene: mujoco.MjvScene, hits_w: np.ndarray) -> None:
    size = np.array([_HIT_RADIUS, 0.0, 0.0])
    eye = np.eye(3).ravel()
    for p in hits_w[: scene.maxgeom - scene.ngeom]:
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, p, eye, _HIT_RGBA
        )
        scene.ngeom += 1


def render_frame(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    cfg: RenderConfig,
    hits_w: np.ndarray | None,
    frame_renderer: FrameRenderer | None,
) -> FrameRenderer:
    """Render ``data``'s state, with ``hits_w`` ((K, 3) world-frame hits, m) as markers.

    Returns the renderer (a new one when ``frame_renderer`` is None or bound to another
    model), its ``last_frame`` the ``(cfg.height, cfg.width, 3)`` uint8 image.
    """
    if frame_renderer is None or frame_renderer.model is not model:
        frame_renderer = FrameRenderer(model, cfg.width, cfg.height)
    r = frame_renderer.renderer
    r.update_scene(data, camera=cfg.camera)
    if hits_w is not None:
        _draw_hits(r.scene, hits_w)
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
