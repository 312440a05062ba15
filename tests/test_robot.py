"""Tests of the Go2 model, the scene builder and the kinematic body."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from pcbf_gym.config import ConfigError, from_dict
from pcbf_gym.envs.scene_xml import scene_xml
from pcbf_gym.robots import (
    FOOTPRINT_HALF_EXTENTS,
    FOOTPRINT_OFFSET_B,
    KinematicBody,
    KinematicBodyConfig,
    arc_step,
    go2_body_xml,
    in_collision,
)
from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.go2_model import collision_box_b

OBSTACLES = (
    '<geom name="box" type="box" size="0.5 0.75 1" pos="3 0 1" contype="1" conaffinity="1"/>'
    '<geom name="cyl" type="cylinder" size="0.5 1" pos="-3 2 1" contype="1" conaffinity="1"/>'
)


def make(config: KinematicBodyConfig | None = None, world: str = OBSTACLES):
    body = KinematicBody(config)
    model = mujoco.MjModel.from_xml_string(scene_xml(world, body.xml(), goal=(5.0, 5.0)))
    data = mujoco.MjData(model)
    body.bind(model, data)
    body.reset((0.0, 0.0, 0.0))
    return body, model, data


@pytest.fixture(scope="module")
def scene():
    return make()


# ----------------------------------------------------------------------- model
def test_model_compiles_with_mass_and_leg_order(scene):
    _, model, _ = scene
    assert mujoco.mj_getTotalmass(model) == pytest.approx(15.0, abs=0.5)
    hips = [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"go2_{leg}_hip")
        for leg in ("FR", "FL", "RR", "RL")
    ]
    assert min(hips) > 0 and hips == sorted(hips)
    for leg in C.LEG_NAMES:
        for part in ("thigh", "calf"):
            assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"go2_{leg}_{part}") > 0
    assert model.nq == 3 and model.nv == 3
    kinds = [model.jnt_type[model.joint(f"go2_{s}").id] for s in ("x", "y", "yaw")]
    assert kinds == [
        mujoco.mjtJoint.mjJNT_SLIDE,
        mujoco.mjtJoint.mjJNT_SLIDE,
        mujoco.mjtJoint.mjJNT_HINGE,
    ]
    assert model.vis.global_.offwidth >= 640 and model.vis.global_.offheight >= 480
    for cam in ("chase", "top"):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, cam) >= 0
    for site in ("lidar", "imu", "goal"):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0


def test_standing_pose_feet_and_sites(scene):
    body, model, data = scene
    body.reset((0.0, 0.0, 0.0))
    _, thigh, calf = C.STANDING_JOINT_ANGLES
    for leg in C.LEG_NAMES:
        sx, sy = C.LEG_SIGNS[leg]
        hip = np.array([sx * C.HIP_OFFSET[0], sy * C.HIP_OFFSET[1], 0.0])
        t0 = hip + np.array([0.0, sy * C.THIGH_OFFSET[1], 0.0])
        knee = t0 + 0.213 * np.array([-math.sin(thigh), 0.0, -math.cos(thigh)])
        a = thigh + calf
        fx, _, fz = C.FOOT_POS
        foot = knee + np.array(
            [fx * math.cos(a) + fz * math.sin(a), 0.0, -fx * math.sin(a) + fz * math.cos(a)]
        )
        gid = model.geom(f"go2_{leg}_foot").id
        np.testing.assert_allclose(data.geom_xpos[gid], foot + np.array([0, 0, 0.27]), atol=1e-9)
    np.testing.assert_allclose(data.site_xpos[model.site("lidar").id], [0, 0, 0.52], atol=1e-12)
    np.testing.assert_allclose(
        data.site_xpos[model.site("imu").id], np.add(C.IMU_POS, [0, 0, 0.27]), atol=1e-12
    )


def _world_half_extents(model, data, g) -> np.ndarray:
    """Exact half-extents of geom g's world AABB (box, sphere, cylinder)."""
    rot = data.geom_xmat[g].reshape(3, 3)
    size = model.geom_size[g]
    kind = model.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return np.abs(rot) @ size
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return np.full(3, size[0])
    assert kind == mujoco.mjtGeom.mjGEOM_CYLINDER
    axis = rot[:, 2]
    return size[1] * np.abs(axis) + size[0] * np.sqrt(np.clip(1 - axis**2, 0, None))


def test_footprint_box_encloses_visual_geoms(scene):
    body, model, data = scene
    body.reset((0.0, 0.0, 0.0))
    box = body.collision_geom_id
    lo = np.full(3, np.inf)
    hi = -lo
    for g in body.geom_ids:
        if g == box or model.geom_group[g] != 2:
            continue
        e = _world_half_extents(model, data, g)
        lo, hi = np.minimum(lo, data.geom_xpos[g] - e), np.maximum(hi, data.geom_xpos[g] + e)
    half, center = np.array(FOOTPRINT_HALF_EXTENTS), np.array(FOOTPRINT_OFFSET_B)
    assert np.all(center - half <= lo[:2] + 1e-12) and np.all(hi[:2] <= center + half + 1e-12)
    np.testing.assert_allclose(center - half, lo[:2], atol=2e-4)  # tight, up to rounding
    np.testing.assert_allclose(half * 2, [0.71, 0.33], atol=0.02)
    np.testing.assert_allclose(data.geom_xpos[box][:2], center, atol=1e-12)
    np.testing.assert_allclose(model.geom_size[box][:2], half, atol=1e-12)
    bottom = data.geom_xpos[box][2] - model.geom_size[box][2]
    top = data.geom_xpos[box][2] + model.geom_size[box][2]
    assert bottom == pytest.approx(C.DEFAULT_FLOOR_CLEARANCE)
    assert top == pytest.approx(0.27 + 0.06)  # the head cylinder's top
    assert body.footprint.half_extents == FOOTPRINT_HALF_EXTENTS


def test_geom_groups_and_collision_bits(scene):
    body, model, _ = scene
    box = body.collision_geom_id
    for g in body.geom_ids:
        bits = (model.geom_group[g], model.geom_contype[g], model.geom_conaffinity[g])
        assert bits == ((3, 2, 1) if g == box else (2, 0, 0))
    floor = model.geom("floor").id
    assert (model.geom_contype[floor], model.geom_conaffinity[floor]) == (4, 4)
    assert len(body.geom_ids) == model.ngeom - 3  # all but floor and the two obstacles


def test_collision_box_height_follows_standing_height():
    half, center = collision_box_b(0.35, 0.02)
    assert center[2] - half[2] == pytest.approx(-0.35 + 0.02)
    with pytest.raises(ValueError, match="floor_clearance"):
        collision_box_b(0.27, -0.1)


# --------------------------------------------------------------- integration
def _rk4_steps(f, s, duration, n):
    """``n`` classical Runge-Kutta steps of ``ds/dt = f(s)`` over ``duration``."""
    h = duration / n
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + h / 2 * k1)
        k3 = f(s + h / 2 * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def _rk4(pose, v, duration, n=4000):
    def f(s):
        c, sn = math.cos(s[2]), math.sin(s[2])
        return np.array([c * v[0] - sn * v[1], sn * v[0] + c * v[1], v[2]])

    return _rk4_steps(f, np.array(pose, float), duration, n)


def _angle_diff(a, b):
    return (a - b + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize(
    "v",
    [
        (1.0, 0.0, 0.0),
        (0.7, -0.4, 0.0),
        (0.5, 0.3, 1e-12),
        (0.5, 0.3, -3e-6),
        (0.8, 0.2, 1.5),
        (-0.3, 0.9, -2.7),
        (0.0, 0.0, 2.0),
    ],
)
def test_arc_step_matches_fine_integration(v):
    pose = (0.3, -1.2, 2.9)
    for duration in (0.1, 1.7):
        exact = arc_step(pose, v, duration)
        ref = _rk4(pose, v, duration)
        np.testing.assert_allclose(exact[:2], ref[:2], atol=1e-10)
        assert abs(_angle_diff(exact[2], ref[2])) < 1e-10
        assert -math.pi <= exact[2] < math.pi


def test_apply_writes_pose_to_mujoco(scene):
    body, model, data = scene
    body.reset((-1.0, 0.5, 3.0))
    expect = np.array([-1.0, 0.5, 3.0])
    for cmd in [(0.5, 0.1, 0.4), (0.2, -0.3, -1.0), (0.0, 0.0, 2.0)]:
        body.apply(cmd, 0.1)
        expect = arc_step(expect, cmd, 0.1)
        np.testing.assert_allclose(body.pose, expect, atol=1e-12)
        np.testing.assert_allclose(body.velocity_b, cmd, atol=0)
    root = model.body("go2").id
    x, y, yaw = body.pose
    np.testing.assert_allclose(data.xpos[root], [x, y, 0.27], atol=1e-12)
    rot = data.xmat[root].reshape(3, 3)
    np.testing.assert_allclose(rot[:2, 0], [math.cos(yaw), math.sin(yaw)], atol=1e-12)


def test_lag_converges_with_time_constant():
    tau = 0.2
    body, _, _ = make(KinematicBodyConfig(tau=tau, lag_substep=0.001))
    cmd = np.array([1.0, -0.5, 0.8])
    body.apply(cmd, tau)
    np.testing.assert_allclose(body.velocity_b, cmd * (1 - math.exp(-1)), atol=1e-12)
    body.apply(cmd, 10 * tau)
    np.testing.assert_allclose(body.velocity_b, cmd * (1 - math.exp(-11)), atol=1e-12)


def _rk4_lagged(stages, tau, n=5000):
    """Fine RK4 of the coupled motion + first-order-lag ODE; state (x, y, yaw, v)."""
    s = np.zeros(6)
    for cmd, duration in stages:

        def f(s, cmd=cmd):
            c, sn = math.cos(s[2]), math.sin(s[2])
            v = s[3:]
            return np.concatenate(
                [[c * v[0] - sn * v[1], sn * v[0] + c * v[1], v[2]], (cmd - v) / tau]
            )

        s = _rk4_steps(f, s, duration, n)
    return s


@pytest.mark.parametrize("substep, atol", [(0.001, 2e-7), (0.01, 2e-5)])
def test_lag_pose_matches_fine_integration(substep, atol):
    # the second command is not parallel to the lagged velocity: the path is no arc
    tau = 0.2
    stages = [(np.array([1.0, 0.0, 0.0]), 0.3), (np.array([-0.2, 0.6, -1.5]), 0.5)]
    body, _, _ = make(KinematicBodyConfig(tau=tau, lag_substep=substep))
    for cmd, duration in stages:
        body.apply(cmd, duration)
    ref = _rk4_lagged(stages, tau)
    np.testing.assert_allclose(body.pose, ref[:3], atol=atol)
    np.testing.assert_allclose(body.velocity_b, ref[3:], atol=1e-12)


def test_command_noise_statistics_and_determinism():
    std = np.array([0.1, 0.2, 0.05])
    body, _, _ = make(KinematicBodyConfig(noise_std=tuple(std)))
    cmd = np.array([0.5, -0.2, 0.3])
    rng = np.random.default_rng(123)
    n = 4000
    err = np.empty((n, 3))
    for i in range(n):
        body.apply(cmd, 0.1, rng)
        err[i] = body.velocity_b - cmd
    assert np.all(np.abs(err.mean(axis=0)) < 4 * std / math.sqrt(n))
    np.testing.assert_allclose(err.std(axis=0), std, rtol=0.05)
    with pytest.raises(ValueError, match="rng"):
        body.apply(cmd, 0.1)
    poses = []
    for _ in range(2):
        body.reset((0.0, 0.0, 0.0))
        r = np.random.default_rng(7)
        for _ in range(5):
            body.apply(cmd, 0.1, r)
        poses.append(body.pose)
    np.testing.assert_array_equal(poses[0], poses[1])


# ------------------------------------------------------------------ collision
def test_collision_exactly_at_contact_with_box(scene):
    body, _, _ = scene
    hx, hy = FOOTPRINT_HALF_EXTENTS
    ox, _ = FOOTPRINT_OFFSET_B
    face = 3.0 - 0.5  # the box's -x face
    for gap, hit in ((1e-3, False), (-1e-3, True)):
        body.reset((face - gap - hx - ox, 0.0, 0.0))
        assert body.in_collision() is hit
    # rotated by +90 deg: the robot's right side (-y_b) now faces +x
    for gap, hit in ((1e-3, False), (-1e-3, True)):
        body.reset((face - gap - hy, 0.0, math.pi / 2))
        assert body.in_collision() is hit


def test_collision_with_cylinder(scene):
    body, _, _ = scene
    hx, _ = FOOTPRINT_HALF_EXTENTS
    ox, _ = FOOTPRINT_OFFSET_B
    # robot behind the cylinder (centre (-3, 2), r 0.5), facing -x, offset along y = 2
    for gap, hit in ((1e-3, False), (-1e-3, True)):
        body.reset((-3.0 + 0.5 + gap + hx + ox, 2.0, math.pi))
        assert body.in_collision() is hit


def test_never_collides_with_floor_and_helper(scene):
    body, model, data = scene
    body.reset((0.0, 0.0, 0.7))
    assert data.ncon == 0 and not body.in_collision()
    assert not in_collision(model, data, body.geom_ids)
    body.reset((2.6 - FOOTPRINT_HALF_EXTENTS[0], 0.0, 0.0))
    assert in_collision(model, data, body.geom_ids)
    with pytest.raises(ValueError, match="robot_geom_ids"):
        in_collision(model, data, [model.ngeom])


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"tau": -0.1}, "tau"),
        ({"noise_std": (0.1, -0.1, 0.0)}, "noise_std"),
        ({"lag_substep": 0.0}, "lag_substep"),
        ({"standing_height": 0.0}, "standing_height"),
        ({"lidar_pos_b": (0.0, 0.0)}, "lidar_pos_b"),
        ({"name": "bad name"}, "name"),
    ],
)
def test_bad_body_config(overrides, key):
    with pytest.raises(ConfigError, match=key):
        from_dict(KinematicBodyConfig, overrides)


def test_config_from_dict_and_unknown_key():
    cfg = from_dict(KinematicBodyConfig, {"tau": 1, "noise_std": [0, 0.1, 0]})
    assert cfg.tau == 1.0 and cfg.noise_std == (0.0, 0.1, 0.0)
    with pytest.raises(ConfigError, match="unknown"):
        from_dict(KinematicBodyConfig, {"taus": 0.1})


def test_bad_inputs(scene):
    body, _, _ = scene
    with pytest.raises(ValueError, match="command_b"):
        body.apply((1.0, 0.0), 0.1)
    with pytest.raises(ValueError, match="command_b"):
        body.apply((1.0, np.nan, 0.0), 0.1)
    with pytest.raises(ValueError, match="duration"):
        body.apply((1.0, 0.0, 0.0), -0.1)
    with pytest.raises(ValueError, match="pose"):
        body.reset((0.0, 0.0))
    with pytest.raises(ValueError, match="dt"):
        arc_step((0, 0, 0), (1, 0, 0), math.inf)
    with pytest.raises(RuntimeError, match="bind"):
        KinematicBody().reset((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="mode"):
        go2_body_xml(mode="wheeled")
    with pytest.raises(ValueError, match="offscreen"):
        scene_xml("", go2_body_xml(), offscreen_size=(320, 240))
    with pytest.raises(ValueError, match="goal"):
        scene_xml("", go2_body_xml(), goal=(1.0,))
