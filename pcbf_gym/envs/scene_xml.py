"""The MJCF of a task scene: floor, lights, sky, goal marker, cameras, world and robot.

:func:`scene_xml` wraps a world's obstacle geoms and a robot's ``<body>`` snippet (e.g.
:func:`~pcbf_gym.robots.go2_mjcf.go2_body_xml`) into a complete model; the navigation
env (:class:`~pcbf_gym.envs.scene.ObstaclePool`) and the locomotion task
(:func:`~pcbf_gym.locomotion.env.locomotion_model`) compile theirs from it.
"""

from __future__ import annotations

from collections.abc import Sequence

from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.go2_mjcf import fmt_numbers
from pcbf_gym.robots.go2_model import look_at_xyaxes
from pcbf_gym.utils.checks import finite_vector, positive, require

__all__ = ["scene_xml"]


def scene_xml(
    world_geoms_xml: str,
    robot_xml: str,
    *,
    goal: Sequence[float] = (5.0, 5.0),
    goal_radius: float = 0.5,
    top_center: Sequence[float] = (0.5, 0.5),
    top_height: float = 16.0,
    timestep: float = 0.002,
    offscreen_size: tuple[int, int] = (1280, 960),
    model_name: str = "pcbf_gym_scene",
    extra_xml: str = "",
) -> str:
    """A complete MJCF model: floor, lights, sky, goal marker, cameras, world, robot.

    The floor is an infinite-looking grid plane with ``contype=conaffinity=4`` (robots'
    collision boxes and obstacles ignore it; the LiDAR sees it: group 0). Cameras:
    ``top`` (top-down over ``top_center``) and ``chase`` (from the robot snippet; if the
    snippet has none, a fixed oblique world camera of that name is added).

    Args:
        world_geoms_xml: MJCF ``<geom>`` elements (obstacles) for the world body.
        robot_xml: A robot ``<body>`` snippet, e.g. from
            :func:`~pcbf_gym.robots.go2_mjcf.go2_body_xml`.
        goal: (2,) goal position (x, y), m, world frame; marked by site ``goal``.
        goal_radius: Radius of the goal marker disc, m.
        top_center: (2,) world point under the ``top`` camera, m.
        top_height: Height of the ``top`` camera, m.
        timestep: Simulation timestep, s (used only if dynamics is ever stepped).
        offscreen_size: (width, height) of the offscreen buffer, pixels (>= 640 x 480).
        model_name: The MJCF model name.
        extra_xml: MJCF sections after ``<worldbody>`` (e.g. the legged robot's
            :func:`~pcbf_gym.robots.go2_mjcf.go2_actuators_xml` and
            :func:`~pcbf_gym.robots.go2_mjcf.go2_keyframe_xml`).

    Returns:
        The MJCF text, ready for ``mujoco.MjModel.from_xml_string``.

    Raises:
        ValueError: On non-string XML, non-finite numbers or a too small buffer.
    """
    for what, x in (("world_geoms_xml", world_geoms_xml), ("robot_xml", robot_xml),
                    ("extra_xml", extra_xml)):  # fmt: skip
        require(isinstance(x, str), what, type(x).__name__, "a string of MJCF")
    gx, gy = finite_vector("goal", goal, 2, "m")
    tx, ty = finite_vector("top_center", top_center, 2, "m")
    for what, v in (
        ("goal_radius", goal_radius),
        ("top_height", top_height),
        ("timestep", timestep),
    ):
        positive(what, v)
    w, h = offscreen_size
    require(int(w) >= 640 and int(h) >= 480, "offscreen_size", offscreen_size,
            "at least 640 x 480")  # fmt: skip
    chase = (
        ""
        if 'name="chase"' in robot_xml
        else (
            '    <camera name="chase" pos="-9 -9 7" xyaxes="'
            + fmt_numbers(look_at_xyaxes((-9, -9, 7), (tx, ty, 0)))
            + '"/>\n'
        )
    )
    top_xy = "1 0 0 0 1 0"
    return f"""<mujoco model="{model_name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{fmt_numbers(timestep)}" cone="elliptic" impratio="{fmt_numbers(C.IMPRATIO)}"/>
  <statistic center="{fmt_numbers((tx, ty, 0.5))}" extent="{fmt_numbers(top_height / 2.0)}"/>
  <visual>
    <global offwidth="{int(w)}" offheight="{int(h)}" azimuth="-130" elevation="-25"/>
    <quality shadowsize="4096"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <rgba haze="0.15 0.25 0.35 1"/>
  </visual>
  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.4 0.6 0.8"
             rgb2="0 0 0" width="512" height="3072"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.26 0.30"
             rgb2="0.16 0.19 0.22" width="512" height="512" mark="edge"
             markrgb="0.55 0.6 0.65"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"
              reflectance="0.05"/>
  </asset>
  <worldbody>
    <light name="sun" pos="{fmt_numbers((tx, ty, 12.0))}" dir="0 0 -1" directional="true"
           diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1" castshadow="true"/>
    <light name="key" pos="{fmt_numbers((tx, ty, 8.0))}" dir="0.3 0.4 -0.8" directional="true"
           diffuse="0.35 0.35 0.35" specular="0.2 0.2 0.2" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"
          contype="4" conaffinity="4" group="0" friction="{fmt_numbers(C.GROUND_FRICTION)}"/>
    <site name="goal" type="cylinder" pos="{fmt_numbers((gx, gy, 0.003))}"
          size="{fmt_numbers((goal_radius, 0.003))}" rgba="0.1 0.85 0.3 0.35"/>
    <site name="goal_pole" type="cylinder" pos="{fmt_numbers((gx, gy, 0.5))}" size="0.02 0.5"
          rgba="0.1 0.85 0.3 0.9"/>
    <camera name="top" pos="{fmt_numbers((tx, ty, top_height))}" xyaxes="{top_xy}" fovy="45"/>
{chase}{world_geoms_xml}
{robot_xml}  </worldbody>
{extra_xml}</mujoco>
"""
