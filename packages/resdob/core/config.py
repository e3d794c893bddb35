"""Frozen config dataclasses, documented field by field, parsed into the CLI.

Every component has one frozen config dataclass. Fields are declared with
:func:`option` so that their help text lives next to them; ``__post_init__``
validates. :func:`add_config_arguments` turns such a class into argparse flags
(``--field-name``), :func:`config_from_args` builds it back, and
:func:`config_to_dict` / :func:`config_from_dict` write and read the resolved
config as JSON. No dict configs, no YAML looked up by file name.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from resdob.core.types import InvalidInputError

T = TypeVar("T")


def option(default: Any = dataclasses.MISSING, *, help: str, factory: Any = dataclasses.MISSING) -> Any:
    """Declare a config field with its help text.

    Args:
        default: Default value (immutable).
        help: One sentence for ``--help``: what it is, its unit.
        factory: Default factory instead of ``default`` (nested configs).
    """
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata={"help": help})
    return dataclasses.field(default=default, metadata={"help": help})


def _flag(prefix: str, name: str) -> str:
    return "--" + (prefix + name).replace("_", "-")


def _dest(prefix: str, name: str) -> str:
    return (prefix + name).replace("-", "_")


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(get_args(tp)) == 2:
            return args[0], True
    return tp, False


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, prefix: str = "") -> None:
    """Add one ``--flag`` per field of config dataclass ``cls`` (nested ones prefixed).

    Defaults are left as ``None`` in argparse and resolved by
    :func:`config_from_args`, so the dataclass stays the one source of defaults.
    """
    hints = get_type_hints(cls)
    group = parser.add_argument_group(f"{cls.__name__} ({prefix.rstrip('-') or 'options'})")
    for fld in dataclasses.fields(cls):
        if not fld.init:
            continue
        tp, _ = _unwrap_optional(hints[fld.name])
        help_text = fld.metadata.get("help", "")
        if dataclasses.is_dataclass(tp):
            add_config_arguments(parser, typing.cast(type, tp), prefix=f"{prefix}{fld.name}-")
            continue
        default = fld.default if fld.default is not dataclasses.MISSING else None
        help_full = f"{help_text} (default: {default!r})" if help_text else None
        kwargs: dict[str, Any] = {"dest": _dest(prefix, fld.name), "default": None, "help": help_full}
        origin = get_origin(tp)
        if tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif origin is Literal:
            choices = get_args(tp)
            kwargs["choices"] = choices
            kwargs["type"] = type(choices[0])
        elif origin is tuple:
            args = get_args(tp)
            kwargs["type"] = args[0]
            kwargs["nargs"] = "+" if (len(args) == 2 and args[1] is Ellipsis) else len(args)
        elif tp in (int, float, str):
            kwargs["type"] = tp
        else:
            raise TypeError(f"{cls.__name__}.{fld.name}: unsupported config type {tp!r}")
        group.add_argument(_flag(prefix, fld.name), **kwargs)


def config_from_args(cls: type[T], ns: argparse.Namespace, prefix: str = "") -> T:
    """Build ``cls`` from parsed args; unset flags keep the dataclass default.

    A nested config field starts from its default factory (e.g. a
    ``ResidualConfig(rows=...)`` chosen by the enclosing config), not from the
    nested class's own defaults.

    Raises:
        InvalidInputError: When ``__post_init__`` rejects the values.
    """
    return _from_args(cls, ns, prefix, None)


def _from_args(cls: type[T], ns: argparse.Namespace, prefix: str, base: Any) -> T:
    """Build ``cls`` from the flags given, starting from ``base`` (or the class defaults)."""
    hints = get_type_hints(cls)
    values: dict[str, Any] = {}
    for fld in dataclasses.fields(cls):  # type: ignore[arg-type]
        if not fld.init:
            continue
        tp, _ = _unwrap_optional(hints[fld.name])
        if dataclasses.is_dataclass(tp):
            # A nested config starts from the enclosing default (the field's default
            # factory, or the base's value), so only the flags given replace fields.
            if base is not None:
                inner = getattr(base, fld.name)
            elif fld.default_factory is not dataclasses.MISSING:
                inner = fld.default_factory()
            else:
                inner = None
            values[fld.name] = _from_args(typing.cast(type, tp), ns, f"{prefix}{fld.name}-", inner)
            continue
        value = getattr(ns, _dest(prefix, fld.name), None)
        if value is not None:
            values[fld.name] = tuple(value) if isinstance(value, list) else value
        elif base is not None:
            values[fld.name] = getattr(base, fld.name)
    return cls(**values)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass, with its class names."""
    out: dict[str, Any] = {"__class__": type(cfg).__name__}
    for fld in dataclasses.fields(cfg):
        value = getattr(cfg, fld.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out[fld.name] = config_to_dict(value)
        elif isinstance(value, tuple):
            out[fld.name] = list(value)
        else:
            out[fld.name] = value
    return out


def config_from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Inverse of :func:`config_to_dict`; unknown keys are an error, not ignored."""
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = set(data) - names - {"__class__"}
    if unknown:
        raise InvalidInputError(f"{cls.__name__}: unknown config keys {sorted(unknown)}")
    values: dict[str, Any] = {}
    for name, value in data.items():
        if name == "__class__":
            continue
        tp, _ = _unwrap_optional(hints[name])
        if dataclasses.is_dataclass(tp) and isinstance(value, dict):
            values[name] = config_from_dict(typing.cast(type, tp), value)
        elif isinstance(value, list):
            values[name] = tuple(value)
        else:
            values[name] = value
    return cls(**values)
