#!/usr/bin/env python
"""Learning curves of ``scripts/train.py`` runs: success rate and collisions vs steps.

Groups run directories by a label (the part of the name before ``_s<seed>``), plots the
mean over seeds with the per-seed curves faint, and prints the final figures.

Usage:
    python scripts/plot_training.py runs/ppo_filter_s*_200k runs/ppo_nofilter_s*_200k --out docs/rl
    python scripts/plot_training.py docs/results/rl/ppo_*_200k --out docs/rl   # committed logs
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np


def read_progress(run: Path) -> dict[str, np.ndarray]:
    """Columns of a run's progress log as float arrays (NaN where empty).

    The log is ``<run>/logs/progress.csv``, or ``<run>/progress.csv`` (as the logs under
    ``docs/results/rl/`` are kept).
    """
    path = run / "logs" / "progress.csv"
    if not path.exists() and (run / "progress.csv").exists():
        path = run / "progress.csv"
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{run}: progress.csv has no rows")
    return {k: np.array([float(r[k]) if r[k] else np.nan for r in rows]) for k in rows[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("runs", nargs="+", type=Path, help="run directories")
    ap.add_argument("--out", type=Path, default=Path("outputs/rl"))
    args = ap.parse_args(argv)
    groups: dict[str, list[tuple[Path, dict]]] = defaultdict(list)
    for run in args.runs:
        label = re.sub(r"_s\d+.*$", "", run.name)
        groups[label].append((run, read_progress(run)))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, (label, runs) in enumerate(sorted(groups.items())):
        color = plt.cm.tab10.colors[i]
        for ax, key in zip(axes, ("rollout/success_rate", "safety/collisions_total"), strict=True):
            curves = []
            for _, prog in runs:
                ax.plot(prog["time/total_timesteps"], prog[key], color=color, alpha=0.25, lw=0.8)
                curves.append(prog[key])
            n = min(len(c) for c in curves)
            steps = runs[0][1]["time/total_timesteps"][:n]
            ax.plot(
                steps,
                np.mean([c[:n] for c in curves], axis=0),
                color=color,
                lw=2,
                label=f"{label} ({len(runs)} seeds)",
            )
        finals = [
            (prog["rollout/success_rate"][-1], prog["safety/collisions_total"][-1])
            for _, prog in runs
        ]
        print(
            f"{label}: final training success {np.mean([f[0] for f in finals]):.2f}, "
            f"training collisions per seed {[int(f[1]) for f in finals]}"
        )
    axes[0].set(xlabel="env steps", ylabel="training success rate (last 100 episodes)")
    axes[1].set(xlabel="env steps", ylabel="collisions during training (cumulative)")
    axes[0].legend()
    for ax in axes:  # "50k" ticks, at most 6: full step counts overlap
        ax.xaxis.set_major_locator(MaxNLocator(6))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "learning_curves.png", dpi=110)
    print(f"wrote {args.out / 'learning_curves.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
