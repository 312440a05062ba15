"""The CycloneDDS node over loopback: processes for the LiDAR, the commands, the node, and
this test as the checker; and the wire bytes against rosbags' CDR serializer.

Each test has its own DDS domain and a CycloneDDS config bound to ``lo`` with multicast
off (``CYCLONEDDS_URI`` of the children; the checker's domain is made with the same XML).
"""

from __future__ import annotations

import ast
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
from pcbf_gym.config import from_dict  # noqa: E402
from pcbf_gym.deploy import messages as m  # noqa: E402
from pcbf_gym.deploy.config import NodeConfig, QosConfig  # noqa: E402
from pcbf_gym.deploy.core import FilterCore  # noqa: E402
from pcbf_gym.deploy.node import _Dds, _qos, loopback_config  # noqa: E402
from pcbf_gym.deploy.pointcloud2 import decode_xyz, encode_xyz  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ACTORS = ROOT / "tests" / "deploy_actors.py"
POLICY = ROOT / "models" / "ppo_filter_s0" / "policy.onnx"  # scripts/export_onnx.py's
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


def _run_node(checker, domain, node_args, env, node_log, actors, *, lead, run_for, sig, drain):
    """Run the node (``-m pcbf_gym.deploy.node`` with ``node_args``) against actor processes.

    Once the node's first status arrives, starts the commands ``actors(common)`` returns
    (``common``: their ``--domain`` and a ``--start-at`` ``lead`` s ahead), records with
    ``checker`` for ``run_for`` s from that start, stops the node with ``sig`` and records
    ``drain`` s more. Every process must exit with 0; none outlives the call.

    Returns:
        The actors' start, monotonic s.
    """
    procs = []
    try:
        node = subprocess.Popen(
            [sys.executable, "-m", "pcbf_gym.deploy.node", *node_args], env=env, cwd=ROOT,
            stderr=node_log.open("w"),
        )  # fmt: skip
        procs.append(node)
        # the node is up once its status arrives; then the actors' imports fit in ``lead`` s
        checker.spin(time.monotonic() + 60.0, stop_when=lambda: bool(checker.log["status"]))
        assert checker.log["status"], node_log.read_text()
        start_at = time.time() + lead
        common = ["--domain", str(domain), "--start-at", repr(start_at)]
        procs += [subprocess.Popen(a, env=env, cwd=ROOT) for a in actors(common)]
        t0 = time.monotonic() + (start_at - time.time())
        checker.spin(t0 + run_for)
        assert node.poll() is None, node_log.read_text()
        node.send_signal(sig)
        checker.spin(time.monotonic() + 3.0, stop_when=lambda: node.poll() is not None)
        checker.spin(time.monotonic() + drain)
        assert node.wait(timeout=10) == 0, node_log.read_text()
        for p in procs[1:]:
            assert p.wait(timeout=10) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    return t0


def _stops(outputs) -> np.ndarray:
    return np.array([m.twist_command(s) == (0.0, 0.0, 0.0) for _, s in outputs], bool)


def _node_counts(node_log: Path) -> dict:
    """The counts the node logs as it ends (``stopped: {...}``)."""
    line = [x for x in node_log.read_text().splitlines() if "stopped: " in x][-1]
    return ast.literal_eval(line.split("stopped: ", 1)[1])


def _read_mcap(path: Path) -> dict[str, list[tuple[int, object]]]:
    """(log time ns, message) per topic, read back with rosbags."""
    from rosbags.highlevel import AnyReader

    store = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_HUMBLE)
    out: dict[str, list] = {}
    with AnyReader([path], default_typestore=store) as reader:
        for c, t, raw in reader.messages():
            out.setdefault(c.topic, []).append((t, reader.deserialize(raw, c.msgtype)))
    return out


def _twist(msg) -> tuple[float, float, float]:
    return (msg.linear.x, msg.linear.y, msg.angular.z)


def _check_recording(rec: Path, counts: dict, published: list) -> tuple[dict, list[dict]]:
    """The log has every step and the final stops, and what was sent is what went out."""
    msgs = _read_mcap(rec)
    statuses = [json.loads(s.data) for _, s in msgs["/pcbf/status"]]
    assert statuses[-1]["code"] == "shutdown" and counts["record_dropped"] == 0
    steps = statuses[:-1]
    outs = [_twist(u) for _, u in msgs["/pcbf/cmd_out"]]
    assert len(outs) == len(steps) + 3  # every step, then the final stops
    assert outs[: len(steps)] == [tuple(st["command"]) for st in steps]
    assert [t for t, _ in msgs["/pcbf/cmd_out"][: len(steps)]] == [
        t for t, _ in msgs["/pcbf/status"][:-1]
    ]
    sent = [u for u, st in zip(outs, [*steps, *[{"silent": False}] * 3], strict=True)
            if not st["silent"]]  # fmt: skip
    # the commands the checker got are those sent, in order (a few may be lost to its
    # keep-last history or sent before it matched)
    got = iter(sent)
    received = [m.twist_command(s) for _, s in published]
    assert all(any(u == v for v in got) for u in received), "received a command not logged"
    assert len(received) >= 0.95 * len(sent), (len(received), len(sent))
    assert len(msgs["/pcbf/h"]) == sum(
        st["h"] is not None and math.isfinite(st["h"]) for st in steps
    )
    return msgs, steps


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
    node_log, rec = tmp_path / "node.log", tmp_path / "node.mcap"

    def actors(common: list[str]) -> list[list[str]]:
        lidar = [sys.executable, str(ACTORS), "lidar", *common, "--topic", "rt/test/cloud",
                 "--scans", str(scans), "--rate", str(1 / SCAN_PERIOD), "--duration", "4.6",
                 "--gap", "2.0", "2.8", "--bad", "frame@3.2", "--bad", "data@3.4"]  # fmt: skip
        cmd = [sys.executable, str(ACTORS), "command", *common, "--topic", "rt/test/cmd_in",
               "--rate", "20", "--until", "3.6", "--twist", "0.3", "0.0", "0.1"]  # fmt: skip
        return [lidar, cmd]

    node_args = ["--config", str(node_yaml), "--duration", "30", "--record", str(rec)]
    t0 = _run_node(checker, domain, node_args, env, node_log, actors,
                   lead=4.0, run_for=5.2, sig=signal.SIGTERM, drain=0.3)  # fmt: skip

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

    # --record: every step's inputs and outputs, re-read with rosbags
    counts = _node_counts(node_log)
    msgs, _ = _check_recording(rec, counts, log["out"])
    assert set(msgs) == {"/pcbf/cloud", "/pcbf/cmd_in", "/pcbf/cmd_out", "/pcbf/h", "/pcbf/status"}
    assert len(msgs["/pcbf/cloud"]) == counts["scans"] - 1  # the truncated one never decoded
    assert len(msgs["/pcbf/cmd_in"]) == counts["commands"] >= 60
    frames = {c.header.frame_id for _, c in msgs["/pcbf/cloud"]}
    assert frames == {"utlidar_lidar", "base"}
    sent_scans = np.load(scans)["scans"].astype(np.float32)
    first = decode_xyz(msgs["/pcbf/cloud"][0][1])
    assert any(np.array_equal(first, s) for s in sent_scans)


def test_node_policy_world_goal_equals_stage_and_core_and_stops_on_stale_goal(tmp_path, scans):
    """The node with a policy: its commands are PolicyStage + FilterCore on its inputs."""
    from pcbf_gym.deploy.policy_stage import PolicyStage

    xml = tmp_path / "cyclonedds.xml"
    xml.write_text(LOOPBACK_XML)
    domain = _domain_id("policy")
    origin = np.load(scans)["origin"]
    rec, node_log = tmp_path / "policy.mcap", tmp_path / "node.log"
    cfg = {
        "domain_id": domain,
        "cloud_topic": "rt/p/cloud",
        "output_topic": "rt/p/cmd_out",
        "status_topic": "rt/p/status",
        "stop_hold_time": 3.0,
        "status_every": 5,
        "core": {
            "sensor_to_body": {"translation": origin.tolist()},
            "control_dt": CONTROL_DT,
            "scan_period": SCAN_PERIOD,
            "command_timeout": TIMEOUT,
        },
        "policy": {"model": str(POLICY), "goal_topic": "rt/p/goal", "goal_frame": "world",
                   "pose_topic": "rt/p/odom"},
        "record": {"path": str(rec)},
    }  # fmt: skip
    node_yaml = tmp_path / "node.yaml"
    node_yaml.write_text(yaml.safe_dump(cfg))
    env = _child_env(xml)
    reliable = QosConfig()
    checker = Checker(domain, LOOPBACK_XML, {
        "out": ("rt/p/cmd_out", m.Twist_, reliable),
        "status": ("rt/p/status", m.String_, reliable),
    })  # fmt: skip

    def actors(common: list[str]) -> list[list[str]]:
        lidar = [sys.executable, str(ACTORS), "lidar", *common, "--topic", "rt/p/cloud",
                 "--scans", str(scans), "--rate", "10", "--duration", "2.4"]  # fmt: skip
        goal = [sys.executable, str(ACTORS), "goal", *common, "--topic", "rt/p/goal",
                "--pose-topic", "rt/p/odom", "--rate", "20", "--until", "1.5",
                "--goal", "3.0", "0.5", "--pose", "0.4", "-0.2", "0.3"]  # fmt: skip
        return [lidar, goal]

    _run_node(checker, domain, ["--config", str(node_yaml), "--duration", "30"], env, node_log,
              actors, lead=3.0, run_for=2.4, sig=signal.SIGINT, drain=0.2)  # fmt: skip

    counts = _node_counts(node_log)
    msgs, steps = _check_recording(rec, counts, checker.log["out"])
    assert counts["commands"] == 0 and counts["goals"] >= 20 and counts["poses"] >= 20, counts
    assert len(msgs["/pcbf/goal"]) == counts["goals"] and len(msgs["/pcbf/pose"]) == counts["poses"]
    assert len(msgs["/pcbf/cloud"]) == counts["scans"] >= 18
    assert {g.header.frame_id for _, g in msgs["/pcbf/goal"]} == {"world"}

    # the same inputs through a PolicyStage and a FilterCore of our own
    node_cfg = from_dict(NodeConfig, {k: v for k, v in cfg.items() if k != "record"})
    stage = PolicyStage(POLICY, sensor_to_body=node_cfg.core.sensor_to_body)
    core = FilterCore(node_cfg.core)
    at = {topic: dict(rows) for topic, rows in msgs.items()}
    times = [t for t, _ in msgs["/pcbf/status"][:-1]]
    goal = pose = None
    goal_t = pose_t = math.nan
    n_policy = n_moving = 0
    for t_ns in times:
        now = t_ns * 1e-9
        if (g := at["/pcbf/goal"].get(t_ns)) is not None:
            goal, goal_t = m.goal_xy(g), now
        if (p := at["/pcbf/pose"].get(t_ns)) is not None:
            pose, pose_t = m.planar_pose(p), now
        cloud = at["/pcbf/cloud"].get(t_ns)
        u_in, since = None, min(goal_t, pose_t)
        if cloud is not None and goal is not None and pose is not None and now - since <= TIMEOUT:
            u_in = stage.command(decode_xyz(cloud), goal, frame="world", pose=pose,
                                 last_action=core.last_command)  # fmt: skip
            np.testing.assert_allclose(_twist(at["/pcbf/cmd_in"][t_ns]), u_in, atol=1e-6)
            n_policy += 1
        else:
            assert t_ns not in at["/pcbf/cmd_in"]
        stamp = None if cloud is None else m.seconds(cloud.header.stamp)
        frame = None if cloud is None else cloud.header.frame_id
        points = None if cloud is None else decode_xyz(cloud)
        u, status = core.step(points, stamp, u_in, now, frame=frame,
                              command_time=None if u_in is None else since)  # fmt: skip
        np.testing.assert_allclose(u, _twist(at["/pcbf/cmd_out"][t_ns]), atol=1e-6)
        n_moving += status.moving
    assert n_policy >= 10 and n_moving >= 20, (n_policy, n_moving)

    # the goal (and pose) stop at 1.5 s: stop within T + one period of the last one
    last_goal = max(at["/pcbf/goal"]) * 1e-9
    outs = [
        (t * 1e-9, _twist(at["/pcbf/cmd_out"][t]), st) for t, st in zip(times, steps, strict=True)
    ]
    moving_after = [t for t, u, _ in outs if t > last_goal and u != (0.0, 0.0, 0.0)]
    assert moving_after and max(moving_after) <= last_goal + TIMEOUT, (moving_after, last_goal)
    first_stop = min(t for t, u, _ in outs if t > max(moving_after))
    print(f"goal loss -> stop {first_stop - last_goal:.3f} s")
    # one period more for a loaded machine, whose control loop can wake a little late
    assert first_stop - last_goal <= TIMEOUT + 2 * CONTROL_DT
    # (until the scans end too, at 2.4 s)
    codes = {st["code"] for t, _, st in outs if first_stop < t < last_goal + 0.7}
    assert codes == {"stale_command"}, codes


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

    # a policy's goal (PoseStamped) and the robot's pose (Odometry)
    goal = m.pose_message(2.5, -1.25, 0.75, frame_id="odom", stamp=7.25)
    q = goal.pose.orientation
    ref_pose = T["geometry_msgs/msg/Pose"](
        T["geometry_msgs/msg/Point"](2.5, -1.25, 0.0),
        T["geometry_msgs/msg/Quaternion"](q.x, q.y, q.z, q.w),
    )
    ref = T["geometry_msgs/msg/PoseStamped"](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](7, 250_000_000), "odom"), ref_pose
    )
    assert goal.serialize() == bytes(store.serialize_cdr(ref, "geometry_msgs/msg/PoseStamped"))
    cov_p, cov_t = rng.normal(size=36), rng.normal(size=36)
    odom = m.Odometry_(
        goal.header, "base_link", m.PoseWithCovariance_(goal.pose, cov_p.tolist()),
        m.TwistWithCovariance_(m.twist_message((0.5, -0.25, 1.5)), cov_t.tolist()),
    )  # fmt: skip
    ref = T["nav_msgs/msg/Odometry"](
        ref.header, "base_link", T["geometry_msgs/msg/PoseWithCovariance"](ref_pose, cov_p),
        T["geometry_msgs/msg/TwistWithCovariance"](ref_twist, cov_t),
    )  # fmt: skip
    raw = odom.serialize()
    assert raw == bytes(store.serialize_cdr(ref, "nav_msgs/msg/Odometry"))
    assert m.Odometry_.deserialize(raw) == odom
    assert m.planar_pose(odom) == pytest.approx((2.5, -1.25, 0.75), abs=1e-12)
    assert m.goal_xy(goal) == (2.5, -1.25)
    # a tilted body: the heading of its x axis on the ground plane, against the matrix
    roll, pitch, yaw = 0.4, -0.3, 2.9
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    tilted = m.Pose_(orientation=m.Quaternion_(
        sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy,
    ))  # fmt: skip
    x_axis = (math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch))
    assert m.planar_pose(tilted)[2] == pytest.approx(math.atan2(x_axis[1], x_axis[0]), abs=1e-12)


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
