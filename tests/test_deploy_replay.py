"""Bag replay and MCAP logs (pcbf_gym.deploy.replay, recorder) on the shipped sim bag.

The replay is checked against a FilterCore stepped by hand on the bag's messages read
with rosbags directly; the recording is read back with rosbags and compared with the
replay's steps.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from pcbf_gym.config import load_yaml
from pcbf_gym.deploy.config import NodeConfig
from pcbf_gym.deploy.core import CoreStatus, FilterCore
from pcbf_gym.deploy.pointcloud2 import decode_xyz
from pcbf_gym.deploy.recorder import TYPES, McapWriter, Recorder, RecorderTopics
from pcbf_gym.deploy.replay import BagError, read_bag, replay, ros_topic

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "tests" / "data" / "sim_go2.mcap"
CONFIG = ROOT / "configs" / "deploy" / "sim_go2.yaml"


def _raw_messages(path: Path) -> list[tuple[float, str, object]]:
    """(log time s, topic, decoded message) of every message, straight from rosbags."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([path], default_typestore=store) as reader:
        return [
            (t * 1e-9, c.topic, reader.deserialize(raw, c.msgtype))
            for c, t, raw in reader.messages()
        ]


def _by_hand(cfg: NodeConfig, tick: str) -> tuple[np.ndarray, list[CoreStatus]]:
    """The commands of a FilterCore stepped on the bag as the node does."""
    msgs = [m for m in _raw_messages(BAG) if m[1] != "/clock"]
    core = FilterCore(cfg.core)
    dt = cfg.core.control_dt
    if tick == "message":
        groups = [(t, [(t, topic, m)]) for t, topic, m in msgs]
    else:
        groups, k, t0 = [], 0, msgs[0][0]
        while sum(len(g) for _, g in groups) < len(msgs):
            now = t0 + k * dt
            done = sum(len(g) for _, g in groups)
            groups.append((now, [m for m in msgs[done:] if m[0] <= now]))
            k += 1
    out, statuses = [], []
    for now, group in groups:
        clouds = [m for _, topic, m in group if topic == "/utlidar/cloud"]
        cmds = [m for _, topic, m in group if topic == "/pcbf/cmd_vel_in"]
        cloud = clouds[-1] if clouds else None
        cmd = cmds[-1] if cmds else None
        stamp = cloud.header.stamp.sec + 1e-9 * cloud.header.stamp.nanosec if cloud else None
        u_in = None if cmd is None else (cmd.linear.x, cmd.linear.y, cmd.angular.z)
        frame = cloud.header.frame_id if cloud else None
        u, status = core.step(cloud, stamp, u_in, now, frame=frame)
        out.append(u)
        statuses.append(status)
    return np.array(out), statuses


@pytest.mark.parametrize("tick", ["control", "message"])
def test_replay_equals_core_stepped_by_hand(tick):
    cfg = load_yaml(NodeConfig, CONFIG)
    result = replay(BAG, CONFIG, tick=tick)
    want, statuses = _by_hand(cfg, tick)
    np.testing.assert_array_equal(result.commands, want)
    assert result.statuses == statuses
    s = result.summary()
    assert s["steps"] == len(want) and s["messages"] == {"cloud": 100, "command": 100}
    assert s["interventions"] == sum(st.code == "active" for st in statuses) > 0
    assert s["stops"] == sum(not st.moving for st in statuses)
    assert sum(s["by_code"].values()) == s["steps"]
    h = [st.h for st in statuses if np.isfinite(st.h)]
    assert s["min_h"] == min(h) > 0.0


def test_replay_reads_rosbag2_sqlite3(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    folder = tmp_path / "sim_db3"
    with AnyReader([BAG], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        with Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
            conns = {
                c.id: writer.add_connection(c.topic, c.msgtype, typestore=reader.typestore)
                for c in reader.connections
            }
            for c, t, raw in reader.messages():
                writer.write(conns[c.id], t, raw)
    assert list(folder.glob("*.db3"))
    np.testing.assert_array_equal(replay(folder, CONFIG).commands, replay(BAG, CONFIG).commands)


def test_shipped_bag_is_small_and_remade_by_the_script(tmp_path):
    assert BAG.stat().st_size < 2_000_000
    out = tmp_path / "head.mcap"
    cmd = [sys.executable, str(ROOT / "scripts" / "make_sim_bag.py"), "--out", str(out)]
    subprocess.run([*cmd, "--seconds", "0.5"], check=True, capture_output=True, cwd=ROOT)
    head, shipped = _raw_messages(out), _raw_messages(BAG)[:15]
    assert len(head) == 15
    for (t, topic, m), (t2, topic2, m2) in zip(head, shipped, strict=True):
        assert (t, topic) == (t2, topic2)
        if topic == "/utlidar/cloud":
            np.testing.assert_array_equal(decode_xyz(m), decode_xyz(m2))
            assert m.header.frame_id == "lidar"


def test_recording_reads_back(tmp_path):
    rec = tmp_path / "rec.mcap"
    result = replay(BAG, CONFIG, record=rec)
    assert rec.read_bytes()[:8] == b"\x89MCAP0\r\n"
    top = RecorderTopics()
    want_types = {
        top.cloud: TYPES["cloud"],
        top.command_in: TYPES["twist"],
        top.command_out: TYPES["twist"],
        top.h: TYPES["float64"],
        top.status: TYPES["string"],
    }
    with Reader(rec) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == want_types
        for c in conns.values():  # schemas Foxglove decodes: ros2msg text, CDR payloads
            assert c.msgdef.format == MessageDefinitionFormat.MSG and c.msgdef.data
            assert c.ext.serialization_format == "cdr"
    msgs = _raw_messages(rec)
    by_topic: dict[str, list] = {t: [] for t in want_types}
    for t, topic, m in msgs:
        by_topic[topic].append((t, m))
    n = len(result.statuses)
    assert len(by_topic[top.command_out]) == len(by_topic[top.status]) == n
    assert len(by_topic[top.cloud]) == int(result.scans.sum()) == 100
    assert len(by_topic[top.command_in]) == int(np.isfinite(result.commands_in[:, 0]).sum())
    outs = np.array([(m.linear.x, m.linear.y, m.angular.z) for _, m in by_topic[top.command_out]])
    np.testing.assert_array_equal(outs, result.commands)
    times = np.array([t for t, _ in by_topic[top.status]])
    np.testing.assert_allclose(times, result.times, atol=1e-6, rtol=0)  # ns at 1.7e9 s
    for (_, m), status in zip(by_topic[top.status], result.statuses, strict=True):
        report = json.loads(m.data)
        assert report["code"] == status.code and report["detail"] == status.detail
    hs = [st.h for st in result.statuses if np.isfinite(st.h)]
    assert [m.data for _, m in by_topic[top.h]] == hs
    # the recorded clouds are the bag's
    bag_clouds = [decode_xyz(m) for _, topic, m in _raw_messages(BAG) if topic == "/utlidar/cloud"]
    for (_, m), want in zip(by_topic[top.cloud], bag_clouds, strict=True):
        np.testing.assert_array_equal(decode_xyz(m), want)
        assert m.header.frame_id == "lidar"


def test_bad_bags(tmp_path):
    with pytest.raises(FileNotFoundError):
        replay(tmp_path / "none.mcap", CONFIG)
    other = load_yaml(NodeConfig, CONFIG)
    from pcbf_gym.config import replace

    with pytest.raises(BagError, match=r"no topic '/points'.*/utlidar/cloud"):
        replay(BAG, replace(other, cloud_topic="rt/points"))
    wrong = tmp_path / "wrong.mcap"
    with McapWriter(wrong) as w:
        w.string("/utlidar/cloud", 1.0, "not a cloud")
        w.twist("/pcbf/cmd_vel_in", 1.0, (0.1, 0.0, 0.0))
    with pytest.raises(BagError, match="std_msgs/msg/String, expected"):
        replay(wrong, CONFIG)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(BAG.read_bytes()[: BAG.stat().st_size // 2])
    with pytest.raises(BagError, match=r"cut\.mcap"):
        replay(cut, CONFIG)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="cannot open"):
        list(read_bag(junk, "/a", "/b"))
    with pytest.raises(ValueError, match="tick"):
        replay(BAG, CONFIG, tick="fast")


def test_recorder_checks(tmp_path):
    path = tmp_path / "r.mcap"
    status = CoreStatus("clear", 0.5, "", 0.01, 10)
    with Recorder(path) as rec:
        rec.step(1.0, (0.1, 0.0, 0.0), status, command_in=(np.nan, 0.0, 0.0))
        with pytest.raises(TypeError, match="CoreStatus"):
            rec.step(1.1, (0.0, 0.0, 0.0), {"code": "clear"})
    msgs = _raw_messages(path)
    assert sorted(topic for _, topic, _ in msgs) == ["/pcbf/cmd_out", "/pcbf/h", "/pcbf/status"]
    with pytest.raises(FileExistsError):
        Recorder(path)
    with pytest.raises(ValueError, match=r"\.mcap"):
        McapWriter(tmp_path / "x.bag")
    with pytest.raises(ValueError, match=r"RecorderTopics\.h"):
        RecorderTopics(h="pcbf/h")
    with McapWriter(tmp_path / "t.mcap") as w, pytest.raises(ValueError, match="time"):
        w.twist("/a", -1.0, (0.0, 0.0, 0.0))
    assert ros_topic("rt/utlidar/cloud") == "/utlidar/cloud" and ros_topic("/x") == "/x"
