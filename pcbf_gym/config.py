"""Typed configuration: dataclasses that YAML files and keyword overrides fill in.

Every configurable part of pcbf_gym is a frozen dataclass with documented defaults.
YAML files under ``configs/`` and keyword arguments only *override* those defaults;
an unknown key is an error that names the key and lists the valid ones, so a typo
never silently falls back to a default.

Example:
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Gains:
    ...     kv: float = 1.0
    ...     kw: float = 1.5
    >>> from_dict(Gains, {"kv": 2.0})
    Gains(kv=2.0, kw=1.5)
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, TypeVar

import yaml

from pcbf_gym.utils import checks
from pcbf_gym.utils.checks import ConfigError, require

T = TypeVar("T")

__all__ = [
    "Config",
    "ConfigError",
    "Finite",
    "NonNegative",
    "NonNegativeInt",
    "Positive",
    "PositiveInt",
    "Probability",
    "check_fields",
    "coerce",
    "config_path",
    "from_dict",
    "load_yaml",
    "replace",
    "require",
    "to_dict",
]


# Field types that carry their range: ``check_fields`` applies the check after the kind
# check, so a constraint is stated once, where the field is declared.
#: A finite float.
Finite = Annotated[float, checks.finite]
#: A finite float > 0.
Positive = Annotated[float, checks.positive]
#: A finite float >= 0.
NonNegative = Annotated[float, checks.nonnegative]
#: A float in [0, 1].
Probability = Annotated[float, checks.probability]
#: An integer >= 1.
PositiveInt = Annotated[int, functools.partial(checks.integer, minimum=1)]
#: An integer >= 0.
NonNegativeInt = Annotated[int, functools.partial(checks.integer, minimum=0)]


@dataclasses.dataclass(frozen=True)
class Config:
    """Base of the configuration dataclasses: every field is checked on construction.

    A subclass declares its fields with their kinds and ranges (e.g. ``gamma: Positive
    = 2.0``, see :func:`check_fields`); one with rules across fields extends
    ``__post_init__`` and calls ``super().__post_init__()`` first.
    """

    def __post_init__(self) -> None:
        check_fields(self)


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)


def check_fields(config: Any) -> None:
    """Check every field of a config dataclass against its annotation, in place.

    The first step of every config's ``__post_init__``: a field annotated ``bool``
    takes only ``True``/``False`` (not ``"no"``), ``int`` only integers (not ``True`` or
    ``1.5``), ``float`` only real numbers that are not NaN (stored as ``float``), ``str``
    only strings, ``tuple[...]`` a sequence of the annotated length and element types
    (stored as a tuple), a nested config an instance of its class; ``X | None`` also
    takes ``None``. A field typed :data:`Positive`, :data:`NonNegative`,
    :data:`Probability`, :data:`Finite`, :data:`PositiveInt` or :data:`NonNegativeInt`
    (or any ``Annotated[kind, check]`` with ``check(name, value)``) is range-checked too.
    Cross-field rules stay with each config's own ``__post_init__``.

    Raises:
        ConfigError: Naming ``<Class>.<field>``, the expected kind and the value.
    """
    cls = type(config)
    hints = _field_types(cls)
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        checked = _checked(value, hints[f.name], f"{cls.__name__}.{f.name}")
        if checked is not value:
            object.__setattr__(config, f.name, checked)


def _checked(value: Any, tp: Any, name: str) -> Any:
    """``value`` if it fits annotation ``tp`` (converted: int -> float, list -> tuple)."""
    origin = typing.get_origin(tp)
    if origin is Annotated:
        kind, *constraints = typing.get_args(tp)
        value = _checked(value, kind, name)
        for check in constraints:
            check(name, value)
        return value
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None and len(args) < len(typing.get_args(tp)):
            return None
        return _checked(value, args[0], name) if len(args) == 1 else value
    if origin is typing.Literal:
        checks.one_of(name, value, typing.get_args(tp))
        return value
    if tp is bool:
        return checks.boolean(name, value)
    if tp is int:
        return checks.integer(name, value)
    if tp is float:
        require(checks.is_real(value) and not math.isnan(value), name, value, "a number")
        return value if type(value) is float else float(value)
    if tp is str:
        require(isinstance(value, str), name, value, "a string")
        return value
    if origin is tuple:
        return _checked_tuple(value, typing.get_args(tp), name)
    if _is_dataclass_type(tp):
        require(isinstance(value, tp), name, value, f"a {tp.__name__}")
    return value


def _checked_tuple(value: Any, args: tuple[Any, ...], name: str) -> tuple[Any, ...]:
    require(isinstance(value, (tuple, list)), name, value, "a sequence")
    if len(args) == 2 and args[1] is Ellipsis:
        args = (args[0],) * len(value)
    require(len(value) == len(args), name, value, f"{len(args)} values")
    pairs = enumerate(zip(value, args, strict=True))
    out = tuple(_checked(v, a, f"{name}[{i}]") for i, (v, a) in pairs)
    unchanged = isinstance(value, tuple) and all(a is b for a, b in zip(out, value, strict=True))
    return value if unchanged else out


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Convert a YAML value to the annotated type: nested dataclasses and tuples."""
    if typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    if _is_dataclass_type(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, got {value!r}")
        return from_dict(tp, value, _where=where)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        if len(args) == 1:
            return _convert(value, args[0], where)
        return value
    if origin is tuple and isinstance(value, (list, tuple)):
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}: {value!r}")
        return tuple(
            _convert(v, a, f"{where}[{i}]")
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def from_dict(cls: type[T], data: Mapping[str, Any] | None, *, _where: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys.

    Args:
        cls: A dataclass type whose fields all have defaults.
        data: Overrides keyed by field name; nested dataclass fields take nested mappings.

    Returns:
        A ``cls`` instance: defaults overridden by ``data``.

    Raises:
        ConfigError: If a key is not a field of ``cls`` (the message lists valid keys),
            or a nested value has the wrong structure.
    """
    if not _is_dataclass_type(cls):
        raise TypeError(f"from_dict needs a dataclass type, got {cls!r}")
    data = dict(data or {})
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        where = f" in {_where}" if _where else ""
        raise ConfigError(
            f"unknown {cls.__name__} key(s){where}: {', '.join(map(repr, unknown))}; "
            f"valid keys are: {', '.join(names)}"
        )
    hints = _field_types(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for k, v in data.items():
        where = f"{_where + '.' if _where else ''}{k}"
        default = _field_default(fields[k])
        if dataclasses.is_dataclass(default) and isinstance(v, Mapping):
            # a nested mapping overrides the field's own default, not the nested class's
            v = {**to_dict(default), **v}
        kwargs[k] = _convert(v, hints[k], where)
    return cls(**kwargs)


def _field_default(f: dataclasses.Field) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None if f.default is dataclasses.MISSING else f.default


def replace(obj: T, **overrides: Any) -> T:
    """Return a copy of dataclass instance ``obj`` with validated, converted overrides.

    Nested dataclass fields accept a mapping, which overrides only the keys it names.
    """
    base = to_dict(obj)
    for key, value in overrides.items():
        current = getattr(obj, key, None)
        if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
            merged = to_dict(current)
            merged.update(value)
            value = merged
        base[key] = value
    return from_dict(type(obj), base)


def to_dict(obj: Any) -> dict[str, Any]:
    """Shallow-convert a dataclass instance to a dict (nested dataclasses stay instances)."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def load_yaml(cls: type[T], path: str | Path, *, section: str | None = None) -> T:
    """Load dataclass ``cls`` from a YAML file (optionally one top-level ``section`` of it).

    Raises:
        FileNotFoundError: If ``path`` does not exist.
        ConfigError: On unknown keys or a missing section.
    """
    path = Path(path)
    with path.open() as f:
        data = yaml.safe_load(f) or {}
    if section is not None:
        if section not in data:
            raise ConfigError(f"{path}: no section {section!r}; sections are {sorted(data)}")
        data = data[section]
    return from_dict(cls, data, _where=path.name if section is None else f"{path.name}:{section}")


def coerce(
    cls: type[T], config: T | Mapping[str, Any] | str | Path | None, overrides: Mapping[str, Any]
) -> T:
    """A ``cls`` from an instance, mapping, YAML path or None (defaults), then overrides.

    The one way every component accepts its configuration.

    Raises:
        ConfigError: On unknown keys. TypeError: On any other kind of ``config``.
    """
    if config is None:
        cfg = cls()
    elif isinstance(config, cls):
        cfg = config
    elif isinstance(config, Mapping):
        cfg = from_dict(cls, config)
    elif isinstance(config, (str, Path)):
        cfg = load_yaml(cls, config)
    else:
        raise TypeError(
            f"config must be a {cls.__name__}, a mapping or a YAML path, "
            f"got {type(config).__name__}"
        )
    return replace(cfg, **overrides) if overrides else cfg


# A checkout keeps the YAML in configs/ beside the package; a wheel ships the same files
# as the package data pcbf_gym/_configs (pyproject.toml maps the folder).
_CHECKOUT = Path(__file__).resolve().parents[1]


def config_path(name: str = "") -> Path:
    """The shipped config file or folder ``name`` (e.g. ``"rl/ppo.yaml"``, ``"rl"``).

    Looks in the repository's ``configs/`` when pcbf_gym runs from a checkout (an
    editable install included), else in the package data of an installed wheel, so the
    same call works both ways. ``""`` is the config folder itself.

    Raises:
        ConfigError: If ``name`` is not a relative path inside the config folder.
        FileNotFoundError: If no shipped config has that name (the message lists them).
    """
    require(isinstance(name, str), "name", name, "a relative path such as 'rl/ppo.yaml'")
    rel = Path(name)
    require(
        not rel.is_absolute() and ".." not in rel.parts,
        "name",
        name,
        "a relative path inside the config folder",
    )
    root = _config_root()
    path = root / rel
    if not path.exists():
        shipped = sorted(str(p.relative_to(root)) for p in root.rglob("*.yaml"))
        raise FileNotFoundError(f"no shipped config {name!r} in {root}; configs: {shipped}")
    return path


def _config_root() -> Path:
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "configs").is_dir():
        return _CHECKOUT / "configs"
    # an installed package is a folder on disk, so its data is a real path
    return Path(str(importlib.resources.files("pcbf_gym") / "_configs"))
