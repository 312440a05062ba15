"""The paper's comparison study (Table I): trajectory metrics and the results table.

- :func:`path_length`, :func:`smoothness`, :func:`min_distance`: metrics of one path.
- :func:`episode_metrics` -> :class:`EpisodeMetrics`: all metrics of one episode.
- :func:`relative_metrics`: per-method aggregates relative to the reference ("ours").
- :func:`format_table`, :data:`PAPER_TABLE`: the markdown table beside the paper's.
"""

from __future__ import annotations

from pcbf_gym.benchmark.metrics import (
    CSV_FIELDS,
    PAPER_TABLE,
    EpisodeMetrics,
    MetricsConfig,
    PaperRow,
    episode_metrics,
    episode_rows,
    format_table,
    min_distance,
    path_length,
    relative_metrics,
    smoothness,
    to_csv_rows,
)

__all__ = [
    "CSV_FIELDS",
    "PAPER_TABLE",
    "EpisodeMetrics",
    "MetricsConfig",
    "PaperRow",
    "episode_metrics",
    "episode_rows",
    "format_table",
    "min_distance",
    "path_length",
    "relative_metrics",
    "smoothness",
    "to_csv_rows",
]
