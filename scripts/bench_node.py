#!/usr/bin/env python
"""Latency of the deployed filter: scan arrival to filtered command out.

Two paths, each over ``--scans`` scans of every ``--points`` size (simulator LiDAR scans
of the Go2Nav env, tilted down so that every ray returns, replayed with fresh stamps):

- ``core``: :meth:`FilterCore.step` on the PointCloud2 buffer (decode, checks, transform,
  range margin, Vessel, CBF-QP, hold check), this process pinned to one core;
- ``dds``: this process publishes each scan as a ``sensor_msgs/PointCloud2`` over
  loopback CycloneDDS to a ``pcbf-filter-node`` process pinned to another core, and
  times from the return of ``write`` to the arrival of the node's ``Twist`` (one scan in
  flight at a time). It includes both DDS hops, the node's deserialisation and its core
  step, not the publisher's serialisation.

- ``record``: :meth:`Recorder.step <pcbf_gym.deploy.recorder.Recorder.step>` with a
  cloud every step, what the node's MCAP writer thread spends per scan (``--record``);
- ``policy``: :meth:`PolicySource.step <pcbf_gym.deploy.policy_source.PolicySource.step>`
  on each scan (resampling onto the trained LiDAR, observation, ONNX) with the committed
  ``models/ppo_filter_s0/policy.onnx``: what the node spends per scan with ``policy:``.

- ``step``: ``FilterNode.step`` in this process on loopback samples (a command every
  step, a scan every 5th; the steps with a scan are timed), and apart the node's queueing
  of each step for its MCAP writer thread (``queue_*_ms``).

``--record none steps clouds`` repeats the ``dds`` and ``step`` rows with the node
recording (no log; every step without clouds; with clouds): the writer thread shares
the node's core.

The table gives p50/p99/max in ms and the target p99 (2 ms at 1,024 points, 10 ms at
20,000), and a ``fixed work`` row: the Vessel on one scan, repeated, whose tail is the
machine's (time the process waited for a core), not the filter's.

Usage:
    python scripts/bench_node.py                       # 10,000 scans per row
    python scripts/bench_node.py --scans 500 --json out.json
    python scripts/bench_node.py --paths core --points 1024
    python scripts/bench_node.py --paths step record policy --record none steps clouds --scans 200
"""

from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pcbf_gym.utils import bench

TARGET_P99_MS = {1024: 2.0, 20000: 10.0}
#: Distinct scans replayed in turn (each a few simulator steps apart).
DISTINCT = 16
COMMAND = (0.8, 0.2, 0.5)


def lidar_for(points: int) -> dict[str, Any]:
    """A multi-ring LiDAR whose ``points`` rays all return (the lower rings hit the floor)."""
    channels = 4 if points <= 4096 else 20
    if points % channels:
        raise SystemExit(f"--points must be a multiple of {channels}, got {points}")
    return {
        "mode": "multi",
        "n_rays": points // channels,
        "channels": channels,
        "vertical_fov": (-35.0, -8.0),
        "z_min_b": None,
    }


def simulator_scans(points: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(DISTINCT, points, 3)`` sensor-frame scans and the sensor's body-frame origin."""
    import gymnasium as gym

    import pcbf_gym  # noqa: F401

    env = gym.make("pcbf_gym/Go2Nav-v0", lidar=lidar_for(points))
    _, info = env.reset(seed=seed)
    origin = np.asarray(env.unwrapped.cloud_origin_b)
    scans = []
    while len(scans) < DISTINCT:
        cloud = np.asarray(info["points_b"], np.float64)
        if len(cloud) == points:
            scans.append(cloud - origin)
        _, _, term, trunc, info = env.step(np.array([0.3, 0.0, 0.2], np.float32))
        if term or trunc:
            _, info = env.reset(seed=seed + len(scans) + 1)
    env.close()
    return np.stack(scans), origin


def core_config(origin: np.ndarray, points: int) -> dict[str, Any]:
    return {
        "frame_id": "utlidar_lidar",
        "sensor_to_body": {"translation": origin.tolist()},
        "max_points": max(points, 1024),
        "range_noise_std": 0.02,
        "command_timeout": 3600.0,  # one command, sent first
        "scan_period": 0.1,
        # the node publishes on each scan; its ticks (control_dt) stay out of the way, and
        # the hold is what the Go2's config checks (scan_period + 20 ms)
        "control_dt": 1.0,
        "filter": {"intersample": {"control_dt": 0.12}},
    }


def stats(lat_s: list[float], points: int, path: str, codes: dict[str, int]) -> dict[str, Any]:
    ms = np.asarray(lat_s) * 1e3
    p99 = float(np.percentile(ms, 99))
    target = TARGET_P99_MS.get(points) if path in ("core", "dds") else None
    return {
        "path": path,
        "points": points,
        "scans": len(ms),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": p99,
        "max_ms": float(ms.max()),
        "target_p99_ms": target,
        "meets_target": None if target is None else p99 <= target,
        "codes": codes,
    }


def bench_core(scans: np.ndarray, origin: np.ndarray, n: int) -> dict[str, Any]:
    from pcbf_gym.deploy.core import FilterCore
    from pcbf_gym.deploy.pointcloud2 import encode_xyz

    core = FilterCore(core_config(origin, scans.shape[1]))
    buffers = [encode_xyz(s) for s in scans]
    gc.collect()
    gc.freeze()  # as the node does before its loop
    lat, codes = [], {}
    t_base = time.time()
    for k in range(n):
        stamp = t_base + 1e-3 * k
        t0 = time.perf_counter()
        _, status = core.step(buffers[k % len(buffers)], stamp, COMMAND, stamp)
        lat.append(time.perf_counter() - t0)
        codes[status.code] = codes.get(status.code, 0) + 1
    return stats(lat, scans.shape[1], "core", codes)


def bench_noise(scans: np.ndarray, n: int, duration_s: float) -> dict[str, Any]:
    """Fixed work of about ``duration_s`` (the Vessel on one scan, repeated), ``n`` times.

    On a shared box the tail of the rows above includes time the process waited while
    another job held its core; this row's tail, on work that never changes and lasts
    about as long as a core step, shows how much of it is the machine's.
    """
    from pcbf_gym.cbf import Vessel

    vessel, cloud = Vessel(), np.asarray(scans[0], np.float64)
    once = []
    for _ in range(50):
        t0 = time.perf_counter()
        vessel(cloud)
        once.append(time.perf_counter() - t0)
    reps = max(1, round(duration_s / float(np.median(once))))
    lat = []
    for _ in range(n):
        t0 = time.perf_counter()
        for _ in range(reps):
            vessel(cloud)
        lat.append(time.perf_counter() - t0)
    row = stats(lat, scans.shape[1], "fixed work", {})
    row["vessel_calls"] = reps
    row["target_p99_ms"] = row["meets_target"] = None
    return row


def bench_step(scans: np.ndarray, origin: np.ndarray, n: int, record: str) -> dict[str, Any]:
    """``FilterNode.step`` in this process on loopback samples, a scan every 5th step.

    Rows ``step`` (the steps with a scan) with the node's ``_record`` (queueing the step
    for the writer thread) timed apart: ``queue_p50_ms`` ..., and the steps dropped.
    """
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from pcbf_gym.deploy import messages as m
    from pcbf_gym.deploy.config import QosConfig
    from pcbf_gym.deploy.node import FilterNode, _Dds, _qos, loopback_config
    from pcbf_gym.deploy.pointcloud2 import encode_xyz

    tmp = Path(tempfile.mkdtemp(prefix="bench_step_"))
    (tmp / "dds.xml").write_text(loopback_config())
    os.environ["CYCLONEDDS_URI"] = (tmp / "dds.xml").as_uri()
    core = {**core_config(origin, scans.shape[1]), "control_dt": 0.02, "command_timeout": 1.0}
    log = {"path": str(tmp / "node.mcap"), "clouds": record == "clouds"}
    node = FilterNode(domain_id=150 + os.getpid() % 50, cloud_topic="rt/b/cloud",
                      command_topic="rt/b/cmd", output_topic="rt/b/out", status_topic="",
                      core=core, **({} if record == "none" else {"record": log}))  # fmt: skip
    dp, dds = node.participant, _Dds()
    sensor = _qos(dds, QosConfig(reliability="best_effort", depth=5))
    cloud_w = DataWriter(dp, Topic(dp, "rt/b/cloud", m.PointCloud2_), qos=sensor)
    cmd_w = DataWriter(dp, Topic(dp, "rt/b/cmd", m.Twist_), qos=_qos(dds, QosConfig()))
    queued: list[float] = []
    if node.recorder is not None:
        inner = node._record

        def timed(*args: Any) -> None:
            t0 = time.perf_counter()
            inner(*args)
            queued.append(time.perf_counter() - t0)

        node._record = timed
    buffers = [encode_xyz(s) for s in scans]
    lat = []
    for k in range(5 * n):
        if k % 5 == 0:
            cloud_w.write(m.cloud_message(buffers[k // 5 % len(buffers)], "utlidar_lidar",
                                          node.clock()))  # fmt: skip
        cmd_w.write(m.twist_message(COMMAND))
        time.sleep(0.002)  # the samples arrive
        t0 = time.perf_counter()
        node.step()
        if k % 5 == 0:
            lat.append(time.perf_counter() - t0)
        time.sleep(0.01)
    node.close()
    row = stats(lat, scans.shape[1], "step" if record == "none" else f"step+{record}", {})
    row["dropped"] = node.counts["record_dropped"]
    if queued:
        ms = np.asarray(queued) * 1e3
        row |= {f"queue_{q}_ms": float(np.percentile(ms, p)) for q, p in (("p50", 50), ("p99", 99))}
        row["queue_max_ms"] = float(ms.max())
        row["record_mb"] = (tmp / "node.mcap").stat().st_size / 1e6
    return row


def bench_record(scans: np.ndarray, n: int) -> dict[str, Any]:
    from pcbf_gym.deploy.core import CoreStatus
    from pcbf_gym.deploy.recorder import Recorder

    status = CoreStatus("active", 0.5, "", 0.01, scans.shape[1])
    clouds = scans.astype(np.float32)
    with tempfile.TemporaryDirectory(prefix="bench_record_") as tmp:
        rec = Recorder(Path(tmp) / "bench.mcap")
        lat, t_base = [], time.time()
        for k in range(n):
            now = t_base + 0.1 * k
            t0 = time.perf_counter()
            rec.step(now, COMMAND, status, cloud=clouds[k % len(clouds)], stamp=now,
                     frame="utlidar_lidar", command_in=COMMAND)  # fmt: skip
            lat.append(time.perf_counter() - t0)
        rec.close()
    return stats(lat, scans.shape[1], "record", {})


def bench_policy(scans: np.ndarray, origin: np.ndarray, n: int) -> dict[str, Any]:
    from pcbf_gym.config import from_dict
    from pcbf_gym.deploy.config import CoreConfig, PolicyConfig
    from pcbf_gym.deploy.policy_source import PolicySource

    core = from_dict(CoreConfig, {**core_config(origin, scans.shape[1]), "command_timeout": 1e9})
    src = PolicySource(PolicyConfig(model=str(ROOT / "models/ppo_filter_s0/policy.onnx")), core)
    src.step(0.0, np.zeros(3), goal=(3.0, 0.5))
    lat, codes, last = [], {}, np.zeros(3)
    for k in range(n):
        t0 = time.perf_counter()
        u, _ = src.step(0.1 * k, last, cloud=scans[k % len(scans)])
        lat.append(time.perf_counter() - t0)
        last = np.asarray(u)
    return stats(lat, scans.shape[1], "policy", codes)


def bench_dds(
    scans: np.ndarray, origin: np.ndarray, n: int, node_core: int | None, record: str = "none"
) -> dict:
    from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
    from cyclonedds.domain import Domain, DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    from pcbf_gym.deploy import messages as m
    from pcbf_gym.deploy.config import QosConfig
    from pcbf_gym.deploy.node import _Dds, _qos, loopback_config
    from pcbf_gym.deploy.pointcloud2 import encode_xyz

    domain_id = 200 + os.getpid() % 30
    xml = loopback_config()
    tmp = Path(tempfile.mkdtemp(prefix="bench_node_"))
    (tmp / "dds.xml").write_text(xml)
    cfg = {
        "domain_id": domain_id,
        "cloud_topic": "rt/bench/cloud",
        "command_topic": "rt/bench/cmd_in",
        "output_topic": "rt/bench/cmd_out",
        "status_topic": "",
        "core": core_config(origin, scans.shape[1]),
    }
    if record != "none":
        cfg["record"] = {"path": str(tmp / "node.mcap"), "clouds": record == "clouds"}
    (tmp / "node.yaml").write_text(yaml.safe_dump(cfg))
    pin = "" if node_core is None else f"import os; os.sched_setaffinity(0, {{{node_core}}}); "
    code = (
        f"{pin}from pcbf_gym.deploy.node import main; "
        f"main(['--config', {str(tmp / 'node.yaml')!r}, '--log-level', 'WARNING'])"
    )
    env = {
        **os.environ,
        "CYCLONEDDS_URI": (tmp / "dds.xml").as_uri(),
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    node = subprocess.Popen([sys.executable, "-c", code], env=env)
    domain = Domain(domain_id, xml)  # kept: the participant below joins this config
    dp = DomainParticipant(domain_id)
    dds = _Dds()
    sensor = _qos(dds, QosConfig(reliability="best_effort", depth=5))
    reliable = _qos(dds, QosConfig())
    cloud_w = DataWriter(dp, Topic(dp, "rt/bench/cloud", m.PointCloud2_), qos=sensor)
    cmd_w = DataWriter(dp, Topic(dp, "rt/bench/cmd_in", m.Twist_), qos=reliable)
    out_r = DataReader(dp, Topic(dp, "rt/bench/cmd_out", m.Twist_), qos=reliable)
    ws = WaitSet(dp)
    ws.attach(ReadCondition(out_r, SampleState.NotRead | ViewState.Any | InstanceState.Any))
    try:
        deadline = time.monotonic() + 60.0
        while (
            cloud_w.get_publication_matched_status().current_count == 0
            or out_r.get_subscription_matched_status().current_count == 0
        ):
            if time.monotonic() > deadline or node.poll() is not None:
                raise SystemExit("the node did not come up within 60 s")
            time.sleep(0.05)
        cmd_w.write(m.twist_message(COMMAND))
        time.sleep(0.5)
        out_r.take(N=1000)
        buffers = [encode_xyz(s) for s in scans]
        lat, lost, codes = [], 0, {}
        warmup = 20
        for k in range(n + warmup):
            msg = m.cloud_message(buffers[k % len(buffers)], "utlidar_lidar", time.time())
            cloud_w.write(msg)
            t0 = time.perf_counter()
            got = None
            end = t0 + 1.0
            while got is None and time.perf_counter() < end:
                ws.wait(duration(milliseconds=100))
                samples = [s for s in out_r.take(N=10) if s.sample_info.valid_data]
                got = samples[-1] if samples else None
            if got is None:
                lost += 1
                continue
            if k >= warmup:
                lat.append(time.perf_counter() - t0)
                moving = m.twist_command(got) != (0.0, 0.0, 0.0)
                key = "moving" if moving else "stop"
                codes[key] = codes.get(key, 0) + 1
        row = stats(lat, scans.shape[1], "dds" if record == "none" else f"dds+{record}", codes)
        row["lost"] = lost
    finally:
        node.terminate()  # SIGTERM: the node ends cleanly and finishes its log
        node.wait(timeout=60)
        del domain
    if record != "none":
        row["record_mb"] = (tmp / "node.mcap").stat().st_size / 1e6
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scans", type=int, default=10_000, help="scans per row")
    ap.add_argument("--points", type=int, nargs="+", default=[1024, 20000])
    ap.add_argument(
        "--paths",
        nargs="+",
        choices=("core", "dds", "noise", "record", "policy", "step"),
        default=["core", "dds", "noise"],
    )
    ap.add_argument(
        "--record", nargs="+", choices=("none", "steps", "clouds"), default=["none"],
        help="the dds rows: the node without a log, logging steps, logging clouds too",
    )  # fmt: skip
    ap.add_argument("--json", help="write the rows and the machine here ('-': stdout)")
    args = ap.parse_args()
    if args.scans < 1:
        raise SystemExit(f"--scans must be >= 1, got {args.scans}")
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pinned = bench.pin_to_one_core()
    node_core = next((c for c in cores if c != pinned), None)
    rows = []
    for points in args.points:
        scans, origin = simulator_scans(points)
        for path in args.paths:
            if path == "core":
                rows.append(bench_core(scans, origin, args.scans))
            elif path == "noise":
                p50 = next((r["p50_ms"] for r in rows[::-1] if r["path"] == "core"), 1.0)
                rows.append(bench_noise(scans, args.scans, p50 * 1e-3))
            elif path == "record":
                rows.append(bench_record(scans, args.scans))
            elif path == "step":
                for record in args.record:
                    rows.append(bench_step(scans, origin, args.scans, record))
            elif path == "policy":
                rows.append(bench_policy(scans, origin, args.scans))
            else:
                for record in args.record:
                    rows.append(bench_dds(scans, origin, args.scans, node_core, record))
            print(
                f"{path} {points}: p50 {rows[-1]['p50_ms']:.3f} ms, p99 "
                f"{rows[-1]['p99_ms']:.3f} ms",
                file=sys.stderr,
            )
    info = bench.machine_info() | {
        "pinned_core": pinned,
        "node_core": node_core,
        "gpus": [],
    }
    cols = [
        "path",
        "points",
        "scans",
        "p50_ms",
        "p99_ms",
        "max_ms",
        "target_p99_ms",
        "meets_target",
    ]
    bench.report("bench_node", rows, cols, info, args.json)


if __name__ == "__main__":
    main()
