"""Build nested dataclass configs from TOML tables, with one-line errors a user can act on."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any


class ConfigError(ValueError):
    """A configuration mistake; the message says what is wrong and what to write instead."""


def _coerce(value: Any, typ: Any, where: str) -> Any:
    origin = typing.get_origin(typ)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if value is None:
            return None
        return _coerce(value, args[0], where)
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a table ([{where}] section), got {value!r}")
        return from_dict(typ, value, where)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} must be a list, e.g. {where} = [...], got {value!r}")
        (inner, *_) = typing.get_args(typ) or (Any,)
        items = [_coerce(v, inner, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f'{where} must be a string in quotes, e.g. {where} = "...", got {value!r}')
        return value
    return value


def _default_of(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _table(value: Any, typ: Any, default: Any, where: str) -> dict:
    """A ``dict[str, X]`` setting: a TOML table overlaid on the default table (a partial
    table keeps the other defaults); unknown keys and wrong value types are errors."""
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table, e.g. [{where}] with key = value lines, got {value!r}")
    _, inner = typing.get_args(typ) or (str, Any)
    out = dict(default or {})
    for k, v in value.items():
        if out and k not in out:
            raise ConfigError(f"unknown setting '{where}.{k}'; known here: {', '.join(sorted(out))}")
        out[k] = _coerce(v, inner, f"{where}.{k}")
    return out


def from_dict(cls: type, data: dict, where: str = "", base: Any = None) -> Any:
    """Instantiate dataclass ``cls`` from ``data``; unknown keys and wrong types raise
    ConfigError naming the key and the expected form. With ``base`` (the field's default
    instance) the keys given overlay it: a section's other settings keep the enclosing
    default (``Config.prefilter`` holds back 0.2 s, not ``PreFilterConfig``'s 0), so one key
    set in a file never changes another."""
    if not isinstance(data, dict):
        raise ConfigError(f"[{where or cls.__name__}] must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key, value in data.items():
        if key not in known:
            prefix = f"{where}." if where else ""
            raise ConfigError(f"unknown setting '{prefix}{key}'; known here: {', '.join(sorted(known))}")
        name = f"{where}.{key}" if where else key
        if typing.get_origin(hints[key]) is dict:
            kwargs[key] = _table(value, hints[key], _default_of(known[key]), name)
        elif dataclasses.is_dataclass(hints[key]) and isinstance(value, dict):
            sub_base = getattr(base, key) if base is not None else _default_of(known[key])
            kwargs[key] = from_dict(hints[key], value, name,
                                    sub_base if dataclasses.is_dataclass(sub_base) else None)
        else:
            kwargs[key] = _coerce(value, hints[key], name)
    try:
        return dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)
    except (TypeError, ValueError) as e:
        # the whole file's cross-section checks name their keys themselves
        raise ConfigError(f"[{where}]: {e}" if where else str(e)) from None


def to_dict(obj: Any) -> dict:
    return dataclasses.asdict(obj)
