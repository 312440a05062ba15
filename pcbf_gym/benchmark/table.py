"""The paper's comparison table (Table I): its numbers and the markdown table beside ours."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pcbf_gym.benchmark.aggregate import CSV_FIELDS

__all__ = ["PAPER_TABLE", "PaperRow", "format_table"]


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's Table I (Jetson Orin GPU), as the paper reports it.

    Attributes:
        label: Human-readable method name for the table.
        rel_path_length: Path length relative to ours, or None if not reported.
        rel_smoothness: Mean curvature relative to ours, or None if not reported.
        rel_min_distance: Minimal obstacle distance relative to ours, or None.
        t_cbf_ms: Mean CBF time, ms, or None.
        t_lp_ms: Mean local-planner time, ms, or None (not reported, or no planner).
        success_rate: Success fraction in [0, 1], or None if not reported.
        has_local_planner: False for a method without a local planner.
    """

    label: str
    rel_path_length: float | None
    rel_smoothness: float | None
    rel_min_distance: float | None
    t_cbf_ms: float | None
    t_lp_ms: float | None
    success_rate: float | None
    has_local_planner: bool = True


PAPER_TABLE: dict[str, PaperRow] = {
    "ours": PaperRow("Vessel CBF + Mariner (ours)", 1.00, 1.00, 1.00, 0.78, 0.37, 1.00),
    "nmpc_ellipse": PaperRow("Ellipse CBF + NMPC", 1.11, 4.60, 1.33, 7.68, 174.86, None),
    "sdf_circulation": PaperRow(
        "SDF CBF + circulation", 1.11, 4.37, 1.53, 0.65, None, None, has_local_planner=False
    ),
}
"""The paper's Table I by method name; baseline success rates are not given (None)."""

_NA = "—"


def _fmt_rel(v: float | None) -> str:
    return _NA if v is None else f"{v:.2f}"


def _fmt_ms(v: float | None) -> str:
    if v is None:
        return _NA
    return f"{v:.2f}" if v >= 0.1 else f"{v:.2g}"


def _fmt_rate(v: float | None) -> str:
    return _NA if v is None else f"{100.0 * v:.0f}%"


def _cell(ours: str, paper: str | None) -> str:
    return ours if paper is None else f"{ours} (paper {paper})"


def format_table(
    summary: Mapping[str, Mapping[str, Any]],
    paper: Mapping[str, PaperRow] | None = None,
    extras: bool = True,
) -> str:
    """Markdown table in the layout of the paper's Table I, with its numbers beside ours.

    Each cell reads ``"ours (paper X)"`` where the paper reports the value, else just
    ours; ``—`` marks an undefined value and ``no LP`` a method without a local planner.

    Args:
        summary: Method name -> summary dict, as ``relative_metrics`` returns.
        paper: Method name -> ``PaperRow``; defaults to ``PAPER_TABLE``. Methods not in
            it get no paper numbers and their key as label.
        extras: Append columns beyond the paper's: collisions, timeouts and the number
            of worlds compared (both succeeded) out of the total.

    Returns:
        The table, header line first, one row per method in the summary's order.

    Raises:
        ValueError: If a summary entry lacks a field the table needs.
    """
    paper = PAPER_TABLE if paper is None else paper
    header = [
        "method",
        "rel. length",
        "rel. smoothness",
        "rel. min distance",
        "t_CBF [ms]",
        "t_LP [ms]",
        "success",
    ]
    if extras:
        header += ["collisions", "timeouts", "worlds compared"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, row in summary.items():
        missing = [k for k in CSV_FIELDS[1:] if k not in row]
        if missing:
            raise ValueError(f"summary[{name!r}] lacks {missing}")
        p = paper.get(name)
        if p is not None and not isinstance(p, PaperRow):
            raise ValueError(f"paper[{name!r}] must be a PaperRow, got {p!r}")
        ours_lp = "no LP" if row["mean_t_lp_ms"] is None else _fmt_ms(row["mean_t_lp_ms"])
        if p is None:
            paper_lp = None
        elif not p.has_local_planner:
            paper_lp = "no LP"
        else:
            paper_lp = None if p.t_lp_ms is None else _fmt_ms(p.t_lp_ms)

        def _p(attr: str, fmt: Any, p: PaperRow | None = p) -> str | None:
            value = None if p is None else getattr(p, attr)
            return None if value is None else fmt(value)

        cells = [
            p.label if p is not None else name,
            _cell(_fmt_rel(row["rel_path_length"]), _p("rel_path_length", _fmt_rel)),
            _cell(_fmt_rel(row["rel_smoothness"]), _p("rel_smoothness", _fmt_rel)),
            _cell(_fmt_rel(row["rel_min_distance"]), _p("rel_min_distance", _fmt_rel)),
            _cell(_fmt_ms(row["mean_t_cbf_ms"]), _p("t_cbf_ms", _fmt_ms)),
            _cell(ours_lp, paper_lp),
            _cell(_fmt_rate(row["success_rate"]), _p("success_rate", _fmt_rate)),
        ]
        if extras:
            cells += [
                str(row["collisions"]),
                str(row["timeouts"]),
                f"{row['n_compared']}/{row['n_worlds']}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
