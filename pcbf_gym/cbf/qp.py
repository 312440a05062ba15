"""The CBF-QP safety filter: the action closest to the reference that keeps h safe.

    minimise   (u - u_ref)^T W (u - u_ref)
    subject to Lg h . u >= -gamma h            (the CBF condition)
               lower <= u <= upper             (optional box bounds)
               G u >= g                        (optional extra linear constraints)

``u`` is the body velocity command (``(vx, vy, wz)`` in m/s, m/s, rad/s for a ground
robot; any dimension ``m`` works, e.g. the 6-D twist of a drone).

**Solvers.** With only the CBF constraint the solution has a closed form,
``u = u_ref + max(0, b - a.u_ref) / (a^T W^-1 a) W^-1 a`` with ``a = Lg h``,
``b = -gamma h``. With bounds, the closed-form point is returned when it lies inside
the box (it is then optimal for the bounded problem too); otherwise, for a diagonal
``W``, the bounded problem is solved exactly by :func:`pcbf_gym.cbf.box_qp.box_qp`
(clip the multiplier's step and search the bounds' breakpoints). With extra
constraints, a full ``W`` with bounds, or ``method="osqp"``, OSQP solves the QP. Its
problem is set up once at construction and only updated (values of ``q``, ``A``,
``l``, ``u``) and warm-started per call.

**Fallback.** When no action satisfies all constraints (``h < 0`` with bounds too tight
to recover, a zero gradient with ``h < 0``, or infeasible extra constraints), or when the
solve overflows (finite but huge ``h``/``Lg h``, e.g. ``a^T W^-1 a`` or ``Lg h . u_ref``
beyond the float range), the filter never raises, never returns NaN and never reports
an action it could not verify as safe: it returns the documented fallback and sets
``info.fallback``. ``"max_ascent"`` (default) picks the box corner that increases ``h``
fastest (the action closest to satisfying the CBF condition; ``u = 0`` if unbounded
with zero gradient); ``"zero"`` stops (``u = 0`` clipped into the box). Inside the safe
set (``h >= 0``) and with ``0`` in the box, ``u = 0`` is always feasible for this
velocity-controlled model, so a fallback means the robot was already inside its margin.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from pcbf_gym.cbf.box_qp import FALLBACKS, box_fallback, box_qp, meet_row
from pcbf_gym.config import coerce
from pcbf_gym.utils.checks import finite_vector, integer, one_of, positive, require

__all__ = ["CBFQP", "CBFQPConfig", "QPInfo", "closed_form", "lag_row", "robust_row"]

METHODS = ("auto", "closed_form", "osqp")
#: ``a^T W^-1 a`` below this counts as a zero gradient (no direction can raise h).
_TINY = 1e-12


@dataclass(frozen=True)
class CBFQPConfig:
    """CBF-QP parameters (defaults: the paper's gamma 2, W = diag(1.0, 1.1, 1.2)).

    Attributes:
        gamma: Class-K gain of the CBF condition, 1/s, > 0.
        weights: Diagonal of ``W`` (length ``m``), or a full SPD ``m x m`` matrix given
            as nested rows.
        lower: Lower bounds on ``u`` (length ``m``), or None.
        upper: Upper bounds on ``u`` (length ``m``), or None.
        n_extra: Number of extra constraint rows ``G u >= g`` passed to every solve.
        fallback: ``"max_ascent"`` or ``"zero"`` (see the module docstring).
        method: ``"auto"`` (closed form, exact box solve for bounds with a diagonal
            ``W``, else OSQP), ``"closed_form"`` (only without bounds and extra rows) or
            ``"osqp"`` (always the iterative solver in :meth:`CBFQP.solve`).
        eps: OSQP absolute and relative tolerance (solution polishing then recovers the
            exact active-set solution).
        max_iter: OSQP iteration limit.
    """

    gamma: float = 2.0
    weights: tuple[Any, ...] = (1.0, 1.1, 1.2)
    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None
    n_extra: int = 0
    fallback: str = "max_ascent"
    method: str = "auto"
    eps: float = 1e-6
    max_iter: int = 4000

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "gamma", positive("gamma", self.gamma))
        w = np.asarray(_weight_matrix(self.weights, diagonal_as_given=True))
        set_(self, "weights", tuple(w.tolist()) if w.ndim == 1 else tuple(map(tuple, w.tolist())))
        m = w.shape[0]
        for name in ("lower", "upper"):
            if getattr(self, name) is not None:
                set_(self, name, finite_vector(name, getattr(self, name), m))
        lo, hi = self.lower, self.upper
        paired = (lo is None) == (hi is None)
        require(paired, "bounds", (lo, hi), "both lower and upper, or neither")
        ok = lo is None or all(a < b for a, b in zip(lo, hi, strict=True))
        require(ok, "bounds", (lo, hi), "lower < upper in every entry")
        set_(self, "n_extra", integer("n_extra", self.n_extra, minimum=0))
        one_of("fallback", self.fallback, FALLBACKS)
        one_of("method", self.method, METHODS)
        ok = self.method != "closed_form" or (lo is None and self.n_extra == 0)
        require(ok, "method", self.method, "'auto' or 'osqp' with bounds or extra rows")
        set_(self, "eps", positive("eps", self.eps))
        set_(self, "max_iter", integer("max_iter", self.max_iter, minimum=1))


@dataclass(slots=True)
class QPInfo:
    """What one CBF-QP solve did.

    Attributes:
        h: Barrier value the constraint used.
        active: True unless ``status == "pass"``: the CBF condition (``a.u_ref < b``) or
            the box (``u_ref`` outside it) changed the action.
        intervention: ``|u - u_ref|`` (Euclidean, in the units of ``u``).
        margin: ``a.u - b`` at the returned action (>= 0 when the condition holds).
        status: ``"pass"`` (u_ref already safe and inside the box), ``"closed_form"``,
            ``"box"`` (the exact bounded solve, :func:`~pcbf_gym.cbf.box_qp.box_qp`),
            ``"osqp"`` or ``"infeasible"`` (fallback returned).
        fallback: True when the fallback action was returned.
        solve_time: Wall time of the solve in s.
        iterations: OSQP iterations (0 for the closed form).
    """

    h: float
    active: bool
    intervention: float
    margin: float
    status: str
    fallback: bool
    solve_time: float
    iterations: int = 0


def closed_form(
    u_ref: NDArray[np.float64],
    a: NDArray[np.float64],
    b: NDArray[np.float64] | float,
    w_inv: NDArray[np.float64],
    a_dot_u: float | None = None,
) -> tuple[NDArray[np.float64], Any, Any]:
    """Closed-form single-constraint CBF-QP, for one problem or vectorised over a batch.

    ``u = u_ref + max(0, b - a.u_ref) / (a^T W^-1 a) W^-1 a``: the one statement of the
    formula for numpy (:meth:`CBFQP.solve` and :meth:`CBFQP.solve_batch` both call it;
    ``qp_kernels.closed_form_qp`` is the Warp one).

    Args:
        u_ref: ``(..., m)`` reference action.
        a: ``(..., m)`` constraint normal ``Lg h``.
        b: ``(...,)`` right-hand side ``-gamma h`` (``-inf``: no constraint).
        w_inv: ``(m, m)`` inverse of the weight matrix.
        a_dot_u: ``a . u_ref`` when the caller has it already (one problem only; NaN
            when it overflowed).

    Returns:
        ``u``: ``(..., m)``; ``active``: ``(...,)`` True where the constraint binds (or
        ``a . u_ref`` is NaN); ``degenerate``: ``(...,)`` True where it binds but no
        reliable action exists: ``a^T W^-1 a <= 1e-12`` (no action can raise h) or an
        intermediate overflowed (``u`` is then ``u_ref`` there, the caller picks a
        fallback). One problem (1-D ``a``) gives plain bools.
    """
    if a.ndim == 1:  # one problem: ndarray.dot and floats, ~5x faster than the array ops
        if b == -math.inf:
            return u_ref, False, False
        s = float(a.dot(u_ref)) if a_dot_u is None else a_dot_u
        viol = b - s
        if viol <= 0:
            return u_ref, False, False
        w_a = w_inv.dot(a)
        denom = float(a.dot(w_a))
        if not _TINY < denom < math.inf or viol == math.inf:  # NaN viol: NaN w_a below
            return u_ref, True, True
        u = meet_row(u_ref + (viol / denom) * w_a, a, b)
        if not math.isfinite(u.sum()):
            return u_ref, True, True
        return u, True, False
    with np.errstate(over="ignore", invalid="ignore"):
        w_a = a @ w_inv.T
        viol = b - np.einsum("...i,...i->...", a, u_ref)
        active = (viol > 0) | (np.isnan(viol) & (b > -np.inf))
        denom = np.einsum("...i,...i->...", a, w_a)
        solvable = active & (denom > _TINY) & (denom < np.inf)
        scale = np.where(solvable, viol / np.where(solvable, denom, 1.0), 0.0)
        u = meet_row(u_ref + scale[..., None] * w_a, a, np.where(solvable, b, -np.inf))
        solvable &= np.isfinite(u).all(axis=-1)
    u = np.where(solvable[..., None], u, u_ref)
    return u, active, active & ~solvable


def lag_row(h: Any, grad: Any, velocity: Any, gain: float, gamma: float) -> tuple[Any, Any]:
    """The CBF row ``(h, Lg h)`` restated for a first-order lag's mean velocity.

    Over a hold the lagged velocity's mean is ``(1 - g) u + g v0`` (``g``: the lag's mean
    gain over the hold, ``v0``: the velocity at its start); imposing the CBF condition
    on it is the row ``(1 - g) Lg h . u >= -gamma (h + (g / gamma) Lg h . v0)``
    (:meth:`pcbf_gym.cbf.intersample.HoldCheck.lag_constraint` applies it with the hold's
    gain); ``qp_kernels.lag_row`` is the Warp statement.

    Args:
        h: ``(...,)`` barrier values (``+inf`` stays ``+inf``).
        grad: ``(..., m)`` ``Lg h``.
        velocity: ``(..., m)`` velocity at the start of the hold, in the units of ``u``.
        gain: The lag's mean gain ``g``, in ``[0, 1)``.
        gamma: The CBF-QP's class-K gain, 1/s.

    Returns:
        ``(h_eff (...,), grad_eff (..., m))`` float64.
    """
    a = np.asarray(grad, dtype=np.float64)
    rate = np.einsum("...i,...i->...", a, np.asarray(velocity, dtype=np.float64))
    return np.asarray(h, dtype=np.float64) + (gain / gamma) * rate, (1.0 - gain) * a


def robust_row(h: Any, motion_cost: Any, gamma: float) -> Any:
    """The CBF row's ``h`` for points that move: ``h - motion_cost / gamma``.

    With the points' worst-case motion the CBF condition reads
    ``Lg h . u - motion_cost >= -gamma h`` (``motion_cost`` of
    :class:`~pcbf_gym.cbf.VesselResult`), i.e. the row ``Lg h . u >= -gamma h_eff``;
    ``Lg h`` is unchanged. ``qp_kernels.robust_row`` is the Warp statement.

    Args:
        h: ``(...,)`` barrier values (``+inf`` stays ``+inf``).
        motion_cost: ``(...,)`` 1/s, finite.
        gamma: The CBF-QP's class-K gain, 1/s (> 0).

    Returns:
        ``(...,)`` float64 ``h_eff`` (a float for float input).
    """
    if isinstance(h, float) and isinstance(motion_cost, float):
        return h - motion_cost / gamma
    return np.asarray(h, dtype=np.float64) - np.asarray(motion_cost, dtype=np.float64) / gamma


def _vector(name: str, value: Any, m: int | None = None) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 1 or (m is not None and arr.shape[0] != m):
        want = f"({m},)" if m is not None else "(m,)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _weight_matrix(weights: Any, diagonal_as_given: bool = False) -> NDArray[np.float64]:
    """The SPD ``(m, m)`` weight matrix of ``weights`` (a diagonal or a full matrix).

    With ``diagonal_as_given`` a valid diagonal comes back as the ``(m,)`` vector.
    """
    try:
        w_in = np.asarray(weights, dtype=np.float64)
    except (TypeError, ValueError):
        w_in = np.zeros((0, 0))
    w = np.diag(w_in) if w_in.ndim == 1 else w_in
    ok = w.ndim == 2 and w.shape[0] == w.shape[1] and w.shape[0] > 0
    require(ok, "weights", weights, "a diagonal (m,) or a square (m, m) matrix")
    ok = bool(np.isfinite(w).all()) and np.allclose(w, w.T)
    require(ok, "weights", weights, "a finite symmetric matrix")
    try:
        np.linalg.cholesky(w)
    except np.linalg.LinAlgError:
        eigenvalues = np.linalg.eigvalsh(w)
        require(False, "weights", weights, f"positive definite (eigenvalues {eigenvalues})")
    return w_in if diagonal_as_given and w_in.ndim == 1 else w


class CBFQP:
    """CBF-QP safety filter (see the module docstring for solvers and fallback).

    Args:
        config: A :class:`CBFQPConfig`, or None for defaults; keyword arguments
            override its fields (``CBFQP(gamma=1.0, lower=(-1, -1, -2), ...)``).

    Raises:
        ValueError: On invalid parameters, naming them.

    Example:
        >>> import numpy as np
        >>> qp = CBFQP(gamma=2.0, weights=(1.0, 1.0, 1.0))
        >>> # h = 0.5 with an obstacle ahead (Lg h = (-1, 0, 0)): vx <= gamma h = 1 m/s
        >>> u, info = qp.solve(np.array([2.0, 0.0, 0.0]), 0.5, np.array([-1.0, 0.0, 0.0]))
        >>> u.round(6).tolist(), info.active
        ([1.0, 0.0, 0.0], True)
    """

    def __init__(self, config: CBFQPConfig | None = None, **overrides: Any) -> None:
        self.config = coerce(CBFQPConfig, config, overrides)
        c = self.config
        self.W = _weight_matrix(c.weights)
        self.m = self.W.shape[0]
        self.W_inv = np.linalg.inv(self.W)
        self.lower = None if c.lower is None else np.array(c.lower)
        self.upper = None if c.upper is None else np.array(c.upper)
        self.bounded = self.lower is not None
        self.diagonal = not np.any(self.W - np.diag(np.diag(self.W)))
        #: ``(m,)`` diagonal of ``W^-1`` (the exact box solve's; a diagonal ``W`` only).
        self.w_inv_diag = np.diag(self.W_inv).copy()
        self._box = self.bounded and self.diagonal and c.n_extra == 0 and c.method == "auto"
        self._use_osqp = c.method == "osqp" or c.n_extra > 0 or (self.bounded and not self._box)
        self._osqp = _OSQPProblem(self) if self._use_osqp else None
        self._warp_qp: Any = None

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle, copy and deep-copy from the config (the OSQP workspace is rebuilt)."""
        return CBFQP, (self.config,)

    def __repr__(self) -> str:
        return f"CBFQP({self.config})"

    # ------------------------------------------------------------------ one problem
    def solve(
        self, u_ref: Any, h: float, grad: Any, G: Any | None = None, g: Any | None = None
    ) -> tuple[NDArray[np.float64], QPInfo]:
        """Filter one reference action.

        Args:
            u_ref: ``(m,)`` reference action (e.g. m/s, m/s, rad/s).
            h: Barrier value; ``+inf`` (empty cloud) disables the CBF constraint.
            grad: ``(m,)`` ``Lg h`` in the same coordinates as ``u``.
            G: ``(n_extra, m)`` extra constraint matrix (required iff ``n_extra > 0``).
            g: ``(n_extra,)`` extra right-hand side.

        Returns:
            ``u``: ``(m,)`` float64 safe action; ``info``: a :class:`QPInfo`.

        Raises:
            ValueError: On NaN/inf or wrongly shaped inputs (``h = +inf`` is allowed).
        """
        t0 = time.perf_counter()
        u_ref, a, h, s = self._checked(u_ref, h, grad)
        extra = self._extra(G, g)
        b = -self.config.gamma * h if h != math.inf else -math.inf
        if (
            s >= b
            and self._inside(u_ref)
            and (extra is None or (extra[0] @ u_ref >= extra[1]).all())
        ):
            return u_ref, self._info(u_ref, u_ref, a, b, h, "pass", False, t0)
        if self._osqp is None or (self.config.method == "auto" and extra is None):
            u, _, degenerate = closed_form(u_ref, a, b, self.W_inv, s)
            if not degenerate and self._inside(u):
                return u, self._info(u, u_ref, a, b, h, "closed_form", False, t0)
            if self._box:
                u, _, infeasible = box_qp(u_ref, a, b, self.w_inv_diag, self.lower, self.upper,
                                          self.config.fallback)  # fmt: skip
                status = "infeasible" if infeasible else "box"
                return u, self._info(u, u_ref, a, b, h, status, infeasible, t0)
            if self._osqp is None or not self._box_feasible(a, b):
                return self._fallback(u_ref, a, b, h, t0)
        u, iters = self._osqp.solve(u_ref, a, b, extra)
        if u is not None and self.bounded:  # OSQP meets the bounds to its tolerance only
            u = np.clip(u, self.lower, self.upper)
        if u is None or (h != math.inf and not a.dot(u) >= b - 1e-6 * (1.0 + abs(b))):
            return self._fallback(u_ref, a, b, h, t0)
        return u, self._info(u, u_ref, a, b, h, "osqp", False, t0, iters)

    def _checked(self, u_ref: Any, h: Any, grad: Any) -> tuple[NDArray, NDArray, float, float]:
        """Validated ``(u_ref, grad, h, grad . u_ref)``.

        One dot product screens both vectors: any NaN/inf makes it non-finite, and only
        then are they inspected one by one for the error message.
        """
        u = np.asarray(u_ref, dtype=np.float64)
        a = np.asarray(grad, dtype=np.float64)
        if u.shape != (self.m,) or a.shape != (self.m,):
            _vector("u_ref", u, self.m)
            _vector("grad", a, self.m)
        h = float(h)
        if math.isnan(h) or h == -math.inf:
            raise ValueError(f"h must be a number or +inf, got {h}")
        s = float(a.dot(u))
        if not math.isfinite(s):
            _vector("u_ref", u, self.m)
            _vector("grad", a, self.m)
            s = math.nan  # finite vectors whose product overflowed: sign unknown
        return u, a, h, s

    def _extra(self, G: Any, g: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        k = self.config.n_extra
        if k == 0:
            if G is not None or g is not None:
                raise ValueError("extra constraints given but the CBFQP was built with n_extra=0")
            return None
        if G is None or g is None:
            raise ValueError(f"this CBFQP needs G ({k}, {self.m}) and g ({k},) on every solve")
        G_arr = np.asarray(G, dtype=np.float64)
        if G_arr.shape != (k, self.m) or not np.isfinite(G_arr).all():
            raise ValueError(f"G must be finite with shape ({k}, {self.m}), got {G_arr.shape}")
        return G_arr, _vector("g", g, k)

    def _inside(self, u: NDArray[np.float64]) -> bool:
        return not self.bounded or bool((u >= self.lower).all() and (u <= self.upper).all())

    def _box_feasible(self, a: NDArray, b: float) -> bool:
        """Whether ``max_{lower <= u <= upper} a.u >= b``."""
        if not self.bounded:
            return True
        return float(np.maximum(a * self.lower, a * self.upper).sum()) >= b

    def _fallback(
        self, u_ref: NDArray, a: NDArray, b: float, h: float, t0: float
    ) -> tuple[NDArray, QPInfo]:
        u = self.fallback_action(a)
        return u, self._info(u, u_ref, a, b, h, "infeasible", True, t0)

    def fallback_action(self, grad: Any) -> NDArray[np.float64]:
        """The documented fallback for constraint normal ``grad`` (see module docstring)."""
        if not self.bounded:
            return np.zeros(self.m)
        a = np.asarray(grad, dtype=np.float64)
        return box_fallback(a, self.lower, self.upper, self.config.fallback)

    def _info(
        self,
        u: NDArray,
        u_ref: NDArray,
        a: NDArray,
        b: float,
        h: float,
        status: str,
        fallback: bool,
        t0: float,
        iterations: int = 0,
    ) -> QPInfo:
        if status == "pass":
            margin = math.inf if b == -math.inf else float(a.dot(u)) - b
            return QPInfo(h, False, 0.0, margin, status, False, time.perf_counter() - t0)
        d = u - u_ref
        margin = math.inf if b == -math.inf else float(a.dot(u)) - b
        return QPInfo(
            h,
            True,
            math.sqrt(d.dot(d)),
            margin,
            status,
            fallback,
            time.perf_counter() - t0,
            iterations,
        )

    # ------------------------------------------------------------------ batches
    def solve_batch(self, u_ref: Any, h: Any, grad: Any) -> tuple[Any, Any, Any]:
        """CBF-QP for ``B`` environments at once (closed form, or the exact box solve).

        With bounds the exact box solve (:func:`~pcbf_gym.cbf.box_qp.box_qp`) answers,
        also for ``method="osqp"``.

        numpy inputs are solved in numpy (float64); Warp arrays or torch tensors (all
        three of one kind, on one device) by a Warp kernel (float32, ``m = 3``) whose
        outputs stay on that device, in buffers reused for each batch size.

        Args:
            u_ref: ``(B, m)`` reference actions.
            h: ``(B,)`` barrier values (``+inf`` = no constraint).
            grad: ``(B, m)`` ``Lg h``.

        Returns:
            ``u (B, m)``, ``active (B,)`` (as :attr:`QPInfo.active`) and ``fallback (B,)``
            (no action meets the row, or non-finite input on the device path: ``u`` is
            then :meth:`fallback_action`, ``0`` without bounds).

        Raises:
            ValueError: If this CBFQP has extra rows, or bounds with a full ``W``; or on
                bad shapes / NaN (numpy path).
        """
        if self.config.n_extra or (self.bounded and not self.diagonal):
            raise ValueError(
                "solve_batch solves the CBF row alone, within bounds only for a diagonal W: "
                f"this CBFQP has n_extra={self.config.n_extra}, bounded={self.bounded}, "
                f"diagonal W={self.diagonal}"
            )
        from pcbf_gym.cbf.warp_interop import array_kind

        if array_kind(u_ref) != "numpy":
            if self._warp_qp is None:
                from pcbf_gym.cbf.qp_warp import WarpQP

                self._warp_qp = WarpQP(self)
            return self._warp_qp(u_ref, h, grad)
        u_ref = np.asarray(u_ref, dtype=np.float64)
        grad = np.asarray(grad, dtype=np.float64)
        h = np.asarray(h, dtype=np.float64)
        b_ = h.shape[0] if h.ndim == 1 else -1
        if h.ndim != 1 or u_ref.shape != (b_, self.m) or grad.shape != (b_, self.m):
            raise ValueError(
                f"need h (B,), u_ref (B, {self.m}), grad (B, {self.m}); got {h.shape}, "
                f"{u_ref.shape}, {grad.shape}"
            )
        if (
            np.isnan(h).any()
            or (h == -np.inf).any()
            or not (np.isfinite(u_ref).all() and np.isfinite(grad).all())
        ):
            raise ValueError("u_ref, grad and h must be finite (h may be +inf)")
        rhs = np.where(h == np.inf, -np.inf, -self.config.gamma * np.where(h == np.inf, 0.0, h))
        if self.bounded:
            c = self.config
            return box_qp(u_ref, grad, rhs, self.w_inv_diag, self.lower, self.upper, c.fallback)
        u, active, fallback = closed_form(u_ref, grad, rhs, self.W_inv)
        u[fallback] = 0.0
        return u, active, fallback


class _OSQPProblem:
    """The OSQP problem of a :class:`CBFQP`: sparsity fixed at setup, values updated."""

    def __init__(self, qp: CBFQP) -> None:
        m, k = qp.m, qp.config.n_extra
        nb = m if qp.bounded else 0
        self.m, self.k, self.nb = m, k, nb
        n_rows = 1 + nb + k
        # Column j holds: row 0 (CBF), row 1 + j (bound), rows 1 + nb .. (extra).
        rows_per_col = [[0, *([1 + j] if nb else []), *range(1 + nb, n_rows)] for j in range(m)]
        indptr = np.cumsum([0] + [len(r) for r in rows_per_col])
        indices = np.concatenate(rows_per_col)
        self.Ax = np.ones(indices.size)
        self.pos_a = indptr[:-1].copy()
        self.pos_G = (
            (indptr[:-1][None, :] + (1 + (1 if nb else 0)) + np.arange(k)[:, None]) if k else None
        )
        A = sp.csc_matrix((self.Ax, indices, indptr), shape=(n_rows, m))
        P = sp.csc_matrix(np.triu(2.0 * qp.W))
        self.l = np.full(n_rows, -np.inf)
        self.u = np.full(n_rows, np.inf)
        if nb:
            self.l[1 : 1 + nb] = qp.lower
            self.u[1 : 1 + nb] = qp.upper
        self.two_w = 2.0 * qp.W
        self.solver = osqp.OSQP()
        c = qp.config
        self.solver.setup(
            P,
            np.zeros(m),
            A,
            self.l,
            self.u,
            verbose=False,
            eps_abs=c.eps,
            eps_rel=c.eps,
            max_iter=c.max_iter,
            polishing=True,
            warm_starting=True,
        )

    def solve(
        self,
        u_ref: NDArray,
        a: NDArray,
        b: float,
        extra: tuple[NDArray, NDArray] | None,
    ) -> tuple[NDArray | None, int]:
        """Update values, warm-start and solve; ``(None, iters)`` unless solved."""
        self.Ax[self.pos_a] = a
        self.l[0] = b
        if extra is not None:
            self.Ax[self.pos_G] = extra[0]
            self.l[1 + self.nb :] = extra[1]
        self.solver.update(q=-self.two_w.dot(u_ref), l=self.l, Ax=self.Ax)
        res = self.solver.solve(raise_error=False)
        status = res.info.status_val
        ok = status in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        if not ok or not np.isfinite(res.x).all():
            return None, int(res.info.iter)
        return np.array(res.x), int(res.info.iter)
