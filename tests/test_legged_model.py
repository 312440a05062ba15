"""The 12-joint legged Go2 model (issue 7, part 1): figures, joints, motors, standing."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from pcbf_gym.envs.scene_xml import scene_xml
from pcbf_gym.robots import go2_constants as C
from pcbf_gym.robots.go2_mjcf import go2_actuators_xml, go2_body_xml, go2_keyframe_xml
from pcbf_gym.robots.go2_model import JOINT_RANGES, TORQUE_LIMITS, PDGains, legged_standing_height


def _model(gains: PDGains | None = None, timestep: float = 0.005) -> mujoco.MjModel:
    xml = scene_xml(
        "",
        go2_body_xml(mode="legged"),
        extra_xml=go2_actuators_xml(gains=gains) + go2_keyframe_xml(),
        timestep=timestep,
    )
    return mujoco.MjModel.from_xml_string(xml)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return _model()


def test_masses_match_the_figures(model):
    root = model.body("go2").id
    parts = C.TRUNK_MASS + 4 * (C.HIP_MASS + C.THIGH_MASS + C.CALF_MASS)
    assert model.body_subtreemass[root] == pytest.approx(parts, abs=1e-9)
    assert parts == pytest.approx(C.NOMINAL_TOTAL_MASS, abs=0.3)
    assert model.body_mass[root] == pytest.approx(C.TRUNK_MASS)
    for leg in C.LEG_NAMES:
        for part, mass in (("hip", C.HIP_MASS), ("thigh", C.THIGH_MASS), ("calf", C.CALF_MASS)):
            assert model.body(f"go2_{leg}_{part}").mass[0] == pytest.approx(mass)


def test_joints_ranges_and_dynamics(model):
    assert model.nq == 7 + 12 and model.nv == 6 + 12 and model.nu == 12
    assert model.jnt_type[model.joint("go2_root").id] == mujoco.mjtJoint.mjJNT_FREE
    for name, rng in zip(C.JOINT_NAMES, JOINT_RANGES, strict=True):
        j = model.joint(f"go2_{name}")
        np.testing.assert_allclose(j.range, rng)
        assert j.limited[0] == 1
        assert model.dof_damping[j.dofadr[0]] == pytest.approx(C.JOINT_DAMPING)
        assert model.dof_armature[j.dofadr[0]] == pytest.approx(C.JOINT_ARMATURE)
        assert model.dof_frictionloss[j.dofadr[0]] == pytest.approx(C.JOINT_FRICTIONLOSS)
        axis = (1, 0, 0) if name.endswith("hip") else (0, 1, 0)
        np.testing.assert_allclose(j.axis, axis)
    # front thighs and rear thighs differ (go2_facts.md)
    assert JOINT_RANGES[1] == C.THIGH_JOINT_RANGE_FRONT
    assert JOINT_RANGES[7] == C.THIGH_JOINT_RANGE_REAR


def test_motors_are_pd_position_actuators_with_torque_limits(model):
    gains = PDGains()
    for k, (name, rng, tau) in enumerate(
        zip(C.JOINT_NAMES, JOINT_RANGES, TORQUE_LIMITS, strict=True)
    ):
        a = model.actuator(f"go2_{name}")
        assert a.trnid[0] == model.joint(f"go2_{name}").id
        np.testing.assert_allclose(a.ctrlrange, rng)
        np.testing.assert_allclose(a.forcerange, (-tau, tau))
        assert a.gainprm[0] == pytest.approx(gains.kp)
        assert a.biasprm[1] == pytest.approx(-gains.kp) and a.biasprm[2] == pytest.approx(-gains.kd)
        assert k == a.id
    # the torque a motor applies: kp (target - q) - kd qdot, clipped
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    d.ctrl[2] = JOINT_RANGES[2][1]  # FR knee pushed to its upper limit: large error
    mujoco.mj_forward(model, d)
    want = np.clip(gains.kp * (d.ctrl[2] - d.qpos[7 + 2]), -TORQUE_LIMITS[2], TORQUE_LIMITS[2])
    assert d.actuator_force[2] == pytest.approx(want)


def test_feet_touch_only_the_floor(model):
    for leg in C.LEG_NAMES:
        g = model.geom(f"go2_{leg}_foot")
        assert (g.contype[0], g.conaffinity[0]) == (4, 0)
        assert g.friction[0] == pytest.approx(C.FOOT_FRICTION)
    floor = model.geom("floor")
    assert floor.conaffinity[0] & 4
    # the obstacle-collision box is the kinematic body's, fixed to the trunk
    box = model.geom("go2_collision")
    assert box.bodyid[0] == model.body("go2").id and (box.contype[0], box.conaffinity[0]) == (2, 1)


def test_keyframe_stands_on_the_feet(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    mujoco.mj_forward(model, d)
    np.testing.assert_allclose(d.qpos[7:], C.STANDING_LEG_QPOS)
    np.testing.assert_allclose(d.ctrl, C.STANDING_LEG_QPOS)
    assert d.qpos[2] == pytest.approx(legged_standing_height())
    feet = [d.geom(f"go2_{leg}_foot") for leg in C.LEG_NAMES]
    bottoms = [f.xpos[2] - C.FOOT_RADIUS for f in feet]
    np.testing.assert_allclose(bottoms, 0.0, atol=1e-4)


def test_standing_pose_holds_for_ten_seconds(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    heights, tilts = [], []
    for _ in range(int(10.0 / model.opt.timestep)):
        mujoco.mj_step(model, d)
        heights.append(d.qpos[2])
        up_z = 1.0 - 2.0 * (d.qpos[4] ** 2 + d.qpos[5] ** 2)  # body z axis . world z
        tilts.append(math.degrees(math.acos(min(1.0, up_z))))
    assert min(heights) > 0.24 and max(tilts) < 3.0
    assert np.hypot(*d.qpos[:2]) < 0.08  # creeps a few cm at most
    assert np.abs(d.qvel).max() < 0.05  # and has come to rest


def test_bad_gains_and_heights():
    with pytest.raises(ValueError, match="kp"):
        PDGains(kp=0.0)
    with pytest.raises(ValueError, match="kd"):
        PDGains(kd=-1.0)
    with pytest.raises(ValueError, match="base_height"):
        go2_keyframe_xml(base_height=math.nan)
    with pytest.raises(ValueError, match="name"):
        go2_actuators_xml(name="bad name")
    with pytest.raises(ValueError, match="mode"):
        go2_body_xml(mode="wheeled")


def test_legged_model_renders():
    model = _model()
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    mujoco.mj_forward(model, d)
    with mujoco.Renderer(model, 240, 320) as r:
        r.update_scene(d, camera="chase")
        img = r.render()
    assert img.shape == (240, 320, 3) and img.std() > 5
