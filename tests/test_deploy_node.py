"""The CycloneDDS node over loopback: processes for the LiDAR, the commands, the node, and
this test as the checker; and the wire bytes against rosbags' CDR serializer.

Each test has its own DDS domain and a CycloneDDS config bound to ``lo`` with multicast
off (``CYCLONEDDS_URI`` of the children; the checker's domain is made with the same XML).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("cyclonedds")  # the deploy extra (in dev, so CI runs these)
rosbags_typesys = pytest.importorskip("rosbags.typesys")

import gymnasium as gym  # noqa: E402
from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet  # noqa: E402
from cyclonedds.domain import Domain, DomainParticipant  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

import pcbf_gym  # noqa: E402, F401
from pcbf_gym.deploy import messages as m  # noqa: E402
from pcbf_gym.deploy.config import QosConfig  # noqa: E402
from pcbf_gym.deploy.node import _Dds, _qos, loopback_config  # noqa: E402
from pcbf_gym.deploy.pointcloud2 import decode_xyz, encode_xyz  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ACTORS = ROOT / "tests" / "deploy_actors.py"
LOOPBACK_XML = loopback_config()
SCAN_PERIOD, CONTROL_DT, TIMEOUT = 0.1, 0.02, 0.3


def _domain_id(name: str) -> int:
    # unique per test and per run (a crashed earlier run's participants must not mix in)
    return 100 + (hash((name, os.getpid())) % 120)


@pytest.fixture(scope="module")
def scans(tmp_path_factory) -> Path:
    """Sensor-frame scans of the simulator's LiDAR at a Go2Nav start (a clear path ahead)."""
    env = gym.make("pcbf_gym/Go2Nav-v0")
    _, info = env.reset(seed=0)
    origin = np.asarray(env.unwrapped.cloud_origin_b)
    out = []
    for _ in range(5):
        out.append(np.asarray(info["points_b"], np.float64) - origin)
        _, _, _, _, info = env.step(np.zeros(3, np.float32))
    env.close()
    n = min(len(s) for s in out)
    path = tmp_path_factory.mktemp("scans") / "scans.npz"
    np.savez(path, scans=np.stack([s[:n] for s in out]), origin=origin)
    return path


def _child_env(xml: Path) -> dict[str, str]:
    return {
        **os.environ,
        "CYCLONEDDS_URI": xml.as_uri(),
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        "OMP_NUM_THREADS": "1",
    }


class Checker:
    """This process's participant: records the arrival (monotonic s) of every sample."""

    def __init__(self, domain_id: int, xml: str, topics: dict[str, tuple[str, type, QosConfig]]):
        self.domain = Domain(domain_id, xml)
        self.dp = DomainParticipant(domain_id)
        dds = _Dds()
        self.readers = {
            key: DataReader(self.dp, Topic(self.dp, name, kind), qos=_qos(dds, qos))
            for key, (name, kind, qos) in topics.items()
        }
        self.ws = WaitSet(self.dp)
        mask = SampleState.NotRead | ViewState.Any | InstanceState.Any
        for r in self.readers.values():
            self.ws.attach(ReadCondition(r, mask))
        self.log: dict[str, list] = {k: [] for k in topics}

    def spin(self, until: float, stop_when=None) -> None:
        """Record samples until monotonic ``until`` (or ``stop_when()`` is true)."""
        while time.monotonic() < until and not (stop_when and stop_when()):
            self.ws.wait(duration(milliseconds=10))
            for key, r in self.readers.items():
                now = time.monotonic()
                for s in r.take(N=100):
                    if s.sample_info.valid_data:  # not a writer's disposal notice
                        self.log[key].append((now, s))


def _stops(outputs) -> np.ndarray:
    return np.array([m.twist_command(s) == (0.0, 0.0, 0.0) for _, s in outputs], bool)


def test_node_stops_on_stale_scans_and_commands_and_survives_bad_scans(tmp_path, scans):
    xml = tmp_path / "cyclonedds.xml"
    xml.write_text(LOOPBACK_XML)
    domain = _domain_id("timing")
    origin = np.load(scans)["origin"]
    cfg = {
        "domain_id": domain,
        "cloud_topic": "rt/test/cloud",
        "command_topic": "rt/test/cmd_in",
        "output_topic": "rt/test/cmd_out",
        "status_topic": "rt/test/status",
        "sport_api": True,
        "sport_topic": "rt/test/sport",
        "stop_hold_time": 3.0,
        "status_every": 1,
        "core": {
            "frame_id": "utlidar_lidar",
            "sensor_to_body": {"translation": origin.tolist()},
            "control_dt": CONTROL_DT,
            "scan_period": SCAN_PERIOD,
            "command_timeout": TIMEOUT,
        },
    }
    node_yaml = tmp_path / "node.yaml"
    node_yaml.write_text(yaml.safe_dump(cfg))
    env = _child_env(xml)
    reliable, sensor = QosConfig(), QosConfig(reliability="best_effort", depth=5)
    checker = Checker(domain, LOOPBACK_XML, {
        "cloud": ("rt/test/cloud", m.PointCloud2_, sensor),
        "cmd": ("rt/test/cmd_in", m.Twist_, reliable),
        "out": ("rt/test/cmd_out", m.Twist_, reliable),
        "status": ("rt/test/status", m.String_, reliable),
        "sport": ("rt/test/sport", m.Request_, reliable),
    })  # fmt: skip
    procs = []
    node_log = tmp_path / "node.log"
    try:
        node = subprocess.Popen(
            [sys.executable, "-m", "pcbf_gym.deploy.node", "--config", str(node_yaml),
             "--duration", "30"], env=env, cwd=ROOT, stderr=node_log.open("w"),
        )  # fmt: skip
        procs.append(node)
        # the node is up once its status arrives; then the sources' imports fit in 4 s
        checker.spin(time.monotonic() + 60.0, stop_when=lambda: bool(checker.log["status"]))
        assert checker.log["status"], node_log.read_text()
        start_at = time.time() + 4.0
        common = ["--domain", str(domain), "--start-at", repr(start_at)]
        lidar = [sys.executable, str(ACTORS), "lidar", *common, "--topic", "rt/test/cloud",
                 "--scans", str(scans), "--rate", str(1 / SCAN_PERIOD), "--duration", "4.6",
                 "--gap", "2.0", "2.8", "--bad", "frame@3.2", "--bad", "data@3.4"]  # fmt: skip
        cmd = [sys.executable, str(ACTORS), "command", *common, "--topic", "rt/test/cmd_in",
               "--rate", "20", "--until", "3.6", "--twist", "0.3", "0.0", "0.1"]  # fmt: skip
        procs += [subprocess.Popen(a, env=env, cwd=ROOT) for a in (lidar, cmd)]
        t0 = time.monotonic() + (start_at - time.time())
        checker.spin(t0 + 5.2)
        assert node.poll() is None, node_log.read_text()
        node.send_signal(signal.SIGTERM)
        checker.spin(time.monotonic() + 3.0, stop_when=lambda: node.poll() is not None)
        checker.spin(time.monotonic() + 0.3)
        assert node.wait(timeout=10) == 0, node_log.read_text()
        for p in procs[1:]:
            assert p.wait(timeout=10) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)

    log = checker.log
    rel = lambda rows: np.array([t - t0 for t, _ in rows])  # noqa: E731
    out_t, stops = rel(log["out"]), _stops(log["out"])
    cloud_t, cmd_t = rel(log["cloud"]), rel(log["cmd"])
    assert len(cloud_t) >= 30 and len(cmd_t) >= 60, (len(cloud_t), len(cmd_t))

    # a clear path: no false stops once both inputs flow
    clear = (out_t > 0.5) & (out_t < 1.95)
    assert clear.sum() >= 60, clear.sum()
    assert stops[clear].mean() <= 0.01, stops[clear].mean()
    moving = [m.twist_command(s) for (_, s), c in zip(log["out"], clear, strict=True) if c]
    np.testing.assert_allclose(np.median(moving, axis=0), (0.3, 0.0, 0.1), atol=1e-9)

    # the LiDAR stops at 2.0 s: stop within two scan periods + 50 ms of its last scan
    last_scan = cloud_t[cloud_t < 2.0].max()
    first_stop = out_t[(out_t > last_scan) & stops].min()
    print(f"scan loss -> stop {first_stop - last_scan:.3f} s")
    assert first_stop - last_scan <= 2 * SCAN_PERIOD + 0.05, first_stop - last_scan
    resumed = cloud_t[cloud_t > 2.5].min()
    held = (out_t >= first_stop) & (out_t < resumed)
    assert stops[held].mean() >= 0.99 and held.sum() >= 20, (stops[held].mean(), held.sum())

    # bad scans are stops that name the problem, and the node carries on
    statuses = [(t - t0, json.loads(s.data)) for t, s in log["status"]]
    details = [d.get("detail", "") for _, d in statuses if d.get("code") == "invalid_scan"]
    assert any("frame 'base' != 'utlidar_lidar'" in d for d in details), details
    assert any("data has" in d for d in details), details
    after_bad = (out_t > 3.5) & (out_t < 3.55 + TIMEOUT - 0.05)
    assert (~stops[after_bad]).any()

    # the commands stop at 3.6 s: stop within T + one period of the last one
    last_cmd = cmd_t.max()
    first_stop = out_t[(out_t > last_cmd) & stops].min()
    print(f"command loss -> stop {first_stop - last_cmd:.3f} s")
    assert first_stop - last_cmd <= TIMEOUT + CONTROL_DT, first_stop - last_cmd
    held = (out_t >= first_stop) & (out_t < 5.2)
    assert stops[held].mean() >= 0.99 and held.sum() >= 50
    codes = {d.get("code") for t, d in statuses if first_stop < t < 4.5}
    assert "stale_command" in codes, codes

    # the sport API: Move with the filtered command, StopMove for every stop, StopMove last
    requests = [s for _, s in log["sport"]]
    window = (rel(log["sport"]) > 0) & (rel(log["sport"]) < 5.2)
    ids = np.array([r.header.identity.api_id for r in requests])
    moves = [
        r
        for r, w in zip(requests, window, strict=True)
        if w and r.header.identity.api_id == m.SPORT_MOVE
    ]
    assert moves and all(json.loads(r.parameter)["x"] == pytest.approx(0.3, abs=0.3) for r in moves)
    assert not any(json.loads(r.parameter) == {"x": 0.0, "y": 0.0, "z": 0.0} for r in moves)
    # one request per output (a few may be lost to the checker's keep-last history)
    n_stop, n_zero = (
        (ids[window] == m.SPORT_STOP_MOVE).sum(),
        stops[(out_t > 0) & (out_t < 5.2)].sum(),
    )
    assert n_stop >= 0.98 * n_zero and n_zero > 100, (n_stop, n_zero)
    assert len(moves) >= 0.98 * (~stops[(out_t > 0) & (out_t < 5.2)]).sum()
    assert requests[-1].header.identity.api_id == m.SPORT_STOP_MOVE
    assert statuses[-1][1]["code"] == "shutdown"


# ---------------------------------------------------------------- wire format
def _typestore():
    store = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_HUMBLE)
    # the unitree_api messages, from their .msg definitions
    defs = {
        "unitree_api/msg/RequestIdentity": "int64 id\nint64 api_id",
        "unitree_api/msg/RequestLease": "int64 id",
        "unitree_api/msg/RequestPolicy": "int32 priority\nbool noreply",
        "unitree_api/msg/RequestHeader": (
            "unitree_api/RequestIdentity identity\nunitree_api/RequestLease lease\n"
            "unitree_api/RequestPolicy policy"
        ),
        "unitree_api/msg/Request": (
            "unitree_api/RequestHeader header\nstring parameter\nuint8[] binary"
        ),
    }
    types = {}
    for name, text in defs.items():
        types.update(rosbags_typesys.get_types_from_msg(text, name))
    store.register(types)
    return store


def test_wire_bytes_equal_rosbags_cdr():
    store = _typestore()
    T = store.types
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(33, 3))
    for buf in (encode_xyz(pts), encode_xyz(pts, dtype="float64", extra_bytes=4)):
        ours = m.cloud_message(buf, "utlidar_lidar", 1700000000.25)
        stamp = T["builtin_interfaces/msg/Time"](ours.header.stamp.sec, ours.header.stamp.nanosec)
        fields = [T["sensor_msgs/msg/PointField"](f.name, f.offset, f.datatype, f.count)
                  for f in ours.fields]  # fmt: skip
        ref = T["sensor_msgs/msg/PointCloud2"](
            T["std_msgs/msg/Header"](stamp, "utlidar_lidar"), ours.height, ours.width, fields,
            ours.is_bigendian, ours.point_step, ours.row_step,
            np.frombuffer(ours.data, np.uint8), ours.is_dense,
        )  # fmt: skip
        raw = ours.serialize()
        assert raw == bytes(store.serialize_cdr(ref, "sensor_msgs/msg/PointCloud2"))
        back = store.deserialize_cdr(raw, "sensor_msgs/msg/PointCloud2")
        np.testing.assert_array_equal(decode_xyz(back), decode_xyz(ours))
    V, Tw = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Twist"]
    ref_twist = Tw(V(0.5, -0.25, 0.0), V(0.0, 0.0, 1.5))
    assert m.twist_message((0.5, -0.25, 1.5)).serialize() == bytes(
        store.serialize_cdr(ref_twist, "geometry_msgs/msg/Twist")
    )
    stamped = m.twist_message((0.5, -0.25, 1.5), stamped=True, frame_id="base_link", stamp=3.5)
    ref = T["geometry_msgs/msg/TwistStamped"](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](3, 500_000_000), "base_link"),
        ref_twist,
    )
    assert stamped.serialize() == bytes(store.serialize_cdr(ref, "geometry_msgs/msg/TwistStamped"))
    req = m.sport_request((0.25, 0.0, -0.5))
    h = req.header
    ref = T["unitree_api/msg/Request"](
        T["unitree_api/msg/RequestHeader"](
            T["unitree_api/msg/RequestIdentity"](h.identity.id, m.SPORT_MOVE),
            T["unitree_api/msg/RequestLease"](0),
            T["unitree_api/msg/RequestPolicy"](0, False),
        ),
        req.parameter,
        np.zeros(0, np.uint8),
    )
    assert req.serialize() == bytes(store.serialize_cdr(ref, "unitree_api/msg/Request"))
    assert json.loads(req.parameter) == {"x": 0.25, "y": 0.0, "z": -0.5}


def test_sport_request_stops_with_stopmove_never_a_zero_move():
    for u in ((0.0, 0.0, 0.0), (math.nan, 0.0, 0.0), (-0.0, 0.0, 0.0)):
        r = m.sport_request(u)
        assert (r.header.identity.api_id, r.parameter) == (m.SPORT_STOP_MOVE, "")
    a, b = m.sport_request((0.1, 0, 0)), m.sport_request((0.1, 0, 0))
    assert b.header.identity.id > a.header.identity.id  # unique request ids
    assert m.seconds(m.time_of(1700000000.123456789)) == pytest.approx(1700000000.123456789)
    assert m.time_of(-0.5) == m.Time_(-1, 500_000_000)


def test_node_runs_for_its_duration_and_ends_with_stops(tmp_path, monkeypatch):
    from pcbf_gym.deploy.node import FilterNode

    xml = tmp_path / "cyclonedds.xml"
    xml.write_text(LOOPBACK_XML)
    monkeypatch.setenv("CYCLONEDDS_URI", xml.as_uri())
    node = FilterNode(domain_id=_domain_id("duration"), status_topic="", core={"control_dt": 0.02})
    with pytest.raises(ValueError, match="duration"):
        node.run(duration=-1.0)
    t0 = time.monotonic()
    node.run(duration=0.3)
    took = time.monotonic() - t0
    assert 0.3 <= took < 1.5, took
    # no scan, no command: a stop every period, then the final ones
    assert node.last_status.code == "stale_scan"
    assert node.counts["published"] >= 0.3 / 0.02 * 0.5 + 3, node.counts
    with pytest.raises(ValueError, match="max_participants"):
        loopback_config(0)


def test_node_step_in_process_twist_stamped_and_arrival_time(tmp_path, monkeypatch, scans):
    """One process: TwistStamped in and out, scans stamped on another clock."""
    from cyclonedds.pub import DataWriter

    from pcbf_gym.deploy.node import FilterNode

    xml = tmp_path / "cyclonedds.xml"
    xml.write_text(LOOPBACK_XML)
    monkeypatch.setenv("CYCLONEDDS_URI", xml.as_uri())
    origin = np.load(scans)["origin"]
    node = FilterNode(
        domain_id=_domain_id("stamped"), command_type="TwistStamped", use_arrival_time=True,
        cloud_topic="rt/s/cloud", command_topic="rt/s/cmd_in", output_topic="rt/s/cmd_out",
        status_topic="", core={"sensor_to_body": {"translation": origin.tolist()}},
    )  # fmt: skip
    dp, dds = node.participant, _Dds()
    reliable, sensor = _qos(dds, QosConfig()), _qos(dds, QosConfig(reliability="best_effort"))
    cloud_w = DataWriter(dp, Topic(dp, "rt/s/cloud", m.PointCloud2_), qos=sensor)
    cmd_w = DataWriter(dp, Topic(dp, "rt/s/cmd_in", m.TwistStamped_), qos=reliable)
    out_r = DataReader(dp, Topic(dp, "rt/s/cmd_out", m.TwistStamped_), qos=reliable)
    scan = np.load(scans)["scans"][0]
    # stamped in 1970: judged by arrival, so not stale
    cloud_w.write(m.cloud_message(encode_xyz(scan), "utlidar_lidar", 5.0))
    cmd_w.write(m.twist_message((0.2, 0.0, 0.0), stamped=True, frame_id="base_link"))
    end = time.monotonic() + 5.0
    while node.counts["scans"] == 0 or node.counts["commands"] == 0:
        assert time.monotonic() < end, node.counts
        status = node.step()
        time.sleep(0.01)
    assert status.moving and status.scan_age == 0.0, status
    end = time.monotonic() + 5.0
    got = []
    while not got and time.monotonic() < end:
        got = [s for s in out_r.take(N=100) if s.sample_info.valid_data]
        time.sleep(0.01)
    assert got and got[-1].header.frame_id == "base_link"
    assert m.twist_command(got[-1]) == pytest.approx((0.2, 0.0, 0.0))
