"""Timing and reporting helpers shared by the ``scripts/bench_*.py`` benchmarks.

Times are medians of individually timed calls after a warm-up, so one slow call (a
page fault, the other core's load) does not move the figure. Device work is timed
between explicit synchronisations by the caller-supplied ``sync``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Collection, Sequence
from types import ModuleType
from typing import Any

__all__ = [
    "TIMING_COLUMNS",
    "add_common_args",
    "add_warp_args",
    "cuda_devices",
    "machine_info",
    "median_time",
    "pin_to_one_core",
    "print_table",
    "report",
    "ring_cloud",
    "rss_mib",
    "timing_row",
    "warp_setup",
    "write_json",
]

#: The timing columns of :func:`timing_row`, after a benchmark's own key columns.
TIMING_COLUMNS = ["median_us", "baseline_us", "speedup", "target_us", "meets_target"]


def add_common_args(ap: argparse.ArgumentParser) -> None:
    """Add the shared ``bench_*`` options: ``--json``, ``--quick``, ``--device``, ``--no-pin``."""
    ap.add_argument("--json", metavar="PATH", help="also write results as JSON ('-' = stdout)")
    ap.add_argument("--quick", action="store_true", help="small sizes and short timings")
    ap.add_argument(
        "--device", default="auto", help="'cpu', 'cuda:N' or 'auto' (CUDA rows when present)"
    )
    ap.add_argument("--no-pin", action="store_true", help="do not pin to one CPU core")


def add_warp_args(
    ap: argparse.ArgumentParser, cuda_only: str, block_dim: str = "CUDA threads per block (tuning)"
) -> None:
    """Add ``--cuda-only`` and ``--block-dim`` of a Warp kernel's benchmark (their help texts).

    ``--block-dim`` is applied by :func:`warp_setup`; what ``--cuda-only`` leaves out is
    the script's own.
    """
    ap.add_argument("--cuda-only", action="store_true", help=cuda_only)
    ap.add_argument("--block-dim", type=int, default=None, help=block_dim)


def warp_setup(args: argparse.Namespace, kernels: ModuleType) -> tuple[list[str], dict[str, Any]]:
    """Start a Warp benchmark from the options of :func:`add_common_args` and :func:`add_warp_args`.

    Sets ``kernels.CUDA_BLOCK_DIM`` to ``--block-dim`` (when given), lists the CUDA
    devices of ``--device`` and pins to one core unless ``--no-pin``.

    Args:
        args: The parsed options.
        kernels: The module whose ``CUDA_BLOCK_DIM`` the launches read.

    Returns:
        The CUDA devices to time, and the run's machine info for :func:`report`:
        :func:`machine_info` plus ``pinned_core``, ``gpus`` (names) and ``cuda_block_dim``.
    """
    import warp as wp

    if args.block_dim is not None:
        kernels.CUDA_BLOCK_DIM = args.block_dim
    cuda = cuda_devices(args.device)
    core = None if args.no_pin else pin_to_one_core()
    return cuda, machine_info() | {
        "pinned_core": core,
        "gpus": [wp.get_device(d).name for d in cuda],
        "cuda_block_dim": kernels.CUDA_BLOCK_DIM,
    }


def timing_row(
    keys: dict[str, Any], t: float, base: float | None, target_us: float | None
) -> dict[str, Any]:
    """One result row: ``keys`` then the :data:`TIMING_COLUMNS`.

    Args:
        keys: The row's identifying columns (component, backend, device, sizes, ...).
        t: Median time per call, s.
        base: The baseline's median time per call, s, or None.
        target_us: The row's target, us, or None.
    """
    us = t * 1e6
    return keys | {
        "median_us": us,
        "baseline_us": None if base is None else base * 1e6,
        "speedup": None if base is None else base / t,
        "target_us": target_us,
        "meets_target": None if target_us is None else us <= target_us,
    }


def report(
    name: str,
    rows: Sequence[dict[str, Any]],
    columns: Sequence[str],
    info: dict[str, Any],
    json_path: str | None,
) -> None:
    """Print the table of benchmark ``name`` and write ``{"machine": info, "rows": rows}``.

    Args:
        name: The script's name, for the title.
        rows: Result rows.
        columns: Columns to print.
        info: :func:`machine_info` plus the run's settings (``pinned_core``, ``gpus``).
        json_path: Where to write the JSON (``-``: stdout), or None.
    """
    title = f"{name}  cpu={info['cpu']}  gpus={info['gpus']}  pinned_core={info['pinned_core']}"
    print_table(rows, columns, title=title)
    if json_path:
        write_json(json_path, {"machine": info, "rows": rows})


def pin_to_one_core() -> int | None:
    """Pin this process to one CPU core (Linux); returns the core or None."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core


def cuda_devices(choice: str) -> list[str]:
    """Warp CUDA devices to benchmark (initialises Warp quietly).

    ``"auto"``: the first CUDA device, if any; ``"cpu"``: none; else the named device.
    """
    import warp as wp

    from pcbf_gym.utils.warp_init import init_warp

    init_warp()
    if choice == "auto":
        return [str(d) for d in wp.get_cuda_devices()][:1]
    return [] if choice == "cpu" else [choice]


def ring_cloud(rng: Any, n: int, radii: tuple[float, float] = (0.8, 6.0), z: float = 0.25) -> Any:
    """A LiDAR-like benchmark cloud: ``(n, 3)`` float32, m, body frame.

    Points at uniform azimuths and radii in ``radii`` (m), all at height ``z``.
    """
    import numpy as np

    theta = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(radii[0], radii[1], n)
    return np.stack([r * np.cos(theta), r * np.sin(theta), np.full(n, z)], 1).astype(np.float32)


def median_time(
    fn: Callable[[], Any],
    *,
    min_time: float = 0.3,
    min_calls: int = 5,
    max_calls: int = 100_000,
    warmup: int = 3,
    sync: Callable[[], Any] | None = None,
    inner: int = 1,
) -> float:
    """Median wall time of ``fn()`` in seconds.

    Args:
        fn: The call to time.
        min_time: Keep calling until this much time (s) has been spent...
        min_calls: ...and at least this many samples were taken.
        max_calls: Upper bound on samples.
        warmup: Untimed calls first (compilation, caches).
        sync: Called before starting and after each sample (device synchronisation).
        inner: Calls per sample (for calls far below a microsecond, or asynchronous
            device launches whose throughput is wanted); the sample is divided by it.
    """
    for _ in range(warmup):
        fn()
    if sync:
        sync()
    samples: list[float] = []
    start = time.perf_counter()
    while len(samples) < max_calls and (
        len(samples) < min_calls or time.perf_counter() - start < min_time
    ):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        if sync:
            sync()
        samples.append((time.perf_counter() - t0) / inner)
    return statistics.median(samples)


def machine_info() -> dict[str, Any]:
    """CPU, Python and core-count facts to store beside benchmark figures.

    ``load_average`` is the system's 1, 5 and 15 minute load when this is called
    (``os.getloadavg``; absent where the platform has none): how busy the machine was,
    measured rather than described, since a shared box's tails move with its load.
    """
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info: dict[str, Any] = {"cpu": cpu, "cores": os.cpu_count()}
    info["python"] = platform.python_version()
    if hasattr(os, "getloadavg"):
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    return info


def rss_mib() -> float:
    """This process's resident set size now, MiB (Linux: ``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def choice_list(choices: Collection[str], flag: str) -> Callable[[str], list[str]]:
    """An argparse ``type`` for a comma-separated list of ``choices`` (``flag`` names it).

    The parser rejects an empty list or an unknown item, naming the choices.
    """

    def parse(text: str) -> list[str]:
        items = text.split(",")
        if not text or any(i not in choices for i in items):
            raise argparse.ArgumentTypeError(f"{flag} must list {sorted(choices)}, got {text!r}")
        return items

    return parse


def print_table(rows: Sequence[dict[str, Any]], columns: Sequence[str], title: str = "") -> None:
    """Print ``rows`` as an aligned plain-text table of the given ``columns``."""

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return "" if v is None else str(v)

    cells = [[fmt(r.get(c)) for c in columns] for r in rows]
    widths = [max([len(c)] + [len(row[i]) for row in cells]) for i, c in enumerate(columns)]
    if title:
        print(title)
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))


def write_json(path: str, payload: dict[str, Any]) -> None:
    """Write ``payload`` as indented JSON (``-`` for stdout)."""
    text = json.dumps(payload, indent=2, default=float)
    if path == "-":
        print(text)
    else:
        with open(path, "w") as f:
            f.write(text + "\n")
