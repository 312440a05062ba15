"""The deployed filter's core: timing, every bad input, the transform, and agreement with
the library's own filter on simulator scans."""

from __future__ import annotations

import itertools
import math
import struct
from dataclasses import replace as dc_replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import pcbf_gym  # noqa: F401
from pcbf_gym.config import ConfigError, load_yaml
from pcbf_gym.deploy.config import NodeConfig
from pcbf_gym.deploy.core import CODES, CoreStatus, FilterCore
from pcbf_gym.deploy.pointcloud2 import CloudBuffer, CloudError, Field, decode_xyz, encode_xyz
from pcbf_gym.wrappers import VesselSafetyFilter

ROOT = Path(__file__).resolve().parents[1]
GO = (0.8, 0.0, 0.0)


def _wall(x=1.5, n=41):
    return np.array([[x, y, 0.0] for y in np.linspace(-1.5, 1.5, n)])


def _core(**kw):
    kw.setdefault("frame_id", "lidar")
    return FilterCore(**kw)


def _moving_core(**kw):
    core = _core(**kw)
    _u, s = core.step(_wall(), 0.0, GO, 0.0, frame="lidar")
    assert s.moving, s
    return core


# ---------------------------------------------------------------- timing
def test_stale_scan_after_stale_periods_scan_periods():
    core = _core(scan_period=0.1, command_timeout=10.0)
    core.step(_wall(), 0.0, GO, 0.0, frame="lidar")
    u, s = core.step(None, None, None, 0.2)
    assert s.moving and u[0] > 0 and s.scan_age == pytest.approx(0.2)
    u, s = core.step(None, None, None, 0.2001)
    assert s.code == "stale_scan" and "0.200 s old (> 0.2 s)" in s.detail
    np.testing.assert_array_equal(u, 0.0)
    assert math.isnan(s.h)
    u, s = core.step(_wall(), 0.25, None, 0.26, frame="lidar")  # a fresh scan resumes
    assert s.moving and u[0] > 0


def test_stale_command_after_timeout_and_resume():
    core = _core(command_timeout=0.5)
    core.step(_wall(), 0.0, GO, 0.0, frame="lidar")
    for t in (0.1, 0.2, 0.3, 0.4, 0.5):
        _, s = core.step(_wall(), t, None, t, frame="lidar")
        assert s.moving, (t, s)
    u, s = core.step(_wall(), 0.6, None, 0.6, frame="lidar")
    assert s.code == "stale_command" and "no command for 0.600 s" in s.detail
    np.testing.assert_array_equal(u, 0.0)
    _, s = core.step(None, None, GO, 0.61)
    assert s.moving


def test_nothing_received_yet_stops():
    core = _core()
    _, s = core.step(None, None, GO, 0.0)
    assert s.code == "stale_scan" and s.detail == "no scan received yet"
    _, s = _core().step(_wall(), 0.0, None, 0.0, frame="lidar")
    assert s.code == "stale_command" and s.detail == "no command received yet"


def test_repeated_stamp_counts_toward_staleness():
    core = _core(scan_period=1.0, command_timeout=10.0)  # age never trips here
    core.step(_wall(), 0.0, GO, 0.0, frame="lidar")
    for k in (1, 2):
        _, s = core.step(_wall(), 0.0, None, 0.01 * k, frame="lidar")
        assert s.moving
    _, s = core.step(_wall(), 0.0, None, 0.03, frame="lidar")
    assert s.code == "stale_scan" and "repeated 3 times" in s.detail


# ---------------------------------------------------------------- bad input
def _buf(points=None, **changes):
    b = encode_xyz(_wall() if points is None else points)
    return dc_replace(b, **changes)


def _fields(*specs):
    return tuple(Field(*s) for s in specs)


BAD_SCANS = [
    # (cloud, stamp, frame, now, detail substring)
    (_buf(fields=_fields(("x", 0, 7), ("y", 4, 7))), 0.0, "lidar", 0.0, "no z field"),
    (_buf(fields=()), 0.0, "lidar", 0.0, "no x/y/z field"),
    (
        _buf(fields=_fields(("x", 0, 5), ("y", 4, 7), ("z", 8, 7))),
        0.0,
        "lidar",
        0.0,
        "unsupported datatype 5",
    ),
    (_buf(fields=_fields(("x", 0, 7), ("y", 2, 7), ("z", 8, 7))), 0.0, "lidar", 0.0, "overlap"),
    (_buf(fields=_fields(("x", 0, 7), ("y", 4, 7), ("z", 8, 7, 3))), 0.0, "lidar", 0.0, "count 3"),
    (_buf(point_step=8, row_step=8 * 41), 0.0, "lidar", 0.0, "past point_step=8"),
    (_buf(row_step=100), 0.0, "lidar", 0.0, "row_step=100 < width * point_step"),
    (_buf(data=b"\x00" * 10), 0.0, "lidar", 0.0, "data has 10 bytes"),
    (_buf(width=10**7), 0.0, "lidar", 0.0, "more than max_points"),
    (_buf(width=-1), 0.0, "lidar", 0.0, "width must be >= 0"),
    (_buf(data="not bytes"), 0.0, "lidar", 0.0, "data must be bytes-like"),
    (np.vstack([_wall(), [[np.nan, 0, 0]] * 12]), 0.0, "lidar", 0.0, "scan has 12 NaN points"),
    (
        np.vstack([_wall(), [[np.inf, 0, 0], [np.nan, 1, 1]]]),
        0.0,
        "lidar",
        0.0,
        "1 NaN and 1 inf points",
    ),
    (np.zeros((0, 3)), 0.0, "lidar", 0.0, "scan is empty"),
    (_buf(np.zeros((0, 3))), 0.0, "lidar", 0.0, "scan is empty"),
    (_wall(), 0.0, "base", 0.0, "frame 'base' != 'lidar'"),
    (_wall(), 3.2, "lidar", 0.0, "stamp 3.2 s in the future"),
    (_wall(), math.nan, "lidar", 0.0, "not a finite time"),
    (_wall(), "0.0", "lidar", 0.0, "not a finite time"),
    (np.zeros((5, 2)), 0.0, "lidar", 0.0, "shape (N, 3)"),
    ([["a", "b", "c"]], 0.0, "lidar", 0.0, "not numeric"),
]


@pytest.mark.parametrize(("cloud", "stamp", "frame", "now", "detail"), BAD_SCANS)
def test_bad_scan_stops_names_the_problem_and_clears_on_a_good_one(
    cloud, stamp, frame, now, detail
):
    core = _core(max_points=1000)
    u, s = core.step(_wall(), -0.05, GO, -0.05, frame="lidar")
    assert s.moving and u[0] > 0
    u, s = core.step(cloud, stamp, None, now, frame=frame)
    assert s.code == "invalid_scan" and detail in s.detail, s
    np.testing.assert_array_equal(u, 0.0)
    _, s = core.step(None, None, GO, now + 0.01)  # latched until a valid scan
    assert s.code == "invalid_scan"
    _, s = core.step(_wall(), now + 0.02, None, now + 0.02, frame="lidar")
    assert s.moving, s


def test_out_of_order_scan_is_invalid():
    core = _moving_core()
    _, s = core.step(_wall(), 0.1, None, 0.1, frame="lidar")
    assert s.moving
    u, s = core.step(_wall(), 0.05, None, 0.12, frame="lidar")
    assert (
        s.code == "invalid_scan" and "0.05 s before the previous scan's (out of order)" in s.detail
    )
    np.testing.assert_array_equal(u, 0.0)


def test_nonfinite_drop_policy_counts_invalid_points():
    core = _core(nonfinite="drop")
    few = np.vstack([_wall(), [[np.nan, 0, 0]] * 4])
    _, s = core.step(few, 0.0, GO, 0.0, frame="lidar")
    assert s.moving and s.points == 41
    many = np.vstack([_wall(n=10), [[np.nan, 0, 0]] * 11])
    u, s = core.step(many, 0.1, None, 0.1, frame="lidar")
    assert s.code == "invalid_scan" and "52% of the scan's points are NaN/inf" in s.detail
    np.testing.assert_array_equal(u, 0.0)


@pytest.mark.parametrize(
    ("command", "detail"),
    [
        ((np.nan, 0, 0), "not finite"),
        ((1.0, 0.0), "got shape (2,)"),
        ("go", "is not 3 numbers"),
        (object(), "is not 3 numbers"),
    ],
)
def test_bad_command_stops(command, detail):
    core = _moving_core()
    u, s = core.step(None, None, command, 0.01)
    assert s.code == "invalid_command" and detail in s.detail
    np.testing.assert_array_equal(u, 0.0)
    _, s = core.step(None, None, GO, 0.02)
    assert s.moving


def test_bad_measured_velocity_stops():
    core = _moving_core()
    u, s = core.step(None, None, None, 0.01, velocity=(0.0, math.inf, 0.0))
    assert s.code == "invalid_velocity" and "measured velocity" in s.detail
    np.testing.assert_array_equal(u, 0.0)


def test_infeasible_stops_or_sends_the_fallback():
    inside = np.array([[0.1, 0.0, 0.0]])  # deep inside the Vessel: h < 0, no way out in a box
    u, s = _core(command_low=(-0.01, -0.01, -0.01), command_high=(0.01, 0.01, 0.01)).step(
        inside, 0.0, GO, 0.0, frame="lidar"
    )
    assert s.code == "infeasible" and s.h < 0 and "stopping" in s.detail
    np.testing.assert_array_equal(u, 0.0)
    core = _core(
        command_low=(-0.01, -0.01, -0.01), command_high=(0.01, 0.01, 0.01), on_infeasible="fallback"
    )
    u, s = core.step(inside, 0.0, GO, 0.0, frame="lidar")
    assert s.code == "infeasible" and "fallback" in s.detail and np.any(u != 0)


def test_filter_error_stops_without_raising(monkeypatch):
    core = _moving_core()

    def broken(_u):
        raise RuntimeError("boom")

    monkeypatch.setattr(core.filter, "filter", broken)
    u, s = core.step(None, None, (0.5, 0, 0), 0.01)
    assert s.code == "error" and "RuntimeError: boom" in s.detail
    np.testing.assert_array_equal(u, 0.0)


def test_status_codes_and_dict():
    assert set(CODES) >= {
        "clear",
        "active",
        "stale_scan",
        "invalid_scan",
        "stale_command",
        "infeasible",
    }
    with pytest.raises(ValueError, match="code"):
        CoreStatus("fine", 0.0, "", 0.0, 0)
    d = CoreStatus("stale_scan", math.nan, "x", math.nan, 0).to_dict()
    assert d["h"] is None and d["code"] == "stale_scan"


def test_clear_path_passes_the_command_unchanged_and_now_must_be_finite():
    core = _core()
    u, s = core.step(_wall(x=8.0), 0.0, (0.5, 0.1, 0.2), 0.0, frame="lidar")
    assert s.code == "clear" and s.detail == ""
    np.testing.assert_allclose(u, (0.5, 0.1, 0.2))
    with pytest.raises(ValueError, match="now"):
        core.step(None, None, None, math.nan)


# ---------------------------------------------------------------- transform and crop
@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (0.1, -0.4, 2.0), (0.0, 2.8782, 0.0)])
def test_sensor_to_body_transform_matches_scipy(rpy):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-3, 3, (50, 3))
    t = (0.28945, 0.01, -0.046825)
    expected = Rotation.from_euler("xyz", rpy).apply(pts) + t
    by_rpy = _core(sensor_to_body={"translation": t, "rpy": rpy})
    np.testing.assert_allclose(by_rpy.body_cloud(pts), expected, atol=1e-12)
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    by_quat = _core(sensor_to_body={"translation": t, "quaternion": (w, x, y, z)})
    np.testing.assert_allclose(by_quat.body_cloud(pts), expected, atol=1e-12)
    by_quat.step(pts, 0.0, GO, 0.0, frame="lidar")
    np.testing.assert_allclose(by_quat.cloud_b, expected, atol=1e-12)  # range margin 0


def test_crop_drops_ground_and_overhead_points_in_the_body_frame():
    core = _core(sensor_to_body={"translation": (0.0, 0.0, 0.3)}, z_min_b=-0.1, z_max_b=0.5)
    pts = np.array([[1.0, 0, -0.35], [1.0, 0, 0.0], [1.0, 0, 0.3]])  # body z -0.05, 0.3, 0.6
    _, s = core.step(pts, 0.0, GO, 0.0, frame="lidar")
    np.testing.assert_allclose(core.cloud_b, [[1.0, 0, -0.05], [1.0, 0, 0.3]])
    assert s.points == 2


def test_range_margin_shortens_rays_toward_the_sensor():
    core = _core(sensor_to_body={"translation": (0.1, 0.0, 0.2)}, range_noise_std=0.02)
    assert core.range_margin == pytest.approx(0.06)
    core.step(np.array([[2.0, 0.0, 0.0]]), 0.0, GO, 0.0, frame="lidar")
    np.testing.assert_allclose(core.cloud_b, [[0.1 + 1.94, 0.0, 0.2]])


# ---------------------------------------------------------------- configs
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"sensor_to_body": {"quaternion": (1.0, 0.1, 0.0, 0.0)}}, "unit quaternion"),
        ({"sensor_to_body": {"quaternion": (1, 0, 0, 0), "rpy": (0.1, 0, 0)}}, "rpy"),
        ({"filter": {"fault": {"policy": "slow"}}}, "policy"),
        ({"command_low": (0.1, -1.0, -1.0)}, "stop command"),
        ({"max_points": 10**9, "filter": {"vessel": {"delta": 0.05}}}, "softmin"),
        ({"command_timeout": 0.01}, "command_timeout"),
        ({"nonfinite": "ignore"}, "nonfinite"),
        ({"z_min_b": 1.0, "z_max_b": 0.5}, "z_min_b < z_max_b"),
        ({"filter": {"qp": {"lower": (-1, -1, -1), "upper": (1, 1, 1)}}}, "command_low"),
        ({"control_dt": 0.0}, "control_dt"),
    ],
)
def test_bad_core_config_raises(kw, match):
    with pytest.raises((ConfigError, ValueError), match=match):
        FilterCore(**kw)


def test_bad_node_config_raises():
    with pytest.raises(ConfigError, match="domain_id"):
        NodeConfig(domain_id=300)
    with pytest.raises(ConfigError, match="output_topic"):
        NodeConfig(output_topic="", sport_api=False)
    with pytest.raises(ConfigError, match="cloud_topic"):
        NodeConfig(cloud_topic="")


@pytest.mark.parametrize("name", ["go2", "ros2"])
def test_shipped_configs_load_and_build(name):
    cfg = load_yaml(NodeConfig, ROOT / "configs" / "deploy" / f"{name}.yaml")
    core = FilterCore(cfg.core)
    assert core.config.hold_dt == pytest.approx(cfg.core.scan_period + cfg.core.control_dt)
    assert (cfg.sport_api, cfg.cloud_qos.reliability) == (name == "go2", "best_effort")


# ---------------------------------------------------------------- PointCloud2 codec
def _brute_force(buf) -> np.ndarray:
    """Unpack every point with ``struct`` (the reference for decode_xyz)."""
    order = ">" if buf.is_bigendian else "<"
    out = []
    for f in buf.fields:
        assert f.datatype in (7, 8)
    offs = {f.name: (f.offset, "f" if f.datatype == 7 else "d") for f in buf.fields}
    for r in range(buf.height):
        for c in range(buf.width):
            base = r * buf.row_step + c * buf.point_step
            out.append(
                [
                    struct.unpack_from(order + offs[n][1], buf.data, base + offs[n][0])[0]
                    for n in "xyz"
                ]
            )
    return np.array(out, np.float32).reshape(-1, 3)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("big", [False, True])
@pytest.mark.parametrize("extra", [0, 5])
def test_codec_round_trip_matches_struct(dtype, big, extra):
    pts = np.random.default_rng(2).normal(size=(17, 3))
    buf = encode_xyz(pts, dtype=dtype, big_endian=big, extra_bytes=extra)
    out = decode_xyz(buf)
    np.testing.assert_array_equal(out, _brute_force(buf))
    np.testing.assert_allclose(out, pts, rtol=1e-6)


def test_codec_reads_organised_padded_clouds_with_extra_fields():
    # a driver's layout: intensity before x, ring after z, 4 bytes of row padding
    rng = np.random.default_rng(3)
    h, w, step = 3, 4, 20
    row = w * step + 4
    data = bytearray(row * h)
    pts = rng.normal(size=(h * w, 3)).astype(np.float32)
    for k, p in enumerate(pts):
        base = (k // w) * row + (k % w) * step
        struct.pack_into("<f3fH", data, base, 7.0, *p, 9)
    fields = _fields(("intensity", 0, 7), ("x", 4, 7), ("y", 8, 7), ("z", 12, 7), ("ring", 16, 4))
    buf = CloudBuffer(fields, bytes(data), step, row, w, h)
    np.testing.assert_array_equal(decode_xyz(buf), pts)
    np.testing.assert_array_equal(decode_xyz(dc_replace(buf, data=list(data))), pts)


def test_codec_keeps_nonfinite_points_and_rejects_bad_arguments():
    pts = np.array([[np.nan, 0, 0], [np.inf, 1, 2]])
    buf = encode_xyz(pts)
    assert not buf.is_dense
    out = decode_xyz(buf)
    assert np.isnan(out[0, 0]) and np.isinf(out[1, 0])
    with pytest.raises(ValueError, match="shape"):
        encode_xyz(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="max_points"):
        decode_xyz(buf, max_points=-1)
    with pytest.raises(CloudError, match="point_step must be an integer"):
        decode_xyz(dc_replace(buf, point_step=12.0))
    assert issubclass(CloudError, ValueError)


# ---------------------------------------------------------------- the library's filter
def test_commands_equal_the_library_filter_on_simulator_scans():
    """FilterCore on sensor-frame clouds == VesselSafetyFilter on the env's body-frame ones."""
    env = VesselSafetyFilter(gym.make("pcbf_gym/Go2Nav-v0", lidar={"n_rays": 512}),
                             timing=False)  # fmt: skip
    origin = np.asarray(env.unwrapped.cloud_origin_b)
    dt = env.unwrapped.dt
    core = FilterCore(frame_id="", sensor_to_body={"translation": tuple(origin)},
                      scan_period=dt, control_dt=dt, command_timeout=1.0, max_points=512,
                      on_infeasible="fallback",
                      filter={"intersample": {"control_dt": dt}, "range_margin": 0.0})  # fmt: skip
    rng = np.random.default_rng(0)
    _, info = env.reset(seed=4)
    compared = active = 0
    for k in range(60):
        u_ref = (rng.uniform(-1, 1, 3) * [1.0, 1.0, 2.0] + [0.6, 0, 0]).astype(np.float32)
        cloud_s = np.asarray(info["points_b"], np.float64) - origin
        t = float(info["sim_time"])
        u, s = core.step(cloud_s, t, u_ref, t, velocity=info.get("velocity_b"))
        _, _, term, trunc, info = env.step(u_ref)
        lib = info["safety"]
        assert s.code in ("clear", "active", "infeasible"), s
        np.testing.assert_allclose(u, lib["u_safe"], atol=1e-6)
        assert s.h == pytest.approx(lib["h"], abs=1e-9)
        assert (s.code == "active") == (lib["intervened"] and not lib["fallback"])
        compared += 1
        active += s.code == "active"
        if term or trunc:
            core.reset()
            _obs, info = env.reset(seed=5 + k)
    assert compared == 60 and active >= 5


def test_deadline_is_the_next_timeout():
    core = _core(scan_period=0.1, command_timeout=0.5)
    assert core.deadline() == math.inf
    core.step(_wall(), 1.0, None, 1.0, frame="lidar")
    assert core.deadline() == pytest.approx(1.2)  # stale_periods 2 * scan_period
    core.step(None, None, GO, 1.0)
    core.step(_wall(), 1.15, None, 1.15, frame="lidar")
    assert core.deadline() == pytest.approx(1.35)
    core.step(None, None, None, 1.4)
    _, s = core.step(None, None, None, core.deadline() + 1e-3)
    assert s.code == "stale_scan"
    core.step(_wall(x=3.0), 1.5, None, 1.5, frame="lidar")
    assert core.deadline() == pytest.approx(1.5)  # the command's timeout comes first


def test_motion_compensation_moves_the_cloud_by_the_commands_sent_since_the_scan():
    from pcbf_gym.utils.frames import to_body

    core = _core(motion_compensation=True, command_timeout=10.0, scan_period=1.0)
    assert core.config.hold_dt == core.config.control_dt
    pts = np.array([[3.0, 0.5, 0.0], [2.0, -1.0, 0.0]])
    u1, _ = core.step(pts, 0.0, (0.5, 0.0, 0.4), 0.0, frame="lidar")  # sent from t=0
    u2, _ = core.step(None, None, (0.2, 0.1, -0.3), 0.1)  # sent from t=0.1
    assert core.pose_since_scan(0.1) == pytest.approx(_arcs([(u1, 0.1)]))
    expected = _arcs([(u1, 0.1), (u2, 0.15)])
    assert core.pose_since_scan(0.25) == pytest.approx(expected)
    # the filter sees the scan's points in the body frame now
    core.step(None, None, None, 0.25)
    np.testing.assert_allclose(
        core.filter.cloud, to_body(pts, np.array(_arcs([(u1, 0.1), (u2, 0.15)]))), atol=1e-12
    )
    # a new scan starts afresh: the motion since is that of the command in force
    core.step(pts, 0.3, None, 0.3, frame="lidar")
    u3 = core.last_command
    assert core.pose_since_scan(0.35) == pytest.approx(_arcs([(u3, 0.05)]))


def _arcs(segments):
    """Brute force: integrate (u, duration) segments in small midpoint steps."""
    x = y = yaw = 0.0
    for u, dt in segments:
        n = 2000
        h = dt / n
        for _ in range(n):
            mid = yaw + 0.5 * h * u[2]
            x += h * (u[0] * math.cos(mid) - u[1] * math.sin(mid))
            y += h * (u[0] * math.sin(mid) + u[1] * math.cos(mid))
            yaw += h * u[2]
    return (x, y, yaw)


def test_motion_compensation_off_keeps_the_scan_pose():
    core = _moving_core()
    core.step(None, None, None, 0.05)
    assert core.pose_since_scan(0.05) == (0.0, 0.0, 0.0)
    assert core.config.hold_dt == pytest.approx(core.config.scan_period + core.config.control_dt)


def test_motion_compensation_slows_the_robot_as_it_nears_a_wall_between_scans():
    runs = {}
    for on in (True, False):
        core = _core(motion_compensation=on, scan_period=1.0, command_timeout=10.0)
        core.step(_wall(x=1.2), 0.0, (1.0, 0.0, 0.0), 0.0, frame="lidar")
        runs[on] = [core.step(None, None, None, 0.02 * k) for k in range(1, 26)]
    hs = [s.h for _, s in runs[True]]
    assert all(b < a for a, b in itertools.pairwise(hs)), hs
    assert {s.h for _, s in runs[False]} == {runs[False][0][1].h}  # the scan's pose, unchanged
    assert runs[True][-1][0][0] < runs[False][-1][0][0] - 0.05
