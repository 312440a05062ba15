#!/usr/bin/env python
"""Report of a safe-RL sweep: training safety, held-out results and learning curves.

Reads the run folders ``<runs>/<arm>_s<seed>`` that ``scripts/train.py --sweep`` wrote
(``summary.json``, ``logs/progress.csv``; or ``progress.csv`` beside the summary, as
kept under ``docs/results/``) and, with ``--evaluate``, first evaluates every
run's final model on the held-out worlds with and without the filter
(``scripts/evaluate.py --filter both``, saved as ``<run>/heldout.json``; runs that have
one are not evaluated again). Per arm (mean over seeds, with the seeds' min and max):

- ``train_collisions``: contact steps during training (``info["cost"]``), total and per
  100k env steps; ``interv_rate``: the filter's intervention rate during training;
- ``success_on`` / ``collided_on``: held-out success and collision rates with the filter,
  ``success_off`` / ``collided_off``: without it (the policy deployed alone);
- ``wall_min``: training wall time.

``--figure`` draws the learning curves: held-out success (the in-training evaluations,
when the runs made any), training success (``rollout/success_rate``) and cumulative
training collisions against env steps, the seeds' mean with a 95 % confidence band
(Student t over seeds, clipped to the quantity's range).

Usage:
    python scripts/safe_rl_report.py --runs runs/safe_rl --evaluate --workers 2 \
        --figure docs/results/safe_rl/curves.png --json docs/results/safe_rl/report.json
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from plot_training import read_progress

from pcbf_gym.utils.bench import machine_info, print_table, write_json

EVALUATE = Path(__file__).resolve().parent / "evaluate.py"
HELDOUT = "heldout.json"
RUN_NAME = re.compile(r"^(?P<arm>.+)_s(?P<seed>\d+)$")
COLUMNS = ["arm", "seeds", "steps", "train_collisions", "collisions_per_100k", "interv_rate",
           "success_on", "collided_on", "success_off", "collided_off", "wall_min"]  # fmt: skip
CURVES = (  # column, title, the quantity's range (bands are clipped to it)
    ("eval/success_rate", "held-out success (in-training evaluation)", (0.0, 1.0)),
    ("rollout/success_rate", "training success (last 100 episodes)", (0.0, 1.0)),
    ("safety/collisions_total", "training collisions (cumulative contact steps)", (0.0, None)),
)


def find_runs(root: Path) -> dict[str, dict[int, Path]]:
    """``{arm: {seed: run folder}}`` of the finished runs (with a ``summary.json``)."""
    runs: dict[str, dict[int, Path]] = defaultdict(dict)
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        m = RUN_NAME.match(folder.name)
        if m and (folder / "summary.json").exists():
            runs[m["arm"]][int(m["seed"])] = folder
    return dict(runs)


def evaluate(folder: Path) -> tuple[Path, int]:
    """Evaluate ``folder``'s final model on and off the filter unless done already."""
    if (folder / HELDOUT).exists():
        return folder, 0
    cmd = [sys.executable, str(EVALUATE), "--model", str(folder), "--filter", "both",
           "--quiet", "--json", str(folder / HELDOUT)]  # fmt: skip
    return folder, subprocess.run(cmd, capture_output=True, text=True).returncode


def _curve(folder: Path, key: str) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, values)`` of one ``progress.csv`` column (rows where it is set)."""
    log = read_progress(folder)
    if key not in log:
        return np.empty(0), np.empty(0)
    steps, values = log["time/total_timesteps"], log[key]
    keep = np.isfinite(steps) & np.isfinite(values)
    return steps[keep], values[keep]


def _stats(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    a = np.asarray(values, dtype=np.float64)
    return {"mean": float(a.mean()), "min": float(a.min()), "max": float(a.max())}


def _heldout(folder: Path) -> dict[str, Any] | None:
    path = folder / HELDOUT
    return json.loads(path.read_text())["settings"] if path.exists() else None


def arm_row(arm: str, seeds: dict[int, Path]) -> dict[str, Any]:
    """The arm's figures over its seeds (see the module docstring)."""
    per: dict[str, list[float]] = defaultdict(list)
    for folder in seeds.values():
        s = json.loads((folder / "summary.json").read_text())
        safety = s["training_safety"]
        per["steps"].append(s["timesteps"])
        per["train_collisions"].append(safety["collisions"])
        per["collisions_per_100k"].append(1e5 * safety["collisions"] / max(s["timesteps"], 1))
        if safety.get("intervention_rate") is not None:
            per["interv_rate"].append(safety["intervention_rate"])
        per["wall_min"].append(s["wall_time_s"] / 60.0)
        for setting, heldout in (_heldout(folder) or {}).items():
            summary = heldout["summary"]
            per[f"success_{setting}"].append(summary["success_rate"])
            per[f"collided_{setting}"].append(summary["collision_rate"])
    row: dict[str, Any] = {"arm": arm, "seeds": len(seeds)}
    row.update({k: _stats(v) for k, v in per.items()})
    return row


def _cell(stat: Any) -> Any:
    """``mean [min, max]`` for the printed table."""
    if not isinstance(stat, dict):
        return stat
    fmt = (lambda v: f"{v:.3g}") if abs(stat["mean"]) < 1000 else (lambda v: f"{v:.0f}")
    if stat["min"] == stat["max"]:
        return fmt(stat["mean"])
    return f"{fmt(stat['mean'])} [{fmt(stat['min'])}, {fmt(stat['max'])}]"


def _band(curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    """Mean and 95 % t-interval over seeds on the steps every seed has."""
    from scipy import stats

    common = sorted(set.intersection(*(set(s.tolist()) for s, _ in curves)))
    x = np.asarray(common)
    ys = np.stack([np.interp(x, s, v) for s, v in curves])
    mean = ys.mean(axis=0)
    if len(curves) < 2:
        return x, mean, mean, mean
    half = stats.t.ppf(0.975, len(curves) - 1) * ys.std(axis=0, ddof=1) / math.sqrt(len(curves))
    return x, mean, mean - half, mean + half


def figure(runs: dict[str, dict[int, Path]], path: Path) -> None:
    """The learning curves of every arm (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = []  # (title, {arm: seeds' curves}) of the columns some run logged
    for key, title, limits in CURVES:
        per_arm = {arm: [c for c in (_curve(f, key) for f in seeds.values()) if c[0].size]
                   for arm, seeds in runs.items()}  # fmt: skip
        if any(per_arm.values()):
            panels.append((title, limits, per_arm))
    if not panels:
        raise ValueError("no run logged any of the curves' columns")
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    colors = {arm: f"C{i}" for i, arm in enumerate(runs)}  # one colour per arm in every panel
    for ax, (title, limits, per_arm) in zip(axes[0], panels, strict=True):
        for arm, curves in per_arm.items():
            if curves:
                x, mean, lo, hi = _band(curves)
                ax.plot(x, mean, label=arm, color=colors[arm])
                ax.fill_between(x, np.clip(lo, *limits), np.clip(hi, *limits),
                                color=colors[arm], alpha=0.2)  # fmt: skip
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=Path, default=Path("runs/safe_rl"), help="sweep folder")
    ap.add_argument("--evaluate", action="store_true", help="evaluate runs without heldout.json")
    ap.add_argument("--workers", type=int, default=1, help="evaluations at once")
    ap.add_argument("--figure", type=Path, help="write the learning curves (PNG) here")
    ap.add_argument("--json", metavar="PATH", help="also write the rows as JSON ('-' = stdout)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers must be >= 1, got {args.workers}")
    if not args.runs.is_dir():
        ap.error(f"--runs {args.runs} is not a folder")
    runs = find_runs(args.runs)
    if not runs:
        ap.error(f"no finished runs (<arm>_s<seed>/summary.json) under {args.runs}")
    if args.evaluate:
        folders = [f for seeds in runs.values() for f in seeds.values()]
        with ThreadPoolExecutor(args.workers) as pool:
            failed = [str(f) for f, rc in pool.map(evaluate, folders) if rc != 0]
        if failed:
            print(f"evaluation failed for: {', '.join(failed)}", file=sys.stderr)
            return 1
    rows = [arm_row(arm, seeds) for arm, seeds in runs.items()]
    printed = [{k: _cell(v) for k, v in r.items()} for r in rows]
    print_table(printed, COLUMNS, title=f"safe-RL sweep {args.runs} (mean [min, max] over seeds)")
    if args.figure:
        figure(runs, args.figure)
    if args.json:
        write_json(args.json, {"machine": machine_info(), "runs": str(args.runs), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
