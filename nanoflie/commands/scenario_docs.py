"""The scenario reference: every option of a scenario YAML, as Markdown tables.

It walks the :class:`~nanoflie.scenario.Scenario` dataclass tree and writes one table per
option group (one dataclass), with the dotted key, the type, the default, the allowed range
(``bounded(default, lo, hi, doc)`` keeps ``min``, ``max`` and ``doc`` in the field metadata)
or choices (a ``Literal``), and the field's doc. ``docs/scenarios.md`` is this output; a
contract test keeps the two equal. Regenerate it with::

    python -m nanoflie.commands.scenario_docs > docs/scenarios.md
"""

from __future__ import annotations

import dataclasses
import re
import sys
import textwrap
import types
import typing
from dataclasses import dataclass
from typing import Any, Literal, get_args, get_origin, get_type_hints

from nanoflie.scenario import Scenario

REGENERATE = "python -m nanoflie.commands.scenario_docs > docs/scenarios.md"


@dataclass(frozen=True)
class OptionRow:
    key: str
    type: str
    default: str | None  # None: required; "": an option group (no default of its own)
    allowed: str
    doc: str


@dataclass(frozen=True)
class OptionGroup:
    key: str  # dotted prefix; "" for the top level
    cls_name: str
    summary: str
    rows: tuple[OptionRow, ...]


def _args_without_none(tp: Any) -> tuple[Any, ...]:
    return tuple(a for a in get_args(tp) if a is not type(None))


def _is_union(tp: Any) -> bool:
    return get_origin(tp) in (typing.Union, types.UnionType)


def _dataclass_of(tp: Any) -> type | None:
    """The dataclass a field holds directly (or optionally), else None."""
    if _is_union(tp):
        inner = _args_without_none(tp)
        return _dataclass_of(inner[0]) if len(inner) == 1 else None
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def _item_dataclass(tp: Any) -> type | None:
    """The dataclass of the items of a ``tuple[X, ...]`` or ``list[X]`` field, else None."""
    if get_origin(tp) in (tuple, list):
        args = get_args(tp)
        if args and (get_origin(tp) is list or (len(args) == 2 and args[1] is Ellipsis)):
            return _dataclass_of(args[0])
    return None


def type_name(tp: Any) -> str:
    """A YAML-minded name for a type hint: ``float``, ``list of 3 float``, ``float or null``."""
    if tp is type(None):
        return "null"
    if _is_union(tp):
        return " or ".join(type_name(a) for a in get_args(tp))
    origin, args = get_origin(tp), get_args(tp)
    if origin is Literal:  # the choices go in the "allowed" column
        kinds = {type(a) for a in args}
        return kinds.pop().__name__ if len(kinds) == 1 else "choice"
    if origin in (tuple, list):
        if not args:
            return "list"
        if origin is list or (len(args) == 2 and args[1] is Ellipsis):
            return f"list of {type_name(args[0])}"
        if len(set(args)) == 1:
            return f"list of {len(args)} {type_name(args[0])}"
        return "list of (" + ", ".join(type_name(a) for a in args) + ")"
    if origin is dict:
        return f"mapping of {type_name(args[1])}" if args else "mapping"
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return f"options ({tp.__name__})"
    return getattr(tp, "__name__", str(tp))


def format_value(value: Any) -> str:
    """A default as it would be written in YAML (flow style)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {format_value(v)}" for k, v in value.items()) + "}"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        items = ", ".join(
            f"{f.name}: {format_value(getattr(value, f.name))}" for f in dataclasses.fields(value)
        )
        return "{" + items + "}"
    return repr(value)


def _default(f: dataclasses.Field) -> str | None:
    if f.default is not dataclasses.MISSING:
        return format_value(f.default)
    if f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
        return "" if dataclasses.is_dataclass(value) else format_value(value)
    return None


def allowed(tp: Any, meta: typing.Mapping[str, Any]) -> str:
    """The choices of a ``Literal`` (also inside an optional), or the inclusive bounds."""
    literals = [
        a for a in ((tp,) if not _is_union(tp) else get_args(tp)) if get_origin(a) is Literal
    ]
    if literals:
        choices = [format_value(c) for lit in literals for c in get_args(lit)]
        if _is_union(tp) and type(None) in get_args(tp):
            choices.append("null")
        return ", ".join(choices)
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and hi is not None:
        return f"{format_value(lo)} .. {format_value(hi)}"
    if lo is not None:
        return f">= {format_value(lo)}"
    if hi is not None:
        return f"<= {format_value(hi)}"
    return ""


_ROLE = re.compile(r":[a-z]+:`~?(?:[\w.]+\.)?([\w]+)`")


def markdown_inline(text: str) -> str:
    """reST inline markup of a docstring as Markdown: ``x`` and :func:`a.x` become `x`."""
    return _ROLE.sub(r"`\1`", text).replace("``", "`")


def summary(cls: type) -> str:
    """The first paragraph of a class docstring, on one line ("" for dataclass's own repr)."""
    doc = cls.__doc__ or ""
    if not doc or doc.startswith(cls.__name__ + "("):
        return ""
    first = doc.strip().split("\n\n", 1)[0]
    return markdown_inline(" ".join(line.strip() for line in first.splitlines()))


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def option_groups(cls: type = Scenario, prefix: str = "") -> list[OptionGroup]:
    """Every option group under ``cls``, depth first, in field order."""
    hints = get_type_hints(cls)
    rows: list[OptionRow] = []
    nested: list[OptionGroup] = []
    for f in dataclasses.fields(cls):
        tp, key = hints[f.name], _join(prefix, f.name)
        doc = markdown_inline(str(f.metadata.get("doc", "")))
        sub = _dataclass_of(tp)
        item = _item_dataclass(tp)
        if sub is not None:
            doc = doc or f"see `{key}`"
            nested.extend(option_groups(sub, key))
        elif item is not None:
            doc = doc or f"each item: see `{key}[]`"
            nested.extend(option_groups(item, key + "[]"))
        rows.append(OptionRow(key, type_name(tp), _default(f), allowed(tp, f.metadata), doc))
    group = OptionGroup(prefix, cls.__name__, summary(cls), tuple(rows))
    return [group, *nested]


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render_group(group: OptionGroup) -> str:
    title = f"`{group.key}`" if group.key else "Top level"
    lines = [f"## {title} ({group.cls_name})", ""]
    if group.summary:
        lines += [group.summary, ""]
    lines += ["| key | type | default | allowed | doc |", "|---|---|---|---|---|"]
    for r in group.rows:
        default, choices = (f"`{_cell(v)}`" if v else "" for v in (r.default, r.allowed))
        default = "*required*" if r.default is None else default
        lines.append(f"| `{r.key}` | {_cell(r.type)} | {default} | {choices} | {_cell(r.doc)} |")
    return "\n".join(lines) + "\n"


def render(cls: type = Scenario) -> str:
    """The whole reference, as Markdown."""
    groups = option_groups(cls)
    intro = (
        "Every key a scenario YAML file may set (`scenarios/*.yaml`), or `nanoflie fly "
        "--set key.path=value` may override. A missing key takes its default; an unknown key, "
        "a wrong type, a number outside its range or a value that is not among the choices "
        "stops the run with exit code 2 and a message naming the file and the key. Ranges are "
        "inclusive. A `[]` in a key stands for each item of a list. A scenario's `name` "
        "defaults to its file name."
    )
    head = [
        "# Scenario options",
        "",
        "<!-- Generated by nanoflie/commands/scenario_docs.py; do not edit. "
        f"Regenerate: {REGENERATE} -->",
        "",
        textwrap.fill(intro, width=100, break_on_hyphens=False, break_long_words=False),
        "",
        f"{sum(len(g.rows) for g in groups)} keys in {len(groups)} groups:",
        "",
    ]
    head += [f"- `{g.key}`" if g.key else "- top level" for g in groups]
    return "\n".join(head) + "\n\n" + "\n".join(render_group(g) for g in groups)


def main() -> int:
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
