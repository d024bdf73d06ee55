"""From a protocol's resolved settings table to a typed, frozen config."""

from __future__ import annotations

import dataclasses


def config_from(cls, table: dict, **extra):
    """``cls(**table, **extra)``, refusing keys the config does not have with one line (a typo
    in a protocol must not be silently ignored)."""
    d = {**table, **extra}
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ValueError(f"unknown {cls.__name__} setting(s): {', '.join(sorted(unknown))}")
    return cls(**d)
