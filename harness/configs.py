"""From a protocol's resolved settings table to a typed, frozen config."""

from __future__ import annotations

import dataclasses
import types
import typing

from protocols.settings import did_you_mean, range_problem


def config_from(cls, table: dict, **extra):
    """``cls(**table, **extra)``, refusing keys the config does not have, and values whose type
    is not the field's (a number for a string, a fraction for a whole number), with one line
    (a typo in a protocol or a ``--set`` must not be silently ignored)."""
    d = {**table, **extra}
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        first = sorted(unknown)[0]
        raise ValueError(f"unknown {cls.__name__} setting(s): {', '.join(sorted(unknown))}"
                         f"{did_you_mean(first, names - set(extra))}")
    check_types(cls, table)
    hints = _hints(cls)
    for key, value in table.items():
        if _tuple_args(hints.get(key)) is not None and isinstance(value, list):
            d[key] = tuple(value)  # a TOML list for a tuple field (log_std_bounds, augmentations)
        allowed = _plain(hints.get(key)) or ()
        if isinstance(value, float) and int in allowed and float not in allowed:
            d[key] = int(value)  # 1e3 or 256.0 for a whole-number field: the number it names
    return cls(**d)


def check_types(cls, table: dict) -> None:
    """ValueError naming the first key of ``table`` whose value the field's annotation refuses,
    or whose number is not finite or lies outside the field's declared range
    (``metadata["range"]``, :func:`protocols.settings.ranged`). Only plain annotations are
    judged for type (bool, int, float, str, and those or None); any other annotation accepts
    the value as before, but a NaN or an infinity is refused in any numeric field."""
    hints = _hints(cls)
    ranges = {f.name: f.metadata.get("range") for f in dataclasses.fields(cls)}
    for key, value in table.items():
        allowed = _plain(hints.get(key))
        if allowed is not None and not _fits(value, allowed):
            want = " or ".join("none" if t is type(None) else t.__name__ for t in allowed)
            raise ValueError(f"{cls.__name__}.{key}: expected {want}, got {type(value).__name__} {value!r}")
        items = _tuple_args(hints.get(key))
        if items is not None:
            _check_tuple(f"{cls.__name__}.{key}", value, items)
        for x in (value if isinstance(value, (list, tuple)) else (value,)):
            problem = range_problem(x, ranges.get(key))
            if problem:
                raise ValueError(f"{cls.__name__}.{key}: {problem}")


def unranged_fields(cls) -> list[str]:
    """The numeric fields of ``cls`` (int or float, optionally None) without a declared range."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        allowed = _plain(hints.get(f.name)) or ()
        if (int in allowed or float in allowed) and "range" not in f.metadata:
            out.append(f.name)
    return out


def _hints(cls) -> dict:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # an annotation that cannot be resolved is not ours to judge
        return {}


def _tuple_args(hint) -> tuple | None:
    """``(int, int)`` for ``tuple[int, int]``, ``(str, ...)`` for ``tuple[str, ...]``: a tuple
    of plain items; None for any other annotation."""
    if typing.get_origin(hint) is not tuple:
        return None
    args = typing.get_args(hint)
    if args and all(a in (bool, int, float, str) for a in args if a is not Ellipsis):
        return args
    return None


def _check_tuple(name: str, value, items: tuple) -> None:
    """ValueError unless ``value`` is a list (or tuple) of the annotation's items."""
    each = items[:1] * len(value) if len(items) == 2 and items[1] is Ellipsis and isinstance(value, (list, tuple)) \
        else items
    shape = f"a list of {items[0].__name__}" if items[-1] is Ellipsis else \
        f"a list of {len(items)} ({', '.join(t.__name__ for t in items)})"
    if not isinstance(value, (list, tuple)) or len(value) != len(each) or \
            not all(_fits(x, (t,)) for x, t in zip(value, each)):
        raise ValueError(f"{name}: expected {shape}, got {type(value).__name__} {value!r}")


def _plain(hint) -> tuple | None:
    args = typing.get_args(hint) if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union \
        else (hint,)
    if args and all(a in (bool, int, float, str, type(None)) for a in args):
        return tuple(args)
    return None


def _fits(value, allowed: tuple) -> bool:
    if value is None:
        return type(None) in allowed
    if isinstance(value, bool):
        return bool in allowed
    if isinstance(value, int):
        return int in allowed or float in allowed
    if isinstance(value, float):
        return float in allowed or (int in allowed and value.is_integer())
    if isinstance(value, str):
        return str in allowed
    return False
