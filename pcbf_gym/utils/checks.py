"""The validation toolkit: argument and config-field checks that name what is wrong.

Every public function and every config's ``__post_init__`` checks its input through
these helpers, so that a bad value always fails the same way: a :class:`ConfigError`
(a ``ValueError``) reading ``"<name> must be <what>, got <value>"``, raised where the
value enters, never a silent wrong answer or a crash deep inside.

Booleans are not numbers here (``True`` is not a count of 1), and strings are not
booleans (``"no"`` is truthy, so it is rejected rather than kept).

Example:
    >>> positive("gamma", 2)
    2.0
    >>> integer("n_needles", 0, minimum=1)
    Traceback (most recent call last):
    ...
    pcbf_gym.utils.checks.ConfigError: n_needles must be an integer >= 1, got 0
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any

import numpy as np

from pcbf_gym.utils.arrays import is_tensor

__all__ = [
    "ConfigError",
    "boolean",
    "device_tensor",
    "finite",
    "finite_array",
    "finite_vector",
    "in_range",
    "integer",
    "interval",
    "is_integer",
    "is_real",
    "nonnegative",
    "one_of",
    "positive",
    "positive_vector",
    "probability",
    "require",
]


class ConfigError(ValueError):
    """A configuration key or value (or a function argument) that does not fit."""


def require(ok: bool, name: str, value: object, what: str) -> None:
    """Raise :class:`ConfigError` ``"<name> must be <what>, got <value>"`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"{name} must be {what}, got {value!r}")


def is_real(value: object) -> bool:
    """Whether ``value`` is a real number (Python or numpy; booleans excluded)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def is_integer(value: object) -> bool:
    """Whether ``value`` is an integer (Python or numpy; booleans excluded)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def finite(name: str, value: Any) -> float:
    """``float(value)`` if it is a finite real number."""
    require(is_real(value) and math.isfinite(value), name, value, "a finite number")
    return float(value)


def positive(name: str, value: Any) -> float:
    """``float(value)`` if it is a finite real number > 0."""
    require(is_real(value) and math.isfinite(value) and value > 0, name, value,
            "a finite number > 0")  # fmt: skip
    return float(value)


def nonnegative(name: str, value: Any) -> float:
    """``float(value)`` if it is a finite real number >= 0."""
    require(is_real(value) and math.isfinite(value) and value >= 0, name, value,
            "a finite number >= 0")  # fmt: skip
    return float(value)


def in_range(name: str, value: Any, low: float, high: float) -> float:
    """``float(value)`` if it is a finite real number in the closed ``[low, high]``."""
    ok = is_real(value) and math.isfinite(value) and low <= value <= high
    require(ok, name, value, f"a number in [{low:g}, {high:g}]")
    return float(value)


def probability(name: str, value: Any) -> float:
    """``float(value)`` if it is a probability, in ``[0, 1]``."""
    return in_range(name, value, 0.0, 1.0)


def integer(name: str, value: Any, minimum: int | None = None) -> int:
    """``int(value)`` if it is an integer (>= ``minimum`` when given)."""
    ok = is_integer(value) and (minimum is None or value >= minimum)
    require(ok, name, value, "an integer" + ("" if minimum is None else f" >= {minimum}"))
    return int(value)


def boolean(name: str, value: Any) -> bool:
    """``bool(value)`` if it is ``True`` or ``False`` (numpy booleans too, not strings)."""
    require(isinstance(value, (bool, np.bool_)), name, value, "True or False")
    return bool(value)


def one_of(name: str, value: Any, choices: Collection[Any]) -> Any:
    """``value`` if it is one of ``choices``."""
    ok = isinstance(value, str) if all(isinstance(c, str) for c in choices) else True
    require(ok and value in choices, name, value, f"one of {sorted(choices)}")
    return value


def finite_vector(name: str, value: Any, n: int, unit: str = "") -> tuple[float, ...]:
    """``value`` (a sequence or numeric array) as a tuple of ``n`` finite floats.

    ``unit`` goes into the message; strings and booleans are not numbers.
    """
    if isinstance(value, np.ndarray):
        ok = value.shape == (n,) and value.dtype.kind in "iuf"
    else:
        ok = isinstance(value, (tuple, list)) and len(value) == n and all(map(is_real, value))
    ok = ok and all(math.isfinite(v) for v in value)
    what = f"{n} finite numbers" + (f" in {unit}" if unit else "")
    require(ok, name, value, what)
    return tuple(float(v) for v in value)


def positive_vector(name: str, value: Any, n: int, unit: str = "") -> tuple[float, ...]:
    """``value`` as a tuple of ``n`` finite floats, each > 0 (sizes, semi-axes)."""
    out = finite_vector(name, value, n, unit)
    require(min(out) > 0, name, value, f"{n} numbers > 0" + (f" in {unit}" if unit else ""))
    return out


def finite_array(
    name: str, value: Any, shape: tuple[int | str, ...], *, min_rows: int = 0
) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (a letter: any size on that axis).

    Args:
        name: The argument's name in messages.
        value: Array-like of numbers.
        shape: Required shape, e.g. ``("T", 3)``.
        min_rows: Least size of the first axis.

    Returns:
        A float64 array (a copy only where ``value`` was not one already).
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{name} must be an array of numbers, got {value!r}") from err
    fits = arr.ndim == len(shape) and all(
        isinstance(want, str) or want == got for want, got in zip(shape, arr.shape, strict=False)
    )
    wanted = "(" + ", ".join(map(str, shape)) + ")"
    if not fits:
        raise ConfigError(f"{name} must have shape {wanted}, got {arr.shape}")
    if arr.shape[0] < min_rows:
        raise ConfigError(f"{name} must hold at least {min_rows} rows, got {arr.shape[0]}")
    if not np.isfinite(arr).all():
        raise ConfigError(f"{name} contains NaN or inf")
    return arr


def interval(name: str, value: Any) -> tuple[float, float]:
    """``value`` as a finite ``(low, high)`` pair with ``low <= high``."""
    lo, hi = finite_vector(name, value, 2)
    require(lo <= hi, name, value, "a (low, high) pair with low <= high")
    return lo, hi


def device_tensor(
    name: str,
    value: Any,
    shape: tuple[int | None, ...],
    device: Any = None,
    dtypes: Collection[Any] | None = None,
) -> Any:
    """Check a torch tensor's type, shape, device and dtype (metadata only, no values).

    Reading no value, it costs no host round trip, so device code may call it every
    step. torch is not imported here: a tensor is recognised by its module.

    Args:
        name: The argument's name in error messages.
        value: The tensor.
        shape: Its sizes; None leaves a size free (shown as ``N``).
        device: The ``torch.device`` it must live on, or None (any).
        dtypes: The torch dtypes it may have, or None (any floating dtype).

    Returns:
        ``value``.

    Raises:
        TypeError: If ``value`` is no torch tensor or has another dtype.
        ValueError: If its shape or device differs.
    """
    if not is_tensor(value) or not hasattr(value, "is_floating_point"):
        raise TypeError(f"{name} must be a torch tensor, got {type(value).__name__}")
    got = tuple(value.shape)
    sizes_ok = all(s is None or g == s for g, s in zip(got, shape, strict=False))
    if len(got) != len(shape) or not sizes_ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {got}")
    if device is not None and value.device != device:
        raise ValueError(f"{name} is on {value.device}, expected {device}")
    ok = value.is_floating_point() if dtypes is None else value.dtype in dtypes
    if not ok:
        want = ("float tensor (any floating dtype)" if dtypes is None else
                " or ".join(str(d).removeprefix("torch.") for d in dtypes) + " tensor")  # fmt: skip
        raise TypeError(f"{name} must be a {want}, got {value.dtype}")
    return value
