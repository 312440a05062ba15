"""Tests of the ray-cast LiDAR against analytic ranges."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from pcbf_gym.config import ConfigError, from_dict
from pcbf_gym.envs.scene_xml import scene_xml
from pcbf_gym.robots import KinematicBody, KinematicBodyConfig
from pcbf_gym.sensors import Lidar, LidarConfig, ray_directions_s

MOUNT = 0.25
BOX = ((3.0, 0.5), (0.5, 1.0))  # centre (x, y), half-sizes (x, y); tall: z in [0, 2]
CYL = ((-1.0, -3.0), 0.5)  # centre (x, y), radius


def obstacles_xml(box=BOX, cyl=CYL) -> str:
    (bx, by), (hx, hy) = box
    (cx, cy), r = cyl
    return (
        f'<geom name="box" type="box" size="{hx} {hy} 1" pos="{bx} {by} 1"/>'
        f'<geom name="cyl" type="cylinder" size="{r} 1" pos="{cx} {cy} 1"/>'
    )


def make(world: str = "", lidar: LidarConfig | None = None, body_cfg=None, pose=(0, 0, 0)):
    body = KinematicBody(body_cfg)
    model = mujoco.MjModel.from_xml_string(scene_xml(world, body.xml()))
    data = mujoco.MjData(model)
    body.bind(model, data)
    body.reset(pose)
    sensor = Lidar(lidar)
    sensor.bind(model, data)
    return body, sensor, model, data


def ray_box_2d(o, d, center, half):
    """Distance along unit 2D ray (o, d) to an axis-aligned rectangle; inf if none."""
    t0, t1 = -math.inf, math.inf
    for k in range(2):
        lo, hi = center[k] - half[k], center[k] + half[k]
        if abs(d[k]) < 1e-15:
            if not lo <= o[k] <= hi:
                return math.inf
            continue
        a, b = (lo - o[k]) / d[k], (hi - o[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    return t0 if t1 >= max(t0, 0.0) and t0 >= 0 else math.inf


def ray_circle_2d(o, d, center, r):
    oc = np.asarray(o) - center
    b = oc @ d
    disc = b * b - (oc @ oc - r * r)
    if disc < 0:
        return math.inf
    t = -b - math.sqrt(disc)
    return t if t >= 0 else math.inf


def analytic_ranges(pose, n_rays=1024, box=BOX, cyl=CYL, mount_xy=(0.0, 0.0)):
    x, y, yaw = pose
    mx, my = mount_xy
    o = np.array(
        [x + math.cos(yaw) * mx - math.sin(yaw) * my, y + math.sin(yaw) * mx + math.cos(yaw) * my]
    )
    az = -math.pi + 2 * math.pi * np.arange(n_rays) / n_rays + yaw
    out = np.empty(n_rays)
    for i, a in enumerate(az):
        d = np.array([math.cos(a), math.sin(a)])
        out[i] = min(
            ray_box_2d(o, d, np.array(box[0]), box[1]),
            ray_circle_2d(o, d, np.array(cyl[0]), cyl[1]),
        )
    return out


@pytest.fixture(scope="module")
def world():
    return make(obstacles_xml())


# ----------------------------------------------------------------- geometry
@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.4, -0.7, 0.9), (-1.5, 0.3, -2.6)])
def test_ranges_match_box_and_cylinder(world, pose):
    body, lidar, _, _ = world
    body.reset(pose)
    scan = lidar.scan()
    expect = analytic_ranges(pose)
    hit = np.isfinite(expect)
    assert hit.sum() > 50
    np.testing.assert_array_equal(scan.valid, hit)
    np.testing.assert_allclose(scan.ranges[hit], expect[hit], atol=1e-4)
    assert np.all(scan.ranges[~hit] == -1.0)
    # points are range * direction from the mount, body frame, z = mount height
    pts = scan.hits_b()
    assert pts.dtype == np.float32 and pts.shape == (hit.sum(), 3)
    np.testing.assert_allclose(pts[:, 2], MOUNT, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(pts[:, :2], axis=1), scan.ranges[hit], atol=1e-5)


def test_known_points_in_body_frame(world):
    body, lidar, _, _ = world
    # robot at (1, 0.5) facing +x: the ray straight ahead (index 512) hits the box's
    # -x face at x = 2.5 -> body-frame point (1.5, 0, 0.25)
    body.reset((1.0, 0.5, 0.0))
    scan = lidar.scan()
    np.testing.assert_allclose(scan.points_b[512], [1.5, 0.0, MOUNT], atol=1e-5)
    assert scan.geom_id[512] == lidar._model.geom("box").id
    # facing -y from (-1, -1): straight ahead is the cylinder's near side at y = -2.5
    body.reset((-1.0, -1.0, -math.pi / 2))
    scan = lidar.scan()
    np.testing.assert_allclose(scan.points_b[512], [1.5, 0.0, MOUNT], atol=1e-5)
    assert scan.geom_id[512] == lidar._model.geom("cyl").id
    # facing +y from (1.5, 0.5): the box face is to the robot's right, ray index 256
    # (azimuth -90 deg), 1 m away
    body.reset((1.5, 0.5, math.pi / 2))
    scan = lidar.scan()
    np.testing.assert_allclose(scan.points_b[256], [0.0, -1.0, MOUNT], atol=1e-5)


def _rotate_world(pose_t, box=BOX, cyl=CYL):
    """Apply the planar rigid motion pose_t = (x, y, yaw) to the obstacles (as geoms)."""
    x, y, yaw = pose_t
    c, s = math.cos(yaw), math.sin(yaw)

    def move(p):
        return (x + c * p[0] - s * p[1], y + s * p[0] + c * p[1])

    (bx, by), (hx, hy) = box
    (cx, cy), r = cyl
    q = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
    bxw, byw = move((bx, by))
    cxw, cyw = move((cx, cy))
    return (
        f'<geom type="box" size="{hx} {hy} 1" pos="{bxw!r} {byw!r} 1" '
        f'quat="{q[0]!r} 0 0 {q[3]!r}"/>'
        f'<geom type="cylinder" size="{r} 1" pos="{cxw!r} {cyw!r} 1"/>'
    )


def test_body_frame_scan_invariant_under_rigid_motion():
    _, lidar_a, _, _ = make(obstacles_xml())
    scan_a = lidar_a.scan()
    pose = (1.3, -0.8, 2 * math.pi * 100 / 1024)  # a whole number of ray steps
    _, lidar_b, _, _ = make(_rotate_world(pose), pose=pose)
    scan_b = lidar_b.scan()
    np.testing.assert_array_equal(scan_a.valid, scan_b.valid)
    np.testing.assert_allclose(scan_a.points_b, scan_b.points_b, atol=1e-5)


# ------------------------------------------------------------ robot exclusion
def test_robot_geoms_never_seen_from_inside_its_box():
    cfg = LidarConfig(
        mode="multi", n_rays=256, channels=9, vertical_fov=(-80.0, 80.0), z_min_b=None
    )
    body_cfg = KinematicBodyConfig(lidar_pos_b=(0.0, 0.0, 0.0))  # inside the collision box
    body, lidar, model, _ = make(obstacles_xml(), cfg, body_cfg)
    robot = set(body.geom_ids.tolist())
    for pose in [(0.0, 0.0, 0.0), (0.5, 0.2, 1.0)]:
        body.reset(pose)
        scan = lidar.scan()
        assert not robot & set(scan.geom_id[scan.valid].tolist())
        # the horizontal channel still sees the obstacles at their analytic ranges
        mid = scan.ranges.reshape(9, 256)[4]
        expect = analytic_ranges(pose, 256)
        hit = np.isfinite(expect)
        np.testing.assert_allclose(mid[hit], expect[hit], atol=1e-4)
    # the same rays with every geom group enabled do hit the legs (the test bites)
    seen_all = Lidar(LidarConfig(**{**cfg.__dict__, "geomgroup": (1,) * 6}))
    seen_all.bind(model, lidar._data)
    scan = seen_all.scan()
    assert robot & set(scan.geom_id[scan.valid].tolist())


# ---------------------------------------------------------- misses and ground
def test_misses_are_minus_one_and_invalid():
    _, lidar, _, _ = make("")
    scan = lidar.scan()
    assert scan.ranges.shape == (1024,) and scan.ranges.dtype == np.float32
    assert scan.points_b.shape == (1024, 3) and scan.valid.dtype == bool
    assert np.all(scan.ranges == -1.0) and not scan.valid.any()
    assert scan.hits_b().shape == (0, 3) and np.all(scan.points_b == 0)
    assert np.all(scan.geom_id == -1) and scan.num_hits == 0
    # misses are not invalid: the rays saw free space
    assert scan.invalid.shape == (1024,) and scan.invalid.dtype == bool
    assert not scan.invalid.any() and scan.invalid_fraction == 0.0


def test_range_limits():
    world = obstacles_xml()
    _, lidar, _, _ = make(world, LidarConfig(range_max=2.0))
    assert not lidar.scan().valid.any()  # the nearest obstacle is 2.5 m away
    _, lidar, _, _ = make(world, LidarConfig(range_min=2.6))
    scan = lidar.scan()
    assert scan.valid.any() and scan.ranges[scan.valid].min() >= 2.6
    # returns nearer than range_min are the blind zone: invalid, not misses
    expect = analytic_ranges((0.0, 0.0, 0.0))
    near = expect < 2.6 - 1e-3
    assert near.any() and scan.invalid[near].all() and not scan.valid[near].any()
    assert not scan.invalid[expect > 2.6 + 1e-3].any()
    assert np.all(scan.ranges[near] == -1.0) and np.all(scan.geom_id[near] == -1)


def test_multi_channel_removes_ground():
    world = obstacles_xml()
    keep = LidarConfig(mode="multi", n_rays=360, z_min_b=None)
    _, lidar, model, _ = make(world, keep)
    scan = lidar.scan()
    floor = model.geom("floor").id
    on_floor = scan.valid & (scan.geom_id == floor)
    assert on_floor.sum() > 100
    np.testing.assert_allclose(scan.points_b[on_floor, 2], -0.27, atol=1e-5)
    _, lidar, _, _ = make(world, LidarConfig(mode="multi", n_rays=360))  # z_min_b = -0.2
    removed = lidar.scan()
    assert not np.any(removed.valid & (removed.geom_id == floor))
    assert np.all(removed.points_b[removed.valid, 2] >= -0.2)
    # obstacle returns survive unless they are that low too (the foot of an obstacle)
    high = scan.points_b[:, 2] >= -0.2
    np.testing.assert_array_equal(removed.valid, scan.valid & ~on_floor & high)
    assert not removed.invalid.any()  # a removed ground return is a miss, not invalid
    assert (removed.valid & (scan.geom_id != floor)).sum() > 0.9 * (scan.valid & ~on_floor).sum()
    # channel-major layout: channel k has elevation vertical_fov[0] + k * 2 deg
    dirs = ray_directions_s(keep).reshape(16, 360, 3)
    np.testing.assert_allclose(np.degrees(np.arcsin(dirs[:, 0, 2])), np.linspace(-15, 15, 16))


# ------------------------------------------------------------- noise, dropout
def test_noise_and_dropout_statistics():
    world = obstacles_xml()
    expect = analytic_ranges((0.0, 0.0, 0.0))
    hit = np.isfinite(expect)
    _, lidar, _, _ = make(world, LidarConfig(range_noise_std=0.02))
    rng = np.random.default_rng(0)
    err = np.concatenate([lidar.scan(rng).ranges[hit] - expect[hit] for _ in range(40)])
    assert abs(err.mean()) < 4 * 0.02 / math.sqrt(err.size)
    assert err.std() == pytest.approx(0.02, rel=0.05)
    _, lidar, _, _ = make(world, LidarConfig(dropout_prob=0.3))
    kept = np.mean([lidar.scan(rng).valid[hit].mean() for _ in range(40)])
    assert kept == pytest.approx(0.7, abs=0.01)
    scan = lidar.scan(rng)
    assert np.all(scan.ranges[~scan.valid] == -1.0)
    # dropout hits every ray, hits and misses alike; a dropped ray is invalid
    assert not np.any(scan.valid & scan.invalid)
    np.testing.assert_array_equal(scan.invalid[hit], ~scan.valid[hit])
    assert scan.invalid[~hit].mean() == pytest.approx(0.3, abs=0.1)
    assert scan.invalid_fraction == pytest.approx(0.3, abs=0.05)
    _, blind, _, _ = make(world, LidarConfig(dropout_prob=1.0))
    scan = blind.scan(rng)
    assert scan.invalid.all() and scan.invalid_fraction == 1.0 and scan.num_hits == 0
    # seeded determinism
    a = lidar.scan(np.random.default_rng(5))
    b = lidar.scan(np.random.default_rng(5))
    np.testing.assert_array_equal(a.ranges, b.ranges)
    with pytest.raises(ValueError, match="rng"):
        lidar.scan()


def test_scans_do_not_alias(world):
    body, lidar, _, _ = world
    body.reset((0.0, 0.0, 0.0))
    first = lidar.scan()
    saved = first.ranges.copy()
    body.reset((0.7, 0.0, 0.4))
    lidar.scan()
    np.testing.assert_array_equal(first.ranges, saved)


# -------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"mode": "sweep"}, "mode"),
        ({"n_rays": 0}, "n_rays"),
        ({"n_rays": 10.5}, "n_rays"),
        ({"horizontal_fov": (0, 400)}, "horizontal_fov"),
        ({"channels": 0}, "channels"),
        ({"vertical_fov": (10, -10)}, "vertical_fov"),
        ({"range_min": -0.1}, "range_min"),
        ({"range_max": 0.01}, "range_max"),
        ({"range_noise_std": -1}, "range_noise_std"),
        ({"dropout_prob": 1.5}, "dropout_prob"),
        ({"geomgroup": (1, 1, 0)}, "geomgroup"),
        ({"z_min_b": math.nan}, "z_min_b"),
        ({"site": ""}, "site"),
        ({"beams": 3}, "unknown"),
    ],
)
def test_bad_config(overrides, key):
    with pytest.raises(ConfigError, match=key):
        from_dict(LidarConfig, overrides)


def test_bind_and_scan_errors():
    body = KinematicBody()
    model = mujoco.MjModel.from_xml_string(scene_xml("", body.xml()))
    data = mujoco.MjData(model)
    with pytest.raises(RuntimeError, match="bind"):
        Lidar().scan()
    with pytest.raises(ValueError, match="no site"):
        Lidar(LidarConfig(site="nope")).bind(model, data)
    with pytest.raises(ValueError, match="no body"):
        Lidar().bind(model, data, body="nope")


def test_partial_fov_includes_both_ends():
    dirs = ray_directions_s(LidarConfig(n_rays=3, horizontal_fov=(-90, 90)))
    np.testing.assert_allclose(dirs, [[0, -1, 0], [1, 0, 0], [0, 1, 0]], atol=1e-15)
    full = ray_directions_s(LidarConfig(n_rays=4))
    np.testing.assert_allclose(full[:, :2], [[-1, 0], [0, -1], [1, 0], [0, 1]], atol=1e-15)
