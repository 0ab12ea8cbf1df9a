"""Loading frozen configuration dataclasses from plain dicts (YAML), with validation.

Every component has one frozen dataclass of options. :func:`from_dict` builds it from a
mapping and raises :class:`~nanoflie.core.errors.ScenarioError` naming the file, the key path and
what is allowed when anything is off: an unknown key, a wrong type, a value out of range or
not among the allowed choices.

Bounds are declared on the field: ``field(default=1.0, metadata={"min": 0.0, "max": 5.0})``.

Input is echoed in messages through :func:`short_repr` (bounded in size however large or
deeply shared the value is), and YAML files are read with :func:`read_yaml_file`, which refuses
aliases before anything is expanded (a "billion laughs" file fails in milliseconds).
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import os
import reprlib
import shutil
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from nanoflie.core.errors import ScenarioError

T = TypeVar("T")

_HINTS: dict[type, dict[str, Any]] = {}


MAX_REPR = 120  # characters of input quoted in a message
MAX_YAML_BYTES = 1 << 20  # a scenario, sweep or camera file is a few KiB


def _make_repr() -> reprlib.Repr:
    r = reprlib.Repr()
    r.maxlevel, r.maxlist, r.maxtuple, r.maxdict, r.maxset = 3, 4, 4, 4, 4
    r.maxstring, r.maxother, r.maxlong = 100, 60, 40
    return r


_REPR = _make_repr()


def short_repr(value: Any, limit: int = MAX_REPR) -> str:
    """``repr(value)`` cut to about ``limit`` characters, without ever building the full text."""
    text = _REPR.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _short_key(key: str, limit: int = 80) -> str:
    return key if len(key) <= limit else key[: limit - 3] + "..."


class _NoAliasLoader(yaml.SafeLoader):
    """PyYAML's safe loader with aliases (``*name``, ``<<: *name``) refused where they appear."""

    def compose_node(self, parent, index):  # noqa: ANN001 (PyYAML's signature)
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.composer.ComposerError(
                None, None, "YAML aliases (*name) are not allowed; write the value out", mark
            )
        return super().compose_node(parent, index)


def read_text_file(path: str | Path, what: str = "file", max_bytes: int = MAX_YAML_BYTES) -> str:
    """The UTF-8 text of a small input file, or a :class:`ScenarioError` naming it."""
    p = Path(path)
    if not p.is_file():
        why = "is a directory" if p.is_dir() else "does not exist or is not a regular file"
        raise ScenarioError(f"cannot read the {what}: it {why}", file=str(path))
    try:
        with p.open("rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise ScenarioError(f"cannot read the {what} ({exc.strerror})", file=str(path)) from exc
    if len(data) > max_bytes:
        raise ScenarioError(f"the {what} is larger than {max_bytes} bytes", file=str(path))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"the {what} is not UTF-8 text (byte {exc.start}); is it a binary file?",
            file=str(path),
        ) from None


def load_yaml(text: str, file: str | None = None) -> Any:
    """Parse YAML ``text`` safely: no aliases, errors as :class:`ScenarioError` naming ``file``."""
    if "\x00" in text:
        raise ScenarioError("not valid YAML: a NUL byte (is it a binary file?)", file=file)
    try:
        return yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"not valid YAML: {_bounded_text(str(exc))}", file=file) from None
    except (ValueError, OverflowError, RecursionError) as exc:  # e.g. a 5000-digit integer
        raise ScenarioError(
            f"not valid YAML (a value): {_bounded_text(str(exc))}", file=file
        ) from None


def read_yaml_file(path: str | Path, what: str = "file") -> Any:
    """:func:`read_text_file` then :func:`load_yaml`."""
    return load_yaml(read_text_file(path, what), file=str(path))


def _bounded_text(text: str, limit: int = 400) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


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
    unknown = sorted((k for k in data if k not in fields), key=str)
    if unknown:
        raise ScenarioError(
            f"unknown key {short_repr(unknown[0])}; allowed: {', '.join(sorted(fields))}",
            file=file,
            key=_short_key(_join(key, str(unknown[0]))),
        )
    kwargs = {}
    for name, value in data.items():
        f = fields[name]
        kwargs[name] = _convert(hints[name], value, f.metadata, file=file, key=_join(key, name))
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(_bounded_text(str(exc)), file=file, key=key or None) from exc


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
    raise ScenarioError(f"value {short_repr(value)} does not match {tp}", file=file, key=key)


def _convert_sequence(
    tp: Any, value: Any, meta: Mapping[str, Any], *, file: str | None, key: str
) -> Any:
    """A tuple (fixed-length or ``tuple[T, ...]``) or a list, item by item."""
    origin, args = get_origin(tp), get_args(tp)
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(f"expected a list, got {short_repr(value)}", file=file, key=key)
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
        raise ScenarioError(f"expected a number, got {short_repr(value)}", file=file, key=key)
    if tp is int and isinstance(value, float) and not value.is_integer():
        raise ScenarioError(f"expected an integer, got {short_repr(value)}", file=file, key=key)
    try:
        number = tp(value)
        if isinstance(number, int):
            float(number)  # larger than any float: out of every range
    except OverflowError:
        raise ScenarioError(f"{short_repr(value)} is out of range", file=file, key=key) from None
    if isinstance(number, float) and not math.isfinite(number):
        raise ScenarioError(
            f"expected a finite number, got {short_repr(value)}", file=file, key=key
        )
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and number < lo) or (hi is not None and number > hi):
        raise ScenarioError(
            f"{short_repr(number)} is out of range; allowed: {lo if lo is not None else '-inf'} .. "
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
            raise ScenarioError(
                f"{short_repr(value)} is not allowed; allowed: {allowed}", file=file, key=key
            )
        return value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, file=file, key=key)
    if origin in (tuple, list):
        return _convert_sequence(tp, value, meta, file=file, key=key)
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ScenarioError(f"expected a mapping, got {short_repr(value)}", file=file, key=key)
        vt = args[1] if args else Any
        return {
            str(k): _convert(vt, v, meta, file=file, key=_short_key(_join(key, str(k))))
            for k, v in value.items()
        }
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(
                f"expected true or false, got {short_repr(value)}", file=file, key=key
            )
        return value
    if tp in (int, float):
        return _convert_number(tp, value, meta, file=file, key=key)
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(f"expected a string, got {short_repr(value)}", file=file, key=key)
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


# -- output folders --------------------------------------------------------------------------


def check_out_dir(
    out: Path,
    *,
    force: bool = False,
    same_run: Callable[[Path], bool] | None = None,
    flag: str = "--out",
) -> None:
    """Refuse, before any work starts, an output folder that cannot be written, or one that
    holds files of another run (``same_run(out)`` is False) unless ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ScenarioError("is a file, not a folder; allowed: a folder", file=str(out), key=flag)
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ScenarioError(f"{existing} is a file, not a folder", file=str(out), key=flag)
    if not _writable(existing):
        raise ScenarioError(f"{existing} is not writable", file=str(out), key=flag)
    if out.is_dir() and not force and any(out.iterdir()):
        if same_run is None or not same_run(out):
            raise ScenarioError(
                "holds files of another run; allowed: an empty or new folder, the folder of an "
                "earlier run of the same scenario and seed, or --force to overwrite",
                file=str(out),
                key=flag,
            )


def _writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (a real probe: root ignores the mode bits
    but not a read-only file system)."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return False
    probe = folder / f".nanoflie-probe-{os.getpid()}"
    try:
        probe.touch(exist_ok=False)
        probe.unlink()
    except OSError:
        return False
    return True


_STAGE_IDS = itertools.count()


@contextlib.contextmanager
def staged_dir(out: Path) -> Iterator[Path]:
    """A temporary sibling of ``out`` to write into; on success its files replace ``out``'s
    (the folder is renamed when ``out`` is new or empty), on an error it is removed. Where no
    sibling can be made (a read-only parent), ``out`` itself is written."""
    out = Path(out).resolve() if Path(out).is_symlink() else Path(out)
    tmp = out.parent / f".{out.name}.part-{os.getpid()}-{next(_STAGE_IDS)}"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
    except OSError:
        out.mkdir(parents=True, exist_ok=True)
        yield out
        return
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _move_into(tmp, out)


def _move_into(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` to ``out`` when that is new or empty, else move its entries over."""
    with contextlib.suppress(OSError):  # a mount point, say: then entry by entry
        if out.is_dir() and not any(out.iterdir()):
            out.rmdir()
    if not out.exists():
        os.replace(tmp, out)
        return
    for entry in sorted(tmp.iterdir()):
        target = out / entry.name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        try:
            os.replace(entry, target)
        except OSError:  # another file system
            shutil.move(str(entry), str(target))
    tmp.rmdir()
