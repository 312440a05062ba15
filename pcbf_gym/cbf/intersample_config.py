"""The inter-sample check's settings (:class:`IntersampleConfig`, read from YAML).

The check itself is :class:`pcbf_gym.cbf.intersample.HoldCheck`, whose module docstring
describes what each setting does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pcbf_gym.cbf.hold_qp import MAX_ROWS
from pcbf_gym.config import Config, NonNegative, NonNegativeInt, Positive, PositiveInt
from pcbf_gym.utils.checks import require

__all__ = ["IntersampleConfig"]


@dataclass(frozen=True)
class IntersampleConfig(Config):
    """The inter-sample check of the safety filters (:mod:`pcbf_gym.cbf.intersample`).

    Attributes:
        enabled: Check (and tighten) every command over its hold.
        substeps: Sub-times per hold, ``n >= 1`` (10: every 0.01 s of a 0.1 s hold).
        lag_tau: The plant's first-order velocity lag, s; None: the env's declared
            ``command_lag_tau`` (0 when it declares none).
        control_dt: The hold length, s; None: the env's declared ``control_dt``.
        margin: ``h`` kept over the hold (dimensionless, in units of the barrier). It
            covers the gaps between sub-times and unmodelled command noise.
        bisection_steps: Root-finding steps along a segment when tightening a command
            (Illinois false position).
        applies_to: ``"vessel"``: only a filter on the Vessel is checked (``margin`` is in
            its units, and it is evaluated at all sub-times at once); ``"any"``: any
            barrier plugged into the filter too (evaluated once per sub-time).
        projection_steps: Steps of the projection tried first on a failing command
            (each adds the worst sub-time's row, ``h(t_k)`` linearised in the command,
            to a QP that projects the command onto all rows so far and the box);
            0: none, the push and the retreat alone. At most ``hold_qp.MAX_ROWS``.
        projection_slack: How far above the bound each linearised row aims (in units of
            the barrier), so that a projection lands inside the true constraint rather
            than on its linearisation.
    """

    enabled: bool = True
    substeps: PositiveInt = 10
    lag_tau: NonNegative | None = None
    control_dt: Positive | None = None
    margin: NonNegative = 0.05
    bisection_steps: PositiveInt = 5
    applies_to: Literal["vessel", "any"] = "vessel"
    projection_steps: NonNegativeInt = 4
    projection_slack: NonNegative = 1e-3

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.projection_steps <= MAX_ROWS, "IntersampleConfig.projection_steps",
                self.projection_steps, f"an integer in [0, {MAX_ROWS}]")  # fmt: skip
