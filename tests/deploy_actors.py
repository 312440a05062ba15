"""Child processes of the DDS tests and the node benchmark: a LiDAR and a command source.

``python tests/deploy_actors.py lidar --domain D --scans scans.npz --start-at T ...``
replays the ``(S, N, 3)`` sensor-frame scans of ``scans.npz`` (key ``scans``) as
PointCloud2 at ``--rate`` Hz on the wall-clock schedule ``T + k / rate`` (stamped with the
wall clock), pausing over ``--gap A B`` (s after T) and replacing the scan due at each
``--bad KIND@S`` (s after T) by a broken one (``frame``: wrong frame id, ``data``:
truncated data). ``command`` publishes ``--twist vx vy wz`` at ``--rate`` Hz from T until
``--until`` s after T. Both wait (bounded) until a reader matches their writer, then exit
after their schedule; every loop is bounded in time.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from pcbf_gym.deploy import messages as m
from pcbf_gym.deploy.pointcloud2 import encode_xyz

SENSOR_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
RELIABLE_QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.History.KeepLast(10),
)


def _wait_matched(writer: DataWriter, timeout: float) -> None:
    end = time.monotonic() + timeout
    while writer.get_publication_matched_status().current_count == 0:
        if time.monotonic() > end:
            raise SystemExit(f"no reader matched {writer.topic.name} within {timeout} s")
        time.sleep(0.01)


def _sleep_until(t_wall: float) -> None:
    while (left := t_wall - time.time()) > 0:
        time.sleep(min(left, 0.05) if left > 0.002 else 0.0)


def lidar(args: argparse.Namespace) -> None:
    dp = DomainParticipant(args.domain)
    writer = DataWriter(dp, Topic(dp, args.topic, m.PointCloud2_), qos=SENSOR_QOS)
    scans = np.load(args.scans)["scans"]
    buffers = [encode_xyz(s) for s in scans]
    bad = {}
    for spec in args.bad:
        kind, _, at = spec.partition("@")
        bad[round(float(at) * args.rate)] = kind
    _wait_matched(writer, args.match_timeout)
    n = round(args.duration * args.rate)
    gap = [round(v * args.rate) for v in args.gap] if args.gap else None
    for k in range(n):
        if gap is not None and gap[0] <= k < gap[1]:
            continue
        t = args.start_at + k / args.rate
        _sleep_until(t)
        msg = m.cloud_message(buffers[k % len(buffers)], args.frame, time.time())
        if bad.get(k) == "frame":
            msg.header.frame_id = "base"
        elif bad.get(k) == "data":
            msg = replace(msg, data=msg.data[:-7])
        writer.write(msg)
    time.sleep(0.2)  # let best-effort samples leave before the participant goes


def command(args: argparse.Namespace) -> None:
    dp = DomainParticipant(args.domain)
    writer = DataWriter(dp, Topic(dp, args.topic, m.Twist_), qos=RELIABLE_QOS)
    _wait_matched(writer, args.match_timeout)
    msg = m.twist_message(args.twist)
    for k in range(round(args.until * args.rate)):
        _sleep_until(args.start_at + k / args.rate)
        writer.write(msg)
    time.sleep(0.2)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("role", choices=("lidar", "command"))
    p.add_argument("--domain", type=int, required=True)
    p.add_argument("--start-at", type=float, required=True, help="wall-clock time, s")
    p.add_argument("--rate", type=float, default=10.0)
    p.add_argument("--match-timeout", type=float, default=10.0)
    p.add_argument("--topic")
    p.add_argument("--scans")
    p.add_argument("--frame", default="utlidar_lidar")
    p.add_argument("--duration", type=float, default=5.0)
    p.add_argument("--gap", type=float, nargs=2)
    p.add_argument("--bad", action="append", default=[])
    p.add_argument("--twist", type=float, nargs=3, default=(0.3, 0.0, 0.0))
    p.add_argument("--until", type=float, default=5.0)
    args = p.parse_args()
    lidar(args) if args.role == "lidar" else command(args)


if __name__ == "__main__":
    main()
