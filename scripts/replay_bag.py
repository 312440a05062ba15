#!/usr/bin/env python
"""Replay a recorded ROS 2 bag through the filter core, offline, and summarise it.

Reads the node config's cloud and command topics from a rosbag2 folder or a bare
``.mcap``/``.db3`` file, steps a :class:`pcbf_gym.deploy.FilterCore` as the node would
(:func:`pcbf_gym.deploy.replay.replay`), prints the summary as JSON (steps, messages,
steps by status code, stops, interventions, the smallest barrier value) and, with
``--record``, writes every step's inputs, command, h and status to an MCAP file that
Foxglove opens.

Usage:
    python scripts/replay_bag.py tests/data/sim_go2.mcap --config configs/deploy/sim_go2.yaml
    python scripts/replay_bag.py my_bag/ --config configs/deploy/go2.yaml --record out.mcap
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", type=Path, help="rosbag2 folder or .mcap/.db3 file")
    parser.add_argument("--config", type=Path, help="NodeConfig YAML (default: the defaults)")
    parser.add_argument("--tick", choices=("control", "message"), default="control")
    parser.add_argument("--record", type=Path, help="write the steps to this .mcap")
    parser.add_argument("--no-clouds", action="store_true", help="leave clouds out of --record")
    parser.add_argument("--overwrite", action="store_true", help="replace --record's file")
    args = parser.parse_args(argv)

    from pcbf_gym.deploy.replay import BagError, replay

    try:
        result = replay(
            args.bag,
            args.config,
            tick=args.tick,
            record=args.record,
            record_clouds=not args.no_clouds,
            overwrite=args.overwrite,
        )
    except (BagError, FileNotFoundError, FileExistsError) as err:
        print(f"replay_bag: {err}", file=sys.stderr)
        return 2
    summary = result.summary()
    if args.record is not None:
        summary["record"] = str(args.record)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
