"""Typed configuration: dataclasses filled from YAML with strict checking.

Every config in the package is a (frozen or plain) dataclass. :func:`from_dict`
fills one from a mapping and rejects unknown keys, wrong types and invalid
``Literal`` choices with a :class:`~drake_twin.errors.ConfigError` that names the
key, where it is (``planning.sampler.num_candidates``) and the valid choices.

Supported field types: ``bool``, ``int``, ``float`` (ints accepted), ``str``,
``pathlib.Path``, ``Literal[...]``, ``X | None``, ``list[X]``, ``tuple[X, ...]``,
fixed tuples ``tuple[X, Y]``, ``dict[str, X]`` and nested dataclasses.

Example::

    @dataclass
    class SamplerConfig:
        num_candidates: int = 128
        rotations: Literal["uniform", "canonical", "both"] = "both"

    cfg = load_config(SamplerConfig, "num_candidates: 64")
"""

from __future__ import annotations

import dataclasses
import pathlib
import types
import typing
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

from drake_twin.errors import ConfigError, choices

T = TypeVar("T")

__all__ = ["from_dict", "load_config", "to_dict", "read_yaml"]


def read_yaml(source: str | pathlib.Path, *, what: str = "YAML") -> Any:
    """Read YAML from a path or from an inline string (anything with a newline or a
    ``:`` that is not an existing file is taken as YAML text)."""
    text: str
    if isinstance(source, pathlib.Path) or ("\n" not in str(source) and pathlib.Path(str(source)).suffix in (".yaml", ".yml")):
        path = pathlib.Path(source)
        if not path.is_file():
            raise ConfigError(f"{what} file '{path}' does not exist")
        text = path.read_text()
    else:
        text = str(source)
    try:
        # libyaml's C parser when PyYAML has it: the same data, ~8x faster (the object
        # library was parsed 17 times per place plan: 1.3 s -> 0.16 s)
        return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what} is not valid YAML: {exc}") from None


def load_config(cls: type[T], source: str | pathlib.Path | dict | None) -> T:
    """Build ``cls`` from a YAML path, inline YAML text, a dict, or ``None`` (defaults)."""
    if source is None:
        return from_dict(cls, {})
    data = source if isinstance(source, dict) else read_yaml(source, what=f"{cls.__name__} config")
    return from_dict(cls, data if data is not None else {})


def from_dict(cls: type[T], data: Any, *, where: str = "") -> T:
    """Fill dataclass ``cls`` from ``data``, checking every key and type."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    label = where or cls.__name__
    if not isinstance(data, dict):
        raise ConfigError(f"{label}: expected a mapping, got {type(data).__name__} ({data!r})")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(
            f"{label}: unknown key {unknown[0]!r}. Valid keys: {choices(fields)}"
        )
    hints = get_type_hints(cls)
    values = {}
    for name, field in fields.items():
        key_where = f"{where}.{name}" if where else name
        if name in data:
            values[name] = _convert(hints[name], data[name], key_where)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{label}: required key {name!r} is missing")
    try:
        return cls(**values)
    except (ValueError, TypeError) as exc:  # __post_init__ checks
        raise ConfigError(f"{label}: {exc}") from None


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = get_origin(tp)
    args = get_args(tp)
    if tp is Any:
        return value
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{where}: invalid value {value!r}. Valid choices: {choices(args)}")
        return value
    if origin is Union or origin is types.UnionType:
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            if type(None) in args:
                return None
            raise ConfigError(f"{where}: must not be null")
        errors = []
        for option in non_none:
            try:
                return _convert(option, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: {value!r} matches none of {', '.join(_type_name(a) for a in non_none)}")
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, where=where)
    if origin in (list, typing.List):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        (item,) = args or (Any,)
        return [_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin in (tuple, typing.Tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if args and len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin in (dict, typing.Dict):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        key_tp, val_tp = args or (str, Any)
        return {_convert(key_tp, k, where): _convert(val_tp, v, f"{where}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if tp is pathlib.Path:
        if not isinstance(value, (str, pathlib.Path)):
            raise ConfigError(f"{where}: expected a path, got {value!r}")
        return pathlib.Path(value)
    raise TypeError(f"{where}: unsupported config field type {tp!r}")


def to_dict(obj: Any) -> Any:
    """Plain YAML/JSON-ready data from a config dataclass (paths as strings)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, pathlib.Path):
        return str(obj)
    return obj
