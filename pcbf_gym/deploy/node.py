"""``pcbf-filter-node``: the safety filter as a CycloneDDS participant, with no ROS install.

The node subscribes to a ``sensor_msgs/PointCloud2`` topic and a ``geometry_msgs/Twist``
(or ``TwistStamped``) command topic, runs :class:`~pcbf_gym.deploy.core.FilterCore` on
them, and publishes the filtered command (and, with ``sport_api: true``, drives a Unitree
Go2 through its sport API: ``Move`` with the filtered command, ``StopMove`` for a stop).
Its status goes out as a ``std_msgs/String`` of JSON (:meth:`CoreStatus.to_dict` plus the
command sent and the node's time).

Timing: the node wakes on every scan and every command, when a timeout of the core falls
due (:meth:`~pcbf_gym.deploy.core.FilterCore.deadline`, plus 1 ms), and at the latest one
``control_dt`` after its last output; each wake runs one core step and publishes its
command at once. So a command goes out within a step's compute time of a new input, and
at least every ``control_dt`` while inputs are silent (then the core's timeouts stop the
robot). While a fault lasts, stops are published for ``stop_hold_time`` and then the node
falls silent (the status keeps going) until the fault clears.

The node's clock: the wall clock at start plus the monotonic time since (stamps are
compared with it: the sensor's clock must be synchronised, or ``use_arrival_time`` set).

Bad messages never stop the node: a sample that fails to decode, or whose values the core
rejects, is a fault of that step. SIGINT and SIGTERM (and ``--duration``) end it cleanly,
after a last stop.

Needs the ``deploy`` extra (Cyclone DDS's Python binding); nothing else imports it.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import math
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from pcbf_gym.config import coerce
from pcbf_gym.deploy.config import NodeConfig, QosConfig
from pcbf_gym.deploy.core import CoreStatus, FilterCore
from pcbf_gym.utils.optional import require_extra

__all__ = ["FilterNode", "NodeClock", "loopback_config", "main"]

log = logging.getLogger("pcbf_gym.deploy.node")

#: Final stops published when the node ends.
_FINAL_STOPS = 3
#: s after a core timeout falls due that the node wakes to act on it.
_DUE_SLACK = 1e-3


def loopback_config(max_participants: int = 30) -> str:
    """A CycloneDDS XML config that keeps a domain on this machine (for tests, replays).

    Bound to the loopback interface ``lo``, multicast off, the peers found by unicast on
    127.0.0.1 (participant indices up to ``max_participants``), and UDP datagrams of up to
    64 KB (a large cloud then travels in a few fragments, not dozens). Pass it to
    ``cyclonedds.domain.Domain(domain_id, xml)`` or write it to a file named by
    ``CYCLONEDDS_URI``.

    Raises:
        ValueError: If ``max_participants`` is not an integer >= 1.
    """
    if (
        isinstance(max_participants, bool)
        or not isinstance(max_participants, int)
        or (max_participants < 1)
    ):
        raise ValueError(f"max_participants must be an integer >= 1, got {max_participants!r}")
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
      <MaxMessageSize>65500B</MaxMessageSize>
      <FragmentSize>62000B</FragmentSize>
    </General>
    <Discovery>
      <Peers><Peer address="127.0.0.1"/></Peers>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>{max_participants}</MaxAutoParticipantIndex>
    </Discovery>
  </Domain>
</CycloneDDS>
"""


class NodeClock:
    """Seconds since the epoch: the wall clock at start plus monotonic time since.

    Comparable with ROS header stamps (system time) yet immune to wall-clock steps while
    the node runs.
    """

    def __init__(self) -> None:
        self._wall0, self._mono0 = time.time(), time.monotonic()

    def __call__(self) -> float:
        """S since the epoch, now."""
        return self._wall0 + (time.monotonic() - self._mono0)


def _qos(dds: Any, cfg: QosConfig) -> Any:
    """The CycloneDDS ``Qos`` of a :class:`QosConfig`."""
    p = dds.qos.Policy
    reliability = (
        p.Reliability.BestEffort
        if cfg.reliability == "best_effort"
        else p.Reliability.Reliable(max_blocking_time=dds.util.duration(milliseconds=100))
    )
    durability = (
        p.Durability.Volatile if cfg.durability == "volatile" else p.Durability.TransientLocal
    )
    return dds.qos.Qos(reliability, durability, p.History.KeepLast(cfg.depth))


class _Dds:
    """The CycloneDDS modules, imported on first use (the ``deploy`` extra)."""

    def __init__(self) -> None:
        user = "pcbf_gym.deploy.node"
        for name in ("domain", "topic", "pub", "sub", "core", "qos", "util"):
            setattr(self, name, require_extra(f"cyclonedds.{name}", extra="deploy", user=user))


class FilterNode:
    """One filter node: its DDS entities, its core, and the loop.

    Args:
        config: A :class:`~pcbf_gym.deploy.config.NodeConfig`, a mapping or a YAML path.
        clock: The node's clock, s (default :class:`NodeClock`); tests may pass another.
        **overrides: :class:`NodeConfig` fields.

    Raises:
        ConfigError: On a bad config. ModuleNotFoundError: Without the ``deploy`` extra.
    """

    def __init__(
        self,
        config: NodeConfig | dict | str | None = None,
        clock: Callable[[], float] | None = None,
        **overrides: Any,
    ) -> None:
        from pcbf_gym.deploy import messages as m

        self.config = cfg = coerce(NodeConfig, config, overrides)
        self.core = FilterCore(cfg.core)
        self.clock = clock if clock is not None else NodeClock()
        self._m = m
        dds = self._dds = _Dds()
        self.participant = dds.domain.DomainParticipant(cfg.domain_id)
        stamped = cfg.command_type == "TwistStamped"
        self._cmd_type = m.TwistStamped_ if stamped else m.Twist_
        sensor, command = _qos(dds, cfg.cloud_qos), _qos(dds, cfg.command_qos)

        def topic(name: str, kind: Any) -> Any:
            return dds.topic.Topic(self.participant, name, kind)

        self._cloud_reader = dds.sub.DataReader(
            self.participant, topic(cfg.cloud_topic, m.PointCloud2_), qos=sensor
        )
        self._cmd_reader = dds.sub.DataReader(
            self.participant, topic(cfg.command_topic, self._cmd_type), qos=command
        )

        def writer(name: str, kind: Any) -> Any:
            return dds.pub.DataWriter(self.participant, topic(name, kind), qos=command)

        self._out = writer(cfg.output_topic, self._cmd_type) if cfg.output_topic else None
        self._status = writer(cfg.status_topic, m.String_) if cfg.status_topic else None
        self._sport = writer(cfg.sport_topic, m.Request_) if cfg.sport_api else None
        self._waitset = dds.core.WaitSet(self.participant)
        mask = dds.core.SampleState.NotRead | dds.core.ViewState.Any | dds.core.InstanceState.Any
        for reader in (self._cloud_reader, self._cmd_reader):
            self._waitset.attach(dds.core.ReadCondition(reader, mask))
        self._wake = dds.core.GuardCondition(self.participant)
        self._waitset.attach(self._wake)
        self._stop = threading.Event()
        self._fault_since = math.nan
        self._last_code = ""
        self._ticks = 0
        self.counts = {"scans": 0, "commands": 0, "published": 0, "bad_samples": 0}
        """Samples taken and outputs sent (for logs and tests)."""
        self.last_status: CoreStatus | None = None

    # ------------------------------------------------------------------ inputs
    def _newest(self, reader: Any, kind: str) -> Any:
        """The newest valid sample waiting on ``reader`` (older ones are superseded)."""
        try:
            samples = reader.take(N=max(self.config.cloud_qos.depth, self.config.command_qos.depth))
        except Exception as err:  # a sample that does not deserialise: drop it, keep going
            self.counts["bad_samples"] += 1
            log.warning("dropped a %s sample that failed to decode: %s", kind, err)
            return None
        valid = [s for s in samples if getattr(getattr(s, "sample_info", None), "valid_data", True)]
        return valid[-1] if valid else None

    def step(self) -> CoreStatus:
        """Take what arrived, run one core step, publish; returns the step's status."""
        cfg, m = self.config, self._m
        cloud = self._newest(self._cloud_reader, "cloud")
        cmd_msg = self._newest(self._cmd_reader, "command")
        now = self.clock()
        stamp = frame = command = None
        if cloud is not None:
            self.counts["scans"] += 1
            stamp = now if cfg.use_arrival_time else m.seconds(cloud.header.stamp)
            frame = cloud.header.frame_id
        if cmd_msg is not None:
            self.counts["commands"] += 1
            command = m.twist_command(cmd_msg)
        u, status = self.core.step(cloud, stamp, command, now, frame=frame)
        self._publish(u, status, now)
        self.last_status = status
        return status

    # ------------------------------------------------------------------ outputs
    def _publish(self, u: np.ndarray, status: CoreStatus, now: float) -> None:
        cfg, m = self.config, self._m
        if status.moving:
            self._fault_since = math.nan
        elif math.isnan(self._fault_since):
            self._fault_since = now
        silent = not status.moving and now - self._fault_since > cfg.stop_hold_time
        if not silent:
            self._send(u, now)
        self._ticks += 1
        changed = status.code != self._last_code
        if self._status is not None and (changed or self._ticks % cfg.status_every == 0):
            report = {**status.to_dict(), "command": u.tolist(), "time": now, "silent": silent}
            self._status.write(m.String_(json.dumps(report)))
        if changed:
            log.info("status %s: %s", status.code, status.detail)
        self._last_code = status.code

    def _send(self, u: np.ndarray, now: float) -> None:
        cfg, m = self.config, self._m
        if self._out is not None:
            stamped = cfg.command_type == "TwistStamped"
            self._out.write(
                m.twist_message(u, stamped=stamped, frame_id=cfg.output_frame_id, stamp=now)
            )
        if self._sport is not None:
            self._sport.write(m.sport_request(u))
        self.counts["published"] += 1

    # ------------------------------------------------------------------ the loop
    def run(self, duration: float | None = None) -> None:
        """Run until :meth:`shutdown` (or a signal), or for ``duration`` s; then stop.

        Raises:
            ValueError: On a ``duration`` that is not a number > 0.
        """
        if duration is not None and not (isinstance(duration, (int, float)) and duration > 0):
            raise ValueError(f"duration must be a number > 0 s or None, got {duration!r}")
        period = self.config.core.control_dt
        # the imports' long-lived objects leave the collector's generations, so that its
        # collections inside the loop stay short
        gc.collect()
        gc.freeze()
        start = time.monotonic()
        end = math.inf if duration is None else start + duration
        deadline = start
        duration_ns = self._dds.util.duration
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= end:
                break
            # wake at the next tick, or just after a timeout of the core falls due (one
            # that has passed was acted on at the last step)
            ahead = self.core.deadline() - self.clock()
            due = now + ahead + _DUE_SLACK if ahead > 0 else math.inf
            wait = max(0.0, min(deadline, due, end) - now)
            if wait > 0:
                self._waitset.wait(duration_ns(seconds=wait))
            if self._stop.is_set():
                break
            self.step()
            deadline = time.monotonic() + period
        self._final_stop()

    def shutdown(self) -> None:
        """Ask :meth:`run` to end (safe from a signal handler or another thread)."""
        self._stop.set()
        self._wake.set(True)

    def _final_stop(self) -> None:
        """Publish a few stops (StopMove on the sport API) as the node ends."""
        zero = np.zeros(3)
        for _ in range(_FINAL_STOPS):
            self._send(zero, self.clock())
        if self._status is not None:
            self._status.write(
                self._m.String_(json.dumps({"code": "shutdown", "time": self.clock()}))
            )


def main(argv: Sequence[str] | None = None) -> int:
    """The ``pcbf-filter-node`` command: ``--config node.yaml [--duration S]``."""
    parser = argparse.ArgumentParser(prog="pcbf-filter-node", description=__doc__.split("\n")[0])
    parser.add_argument("--config", required=True, help="a NodeConfig YAML file")
    parser.add_argument("--duration", type=float, default=None, help="s, then stop and exit")
    parser.add_argument("--domain-id", type=int, default=None, help="override domain_id")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    overrides = {} if args.domain_id is None else {"domain_id": args.domain_id}
    node = FilterNode(args.config, **overrides)

    def handle(signum: int, _frame: Any) -> None:
        log.info("signal %d: stopping", signum)
        node.shutdown()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handle)
    log.info("filtering %s + %s -> %s", node.config.cloud_topic, node.config.command_topic,
             node.config.output_topic or node.config.sport_topic)  # fmt: skip
    node.run(args.duration)
    log.info("stopped: %s", node.counts)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
