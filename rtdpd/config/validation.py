"""Field rules and the checks that hold a parsed mapping to them, key by key.

A field's rules (range, unit, choices, named values) travel in its dataclass metadata, put there
by :func:`num_field`, :func:`choice_field`, :func:`vec_field` or :func:`rules_field`, so the
schema states each rule once and the docs generator reads the same rules. :func:`build` turns a
mapping into a dataclass, never converting before checking: every problem is one
:class:`ConfigError` naming the dotted key path, what is allowed and (shortly) what was given.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import field
from typing import TYPE_CHECKING, TypedDict, TypeVar, Union

from rtdpd.config.limits import MAX_STRING_CHARS
from rtdpd.config.limits import show as _show
from rtdpd.config.limits import show_key as _show_key
from rtdpd.errors import ConfigError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance


class FieldRules(TypedDict, total=False):
    """What a field's metadata may say about its allowed values."""

    lo: float | None
    hi: float | None
    lo_open: bool
    hi_open: bool
    unit: str
    #: The only strings allowed.
    choices: tuple[str, ...]
    #: Integers allowed, by name.
    allowed: Mapping[int, str]
    #: Integers refused with ``refused_why`` (a known value that must not be used).
    refused: Mapping[int, str]
    refused_why: str
    #: Fewest items of a list field.
    min_items: int


_Number = TypeVar("_Number", bound=float | None)
_Vector = TypeVar("_Vector", bound=tuple[float, ...])
_Value = TypeVar("_Value")
_Dataclass = TypeVar("_Dataclass", bound="DataclassInstance")


def num_field(
    default: _Number,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> _Number:
    """A numeric field with an allowed range carried in its metadata."""
    rules = FieldRules(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, unit=unit)
    return field(default=default, metadata=rules)


def choice_field(default: str, choices: tuple[str, ...]) -> str:
    """A string field that must be one of ``choices``."""
    return field(default=default, metadata=FieldRules(choices=choices))


def vec_field(default: _Vector, lo: float | None = None, hi: float | None = None) -> _Vector:
    """A fixed-length list of numbers, each within [lo, hi]."""
    return field(default=default, metadata=FieldRules(lo=lo, hi=hi, lo_open=False, hi_open=False))


def rules_field(default: _Value, rules: FieldRules) -> _Value:
    """A field with any other combination of rules (named integers, a number or a name)."""
    return field(default=default, metadata=rules)


def _rules(f: dataclasses.Field[object]) -> FieldRules:
    """A field's rules: its metadata, which only the helpers above write."""
    return typing.cast(FieldRules, f.metadata)


def _type_name(tp: object) -> str:
    names: dict[object, str] = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
    if tp in names:
        return names[tp]
    return str(getattr(tp, "__name__", tp))


def _check_range(path: str, value: int | float, meta: FieldRules) -> None:
    """Range check that never converts: an int of any size compares exactly with the bounds
    (``math.isfinite`` or ``float()`` would raise OverflowError on a 4000-digit one)."""
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(path, f"must be a finite number, got {_show(value)}")
    lo_ok = lo is None or (value > lo if meta.get("lo_open") else value >= lo)
    hi_ok = hi is None or (value < hi if meta.get("hi_open") else value <= hi)
    if not (lo_ok and hi_ok):
        left = "(" if meta.get("lo_open") else "["
        right = ")" if meta.get("hi_open") else "]"
        unit = f" {meta['unit']}" if meta.get("unit") else ""
        raise ConfigError(path, f"must be within {left}{lo}, {hi}{right}{unit}, got {_show(value)}")


def _check_allowed(path: str, value: int, allowed: Mapping[int, str], meta: FieldRules) -> None:
    """An integer restricted to a set of named values (``link.safe_offboard_loss_actions``)."""
    if value in allowed:
        return
    listing = ", ".join(f"{k} ({v})" for k, v in allowed.items())
    refused = meta.get("refused", {})
    if value in refused:
        raise ConfigError(path, f"{value} ({refused[value]}) {meta.get('refused_why', '')}; allowed: {listing}")
    raise ConfigError(path, f"must be one of {listing}; got {_show(value)}")


def _check_float(path: str, value: object, meta: FieldRules) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(path, f"must be a number, got {_show(value)}")
    _check_range(path, value, meta)
    try:
        number = float(value)
    except OverflowError as exc:  # an int beyond 1.8e308 in a field without bounds
        raise ConfigError(path, f"must be a finite number, got {_show(value)}") from exc
    if not math.isfinite(number):
        raise ConfigError(path, f"must be a finite number, got {_show(value)}")
    return number


def _check_str(path: str, value: object, meta: FieldRules) -> str:
    if not isinstance(value, str):
        raise ConfigError(path, f"must be a string, got {_show(value)}")
    if len(value) > MAX_STRING_CHARS:
        raise ConfigError(path, f"is {len(value)} characters long; at most {MAX_STRING_CHARS} are allowed")
    if "\x00" in value:  # a path or device name with NUL fails deep inside os calls
        raise ConfigError(path, "must not contain a NUL character")
    choices = meta.get("choices")
    if choices and value not in choices:
        raise ConfigError(path, f"must be one of {', '.join(choices)}; got {_show(value)}")
    return value


def _coerce_scalar(path: str, tp: object, value: object, meta: FieldRules) -> object:
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"must be true or false, got {_show(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"must be an integer, got {_show(value)}")
        if "allowed" in meta:
            _check_allowed(path, value, meta["allowed"], meta)
        _check_range(path, value, meta)
        return int(value)
    if tp is float:
        return _check_float(path, value, meta)
    if tp is str:
        return _check_str(path, value, meta)
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # pragma: no cover


def _coerce_union(path: str, options: tuple[object, ...], value: object, meta: FieldRules) -> object:
    """``float | None``, ``bool | None``, ``float | str``: ``auto`` (or null) is None."""
    if type(None) in options and (value is None or (isinstance(value, str) and value == "auto")):
        return None
    if str in options and isinstance(value, str):
        return _coerce_scalar(path, str, value, meta)
    if bool in options and isinstance(value, bool):
        return value
    number = next((o for o in options if o in (float, int)), None)
    if number is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        return _coerce_scalar(path, number, value, meta)
    allowed = ["true or false"] if bool in options else []
    if number is not None:
        allowed.append(_type_name(number))
    if meta.get("choices"):
        allowed.append("one of " + ", ".join(meta.get("choices", ())))
    if type(None) in options:
        allowed.append("auto")
    raise ConfigError(path, f"must be {' or '.join(allowed)}; got {_show(value)}")


def _coerce_tuple(path: str, args: tuple[object, ...], value: object, meta: FieldRules) -> tuple[object, ...]:
    """``tuple[int, ...]`` (a list of any length) or ``tuple[float, float, float]`` (exactly that many)."""
    if len(args) == 2 and args[1] is Ellipsis:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"must be a list, got {_show(value)}")
        if len(value) < meta.get("min_items", 0):
            of = ", ".join(f"{k} ({v})" for k, v in meta.get("allowed", {}).items()) or "the allowed values"
            raise ConfigError(path, f"must list at least {meta.get('min_items')} of {of}; got {_show(value)}")
        return tuple(_coerce_scalar(f"{path}[{i}]", args[0], v, meta) for i, v in enumerate(value))
    if not isinstance(value, (list, tuple)) or len(value) != len(args):
        raise ConfigError(path, f"must be a list of {len(args)} numbers, got {_show(value)}")
    return tuple(_coerce_scalar(f"{path}[{i}]", a, v, meta) for i, (a, v) in enumerate(zip(args, value, strict=True)))


def _coerce(path: str, tp: object, value: object, meta: FieldRules) -> object:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return _coerce_union(path, typing.get_args(tp), value, meta)
    if origin is tuple:
        return _coerce_tuple(path, typing.get_args(tp), value, meta)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return build(tp, value, path)
    return _coerce_scalar(path, tp, value, meta)


def build(cls: type[_Dataclass], data: object, path: str) -> _Dataclass:
    """``cls`` from a parsed mapping (None is an empty one): unknown keys, wrong types and
    values out of range are errors at ``path``; keys not given keep their defaults."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path or "(top level)", f"must be a mapping of keys, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if not isinstance(key, str) or key not in fields:
            where = f"{path}.{_show_key(key)}" if path else _show_key(key)
            raise ConfigError(where, f"unknown key; allowed here: {', '.join(fields)}")
    values: dict[str, object] = {}
    for name, f in fields.items():
        if name in data:
            where = f"{path}.{name}" if path else name
            values[name] = _coerce(where, hints[name], data[name], _rules(f))
    return cls(**values)


def with_source(exc: ConfigError, source: str | None) -> ConfigError:
    """The same error, naming the file it came from (if it does not already)."""
    if source is not None and exc.source is None:
        return ConfigError(exc.path, exc.problem, source)
    return exc
