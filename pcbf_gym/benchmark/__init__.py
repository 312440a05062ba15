"""The paper's comparison study (Table I): episodes, metrics and the results table.

- :class:`Agent` (:mod:`~pcbf_gym.benchmark.agent`): the protocol of every driven policy.
- :func:`drive_episode` -> :class:`Episode`: one closed-loop episode of an agent.
- :class:`Method`, :func:`register_method`, :func:`get_method`: the method registry that
  method providers (e.g. ``agents.benchmark_methods``) fill.
- :func:`path_length`, :func:`smoothness`, :func:`min_distance`: metrics of one path.
- :func:`episode_metrics` -> :class:`EpisodeMetrics`: all metrics of one episode
  (among moving obstacles too: the collision split and the :class:`SafetyTrace`).
- :func:`relative_metrics`: per-method aggregates relative to the reference ("ours").
- :func:`format_table`, :data:`PAPER_TABLE`: the markdown table beside the paper's.

The parallel, cached benchmark run is :mod:`pcbf_gym.benchmark.runner`.
"""

from __future__ import annotations

from pcbf_gym.benchmark.agent import Agent, StepTimings
from pcbf_gym.benchmark.aggregate import CSV_FIELDS, episode_rows, relative_metrics, to_csv_rows
from pcbf_gym.benchmark.episode import Episode, drive_episode
from pcbf_gym.benchmark.metrics import (
    EpisodeMetrics,
    MetricsConfig,
    SafetyTrace,
    episode_metrics,
    min_distance,
    path_length,
    smoothness,
)
from pcbf_gym.benchmark.registry import Method, get_method, method_names, register_method
from pcbf_gym.benchmark.table import PAPER_TABLE, PaperRow, format_table

__all__ = [
    "CSV_FIELDS",
    "PAPER_TABLE",
    "Agent",
    "Episode",
    "EpisodeMetrics",
    "Method",
    "MetricsConfig",
    "PaperRow",
    "SafetyTrace",
    "StepTimings",
    "drive_episode",
    "episode_metrics",
    "episode_rows",
    "format_table",
    "get_method",
    "method_names",
    "min_distance",
    "path_length",
    "register_method",
    "relative_metrics",
    "smoothness",
    "to_csv_rows",
]
