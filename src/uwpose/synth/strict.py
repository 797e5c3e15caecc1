"""A strict loader: a parsed YAML mapping -> a dataclass schema, or one-line errors.

The schema classes declare types only; every value comes from the files (their
defaults live in conf/, docs/architecture.md "Configuration"). A key the schema does not
know, a missing key and a value of the wrong type are refused with the file, the key
path and what was expected. A field typed ``X | None`` may be left out (it then reads
``None``, whose meaning the field documents); every other field must be given. A union
of dataclasses picks its member by the ``Literal`` field the mapping sets (``kind``).
"""

from __future__ import annotations

import dataclasses
import types
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from uwpose.errors import ConfigError  # re-exported: uwpose.synth.strict.ConfigError

T = TypeVar("T")


_NAMES = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}


def load(schema: type[T], data: Any, path: str, partial: bool = False) -> T:
    """``data`` (from the file ``path``) as an instance of ``schema``.

    ``partial``: check the keys and types present, allow missing ones (a file that an
    inheriting one completes); returns ``None`` then."""
    return _value(schema, data, path, "", partial)


def _fail(path: str, where: str, reason: str) -> ConfigError:
    return ConfigError(f"{path}: {where or '(top level)'}: {reason}")


def _describe(tp: Any) -> str:
    if tp in _NAMES:
        return _NAMES[tp]
    if get_origin(tp) is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if dataclasses.is_dataclass(tp) or get_origin(tp) is dict:
        return "a mapping"
    if get_origin(tp) in (list, tuple):
        args = get_args(tp)
        if get_origin(tp) is tuple and Ellipsis not in args:
            return f"a list of {len(args)} ({_describe(args[0])})"
        return f"a list ({_describe(args[0])})"
    if _is_union(tp):
        return " or ".join(_describe(a) for a in get_args(tp) if a is not type(None))
    return getattr(tp, "__name__", str(tp))


def _is_union(tp: Any) -> bool:
    return get_origin(tp) in (Union, types.UnionType)


def _value(tp: Any, value: Any, path: str, where: str, partial: bool) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        return _mapping(tp, value, path, where, partial)
    if _is_union(tp):
        return _union(tp, value, path, where, partial)
    if origin is Literal:
        if value not in get_args(tp) or isinstance(value, bool) != isinstance(
            get_args(tp)[0], bool
        ):
            raise _fail(path, where, f"expected {_describe(tp)}, got {value!r}")
        return value
    if origin in (list, tuple):
        args = get_args(tp)
        fixed = origin is tuple and Ellipsis not in args
        if not isinstance(value, list | tuple) or (fixed and len(value) != len(args)):
            raise _fail(path, where, f"expected {_describe(tp)}, got {value!r}")
        items = [
            _value(args[i] if fixed else args[0], v, path, f"{where}[{i}]", partial)
            for i, v in enumerate(value)
        ]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise _fail(path, where, f"expected a mapping, got {value!r}")
        return {
            k: _value(get_args(tp)[1], v, path, f"{where}.{k}", partial) for k, v in value.items()
        }
    return _scalar(tp, value, path, where)


def _scalar(tp: type, value: Any, path: str, where: str) -> Any:
    ok = isinstance(value, tp) and not (isinstance(value, bool) and tp is not bool)
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not ok:
        raise _fail(path, where, f"expected {_describe(tp)}, got {value!r}")
    return value


def _union(tp: Any, value: Any, path: str, where: str, partial: bool) -> Any:
    args = [a for a in get_args(tp) if a is not type(None)]
    if value is None and len(args) < len(get_args(tp)):
        return None
    if len(args) == 1:
        return _value(args[0], value, path, where, partial)
    tagged = [a for a in args if dataclasses.is_dataclass(a)]
    if len(tagged) > 1 and isinstance(value, dict):
        key, tags = _tag(tagged)
        for member in tagged:
            if value.get(key) in get_args(get_type_hints(member)[key]):
                return _mapping(member, value, path, where, partial)
        known = ", ".join(repr(t) for t in tags)
        raise _fail(
            path, f"{where}.{key}".lstrip("."), f"expected one of {known}, got {value.get(key)!r}"
        )
    for member in args:
        try:
            return _value(member, value, path, where, partial)
        except ConfigError:
            continue
    raise _fail(path, where, f"expected {_describe(tp)}, got {value!r}")


def _tag(members: list[type]) -> tuple[str, list[Any]]:
    """The Literal field that tells the members of a union of dataclasses apart."""
    hints = get_type_hints(members[0])
    key = next(k for k, t in hints.items() if get_origin(t) is Literal)
    return key, [get_args(get_type_hints(m)[key])[0] for m in members]


def _mapping(schema: type, value: Any, path: str, where: str, partial: bool) -> Any:
    if not isinstance(value, dict):
        raise _fail(path, where, f"expected a mapping, got {value!r}")
    hints = get_type_hints(schema)
    fields = [f.name for f in dataclasses.fields(schema)]
    prefix = f"{where}." if where else ""
    for key in value:
        if key not in hints:
            raise _fail(path, f"{prefix}{key}", f"unknown key (known: {', '.join(fields)})")
    out = {}
    for name in fields:
        if name in value:
            out[name] = _value(hints[name], value[name], path, f"{prefix}{name}", partial)
        elif _is_union(hints[name]) and type(None) in get_args(hints[name]):
            out[name] = None
        elif not partial:
            raise _fail(path, f"{prefix}{name}", f"missing ({_describe(hints[name])})")
    return None if partial else schema(**out)
