#!/usr/bin/env python
"""Benchmark the Vessel CBF and the CBF-QP: single clouds and batches, CPU and CUDA.

Every row gives the median time per call and its speed-up over a plain float64 numpy
implementation timed in the same run (``pcbf_gym.cbf.reference`` for the Vessel, the
textbook closed form for the QP, a fresh OSQP set-up per call for the bounded QP, and a
Python loop of those for batches). CPU rows run pinned to one core.

Usage:
    python scripts/bench_filter.py            # table
    python scripts/bench_filter.py --json out.json
    python scripts/bench_filter.py --quick    # smaller sizes (smoke test)
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import numpy as np
import osqp
import scipy.sparse as sp

from pcbf_gym.cbf import CBFQP, BatchSafetyFilter, Vessel
from pcbf_gym.cbf.reference import vessel_reference
from pcbf_gym.utils import bench
from pcbf_gym.utils.logs import configure_logging

BOUNDS = ((-1.0, -1.0, -2.0), (1.0, 1.0, 2.0))
W = np.diag([1.0, 1.1, 1.2])
GAMMA = 2.0
TARGETS_US = {
    ("vessel", "numpy", "cpu", 1024, 1): 20.0,
    ("qp_closed_form", "numpy", "cpu", 1024, 1): 5.0,
    ("qp_osqp_bounds", "osqp", "cpu", 1024, 1): 50.0,
    ("batch_vessel_qp_graph", "warp", "cuda", 1024, 4096): 50.0,
}


def cloud(rng: np.random.Generator, n: int) -> np.ndarray:
    """A LiDAR-like ring: points 0.8-6 m away at LiDAR height, float32 like a scan."""
    return bench.ring_cloud(rng, n)


def naive_closed_form(u_ref: np.ndarray, h: float, a: np.ndarray) -> np.ndarray:
    w_inv = np.linalg.inv(W)
    b = -GAMMA * h
    if a @ u_ref >= b:
        return u_ref
    return u_ref + (b - a @ u_ref) / (a @ w_inv @ a) * (w_inv @ a)


def naive_osqp(u_ref: np.ndarray, h: float, a: np.ndarray) -> np.ndarray:
    prob = osqp.OSQP()
    A = sp.csc_matrix(np.vstack([a, np.eye(3)]))
    lo = np.concatenate([[-GAMMA * h], BOUNDS[0]])
    hi = np.concatenate([[np.inf], BOUNDS[1]])
    prob.setup(
        sp.csc_matrix(2 * W), -2 * W @ u_ref, A, lo, hi, verbose=False, eps_abs=1e-6, eps_rel=1e-6
    )
    return prob.solve().x


def qp_problems(rng: np.random.Generator, p: np.ndarray, k: int = 64) -> list[tuple]:
    """``k`` binding CBF-QPs from the Vessel on perturbed copies of cloud ``p``.

    References are drawn so the constraint binds and (for the bounded QP) the
    closed-form point leaves the box, so every solve does its full work; consecutive
    problems differ, as in a control loop, so warm starts are not free wins.
    """
    vessel = Vessel()
    out = []
    for _ in range(k):
        r = vessel(p + rng.normal(scale=0.05, size=p.shape).astype(np.float32))
        u_ref = -np.sign(r.grad) * rng.uniform(0.8, 1.5, 3) * np.array([1.0, 1.0, 2.0])
        out.append((u_ref, min(r.h, -0.05), r.grad))
    return out


def cycle(problems: list[tuple], solve: Any) -> Any:
    """A zero-argument callable solving the next problem of ``problems`` each call."""
    state = {"i": 0}

    def call() -> Any:
        i = state["i"] = (state["i"] + 1) % len(problems)
        return solve(*problems[i])

    return call


def row(
    component: str, backend: str, device: str, n: int, b: int, t: float, base: float | None
) -> dict[str, Any]:
    keys = {"component": component, "backend": backend, "device": device, "N": n, "B": b}
    return bench.timing_row(
        keys, t, base, TARGETS_US.get((component, backend, device.split(":")[0], n, b))
    )


def single_rows(
    rng: np.random.Generator, sizes: list[int], cuda: list[str], min_time: float
) -> list[dict]:
    rows = []
    for n in sizes:
        p = cloud(rng, n)
        base = bench.median_time(
            lambda p=p: vessel_reference(p.astype(np.float64)), min_time=min_time
        )
        rows.append(row("vessel", "reference", "cpu", n, 1, base, base))
        for backend, device in [("numpy", "cpu"), ("warp", "cpu"), *(("warp", d) for d in cuda)]:
            v = Vessel(backend=backend, device=device)
            rows.append(
                row(
                    "vessel",
                    backend,
                    device,
                    n,
                    1,
                    bench.median_time(lambda v=v, p=p: v(p), min_time=min_time),
                    base,
                )
            )
        problems = qp_problems(rng, p)
        qp, qpb = CBFQP(), CBFQP(lower=BOUNDS[0], upper=BOUNDS[1], method="osqp")
        for name, backend, solver, naive in [
            ("qp_closed_form", "numpy", qp, naive_closed_form),
            ("qp_osqp_bounds", "osqp", qpb, naive_osqp),
        ]:
            base = bench.median_time(cycle(problems, naive), min_time=min_time)
            t = bench.median_time(cycle(problems, solver.solve), min_time=min_time)
            rows.append(row(name, backend, "cpu", n, 1, t, base))
    return rows


def batch_rows(
    rng: np.random.Generator,
    batches: list[int],
    n: int,
    cuda: list[str],
    min_time: float,
    cpu: bool = True,
) -> list[dict]:
    import warp as wp

    rows = []
    qp = CBFQP()
    for b in batches:
        p = np.stack([cloud(rng, n) for _ in range(b)])
        mask = rng.random((b, n)) < 0.8
        u_ref = rng.normal(size=(b, 3)).astype(np.float32)

        def loop(p=p, mask=mask, u_ref=u_ref):
            for i in range(len(p)):
                h, _, tw, _ = vessel_reference(p[i][mask[i]].astype(np.float64))
                naive_closed_form(u_ref[i].astype(np.float64), h, tw[[0, 1, 5]])

        base = bench.median_time(loop, min_time=min_time, min_calls=3, warmup=1) if cpu else None
        if cpu:
            rows.append(row("batch_vessel_qp", "reference_loop", "cpu", n, b, base, base))
        for backend in ("numpy", "warp") if cpu else ():
            f = BatchSafetyFilter(Vessel(backend=backend), qp)
            t = bench.median_time(
                lambda f=f, p=p, m=mask, u=u_ref: f(p, u, m), min_time=min_time, min_calls=3
            )
            rows.append(row("batch_vessel_qp", backend, "cpu", n, b, t, base))
        for dev in cuda:
            f = BatchSafetyFilter(Vessel(backend="warp", device=dev), qp)
            pd = wp.array(p, dtype=wp.vec3, device=dev)
            md = wp.array(mask.view(np.uint8), dtype=wp.uint8, device=dev)
            ud = wp.array(u_ref, dtype=wp.vec3, device=dev)
            sync = lambda dev=dev: wp.synchronize_device(dev)  # noqa: E731
            t = bench.median_time(
                lambda f=f, pd=pd, ud=ud, md=md: f(pd, ud, md),
                min_time=min_time,
                sync=sync,
                inner=10,
            )
            rows.append(row("batch_vessel_qp", "warp", dev, n, b, t, base))
            f(pd, ud, md)
            with wp.ScopedCapture(device=dev) as cap:
                f(pd, ud, md)
            t = bench.median_time(
                lambda cap=cap: wp.capture_launch(cap.graph), min_time=min_time, sync=sync, inner=50
            )
            rows.append(row("batch_vessel_qp_graph", "warp", dev, n, b, t, base))
    return rows


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    bench.add_common_args(ap)
    ap.add_argument("--sections", default="single,batch", help="comma list of: single, batch")
    bench.add_warp_args(ap, cuda_only="skip CPU rows of the batch section")  # a block per env
    args = ap.parse_args(argv)
    from pcbf_gym.cbf import vessel_warp

    cuda, info = bench.warp_setup(args, vessel_warp)
    rng = np.random.default_rng(0)
    sizes = [256, 1024] if args.quick else [256, 1024, 4096, 16384]
    batches = [1, 64] if args.quick else [1, 64, 1024, 4096]
    min_time = 0.05 if args.quick else 0.3
    sections = set(args.sections.split(","))
    rows = single_rows(rng, sizes, cuda, min_time) if "single" in sections else []
    if "batch" in sections:
        rows += batch_rows(rng, batches, 1024, cuda, min_time, cpu=not args.cuda_only)
    cols = ["component", "backend", "device", "N", "B", *bench.TIMING_COLUMNS]
    bench.report("bench_filter", rows, cols, info, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
