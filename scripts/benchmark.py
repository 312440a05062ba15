#!/usr/bin/env python
"""Reproduce the paper's comparison (Table I) and the ablations on seeded paper worlds.

Runs every method on worlds 0..N-1 in parallel (all cores, progress bar), caching each
episode under ``--cache`` so an interrupted run resumes; prints the table in the paper's
layout with the paper's numbers beside ours, and writes JSON, CSV and figures to
``--out``.

Usage:
    python scripts/benchmark.py                                   # 50 worlds, all methods
    python scripts/benchmark.py --worlds 10 --methods ours,vessel_only
    python scripts/benchmark.py --lidar-noise 0.02 --workers 2
    python scripts/benchmark.py --ray                             # a local Ray instance
    python scripts/benchmark.py --ray --address auto              # an existing Ray cluster
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import _single_thread  # noqa: F401  (thread limits, before numpy loads)
import numpy as np

from pcbf_gym.benchmark import (
    episode_rows,
    format_table,
    method_names,
    relative_metrics,
    to_csv_rows,
)
from pcbf_gym.benchmark.registry import load_plugins
from pcbf_gym.benchmark.runner import RunConfig, run_all
from pcbf_gym.robots.legged_policy import packaged_policy_path
from pcbf_gym.utils.logs import configure_logging
from pcbf_gym.utils.optional import require_extra

REFERENCE_STYLE = {"color": "black", "ls": "-", "marker": None, "lw": 2.6, "zorder": 5}
"""The reference method's (``ours``) line: black, thick, drawn on top."""
STYLES = [
    (color, ls, marker)
    for ls, marker in (("-", "o"), ("--", "s"), (":", "^"), ("-.", "D"))
    for color in ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")
]
"""Distinct (colour, line style, marker) per other method, 20 of them, in method order."""


def method_styles(methods: list[str], reference: str) -> dict[str, dict]:
    """Matplotlib line keywords per method: the reference highlighted, the rest unique."""
    others = [m for m in methods if m != reference]
    if len(others) > len(STYLES):
        raise ValueError(f"at most {len(STYLES) + 1} methods can be told apart in one plot")
    styles = {reference: REFERENCE_STYLE} if reference in methods else {}
    for m, (color, ls, marker) in zip(others, STYLES, strict=False):
        styles[m] = {"color": color, "ls": ls, "marker": marker, "lw": 1.2, "zorder": 3}
    return styles


def plot_trajectories(
    poses: dict[tuple[str, int], np.ndarray], methods, world_ids, reference: str, out: Path
) -> None:
    """``trajectories.png``: every method's driven path on the first six worlds (m)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    from pcbf_gym.worlds import paper_world

    styles = method_styles(list(methods), reference)
    fig, axes = plt.subplots(2, 3, figsize=(14, 8.5), squeeze=False)
    for ax, w in zip(axes.ravel(), world_ids[:6], strict=False):
        world = paper_world(w)
        for o in world.obstacles:
            if hasattr(o, "radius"):
                ax.add_patch(Circle(o.center, o.radius, color="#9c7b5c", alpha=0.7))
            else:
                hx, hy = o.half_size
                xy = (o.center[0] - hx, o.center[1] - hy)
                ax.add_patch(Rectangle(xy, 2 * hx, 2 * hy, color="#9c7b5c", alpha=0.7))
        for m in methods:
            p = poses[(m, w)]
            ax.plot(p[:, 0], p[:, 1], label=m, markevery=max(1, len(p) // 8), ms=4, **styles[m])
        ax.set(xlim=(-6, 6), ylim=(-6, 6), aspect="equal", title=f"world {w}")
        ax.set(xlabel="x (m)", ylabel="y (m)")
    for ax in axes.ravel()[len(world_ids[:6]) :]:
        ax.set_visible(False)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=8, title="method")
    fig.tight_layout(rect=(0, 0, 0.84, 1))
    fig.savefig(out / "trajectories.png", dpi=100)
    plt.close(fig)


def plot_distributions(values: dict[str, dict[str, list[float]]], out: Path) -> None:
    """``metric_distributions.png``: per-method box plots of three episode metrics.

    Args:
        values: Method -> metric name (``path_length``, ``smoothness``,
            ``min_distance``) -> one value per episode.
        out: Output folder.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(values)
    units = {"path_length": "m", "smoothness": "1/m", "min_distance": "m"}
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.8))
    for ax, (field, unit) in zip(axes, units.items(), strict=True):
        ax.boxplot([values[m][field] for m in methods])
        ax.set_xticks(range(1, len(methods) + 1), methods, rotation=60, ha="right", fontsize=8)
        ax.set_title(field)
        ax.set_ylabel(f"{field} ({unit})")
    fig.tight_layout()
    fig.savefig(out / "metric_distributions.png", dpi=100)
    plt.close(fig)


def plot(records, methods, world_ids, reference: str, out: Path) -> None:
    """Both figures from the run's records."""
    require_extra("matplotlib", extra="viz", user="scripts/benchmark.py's plots")
    poses = {(r.method, r.world_id): np.array(r.poses) for r in records}
    plot_trajectories(poses, methods, world_ids, reference, out)
    fields = ("path_length", "smoothness", "min_distance")
    values = {
        m: {f: [getattr(r.metrics, f) for r in records if r.method == m] for f in fields}
        for m in methods
    }
    plot_distributions(values, out)


PLUGINS = ("agents.benchmark_methods",)
"""Modules that register the methods (the built-in 13); the workers import them too."""


def main(argv: list[str] | None = None) -> int:
    configure_logging()
    load_plugins(PLUGINS)
    known = method_names()
    from agents.benchmark_methods import DYNAMIC_METHODS

    default = [m for m in known if m not in DYNAMIC_METHODS]  # the paper's comparison
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--worlds", type=int, default=50, help="worlds 0..N-1 (the paper uses 50)")
    ap.add_argument("--methods", default=",".join(default), help=f"comma list of {known}")
    ap.add_argument("--lidar-noise", type=float, default=0.0, help="range noise std, m")
    ap.add_argument("--max-steps", type=int, default=600)
    ap.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    ap.add_argument("--cache", default="outputs/benchmark/cache")
    ap.add_argument("--out", default="outputs/benchmark")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument(
        "--legged",
        action="store_true",
        help="run the legged Go2 (Go2NavEnv body='legged') on the packaged locomotion policy",
    )
    ap.add_argument(
        "--legged-policy",
        default="",
        help="run the legged Go2 on this exported policy (.npz) instead (implies --legged)",
    )
    ap.add_argument(
        "--ray",
        action="store_true",
        help="run the episodes as Ray tasks (pip install 'pcbf-gym[distributed]')",
    )
    ap.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join with --ray ('auto', 'ray://head:10001'; default: local)",
    )
    args = ap.parse_args(argv)
    if args.address is not None and not args.ray:
        ap.error("--address needs --ray")
    methods = args.methods.split(",")
    unknown = [m for m in methods if m not in known]
    if unknown:
        ap.error(f"unknown methods {unknown}; choose from {known}")
    world_ids = list(range(args.worlds))
    policy = args.legged_policy or (str(packaged_policy_path()) if args.legged else "")
    if policy and not Path(policy).is_file():
        ap.error(f"--legged-policy {policy!r} is not a file")
    cfg = RunConfig(max_steps=args.max_steps, lidar_noise=args.lidar_noise, legged_policy=policy)
    records = run_all(
        methods,
        world_ids,
        cfg,
        args.cache,
        workers=args.workers,
        plugins=PLUGINS,
        executor="ray" if args.ray else "pool",
        address=args.address,
    )
    per_method = {m: [r.metrics for r in records if r.method == m] for m in methods}
    reference = "ours" if "ours" in methods else methods[0]
    summary = relative_metrics(per_method, reference=reference)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = format_table(summary)
    print(table)
    (out / "table.md").write_text(table + "\n")
    (out / "summary.json").write_text(
        json.dumps({"config": vars(args), "summary": summary}, indent=2, default=float)
    )
    rows = episode_rows(per_method, [str(w) for w in world_ids])
    with open(out / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with open(out / "summary.csv", "w", newline="") as f:
        srows = to_csv_rows(summary)
        w = csv.DictWriter(f, fieldnames=list(srows[0]))
        w.writeheader()
        w.writerows(srows)
    if not args.no_plots:
        plot(records, methods, world_ids, reference, out)
    print(
        f"wrote {out}/table.md, summary.json, summary.csv, episodes.csv"
        + ("" if args.no_plots else ", figures")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
