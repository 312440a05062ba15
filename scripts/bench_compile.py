#!/usr/bin/env python
"""How long the package's Warp kernel modules take to build from a cold cache.

A fresh machine (a new GPU lease, a CI runner, a user's first run) compiles every kernel
module before its first launch; the cache in ``~/.cache/warp`` does not travel with the
code. Each module under ``pcbf_gym/`` that defines a ``@wp.kernel`` is built ahead of
time into an empty folder (``warp.compile_aot_module``): for the CPU (the host's C++
compiler) and for CUDA (NVRTC, for ``--arch``; no GPU needed). The package builds its
modules forward only (``pcbf_gym.utils.warp_init.MODULE_OPTIONS``: no backward pass, since
nothing here is differentiated); ``--baseline`` also builds each with Warp's default
backward pass, in the same run, and prints the ratio.

Usage:
    python scripts/bench_compile.py [--targets cpu,cuda] [--arch 90] [--modules NAME,...]
        [--baseline] [--json out.json]
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import warp as wp

from pcbf_gym.utils.bench import choice_list, machine_info, print_table, write_json
from pcbf_gym.utils.warp_init import MODULE_OPTIONS, init_warp

ROOT = Path(__file__).resolve().parents[1]
TARGETS = ("cpu", "cuda")
#: Built once per target before the timed builds (the smallest module).
WARM_UP = "pcbf_gym.vector.row_copy"


def kernel_modules() -> list[str]:
    """Dotted names of the package's modules that define a Warp kernel."""
    return sorted(
        ".".join(p.relative_to(ROOT).with_suffix("").parts)
        for p in (ROOT / "pcbf_gym").rglob("*.py")
        if "@wp.kernel" in p.read_text()
    )


def build_seconds(name: str, target: str, arch: int, backward: bool) -> float:
    """Seconds to build module ``name`` for ``target`` into an empty folder."""
    wp.set_module_options({"enable_backward": backward}, module=name)
    try:
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            if target == "cpu":
                wp.compile_aot_module(name, device="cpu", module_dir=out)
            else:
                wp.compile_aot_module(name, arch=arch, module_dir=out)
            return time.perf_counter() - t0
    finally:
        wp.set_module_options(MODULE_OPTIONS, module=name)


def main(argv: list[str] | None = None) -> int:
    modules = kernel_modules()
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--targets", type=choice_list(TARGETS, "--targets"), default=list(TARGETS))
    ap.add_argument("--arch", type=int, default=90, help="CUDA compute capability x 10")
    ap.add_argument("--modules", type=choice_list(modules, "--modules"), default=modules)
    ap.add_argument("--baseline", action="store_true",
                    help="also build with the backward pass (Warp's default)")  # fmt: skip
    ap.add_argument("--json", metavar="PATH", help="also write results as JSON ('-' = stdout)")
    args = ap.parse_args(argv)
    if args.arch < 50:
        ap.error(f"--arch must be a CUDA compute capability x 10 (>= 50), got {args.arch}")
    init_warp()
    importlib.import_module(WARM_UP)
    for target in args.targets:  # the compilers' own start-up, once, outside the timing
        build_seconds(WARM_UP, target, args.arch, False)
    rows: list[dict[str, Any]] = []
    for name in args.modules:
        importlib.import_module(name)
        for target in args.targets:
            row: dict[str, Any] = {"module": name.removeprefix("pcbf_gym."), "target": target,
                                   "seconds": round(build_seconds(name, target, args.arch,
                                                                  False), 1)}  # fmt: skip
            if args.baseline:
                base = build_seconds(name, target, args.arch, True)
                row |= {"with_backward_s": round(base, 1),
                        "speedup": round(base / max(row["seconds"], 1e-9), 1)}  # fmt: skip
            rows.append(row)
            print(f"  {row['module']:40s} {target:4s} {row['seconds']:7.1f} s", flush=True)
    columns = ["module", "target", "seconds", *(["with_backward_s", "speedup"]
                                                if args.baseline else [])]  # fmt: skip
    print_table(rows, columns, title=f"cold builds (CUDA: sm_{args.arch})")
    if args.json:
        write_json(args.json, {"machine": machine_info(), "arch": args.arch, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
