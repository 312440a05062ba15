#!/usr/bin/env python
"""A short ROS 2 bag from the simulator: LiDAR clouds and reference commands, as MCAP.

Drives the single env (``gym.make("pcbf_gym/Go2Nav-v0")``, a paper world) with a
proportional controller straight at the goal, through the obstacles on the way; the
library's safety filter (``VesselSafetyFilter``, default config) moves the simulated
robot so that the drive stays collision-free. Every control period (0.1 s) it writes,
at the simulated time plus ``--t0``:

- ``/utlidar/cloud``: ``sensor_msgs/msg/PointCloud2``, the scan's valid returns in the
  sensor frame (``frame_id`` ``lidar``: the body frame's axes, origin 0.25 m above the
  base), every ``--stride``-th point;
- ``/pcbf/cmd_vel_in``: ``geometry_msgs/msg/Twist``, the controller's (unfiltered)
  command;
- ``/clock``: ``rosgraph_msgs/msg/Clock``.

``configs/deploy/sim_go2.yaml`` replays it (``scripts/replay_bag.py``). The shipped
``tests/data/sim_go2.mcap`` is ``python scripts/make_sim_bag.py`` with the defaults.

Usage:
    python scripts/make_sim_bag.py --out tests/data/sim_go2.mcap
    python scripts/make_sim_bag.py --out /tmp/long.mcap --seconds 30 --stride 1
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CLOUD_TOPIC = "/utlidar/cloud"
COMMAND_TOPIC = "/pcbf/cmd_vel_in"
FRAME = "lidar"


def controller(goal_b: np.ndarray, speed: float) -> np.ndarray:
    """``(vx, vy, yaw_rate)`` straight at a body-frame goal, turning toward it."""
    dist = float(np.hypot(*goal_b))
    v = speed * goal_b / max(dist, 1e-9) * min(1.0, dist)
    return np.array([v[0], v[1], 1.5 * math.atan2(goal_b[1], goal_b[0])])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "tests" / "data" / "sim_go2.mcap")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--stride", type=int, default=2, help="keep every k-th point")
    parser.add_argument("--world", type=int, default=100003, help="paper world id")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=1.0, help="m/s toward the goal")
    parser.add_argument("--t0", type=float, default=1.7e9, help="s added to the sim time")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)

    import gymnasium as gym

    import pcbf_gym  # noqa: F401  (registers the envs)
    from pcbf_gym.deploy.recorder import McapWriter
    from pcbf_gym.wrappers import VesselSafetyFilter

    env = VesselSafetyFilter(gym.make("pcbf_gym/Go2Nav-v0"))
    obs, _ = env.reset(seed=args.seed, options={"world_id": args.world})
    base = env.unwrapped
    low, high = base.action_space.low, base.action_space.high
    steps = round(args.seconds / base.dt)
    interventions = collided = 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with McapWriter(args.out, overwrite=args.overwrite) as bag:
        for _ in range(steps):
            t = args.t0 + base.sim_time
            cloud_s = (base.points_b - base.cloud_origin_b)[:: args.stride]
            u = np.clip(controller(obs["goal"].astype(np.float64), args.speed), low, high)
            bag.clock(t)
            bag.cloud(CLOUD_TOPIC, t, cloud_s, stamp=t, frame=FRAME)
            bag.twist(COMMAND_TOPIC, t, u)
            obs, _, term, trunc, info = env.step(u.astype(np.float32))
            interventions += bool(info["safety"]["intervened"])
            collided += bool(info.get("collision", False))
            if term or trunc:
                break
        counts = dict(bag.counts)
    env.close()
    report = {
        "out": str(args.out),
        "bytes": args.out.stat().st_size,
        "messages": counts,
        "sim_interventions": interventions,
        "collisions": collided,
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
