"""One loader that checks JSON data against a dataclass's field types: the config, run.json,
camera.json and `fruitapp synth --set` all read their values through it, so a bad value is refused
in one way everywhere, with an error that names the key.

Types understood: bool, int (a whole float such as 640.0 too; never a bool), float (finite; never a
bool), str, Literal, X | None, nested dataclasses, tuple[X, ...], fixed tuples, list[X] and
dict[str, X]. A dataclass's own ``__post_init__`` check (a ValueError) becomes the same error.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, Literal

from .errors import ConfigError
from .printable import is_printable, printable


def dotted(key: str) -> str:
    """How a key is named in an error: ``correct.size_min``."""
    return key


def _part(key: Any) -> str:
    """A key read from the file as it appears in a dotted name: as written where it is printable, else
    quoted (``'a\\nb'``), so an error about it stays one readable line."""
    text = str(key)
    return text if is_printable(text) and text.strip() == text and text else f"'{printable(text)}'"


def load(cls: type, data: Any, *, where: str = "", name: Callable[[str], str] = dotted,
         error: Callable[[str], Exception] = ConfigError) -> Any:
    """``cls`` built from ``data`` (a JSON object), every field checked against its type. Unknown keys and
    missing fields without a default are refused. ``where`` prefixes nested keys (``"segment."``)."""
    fields = _fields(cls, data, where, name, error, partial=False)
    try:
        return cls(**fields)
    except ValueError as exc:
        raise error(f"{name(where.rstrip('.'))}: {exc}" if where else str(exc)) from None


def load_fields(cls: type, data: Any, *, name: Callable[[str], str] = dotted,
                error: Callable[[str], Exception] = ConfigError) -> dict[str, Any]:
    """The given fields of ``cls`` checked against their types, without building it (for
    ``dataclasses.replace``)."""
    return _fields(cls, data, "", name, error, partial=True)


def _fields(cls: type, data: Any, where: str, name, error, *, partial: bool) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise error(f"{name(where.rstrip('.')) or 'the file'} must be an object, got {_kind(data)}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in known:
            raise error(f"{name(where + _part(key))} is not a known key; known keys"
                        f"{' in ' + name(where.rstrip('.')) if where else ''}: {', '.join(sorted(known))}")
    if not partial:
        for key, f in known.items():
            if key not in data and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise error(f"{name(where + key)} is missing")
    return {key: _value(hints[key], value, where + key, name, error) for key, value in data.items()}


def _kind(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "true/false", type(None): "null"}.get(
        type(value), f"the number {str(value)[:20]}" if isinstance(value, (int, float)) else type(value).__name__)


def _value(hint: Any, value: Any, key: str, name, error) -> Any:
    def refuse(wanted: str) -> Exception:
        shown = value if isinstance(value, (int, float, bool, type(None))) else str(value)[:40]
        return error(f"{name(key)} must be {wanted}, got {shown!r}")

    if dataclasses.is_dataclass(hint):
        fields = _fields(hint, value, key + ".", name, error, partial=False)
        try:
            return hint(**fields)
        except ValueError as exc:
            raise error(f"{name(key)}: {exc}") from None
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Literal:
        if value not in args:
            raise refuse("one of " + ", ".join(map(repr, args)))
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        return _value(next(a for a in args if a is not type(None)), value, key, name, error)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise refuse("a list")
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise refuse(f"a list of {len(args)}")
            return tuple(_value(a, v, f"{key}[{i}]", name, error) for i, (a, v) in enumerate(zip(args, value)))
        items = [_value(args[0], v, f"{key}[{i}]", name, error) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise refuse("an object")
        return {_value(args[0], k, f"{key} key", name, error): _value(args[1], v, f"{key}.{_part(k)}", name, error)
                for k, v in value.items()}
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise refuse("true or false")
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            return int(value)
        raise refuse("a whole number")
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            try:
                number = float(value)
            except OverflowError:  # a 400-digit integer: no float holds it
                raise error(f"{name(key)}: {str(value)[:20]}... is too large a number") from None
            if math.isfinite(number):
                return number
        raise refuse("a finite number")
    if hint is str:
        if isinstance(value, str):
            return value
        raise refuse("a string")
    raise TypeError(f"field {key} has a type this loader does not know: {hint!r}")  # a programming error
