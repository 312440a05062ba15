#!/usr/bin/env python
"""Learning curves of ``scripts/train_rsl.py`` runs, from their TensorBoard events.

For each run folder: the success rate, the filter's intervention rate and the mean
reward of the episodes that ended in each iteration, against env steps (iteration x
``num_envs`` x ``runner.num_steps_per_env``, from the run's ``config.yaml``) and, with
``--wall``, against wall time. ``--csv DIR`` also writes each run's curves as
``DIR/<run name>.csv`` (small enough to commit, unlike the event files), and a CSV
folder written so can be plotted again in place of the run.

Usage:
    python scripts/plot_rsl.py runs/rsl_cuda runs/rsl_cluttered --out docs/scale_curves.png
    python scripts/plot_rsl.py docs/results/rsl/*.csv --out docs/scale_curves.png
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from pcbf_gym.utils.logs import USER_ERRORS, user_error

#: Logged every iteration: the curves' iteration and wall-time axis.
CLOCK_TAG = "Loss/value"
#: Columns of a curve: the TensorBoard tags rsl_rl writes for them (only in iterations
#: where an episode ended).
TAGS = {
    "success": "/episode/success",
    "intervention_rate": "/episode/intervention_rate",
    "collision": "/episode/collision",
    "mean_reward": "Training/mean_reward",
}


def read_run(run: Path) -> dict[str, np.ndarray]:
    """The curves of one run: ``iteration``, ``steps``, ``wall_s`` and :data:`TAGS` columns.

    ``run`` is a ``train_rsl.py`` run folder or a CSV this script wrote. Iterations
    without an ended episode have NaN rates.

    Raises:
        FileNotFoundError: If the folder has no events or no ``config.yaml``.
    """
    if run.suffix == ".csv":
        with open(run) as f:
            rows = list(csv.DictReader(f))
        if not rows:
            raise ValueError(f"{run}: no rows")
        return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from agents.rsl import load_rsl_config

    events = sorted(run.glob("events.out.tfevents.*"))
    if not events:
        raise FileNotFoundError(f"{run}: no TensorBoard events (is it a train_rsl.py run?)")
    cfg = load_rsl_config(run / "config.yaml")
    # one event file per learn() call (train_rsl.py --max-minutes learns in chunks)
    tags = (CLOCK_TAG, *TAGS.values())
    scalars: dict[str, dict[int, tuple[float, float]]] = {tag: {} for tag in tags}
    for path in events:
        acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
        acc.Reload()
        available = set(acc.Tags()["scalars"])
        for tag in scalars:
            if tag in available:
                scalars[tag].update({e.step: (e.value, e.wall_time) for e in acc.Scalars(tag)})
    clock = scalars[CLOCK_TAG]
    if not clock:
        raise FileNotFoundError(f"{run}: the events hold no {CLOCK_TAG!r} scalars")
    its = np.array(sorted(clock), dtype=float)
    wall = np.array([clock[int(i)][1] for i in its])
    out = {
        "iteration": its,
        "steps": (its + 1) * cfg.num_envs * cfg.runner.num_steps_per_env,
        "wall_s": wall - wall[0],
    }
    for name, tag in TAGS.items():
        out[name] = np.array([scalars[tag].get(int(i), (np.nan,))[0] for i in its])
    return out


def write_csv(curves: dict[str, np.ndarray], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(curves)
        w.writerows(zip(*(np.round(v, 6) for v in curves.values()), strict=True))


def plot(runs: dict[str, dict[str, np.ndarray]], out: Path, wall: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("success", "success rate"), ("intervention_rate", "filter intervention rate"),
              ("mean_reward", "mean episode reward")]  # fmt: skip
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4))
    for name, curves in runs.items():
        x = curves["wall_s"] / 60.0 if wall else curves["steps"] / 1e6
        for ax, (key, _) in zip(axes, panels, strict=True):
            y = curves[key]
            ok = np.isfinite(y)
            ax.plot(x[ok], y[ok], label=name, lw=1.2)
    for ax, (_, title) in zip(axes, panels, strict=True):
        ax.set_title(title)
        ax.set_xlabel("wall time, min" if wall else "env steps, millions")
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("runs", nargs="+", type=Path, help="train_rsl.py run folders or CSVs")
    ap.add_argument("--out", type=Path, help="PNG of the curves")
    ap.add_argument("--csv", type=Path, metavar="DIR", help="also write <DIR>/<run>.csv")
    ap.add_argument("--wall", action="store_true", help="x axis: wall time, not env steps")
    args = ap.parse_args(argv)
    try:
        runs = {r.stem if r.suffix == ".csv" else r.name: read_run(r) for r in args.runs}
    except (*USER_ERRORS, FileNotFoundError) as err:
        return user_error(err)
    for name, curves in runs.items():
        last = curves["success"][np.isfinite(curves["success"])][-10:]
        print(
            f"{name}: {int(curves['iteration'][-1]) + 1} iterations, "
            f"{curves['steps'][-1]:.0f} env steps, {curves['wall_s'][-1]:.0f} s; "
            f"success over the last {len(last)} logged iterations: {np.mean(last):.1%}"
        )
        if args.csv:
            write_csv(curves, args.csv / f"{name}.csv")
    if args.out:
        plot(runs, args.out, args.wall)
    return 0


if __name__ == "__main__":
    sys.exit(main())
