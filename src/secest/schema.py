"""Checking parsed TOML against a schema: one helper for scenario files and sweep configs.

A schema is a frozen dataclass whose field annotations say what each key holds (``str``,
``int``, ``float``, ``list``, ``tuple[T, ...]``, ``dict[str, T]``); annotations are resolved
with :func:`typing.get_type_hints`, never by evaluating strings. Errors name the key and are
raised as the caller's error class (an ``InputError`` subclass).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping

__all__ = ["check_value", "parse_table", "check_keys"]

_NAMES = {int: "an integer", float: "a number", str: "a string", list: "an array",
          tuple: "an array", dict: "a table"}


def check_value(value: object, annotation: object, where: str, error: type[Exception]) -> object:
    """``value`` checked (and converted: int → float, list → tuple) against ``annotation``.

    Raises
    ------
    error
        ``"{where} must be <what>; got <value>"``.
    """
    origin = typing.get_origin(annotation)
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise error(f"{where} must be a number; got {value!r}")
        return float(value)
    if annotation is int or annotation is str:
        if isinstance(value, bool) or not isinstance(value, annotation):
            raise error(f"{where} must be {_NAMES[annotation]}; got {value!r}")
        return value
    if annotation is list or origin is list or origin is tuple:
        if not isinstance(value, list):
            raise error(f"{where} must be an array; got {value!r}")
        args = typing.get_args(annotation)
        if not args:
            return list(value)
        items = [check_value(v, args[0], f"{where}[{i}]", error) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict or annotation is dict:
        if not isinstance(value, Mapping):
            raise error(f"{where} must be a table; got {value!r}")
        args = typing.get_args(annotation)
        if not args:
            return dict(value)
        return {str(k): check_value(v, args[1], f"{where}.{k}", error) for k, v in value.items()}
    raise TypeError(f"unsupported annotation {annotation!r}")  # pragma: no cover


def check_keys(data: Mapping, allowed, where: str, error: type[Exception],
               what: str = "key") -> None:
    """Raise ``error`` naming the keys of ``data`` outside ``allowed``."""
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise error(f"{where}: unknown {what}(s) {unknown}; expected some of {sorted(allowed)}")


def parse_table(cls: type, data: object, where: str, error: type[Exception]) -> dict:
    """The keys of a TOML table checked against the fields of dataclass ``cls``.

    Returns the checked values (only the keys present); unknown keys and values of the wrong
    type raise ``error`` naming them.
    """
    if not isinstance(data, Mapping):
        raise error(f"{where} must be a table; got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    check_keys(data, names, where, error)
    return {k: check_value(v, hints[k], f"{where}.{k}", error) for k, v in data.items()}
