"""Aggregation of episode metrics: the comparison's per-method figures and CSV rows.

Failure rule (:func:`relative_metrics`):
    A world enters the relative metrics of a method only when both that method and the
    reference succeeded there; and, per metric, only when the reference's value is
    finite and > 0 and the method's is finite (a ratio is undefined otherwise, e.g.
    the reference drove a perfectly straight path, smoothness 0, or a world without
    obstacles, min distance inf). The counts used are reported (``n_compared`` and
    ``n_rel_<metric>``); a relative metric with no usable world is None.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pcbf_gym.benchmark.metrics import EpisodeMetrics

__all__ = ["CSV_FIELDS", "episode_rows", "relative_metrics", "to_csv_rows"]

_RELATIVE = ("path_length", "smoothness", "min_distance")
"""EpisodeMetrics fields that are reported relative to the reference method."""


def _mean_or_none(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def relative_metrics(
    per_world_method: Mapping[str, Sequence[EpisodeMetrics]],
    reference: str = "ours",
) -> dict[str, dict[str, Any]]:
    """Aggregate per-world episodes into the comparison table's figures.

    Args:
        per_world_method: Method name -> its episodes, one per world, in the same world
            order for every method.
        reference: The method the relative metrics divide by.

    Returns:
        Method name -> JSON-friendly dict (insertion order of ``per_world_method``):

        - ``n_worlds``: episodes of the method; ``successes``, ``collisions``,
        ``timeouts``: counts; ``success_rate``: successes / n_worlds in [0, 1];
        - ``n_compared``: worlds where both this method and the reference succeeded;
        - ``rel_path_length``, ``rel_smoothness``, ``rel_min_distance``: mean over those
        worlds of ``metric_method / metric_reference`` (only worlds where the
        reference's value is finite and > 0 and the method's finite), None when no
        world qualifies; ``n_rel_path_length`` etc.: the number of worlds used;
        - ``mean_t_cbf_ms``, ``mean_t_lp_ms``: mean over all episodes (every world
        weighted equally, failures included) of the episode's mean time, ms; None
        when no episode has a value (``mean_t_lp_ms`` None: no local planner).

    Raises:
        ValueError: If the reference is missing, a method has no episodes, the lists
            differ in length, or an entry is not an ``EpisodeMetrics``.
    """
    if not isinstance(per_world_method, Mapping) or not per_world_method:
        raise ValueError("per_world_method must be a non-empty mapping of method -> episodes")
    if reference not in per_world_method:
        raise ValueError(
            f"reference method {reference!r} not in per_world_method "
            f"(methods: {sorted(per_world_method)})"
        )
    n_ref = len(per_world_method[reference])
    for name, eps in per_world_method.items():
        if not isinstance(name, str):
            raise ValueError(f"method names must be strings, got {name!r}")
        if len(eps) == 0:
            raise ValueError(f"method {name!r} has no episodes")
        if len(eps) != n_ref:
            raise ValueError(
                f"method {name!r} has {len(eps)} episodes but reference {reference!r} "
                f"has {n_ref}; every method needs one episode per world"
            )
        for i, ep in enumerate(eps):
            if not isinstance(ep, EpisodeMetrics):
                raise ValueError(f"{name}[{i}] must be an EpisodeMetrics, got {ep!r}")
    ref = per_world_method[reference]
    summary: dict[str, dict[str, Any]] = {}
    for name, eps in per_world_method.items():
        both = [(m, r) for m, r in zip(eps, ref, strict=True) if m.success and r.success]
        row: dict[str, Any] = {
            "n_worlds": len(eps),
            "successes": sum(e.success for e in eps),
            "success_rate": sum(e.success for e in eps) / len(eps),
            "collisions": sum(e.collision for e in eps),
            "timeouts": sum(e.timeout for e in eps),
            "n_compared": len(both),
        }
        for key in _RELATIVE:
            ratios = [
                getattr(m, key) / getattr(r, key)
                for m, r in both
                if math.isfinite(getattr(r, key))
                and getattr(r, key) > 0.0
                and math.isfinite(getattr(m, key))
            ]
            row[f"rel_{key}"] = _mean_or_none(ratios)
            row[f"n_rel_{key}"] = len(ratios)
        for key in ("t_cbf", "t_lp"):
            vals = [getattr(e, f"mean_{key}") for e in eps]
            mean = _mean_or_none([v for v in vals if v is not None])
            row[f"mean_{key}_ms"] = None if mean is None else 1e3 * mean
        summary[name] = row
    return summary


CSV_FIELDS: tuple[str, ...] = (
    "method",
    "n_worlds",
    "successes",
    "success_rate",
    "collisions",
    "timeouts",
    "n_compared",
    "rel_path_length",
    "n_rel_path_length",
    "rel_smoothness",
    "n_rel_smoothness",
    "rel_min_distance",
    "n_rel_min_distance",
    "mean_t_cbf_ms",
    "mean_t_lp_ms",
)
"""Column order of ``to_csv_rows`` (for ``csv.DictWriter(fieldnames=CSV_FIELDS)``)."""


def to_csv_rows(summary: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Flatten a ``relative_metrics`` summary into one row per method.

    Args:
        summary: Method name -> its summary dict, as ``relative_metrics`` returns.

    Returns:
        Rows with exactly the keys of ``CSV_FIELDS`` (None where a value is undefined;
        ``csv.DictWriter`` writes it as an empty cell), in the summary's order.

    Raises:
        ValueError: If a summary entry lacks one of the fields.
    """
    rows = []
    for name, row in summary.items():
        missing = [k for k in CSV_FIELDS[1:] if k not in row]
        if missing:
            raise ValueError(f"summary[{name!r}] lacks {missing}")
        rows.append({"method": name, **{k: row[k] for k in CSV_FIELDS[1:]}})
    return rows


def episode_rows(
    per_world_method: Mapping[str, Sequence[EpisodeMetrics]],
    world_names: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Per-world rows (method, world, every ``EpisodeMetrics`` field) for CSV or JSON.

    Args:
        per_world_method: Method name -> episodes, one per world (as for
            ``relative_metrics``).
        world_names: Name of each world (e.g. ``World.name``); defaults to
            ``"world_000"``, ``"world_001"``, ...

    Returns:
        Rows ``{"method", "world", **EpisodeMetrics.to_dict()}``, method by method.

    Raises:
        ValueError: If ``world_names`` does not have one name per episode.
    """
    rows = []
    for name, eps in per_world_method.items():
        if world_names is None:
            names = [f"world_{i:03d}" for i in range(len(eps))]
        else:
            names = [str(w) for w in world_names]
            if len(names) != len(eps):
                raise ValueError(
                    f"world_names has {len(names)} names but method {name!r} has "
                    f"{len(eps)} episodes"
                )
        for world, ep in zip(names, eps, strict=True):
            if not isinstance(ep, EpisodeMetrics):
                raise ValueError(f"episodes of {name!r} must be EpisodeMetrics, got {ep!r}")
            rows.append({"method": name, "world": world, **ep.to_dict()})
    return rows
