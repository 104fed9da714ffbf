"""Command-line flags generated from a config dataclass, so that a field is declared once.

Each field becomes ``--name`` (its name with ``-`` for ``_``, or its metadata's ``"flag"``; metadata
``{"flag": None}`` keeps it off the command line) of the field's type, its default the field's
default, its help the field's docstring, its choices the metadata's ``"choices"``. Two fields
``X_min`` and ``X_max`` become one flag ``--X MIN MAX``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import typing
from typing import Any


@dataclasses.dataclass(frozen=True)
class Flag:
    """One flag of a config dataclass: the fields it sets, in order (one, or a MIN MAX pair)."""

    dest: str
    """Its attribute in the parsed namespace."""
    fields: tuple[str, ...]
    """The config fields it sets: one, or the ``_min`` and ``_max`` of a pair."""

    @property
    def option(self) -> str:
        return "--" + self.dest.replace("_", "-")


def field_docs(cls: type) -> dict[str, str]:
    """The docstrings of a dataclass's fields (the string literal below each field), whitespace
    collapsed to single spaces."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def config_flags(cls: type) -> list[Flag]:
    """The flags of ``cls``'s fields, in field order."""
    names = [f.name for f in dataclasses.fields(cls)]
    out = []
    for f in dataclasses.fields(cls):
        dest = f.metadata.get("flag", f.name)
        if dest is None or (f.name.endswith("_max") and f.name[: -len("_max")] + "_min" in names):
            continue
        if f.name.endswith("_min") and (pair := f.name[: -len("_min")] + "_max") in names:
            out.append(Flag(f.name[: -len("_min")] if dest == f.name else dest, (f.name, pair)))
        else:
            out.append(Flag(dest, (f.name,)))
    return out


def add_config_flags(group: Any, cls: type) -> list[Flag]:
    """Add the flags of ``cls`` to ``group`` (an ``ArgumentParser`` or one of its groups); returns them."""
    defaults = cls()
    hints = typing.get_type_hints(cls)
    meta = {f.name: f.metadata for f in dataclasses.fields(cls)}
    docs = field_docs(cls)
    flags = config_flags(cls)
    for flag in flags:
        first = flag.fields[0]
        kw: dict[str, Any] = {"type": hints[first], "dest": flag.dest}
        if "choices" in meta[first]:
            kw["choices"] = meta[first]["choices"]
        if len(flag.fields) == 1:
            kw.update(default=getattr(defaults, first), help=docs.get(first, ""))
        else:
            kw.update(
                nargs=2,
                metavar=("MIN", "MAX"),
                default=tuple(getattr(defaults, name) for name in flag.fields),
                help=" ".join(
                    f"{m}: {docs.get(name, '')}" for m, name in zip(("MIN", "MAX"), flag.fields, strict=True)
                ),
            )
        kw["help"] = kw["help"].replace("%", "%%")
        group.add_argument(flag.option, **kw)
    return flags


def config_from_flags(cls: type, flags: list[Flag], args: argparse.Namespace) -> Any:
    """The ``cls`` the parsed flags ask for (the fields with no flag keep their defaults); raises
    the ValueError of ``cls``'s own checks."""
    values: dict[str, Any] = {}
    for flag in flags:
        value = getattr(args, flag.dest)
        values.update(zip(flag.fields, value if len(flag.fields) > 1 else (value,), strict=True))
    return cls(**values)
