"""Stable-Baselines3 callbacks: safety telemetry, normalisation snapshots, a progress bar.

:class:`SafetyTelemetryCallback` reads the ``infos`` of every vectorised step (the
env's ``cost``, the filter's ``info["safety"]``) and logs per rollout, under
``safety/`` in SB3's logger (TensorBoard, CSV, stdout: whatever the model's logger
writes), and, when ``verbose >= 1``, as one INFO record per window to the
``pcbf_gym.rl.callbacks`` logger (the training script shows it on the console):

| key | meaning |
| --- | --- |
| ``safety/collisions`` | sum of ``info["cost"]`` in the rollout (contact steps) |
| ``safety/collisions_total`` | the same since training started |
| ``safety/steps`` | env transitions in the rollout (all envs) |
| ``safety/intervention_rate`` | filtered steps whose action the QP changed / filtered steps |
| ``safety/mean_intervention`` | mean ``|u_safe - u_ref|`` over filtered steps (physical units) |
| ``safety/min_h`` | smallest barrier value ``h`` seen |
| ``safety/fallbacks`` | QP fallbacks (infeasible problems) |
| ``safety/filter_time_ms`` | mean filter wall time per step, ms |

The filter keys appear only when some step carried ``info["safety"]``. The callback
also keeps running totals (:attr:`SafetyTelemetryCallback.totals`, a
:class:`SafetyStats`) and the per-rollout rows (``history``) for tests and reports.

:class:`SaveVecNormalize` saves the ``VecNormalize`` statistics beside a saved model
(e.g. as ``EvalCallback``'s ``callback_on_new_best``), so that the model can later be
evaluated on observations normalised as in training.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from pcbf_gym.utils.checks import integer

_log = logging.getLogger(__name__)

__all__ = [
    "SafetyStats",
    "SafetyTelemetryCallback",
    "SaveVecNormalize",
    "TqdmProgressBar",
    "progress_bar_callback",
]


@dataclass
class SafetyStats:
    """Running safety counts over env transitions (one ``info`` dict each).

    Attributes:
        steps: Transitions seen.
        collisions: Sum of ``info["cost"]`` (1 per contact step in pcbf_gym).
        filtered_steps: Transitions that carried ``info["safety"]``.
        interventions: Filtered steps with ``intervened`` True.
        intervention_sum: Sum of ``|u_safe - u_ref|`` over filtered steps.
        min_h: Smallest ``h`` (``inf`` if none).
        fallbacks: Filtered steps with ``fallback`` True.
        filter_time_sum: Sum of ``filter_time``, s.
        timed_steps: Filtered steps that reported ``filter_time``.
    """

    steps: int = 0
    collisions: float = 0.0
    filtered_steps: int = 0
    interventions: int = 0
    intervention_sum: float = 0.0
    min_h: float = math.inf
    fallbacks: int = 0
    filter_time_sum: float = 0.0
    timed_steps: int = 0

    def add(self, info: Mapping[str, Any]) -> None:
        """Count one transition's ``info``."""
        self.steps += 1
        self.collisions += float(info.get("cost", 0.0))
        safety = info.get("safety")
        if safety is None:
            return
        self.filtered_steps += 1
        self.interventions += int(bool(safety["intervened"]))
        du = np.asarray(safety["u_safe"], np.float64) - np.asarray(safety["u_ref"], np.float64)
        self.intervention_sum += float(np.linalg.norm(du))
        self.min_h = min(self.min_h, float(safety["h"]))
        self.fallbacks += int(bool(safety["fallback"]))
        if "filter_time" in safety:
            self.filter_time_sum += float(safety["filter_time"])
            self.timed_steps += 1

    def extend(self, infos: Iterable[Mapping[str, Any]]) -> None:
        """Count several transitions."""
        for info in infos:
            self.add(info)

    def merge(self, other: SafetyStats) -> None:
        """Add another window's counts to these."""
        self.steps += other.steps
        self.collisions += other.collisions
        self.filtered_steps += other.filtered_steps
        self.interventions += other.interventions
        self.intervention_sum += other.intervention_sum
        self.min_h = min(self.min_h, other.min_h)
        self.fallbacks += other.fallbacks
        self.filter_time_sum += other.filter_time_sum
        self.timed_steps += other.timed_steps

    def summary(self) -> dict[str, float]:
        """The logged quantities (filter ones only when steps were filtered)."""
        out: dict[str, float] = {"steps": float(self.steps), "collisions": self.collisions}
        if self.filtered_steps:
            n = self.filtered_steps
            out["intervention_rate"] = self.interventions / n
            out["mean_intervention"] = self.intervention_sum / n
            out["min_h"] = self.min_h
            out["fallbacks"] = float(self.fallbacks)
        if self.timed_steps:
            out["filter_time_ms"] = 1e3 * self.filter_time_sum / self.timed_steps
        return out


class SafetyTelemetryCallback(BaseCallback):
    """Log collisions and filter activity per rollout (see the module docstring).

    Args:
        min_window_steps: A logging window closes at the first rollout end after at
            least this many transitions (all envs). 1 = every rollout (on-policy
            algorithms); off-policy algorithms end a "rollout" every ``train_freq``
            steps, so give them a larger window (e.g. 1000).
        verbose: 1 logs one line per window (INFO, logger ``pcbf_gym.rl.callbacks``).

    Attributes:
        totals: :class:`SafetyStats` since training started (``totals.collisions`` is
            the number of training collisions).
        history: One ``summary()`` dict per logged window, with ``timesteps``.

    Raises:
        ConfigError: If ``min_window_steps`` is not an integer >= 1.
    """

    def __init__(self, min_window_steps: int = 1, verbose: int = 0) -> None:
        super().__init__(verbose=verbose)
        self.min_window_steps = integer("min_window_steps", min_window_steps, minimum=1)
        self.totals = SafetyStats()
        self.window = SafetyStats()
        self.history: list[dict[str, float]] = []

    @property
    def total_collisions(self) -> float:
        """Sum of ``cost`` over all training transitions."""
        return self.totals.collisions + self.window.collisions

    def _on_step(self) -> bool:
        self.window.extend(self.locals["infos"])
        return True

    def _on_rollout_end(self) -> None:
        if self.window.steps < self.min_window_steps:
            return
        self.totals.merge(self.window)
        row = self.window.summary()
        for key, value in row.items():
            self.logger.record(f"safety/{key}", value)
        self.logger.record("safety/collisions_total", self.totals.collisions)
        row = {**row, "collisions_total": self.totals.collisions}
        row["timesteps"] = float(self.num_timesteps)
        self.history.append(row)
        if self.verbose >= 1:
            parts = [f"{k}={v:.4g}" for k, v in row.items() if k != "timesteps"]
            _log.info("[safety] t=%d %s", self.num_timesteps, " ".join(parts))
        self.window = SafetyStats()


class SaveVecNormalize(BaseCallback):
    """Save the training env's ``VecNormalize`` statistics to ``path`` on every call.

    Meant as a hook of another callback, typically ``EvalCallback(...,
    callback_on_new_best=SaveVecNormalize(best_dir / "vecnormalize.pkl"))``: a model
    trained on normalised observations is useless without the statistics of the moment
    it was saved, which keep drifting afterwards. Does nothing when the model's env is
    not normalised.

    Args:
        path: The pickle file written by ``VecNormalize.save``; its directory is
            created when needed.
    """

    def __init__(self, path: str | Path) -> None:
        super().__init__()
        self.path = Path(path)

    def _on_step(self) -> bool:
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            vec_normalize.save(str(self.path))
        return True


class TqdmProgressBar(BaseCallback):
    """A plain ``tqdm`` progress bar over the training timesteps.

    SB3's own bar (``learn(progress_bar=True)``) needs ``tqdm`` and ``rich``; this one
    needs only ``tqdm``. :func:`progress_bar_callback` picks whichever is installed.
    """

    def __init__(self) -> None:
        super().__init__()
        self._bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        total = self.locals["total_timesteps"] - self.model.num_timesteps
        self._bar = tqdm(total=total, unit="step", dynamic_ncols=True)

    def _on_step(self) -> bool:
        self._bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def progress_bar_callback() -> BaseCallback:
    """SB3's rich progress bar if ``rich`` is installed, else :class:`TqdmProgressBar`."""
    try:
        import rich  # noqa: F401
        import tqdm.rich  # noqa: F401
    except ImportError:
        return TqdmProgressBar()
    from stable_baselines3.common.callbacks import ProgressBarCallback

    return ProgressBarCallback()
