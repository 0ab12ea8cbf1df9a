"""Loading frozen configuration dataclasses from plain dicts (YAML), with validation.

Every component has one frozen dataclass of options. :func:`from_dict` builds it from a
mapping and raises :class:`~nanoflie.errors.ScenarioError` naming the file, the key path and
what is allowed when anything is off: an unknown key, a wrong type, a value out of range or
not among the allowed choices.

Bounds are declared on the field: ``field(default=1.0, metadata={"min": 0.0, "max": 5.0})``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from nanoflie.errors import ScenarioError

T = TypeVar("T")

_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = get_type_hints(cls)
    return _HINTS[cls]


def bounded(default: Any, lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    """A dataclass field with inclusive bounds, checked on load."""
    meta: dict[str, Any] = {"doc": doc}
    if lo is not None:
        meta["min"] = lo
    if hi is not None:
        meta["max"] = hi
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=meta)
    if dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def from_dict(cls: type[T], data: Any, *, file: str | None = None, key: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; missing keys take their defaults."""
    if data is None:
        data = {}
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ScenarioError(
            f"expected a mapping for {cls.__name__}, got {type(data).__name__}",
            file=file,
            key=key or None,
        )
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ScenarioError(
            f"unknown key '{unknown[0]}'; allowed: {', '.join(sorted(fields))}",
            file=file,
            key=_join(key, str(unknown[0])),
        )
    kwargs = {}
    for name, value in data.items():
        f = fields[name]
        kwargs[name] = _convert(hints[name], value, f.metadata, file=file, key=_join(key, name))
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(str(exc), file=file, key=key or None) from exc


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _convert_union(
    tp: Any, value: Any, meta: Mapping[str, Any], *, file: str | None, key: str
) -> Any:
    """The first member of the union ``tp`` that loads ``value`` (None for an Optional)."""
    args = get_args(tp)
    if value is None and type(None) in args:
        return None
    for arg in args:
        if arg is type(None):
            continue
        try:
            return _convert(arg, value, meta, file=file, key=key)
        except ScenarioError:
            continue
    raise ScenarioError(f"value {value!r} does not match {tp}", file=file, key=key)


def _convert_sequence(
    tp: Any, value: Any, meta: Mapping[str, Any], *, file: str | None, key: str
) -> Any:
    """A tuple (fixed-length or ``tuple[T, ...]``) or a list, item by item."""
    origin, args = get_origin(tp), get_args(tp)
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(f"expected a list, got {value!r}", file=file, key=key)
    fixed = origin is tuple and args and args[-1] is not Ellipsis
    if fixed and len(args) != len(value):
        raise ScenarioError(f"expected {len(args)} values, got {len(value)}", file=file, key=key)
    item_types = args if fixed else [args[0] if args else Any] * len(value)
    items = [
        _convert(it, v, meta, file=file, key=f"{key}[{i}]")
        for i, (it, v) in enumerate(zip(item_types, value, strict=True))
    ]
    return tuple(items) if origin is tuple else items


def _convert_number(
    tp: type, value: Any, meta: Mapping[str, Any], *, file: str | None, key: str
) -> int | float:
    """An int or float, finite and within the field's ``min`` .. ``max``; bools are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"expected a number, got {value!r}", file=file, key=key)
    if tp is int and not float(value).is_integer():
        raise ScenarioError(f"expected an integer, got {value!r}", file=file, key=key)
    number = tp(value)
    if isinstance(number, float) and not math.isfinite(number):
        raise ScenarioError(f"expected a finite number, got {value!r}", file=file, key=key)
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and number < lo) or (hi is not None and number > hi):
        raise ScenarioError(
            f"{number} is out of range; allowed: {lo if lo is not None else '-inf'} .. "
            f"{hi if hi is not None else 'inf'}",
            file=file,
            key=key,
        )
    return number


def _convert(tp: Any, value: Any, meta: Mapping[str, Any], *, file: str | None, key: str) -> Any:
    origin = get_origin(tp)
    args = get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return _convert_union(tp, value, meta, file=file, key=key)
    if origin is Literal:
        if value not in args:
            allowed = ", ".join(repr(a) for a in args)
            raise ScenarioError(f"{value!r} is not allowed; allowed: {allowed}", file=file, key=key)
        return value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, file=file, key=key)
    if origin in (tuple, list):
        return _convert_sequence(tp, value, meta, file=file, key=key)
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ScenarioError(f"expected a mapping, got {value!r}", file=file, key=key)
        vt = args[1] if args else Any
        return {
            str(k): _convert(vt, v, meta, file=file, key=_join(key, str(k)))
            for k, v in value.items()
        }
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"expected true or false, got {value!r}", file=file, key=key)
        return value
    if tp in (int, float):
        return _convert_number(tp, value, meta, file=file, key=key)
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"expected a string, got {value!r}", file=file, key=key)
        return value
    raise ScenarioError(f"cannot load a value of type {tp}", file=file, key=key)


def to_dict(obj: Any) -> Any:
    """The inverse of :func:`from_dict`, for logging the loaded options."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def set_path(tree: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c = value`` in a nested dict, creating levels as needed (for ``--set``)."""
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ScenarioError(f"cannot set '{dotted}': '{part}' is not a mapping", key=dotted)
        node = child
    node[parts[-1]] = value
