"""MJCF text of the Go2: the spec tree of :mod:`~pcbf_gym.robots.go2_model` as XML.

:func:`go2_body_xml` writes :func:`~pcbf_gym.robots.go2_model.go2_tree` as a ``<body>``
snippet (it goes inside ``<worldbody>``, see :func:`~pcbf_gym.envs.scene_xml.scene_xml`);
the legged mode adds :func:`go2_actuators_xml` (PD position motors) and
:func:`go2_keyframe_xml` (the ``stand`` pose) after ``<worldbody>``.

Geom groups and collision bits:
    visual geoms: group 2, ``contype=0 conaffinity=0`` (never collide);
    the collision box: group 3, ``contype=2 conaffinity=1`` (collides with obstacles of
    ``contype=conaffinity=1``, not with itself and not with the floor, which has
    ``contype=conaffinity=4``). The LiDAR's default group mask excludes groups 2 and 3.
    Legged feet: group 2, ``contype=4 conaffinity=0``: they touch the floor only.

Why text and not ``mujoco.MjSpec``: the compiled models (and so every trajectory and
benchmark figure) must stay identical to those of the XML the scenes were built and
tested with; the obstacle pools splice worlds into the same text, and MuJoCo compiles
both routes to the same model only when element order and defaults match exactly. The
writer is small and tested against the compiled model; a move to ``MjSpec`` should come
with a test that the compiled models are equal.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.go2_model import (
    JOINT_RANGES,
    TORQUE_LIMITS,
    PDGains,
    check_name,
    go2_tree,
    legged_standing_height,
)
from pcbf_gym.robots.go2_specs import IDENTITY_QUAT, BodySpec, GeomSpec, JointSpec
from pcbf_gym.utils.checks import positive

__all__ = ["fmt_numbers", "go2_actuators_xml", "go2_body_xml", "go2_keyframe_xml"]

VISUAL_GROUP: int = 2
COLLISION_GROUP: int = 3
SITE_GROUP: int = 4  # hidden in the default viewer/renderer options


def fmt_numbers(values: Sequence[float] | float) -> str:
    """Numbers as MJCF attribute text: space-separated, 10 significant digits."""
    if isinstance(values, (int, float)):
        values = (values,)
    return " ".join(f"{float(v):.10g}" for v in values)


def _geom_xml(g: GeomSpec) -> str:
    name = f'name="{g.name}" ' if g.name else ""
    if g.collision:
        bits = f'group="{COLLISION_GROUP}" contype="2" conaffinity="1"'
    elif g.foot:
        friction = fmt_numbers(C.FOOT_FRICTION)
        bits = f'group="{VISUAL_GROUP}" contype="4" conaffinity="0" friction="{friction}"'
    else:
        bits = f'group="{VISUAL_GROUP}" contype="0" conaffinity="0"'
    quat = "" if g.quat == IDENTITY_QUAT else f' quat="{fmt_numbers(g.quat)}"'
    return (
        f'<geom {name}type="{g.kind}" size="{fmt_numbers(g.size)}" '
        f'pos="{fmt_numbers(g.pos)}"{quat} rgba="{fmt_numbers(g.rgba)}" {bits}/>'
    )


def _joint_xml(j: JointSpec) -> str:
    if j.kind == "free":
        return f'<freejoint name="{j.name}"/>'
    rng = "" if j.range is None else f' range="{fmt_numbers(j.range)}" limited="true"'
    dyn = "".join(
        f' {k}="{fmt_numbers(v)}"'
        for k, v in (
            ("damping", j.damping),
            ("armature", j.armature),
            ("frictionloss", j.frictionloss),
        )
        if v
    )
    return f'<joint name="{j.name}" type="{j.kind}" axis="{fmt_numbers(j.axis)}"{rng}{dyn}/>'


def _body_xml(b: BodySpec, indent: int) -> list[str]:
    pad = "  " * indent
    quat = "" if b.quat == IDENTITY_QUAT else f' quat="{fmt_numbers(b.quat)}"'
    lines = [f'{pad}<body name="{b.name}" pos="{fmt_numbers(b.pos)}"{quat}>']
    inner = pad + "  "
    if b.inertial is not None:
        i = b.inertial
        lines.append(
            f'{inner}<inertial mass="{fmt_numbers(i.mass)}" pos="{fmt_numbers(i.pos)}" '
            f'diaginertia="{fmt_numbers(i.diaginertia)}" quat="{fmt_numbers(i.quat)}"/>'
        )
    lines += [inner + _joint_xml(j) for j in b.joints]
    lines += [inner + _geom_xml(g) for g in b.geoms]
    lines += [
        f'{inner}<site name="{s.name}" pos="{fmt_numbers(s.pos)}" size="{fmt_numbers(s.size)}" '
        f'rgba="{fmt_numbers(s.rgba)}" group="{SITE_GROUP}"/>'
        for s in b.sites
    ]
    lines += [
        f'{inner}<camera name="{c.name}" mode="{c.mode}" pos="{fmt_numbers(c.pos)}" '
        f'xyaxes="{fmt_numbers(c.xyaxes)}" fovy="{fmt_numbers(c.fovy)}"/>'
        for c in b.cameras
    ]
    for child in b.children:
        lines += _body_xml(child, indent + 1)
    lines.append(f"{pad}</body>")
    return lines


def go2_body_xml(name: str = "go2", mode: str = "kinematic", **options: Any) -> str:
    """An MJCF ``<body>`` snippet of the Go2 in the nominal standing pose.

    It writes :func:`~pcbf_gym.robots.go2_model.go2_tree`, which takes the same
    arguments. Names: root body ``{name}``; joints ``{name}_x``, ``{name}_y``,
    ``{name}_yaw`` (kinematic mode); legs ``{name}_{leg}_{hip|thigh|calf}`` for leg in
    FR, FL, RR, RL; the collision box ``{name}_collision``; sites ``lidar`` and ``imu``;
    camera ``chase`` (``mode="trackcom"``: follows the robot, fixed world orientation).

    Args:
        name: Root body name and name prefix (identifier characters only).
        mode: ``"kinematic"`` (planar joints, rigid legs) or ``"legged"`` (free joint,
            12 leg joints; add :func:`go2_actuators_xml` and :func:`go2_keyframe_xml`).
        **options: Keyword-only: ``base_height`` (base origin height above the floor,
            m; the body's z), ``lidar_pos_b`` ((3,) LiDAR mount, site ``lidar``, base
            frame, m), ``colors`` (:class:`~pcbf_gym.robots.go2_model.Go2Colors`;
            default a dark grey Go2), ``floor_clearance`` (gap between the floor and the
            collision box bottom, m), ``chase_camera`` (whether to add ``chase``).

    Returns:
        The MJCF text (one ``<body>`` element).

    Raises:
        ValueError: On a bad argument (message names it).
    """
    return "\n".join(_body_xml(go2_tree(name, mode, **options), 2)) + "\n"


def go2_actuators_xml(name: str = "go2", gains: PDGains | None = None) -> str:
    """The ``<actuator>`` block of the legged Go2: one PD position motor per joint.

    Motor ``{name}_{joint}`` drives joint ``{name}_{joint}`` toward its control (a
    target angle in rad within the joint's range) with torque
    ``kp (target - q) - kd qdot``, clipped to the Go2's torque limits.
    """
    check_name(name)
    g = gains or PDGains()
    lines = ["  <actuator>"]
    for joint, rng, tau in zip(C.JOINT_NAMES, JOINT_RANGES, TORQUE_LIMITS, strict=True):
        j = f"{name}_{joint}"
        lines.append(
            f'    <position name="{j}" joint="{j}" kp="{fmt_numbers(g.kp)}" '
            f'kv="{fmt_numbers(g.kd)}" ctrlrange="{fmt_numbers(rng)}" '
            f'forcerange="{fmt_numbers((-tau, tau))}"/>'
        )
    lines.append("  </actuator>")
    return "\n".join(lines) + "\n"


def go2_keyframe_xml(base_height: float | None = None, extra_qpos: Sequence[float] = ()) -> str:
    """The ``<keyframe>`` block with key ``stand``: the standing pose at the origin.

    Args:
        base_height: Trunk height, m; default :func:`legged_standing_height`.
        extra_qpos: qpos of any joints the scene has before the robot's (normally none).
    """
    if base_height is None:
        base_height = legged_standing_height()
    positive("base_height", base_height)
    qpos = (*extra_qpos, 0.0, 0.0, float(base_height), 1.0, 0.0, 0.0, 0.0, *C.STANDING_LEG_QPOS)
    return (
        f'  <keyframe>\n    <key name="stand" qpos="{fmt_numbers(qpos)}" '
        f'ctrl="{fmt_numbers(C.STANDING_LEG_QPOS)}"/>\n  </keyframe>\n'
    )
