"""Type checks of a config's values against its fields' annotations, before any work.

:class:`deformap.config.Config` checks ranges field by field; this module checks what every field
needs whatever its range: an ``int`` field holds an integer and not a boolean (JSON ``true`` is not
1), a ``float`` field a finite number (JSON ``Infinity`` and ``NaN`` parse, but no distance or
noise is infinite), a ``bool`` field ``true`` or ``false``, a ``str`` field a string, a
``tuple[T, ...]`` field a list or tuple of ``T``, a ``dict`` field an object. It reads the
annotations, so a field added later is checked without a line here.
"""

from __future__ import annotations

import json
import math
import types
import typing
from typing import Any

from deformap.errors import ConfigError


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def _matches(value: Any, annotation: Any) -> str | None:
    """``None`` when ``value`` fits ``annotation``, else what was expected (for the message)."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if annotation is typing.Any:
        return None
    if origin is typing.Union or origin is types.UnionType:
        problems = [_matches(value, a) for a in args]
        return None if any(p is None for p in problems) else " or ".join(p for p in problems if p)
    if origin is typing.Literal:
        return None if value in args else "one of " + ", ".join(repr(a) for a in args)
    if annotation is type(None):
        return None if value is None else "null"
    if annotation is bool:
        return None if isinstance(value, bool) else "true or false"
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return "an integer"
        # numpy and the solvers take 64-bit integers; JSON may hold any number of digits
        return None if -2**63 <= value < 2**63 else "an integer of at most 64 bits"
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return "a number"
        try:
            return None if math.isfinite(float(value)) else "a finite number"
        except OverflowError:  # an integer too large for a float
            return "a finite number"
    if annotation is str:
        return None if isinstance(value, str) else "a string"
    if origin is tuple or annotation is tuple:
        if not isinstance(value, (tuple, list)):
            return "a list"
        if len(args) == 2 and args[1] is Ellipsis:
            for item in value:
                inner = _matches(item, args[0])
                if inner is not None:
                    return f"a list of {_plural(inner)} (item {item!r})"
        return None
    if origin is dict or annotation is dict:
        if not isinstance(value, dict):
            return "an object"
        try:  # every output records the config as JSON: a value JSON cannot hold is refused now
            json.dumps(value, allow_nan=False)
        except (TypeError, ValueError):
            return "an object of JSON values (finite numbers, strings, lists, objects)"
        return None
    return None  # a type this check does not know: the field's own range check decides


def _plural(expected: str) -> str:
    return {"an integer": "integers", "a number": "numbers", "a finite number": "finite numbers",
            "a string": "strings", "true or false": "booleans"}.get(expected, expected)


def check_field_types(config: Any, prefix: str = "") -> None:
    """Raise :class:`ConfigError` naming the first field whose value does not fit its type
    (``prefix`` is the section's path, e.g. ``"robust."``, so the message names the whole key)."""
    import dataclasses

    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        annotation = hints.get(f.name)
        if annotation is None:
            continue
        value = getattr(config, f.name)
        expected = _matches(value, annotation)
        if expected is not None:
            raise ConfigError(f"config field '{prefix}{f.name}': must be {expected}, got {_describe(value)}")


def check_range(ok: bool, field: str, expected: str, value: Any) -> None:
    """Raise :class:`ConfigError` ``config field 'FIELD': must be EXPECTED, got VALUE`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"config field '{field}': must be {expected}, got {value!r}")


def tuple_fields(cls: Any) -> set[str]:
    """Names of the fields of dataclass ``cls`` annotated as tuples (JSON gives them as lists)."""
    hints = typing.get_type_hints(cls)
    return {name for name, a in hints.items() if typing.get_origin(a) is tuple or a is tuple}
