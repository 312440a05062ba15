#!/usr/bin/env python
"""Benchmark the device hold check where most commands fail and are tightened.

``B`` robots each face a wall of 64 points at a barrier value of 0.1-0.8 and drive at
it at 0.4-1 m/s (a third already moving at the wall at full speed), with the rest of a
LiDAR-sized cloud (``--points``) 3-6 m away. Every row times
:meth:`~pcbf_gym.cbf.intersample_warp.DeviceHoldCheck.secure` on torch tensors (the
device path: pass test, projection, push, retreat, escapes, fallback in one launch)
against the numpy ``HoldCheck.secure`` (float64, numpy Vessel) on the same batch in the
same run, for static points and for moving ones (``obstacle_speed``: the retreat also
tries the planar escapes). ``tightened`` / ``fallback``: shares of the envs;
``evals``: the mean hold evaluations per env.

Usage:
    python scripts/bench_hold.py                    # table, CPU (+ CUDA when present)
    python scripts/bench_hold.py --json out.json --points 1024 --envs 256
    python scripts/bench_hold.py --quick            # small sizes (smoke test)
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import numpy as np

from pcbf_gym.cbf import Vessel
from pcbf_gym.cbf.intersample import HOLD_STATUSES, HoldCheck
from pcbf_gym.cbf.vessel import VesselConfig
from pcbf_gym.utils import bench
from pcbf_gym.utils.logs import configure_logging

BOX = ((-1.0, -1.0, -2.0), (1.0, 1.0, 2.0))
WALL = 64
COLUMNS = ["speed", "device", "envs", "points", "tightened", "fallback", "evals",
           *bench.TIMING_COLUMNS]  # fmt: skip


def scene(b: int, n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    """``(points (b, n, 3) float32, commands (b, 3), velocities (b, 3))``, body frame."""
    if n < WALL:
        raise ValueError(f"n (points per cloud) must be at least {WALL} (the wall), got {n}")
    rng = np.random.default_rng(seed)
    phi = rng.uniform(-np.pi, np.pi, b)
    ahead, side = np.stack((np.cos(phi), np.sin(phi)), 1), np.stack((-np.sin(phi), np.cos(phi)), 1)
    cfg = VesselConfig()
    a, b_axis = cfg.semi_axes[:2]
    radius = 1.0 / np.sqrt(np.cos(phi) ** 2 / a**2 + np.sin(phi) ** 2 / b_axis**2)
    dist = radius * np.sqrt(cfg.beta + rng.uniform(0.1, 0.8, b))
    along = rng.uniform(-0.5, 0.5, (b, WALL, 1))
    wall = ahead[:, None] * dist[:, None, None] + side[:, None] * along
    ang, r = rng.uniform(-np.pi, np.pi, (b, n - WALL)), rng.uniform(3.0, 6.0, (b, n - WALL))
    far = np.stack((r * np.cos(ang), r * np.sin(ang)), 2)
    xy = np.concatenate((wall, far), 1)
    pts = np.concatenate((xy, rng.uniform(-0.1, 0.1, (b, n, 1))), 2).astype(np.float32)
    speed = rng.uniform(0.4, 1.0, (b, 1))
    u = np.concatenate((ahead * speed, rng.uniform(-1.0, 1.0, (b, 1))), 1)
    v0 = u.copy()
    rushing = rng.random(b) < 1 / 3
    v0[rushing, :2] = ahead[rushing]
    return pts, np.clip(u, *BOX), np.clip(v0, *BOX)


def holds(speed: float, device: str) -> tuple[HoldCheck, HoldCheck]:
    """The check on a Warp Vessel on ``device`` and on a numpy Vessel (the baseline)."""
    cfg = VesselConfig(obstacle_speed=speed)

    def check(vessel: Vessel) -> HoldCheck:
        return HoldCheck(vessel, 0.1, 10, 0.05, 0.05, 5, *BOX, scan_latency=0.03)

    return check(Vessel.from_config(cfg, "warp", device)), check(Vessel.from_config(cfg, "numpy"))


def row_for(speed: float, device: str, envs: int, points: int, min_time: float) -> dict:
    """One row: the device path against the numpy check on the same batch."""
    import torch

    from pcbf_gym.cbf.intersample_warp import DeviceHoldCheck

    warp_hold, numpy_hold = holds(speed, device)
    pts, u, v0 = scene(envs, points)
    res = numpy_hold.barrier.batch(pts)
    h0, grad = np.asarray(res.h, np.float64), np.asarray(res.grad, np.float64)
    dev = "cuda" if device.startswith("cuda") else "cpu"
    args = [torch.as_tensor(x, dtype=torch.float32, device=dev) for x in (pts, u, h0, v0)]
    check = DeviceHoldCheck(warp_hold)
    g = torch.as_tensor(grad, dtype=torch.float32, device=dev)
    sync = torch.cuda.synchronize if dev == "cuda" else None
    t = bench.median_time(lambda: check.secure(*args, None, g), min_time=min_time, sync=sync)
    base = bench.median_time(lambda: numpy_hold.secure(pts, u, h0, v0, None, grad),
                             min_time=min_time, min_calls=3, warmup=1)  # fmt: skip
    out = check.secure(*args, None, g)
    status = np.asarray(HOLD_STATUSES)[out.status.cpu().numpy()]
    keys = {"speed": speed, "device": device, "envs": envs, "points": points,
            "tightened": float(np.mean(status == "tightened")),
            "fallback": float(np.mean(status == "fallback")),
            "evals": float(out.evaluations.float().mean())}  # fmt: skip
    return bench.timing_row(keys, t, base, None)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    bench.add_common_args(ap)
    ap.add_argument("--envs", type=int, default=128, help="robots in the batch")
    ap.add_argument("--points", type=int, default=1024, help="points per cloud (>= 64)")
    args = ap.parse_args(argv)
    configure_logging()
    if args.envs < 1:
        ap.error(f"--envs must be >= 1, got {args.envs}")
    if args.points < WALL:
        ap.error(f"--points must be >= {WALL} (the wall), got {args.points}")
    envs, points = (16, 128) if args.quick else (args.envs, args.points)
    core = None if args.no_pin else bench.pin_to_one_core()
    devices = (["cpu"] if args.device in ("auto", "cpu") else []) + bench.cuda_devices(args.device)
    min_time = 0.05 if args.quick else 0.5
    rows = [row_for(s, d, envs, points, min_time) for s in (0.0, 0.5) for d in devices]
    info: dict[str, Any] = bench.machine_info() | {"pinned_core": core, "gpus": devices[1:]}
    bench.report("bench_hold", rows, COLUMNS, info, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
