#!/usr/bin/env python
"""Training curves of ``scripts/train_locomotion.py``: reward, tracking, std, curriculum.

Reads a ``log.jsonl`` (one row per PPO iteration) and plots, against env steps, the
mean reward per step, the two tracking terms, the action std and the command
curriculum's scale, smoothed over ``--window`` iterations. Rows with a ``stage`` key
(the shipped policy's log) get a labelled line where each stage starts.

Usage:
    python scripts/plot_locomotion.py runs/locomotion/log.jsonl
    python scripts/plot_locomotion.py docs/results/locomotion_shipped_policy.jsonl --out F
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

PANELS = (
    ("mean reward per step", ("mean_reward",)),
    ("tracking reward per step", ("tracking_lin_vel", "tracking_ang_vel")),
    ("action std", ("std",)),
    ("command range scale (curriculum)", ("command_scale",)),
)


def read_log(path: Path) -> list[dict]:
    """The rows of a training log, sorted by iteration.

    Raises:
        ValueError: If the file has no rows or a row lacks ``iteration``/``env_steps``.
    """
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if not rows:
        raise ValueError(f"{path} has no rows")
    for r in rows:
        if "iteration" not in r or "env_steps" not in r:
            raise ValueError(f"{path}: a row lacks 'iteration' or 'env_steps': {list(r)[:6]}")
    return sorted(rows, key=lambda r: r["iteration"])


def series(rows: list[dict], key: str) -> np.ndarray:
    """``key`` of every row (top level or among the reward ``terms``); NaN where absent."""
    return np.array([r.get(key, r.get("terms", {}).get(key, np.nan)) for r in rows], float)


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` values (shorter at the start)."""
    c = np.cumsum(np.insert(np.nan_to_num(y), 0, 0.0))
    n = np.arange(1, len(y) + 1)
    lo = np.maximum(n - window, 0)
    return (c[n] - c[lo]) / (n - lo)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("log", type=Path, help="log.jsonl of scripts/train_locomotion.py")
    ap.add_argument("--out", type=Path, default=Path("outputs/locomotion_training.png"))
    ap.add_argument("--window", type=int, default=20, help="smoothing, iterations")
    args = ap.parse_args(argv)
    if args.window < 1:
        print("--window must be >= 1", file=sys.stderr)
        return 2
    try:
        rows = read_log(args.log)
    except (OSError, ValueError) as e:
        print(f"cannot read the log: {e}", file=sys.stderr)
        return 2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = series(rows, "env_steps") / 1e6
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for ax, (title, keys) in zip(axes.flat, PANELS, strict=True):
        for key in keys:
            ax.plot(steps, smooth(series(rows, key), args.window), lw=1.4, label=key)
        ax.set_title(title, fontsize=10)
        if len(keys) > 1:
            ax.legend(fontsize=8)
        for i, r in enumerate(rows):
            if "stage" in r and (i == 0 or rows[i - 1].get("stage") != r["stage"]):
                ax.axvline(steps[i], color="0.6", lw=0.8, ls="--")
                ax.text(
                    steps[i],
                    0.98,
                    f" {r['stage']}",
                    transform=ax.get_xaxis_transform(),
                    fontsize=6,
                    va="top",
                    rotation=90,
                    color="0.4",
                )
    for ax in axes[1]:
        ax.set_xlabel("env steps (millions)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    last = rows[-1]
    print(
        f"wrote {args.out}: {len(rows)} iterations, {last['env_steps'] / 1e6:.1f} M env steps, "
        f"last mean reward {series(rows, 'mean_reward')[-1]:.4f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
