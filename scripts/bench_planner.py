#!/usr/bin/env python
"""Benchmark the planners: Mariner per call and in batches, CPU and CUDA.

Every row gives the median time per call and its speed-up over a plain float64 numpy
implementation timed in the same run (``pcbf_gym.planning.mariner_reference``: a Python
loop over the needles; a Python loop of it for batches). CPU rows run pinned to one
core.

Clouds (``N`` points, body frame): ``ring`` is LiDAR-like, like ``bench_filter``'s (points
0.8-6 m away in every direction), but in the needles' plane (``z = --z``, default 0):
at the Go2's LiDAR height z = 0.25 m > c_n = 0.2 m every point lies above the needles
and Mariner has nothing to do. ``near`` puts every point within the longest needle's
reach (0.3-3.2 m), the windowed paths' worst realistic case.

Sections are functions ``rows(ctx) -> list[dict]`` listed in ``SECTIONS``; to add one
(e.g. the full filtered environment step), write the function and append it there.

Usage:
    python scripts/bench_planner.py            # table
    python scripts/bench_planner.py --json out.json
    python scripts/bench_planner.py --quick    # smaller sizes (smoke test)
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import numpy as np

from pcbf_gym.planning import Mariner
from pcbf_gym.planning.mariner_reference import mariner_reference
from pcbf_gym.utils import bench
from pcbf_gym.utils.logs import configure_logging

TARGETS_US = {
    ("env_step_filter_mariner", "numpy", "cpu", "paper", 1024, 1): 500.0,  # >= 2,000 steps/s
    ("mariner", "numpy", "cpu", "ring", 1024, 1): 100.0,
    # mean t_LP and t_CBF 10x below the paper's 0.37 ms and 0.78 ms, in closed loop
    ("subgoal_update_in_loop", "warp", "cpu", "paper", 1024, 1): 37.0,
    ("filter_step_in_loop", "numpy", "cpu", "paper", 1024, 1): 78.0,
}
COLUMNS = [
    "component",
    "backend",
    "kernel",
    "device",
    "cloud",
    "order",
    "N",
    "B",
    *bench.TIMING_COLUMNS,
    "steps_per_s",
]


@dataclass
class Context:
    """What every section needs: sizes, devices, timing budget, random source."""

    rng: np.random.Generator
    cuda: list[str]
    min_time: float
    n_points: int
    batches: list[int]
    orders: list[int]
    z: float
    kernels: list[str]
    cpu_rows: bool


def cloud(rng: np.random.Generator, n: int, kind: str = "ring", z: float = 0.0) -> np.ndarray:
    """``ring``: 0.8-6 m in every direction; ``near``: 0.3-3.2 m. float32 like a scan."""
    return bench.ring_cloud(rng, n, (0.8, 6.0) if kind == "ring" else (0.3, 3.2), z)


def row(
    component: str,
    backend: str,
    kernel: str,
    device: str,
    cloud_kind: str,
    order: int,
    n: int,
    b: int,
    t: float,
    base: float | None,
) -> dict[str, Any]:
    target = TARGETS_US.get((component, backend, device.split(":")[0], cloud_kind, n, b))
    keys = {"component": component, "backend": backend, "kernel": kernel, "device": device}
    keys |= {"cloud": cloud_kind, "order": order, "N": n, "B": b}
    return bench.timing_row(keys, t, base, target)


def _warp_mariner(order: int, device: str, kernel: str) -> Mariner:
    return Mariner(order=order, backend="warp", device=device, warp_kernel=kernel)


def single_rows(ctx: Context) -> list[dict]:
    """One cloud per call: reference, numpy, Warp CPU (every kernel), Warp CUDA."""
    rows = []
    n = ctx.n_points
    target = np.array([4.0, 1.5])
    for kind in ("ring", "near"):
        p = cloud(ctx.rng, n, kind, ctx.z)
        for order in ctx.orders:
            ref = Mariner(order=order)
            base = bench.median_time(
                lambda p=p, a=ref.angles, o=order: mariner_reference(p, target, a, order=o),
                min_time=ctx.min_time,
            )
            rows.append(row("mariner", "reference", "", "cpu", kind, order, n, 1, base, base))
            t = bench.median_time(lambda m=ref, p=p: m(p, target), min_time=ctx.min_time)
            rows.append(row("mariner", "numpy", "", "cpu", kind, order, n, 1, t, base))
            for device in ["cpu", *ctx.cuda] if ctx.cpu_rows else ctx.cuda:
                for kernel in ctx.kernels:
                    m = _warp_mariner(order, device, kernel)
                    t = bench.median_time(lambda m=m, p=p: m(p, target), min_time=ctx.min_time)
                    rows.append(row("mariner", "warp", kernel, device, kind, order, n, 1, t, base))
    return rows


def batch_rows(ctx: Context) -> list[dict]:
    """``B`` masked clouds per call: numpy and Warp on CPU, Warp (+ CUDA graph) on GPU."""
    import warp as wp

    from pcbf_gym.planning import mariner_warp

    rows = []
    n = ctx.n_points
    order = ctx.orders[0]
    angles = Mariner(order=order).angles
    for b in ctx.batches:
        p = np.stack([cloud(ctx.rng, n, "ring", ctx.z) for _ in range(b)])
        mask = ctx.rng.random((b, n)) < 0.9
        target = ctx.rng.uniform(-5.0, 5.0, (b, 2)).astype(np.float32)

        def loop(p=p, mask=mask, target=target):
            for i in range(len(p)):
                mariner_reference(p[i][mask[i]], target[i], angles, order=order)

        base = bench.median_time(loop, min_time=ctx.min_time, min_calls=3, warmup=1)
        rows.append(
            row("batch_mariner", "reference_loop", "", "cpu", "ring", order, n, b, base, base)
        )
        if ctx.cpu_rows:
            m = Mariner(order=order)
            t = bench.median_time(
                lambda m=m, p=p, t=target, k=mask: m.batch(p, t, k),
                min_time=ctx.min_time,
                min_calls=3,
            )
            rows.append(row("batch_mariner", "numpy", "", "cpu", "ring", order, n, b, t, base))
            kernel = mariner_warp.CPU_KERNEL
            m = _warp_mariner(order, "cpu", kernel)
            t = bench.median_time(
                lambda m=m, p=p, t=target, k=mask: m.batch(p, t, k),
                min_time=ctx.min_time,
                min_calls=3,
            )
            rows.append(row("batch_mariner", "warp", kernel, "cpu", "ring", order, n, b, t, base))
        for dev in ctx.cuda:
            pd = wp.array(p, dtype=wp.vec3, device=dev)
            md = wp.array(mask.view(np.uint8), dtype=wp.uint8, device=dev)
            td = wp.array(target, dtype=wp.vec2, device=dev)
            sync = lambda dev=dev: wp.synchronize_device(dev)  # noqa: E731
            for kernel in ctx.kernels:
                m = _warp_mariner(order, dev, kernel)
                call = lambda m=m, pd=pd, td=td, md=md: m.batch(pd, td, md)  # noqa: E731
                t = bench.median_time(call, min_time=ctx.min_time, sync=sync, inner=10)
                rows.append(row("batch_mariner", "warp", kernel, dev, "ring", order, n, b, t, base))
                call()
                with wp.ScopedCapture(device=dev) as cap:
                    call()
                t = bench.median_time(
                    lambda cap=cap: wp.capture_launch(cap.graph),
                    min_time=ctx.min_time,
                    sync=sync,
                    inner=50,
                )
                rows.append(
                    row("batch_mariner_graph", "warp", kernel, dev, "ring", order, n, b, t, base)
                )
    return rows


def _env_step_time(env: Any, steps: int) -> float:
    """Mean wall time (s) of ``env.step`` under the performance controller, resets excluded."""
    from agents.performance import PerformanceController

    ctrl = PerformanceController()
    obs, _ = env.reset(seed=0, options={"world_id": 0})
    total, world = 0.0, 0
    for _ in range(steps):
        action = ctrl.act(obs)
        t0 = time.perf_counter()
        obs, _, term, trunc, _ = env.step(action)
        total += time.perf_counter() - t0
        if term or trunc:
            world += 1
            obs, _ = env.reset(options={"world_id": world})
    return total / steps


def env_step_rows(ctx: Context) -> list[dict]:
    """One env step, bare and with the filter (and Mariner, amortised at 2 Hz), one core.

    The baseline of each row is the bare env step timed in the same run, so ``speedup``
    below 1 is the filter's overhead factor; the target is >= 2,000 filtered steps/s.
    """
    import gymnasium as gym

    import pcbf_gym  # noqa: F401
    from pcbf_gym.wrappers import MarinerSubgoal, VesselSafetyFilter

    if not ctx.cpu_rows:
        return []
    steps = 300 if ctx.min_time < 0.1 else 3000
    make = lambda: gym.make("pcbf_gym/Go2Nav-v0").unwrapped  # noqa: E731
    stacks = [
        ("env_step_bare", make),
        ("env_step_filter", lambda: VesselSafetyFilter(make())),
        ("env_step_filter_mariner", lambda: VesselSafetyFilter(MarinerSubgoal(make()))),
    ]
    base = None
    rows = []
    for name, build in stacks:
        t = _env_step_time(build(), steps)
        base = t if base is None else base
        r = row(name, "numpy", "-", "cpu", "paper", 2, 1024, 1, t, base)
        r["steps_per_s"] = 1.0 / t
        rows.append(r)
    return rows


def _in_loop_times(backend: str, worlds: int) -> tuple[list[float], list[float]]:
    """Mariner ``plan_time`` per update and ``filter_time`` per step, pipeline driving."""
    import gymnasium as gym

    import pcbf_gym  # noqa: F401
    from agents.performance import PerformanceController
    from pcbf_gym.wrappers import MarinerSubgoal, VesselSafetyFilter

    env = VesselSafetyFilter(
        MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0"), mode="replace", backend=backend)
    )
    ctrl, plan, filt = PerformanceController(), [], []
    for world in range(worlds):
        obs, _ = env.reset(seed=0, options={"world_id": world})
        for _ in range(600):
            obs, _, term, trunc, info = env.step(ctrl.act(obs))
            filt.append(info["safety"]["filter_time"])
            if info["mariner"]["updated"]:
                plan.append(info["mariner"]["plan_time"])
            if term or trunc:
                break
    return plan, filt


def subgoal_update_rows(ctx: Context) -> list[dict]:
    """``MarinerSubgoal``'s whole update (the benchmark's t_LP), numpy vs fused Warp.

    ``subgoal_update``: the update repeated on one LiDAR cloud (warm caches; ``N`` = its
    hits, a dense scene next to an obstacle).
    ``subgoal_update_in_loop``: the mean ``plan_time`` while the complete pipeline
    drives the paper worlds, as ``scripts/benchmark.py`` measures t_LP: between two
    updates the simulator and the LiDAR evict the planner from the caches. The
    baseline of both is the numpy path timed the same way. ``filter_step_in_loop``: the
    benchmark's t_CBF (Vessel + CBF-QP per step) from the same drive (fused-Mariner
    run; its baseline is the filter step of the numpy-Mariner run).
    """
    import gymnasium as gym

    import pcbf_gym  # noqa: F401
    from pcbf_gym.wrappers import MarinerSubgoal

    if not ctx.cpu_rows:
        return []
    warm: dict[str, float] = {}
    for backend in ("numpy", "warp"):
        env = MarinerSubgoal(gym.make("pcbf_gym/Go2Nav-v0"), mode="replace", backend=backend)
        obs, info = env.reset(seed=0, options={"world_id": 3})
        for _ in range(20):
            obs, *_, info = env.step(np.array([0.5, 0.0, 0.0], np.float32))
        pose, hits = info["pose"], len(info["points_b"])
        plan = lambda e=env, o=obs, i=info, p=pose: e._plan(o, i, p)  # noqa: E731
        warm[backend] = bench.median_time(plan, min_time=ctx.min_time)
    worlds = 2 if ctx.min_time < 0.1 else 10
    drives = {b: _in_loop_times(b, worlds) for b in ("numpy", "warp")}
    loop = {b: float(np.mean(plan)) for b, (plan, _) in drives.items()}
    filt = {b: float(np.mean(f)) for b, (_, f) in drives.items()}
    rows = []
    for name, t, n in (("subgoal_update", warm, hits), ("subgoal_update_in_loop", loop, 1024)):
        for backend in ("numpy", "warp"):
            kernel = "fused" if backend == "warp" else "window"
            rows.append(row(name, backend, kernel, "cpu", "paper", 2, n, 1, t[backend], t["numpy"]))
    rows.append(
        row(
            "filter_step_in_loop",
            "numpy",
            "-",
            "cpu",
            "paper",
            1,
            1024,
            1,
            filt["warp"],
            filt["numpy"],
        )
    )
    return rows


#: Benchmark sections in run order: ``(name, rows(ctx))``. Append new ones here.
SECTIONS: list[tuple[str, Callable[[Context], list[dict]]]] = [
    ("single", single_rows),
    ("batch", batch_rows),
    ("env_step", env_step_rows),
    ("subgoal_update", subgoal_update_rows),
]


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    bench.add_common_args(ap)
    names = [name for name, _ in SECTIONS]
    ap.add_argument("--sections", default=",".join(names), help=f"comma list of: {names}")
    ap.add_argument("--points", type=int, default=1024, help="points per cloud N")
    ap.add_argument("--orders", default="2,4", help="needle orders (batch rows use the first)")
    ap.add_argument("--z", type=float, default=0.0, help="height of the clouds (m, body frame)")
    ap.add_argument(
        "--warp-kernel",
        default="all",
        help="Warp scale kernels to time: comma list of tiled, window, or 'all'",
    )
    bench.add_warp_args(
        ap,
        cuda_only="no numpy / Warp-CPU rows (the reference stays)",
        block_dim="CUDA threads per block (tiled)",
    )
    args = ap.parse_args(argv)
    from pcbf_gym.planning import mariner_warp

    cuda, info = bench.warp_setup(args, mariner_warp)
    kernels = (
        list(mariner_warp.KERNELS) if args.warp_kernel == "all" else args.warp_kernel.split(",")
    )
    ctx = Context(
        rng=np.random.default_rng(0),
        cuda=cuda,
        min_time=0.05 if args.quick else 0.3,
        n_points=args.points,
        batches=[1, 64] if args.quick else [1, 64, 1024],
        orders=[int(o) for o in args.orders.split(",")],
        z=args.z,
        kernels=kernels,
        cpu_rows=not args.cuda_only,
    )
    selected = set(args.sections.split(","))
    unknown = selected - set(names)
    if unknown:
        ap.error(f"unknown sections {sorted(unknown)}; choose from {names}")
    rows: list[dict] = []
    for name, section in SECTIONS:
        if name in selected:
            rows += section(ctx)
    info |= {
        "cpu_kernel": mariner_warp.CPU_KERNEL,
        "cuda_kernel": mariner_warp.CUDA_KERNEL,
        "z": args.z,
    }
    bench.report("bench_planner", rows, COLUMNS, info, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
