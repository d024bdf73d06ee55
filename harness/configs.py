"""From a protocol's resolved settings table to a typed, frozen config."""

from __future__ import annotations

import dataclasses
import types
import typing

from protocols.settings import did_you_mean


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
    return cls(**d)


def check_types(cls, table: dict) -> None:
    """ValueError naming the first key of ``table`` whose value the field's annotation refuses.
    Only plain annotations are judged (bool, int, float, str, and those or None); any other
    annotation accepts the value as before."""
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation that cannot be resolved is not ours to judge
        return
    for key, value in table.items():
        allowed = _plain(hints.get(key))
        if allowed is None or _fits(value, allowed):
            continue
        want = " or ".join("none" if t is type(None) else t.__name__ for t in allowed)
        raise ValueError(f"{cls.__name__}.{key}: expected {want}, got {type(value).__name__} {value!r}")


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
