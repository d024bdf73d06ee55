"""Derived arms: a paper's arm with a few settings changed from the command line.

``replicate PAPER --set agent.lr=3e-4 --set env.action_repeat=4`` (or ``--arm-file my_arm.toml``,
a file of ``[env]``/``[agent]``/``[run]`` tables) makes, for each arm asked for, a derived arm named
by its delta: ``drqv2+action_repeat=4+lr=3e-4``. Its settings are the base arm's resolved settings
with the delta applied last (after the tier's), so its settings hash differs and its runs live
in their own arm directory; the manifest records the base arm, the delta and the delta's hash.

The delta is validated as a protocol file is: an unknown section, an unknown ``run`` key or a
mistyped value is refused with one line (exit 2). ``env`` and ``agent`` keys the protocol itself
sets are typed by the protocol's values; any other key goes to the paper's typed config, which
refuses an unknown key or a mistyped value when the plan is made (``harness.configs.config_from``).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from protocols.settings import RunSettings, RunSettingsError

SECTIONS = ("env", "agent", "run")


class VariantError(ValueError):
    """A ``--set`` or ``--arm-file`` is malformed or names an unknown key or a mistyped value."""


@dataclass(frozen=True)
class Variant:
    delta: dict[str, dict[str, Any]]
    """section -> key -> value, applied after the base arm's resolved settings."""
    label: str
    """What follows ``BASE+`` in the derived arm's name: ``lr=3e-4``, ``my_arm+lr=3e-4``."""
    source: tuple[str, ...]
    """How it was asked for: ``--set agent.lr=3e-4``, ``--arm-file my_arm.toml``."""

    def arm(self, base: str) -> str:
        return f"{base}+{self.label}"

    def record(self, base: str) -> dict[str, Any]:
        """What the manifest records (``derived``)."""
        from protocols import settings_hash

        return {"base_arm": base, "label": self.label, "delta": self.delta,
                "delta_hash": settings_hash({"delta": self.delta}), "source": list(self.source)}


def parse_value(text: str) -> Any:
    """A TOML value (``3e-4``, ``4``, ``true``, ``"x"``, ``[1, 2]``); anything else is a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_set(text: str) -> tuple[str, str, Any]:
    """``SECTION.KEY=VALUE`` -> (section, key, value)."""
    key, eq, value = text.partition("=")
    section, dot, name = key.strip().partition(".")
    if not eq or not dot or not name or not value.strip():
        raise VariantError(f"--set {text!r}: expected SECTION.KEY=VALUE, e.g. agent.lr=3e-4")
    if section not in SECTIONS:
        raise VariantError(f"--set {text!r}: unknown section {section!r} (known: {', '.join(SECTIONS)})")
    if "." in name:
        raise VariantError(f"--set {text!r}: {name!r} is not a setting name (one SECTION.KEY)")
    return section, name, parse_value(value.strip())


def read_arm_file(path: str) -> tuple[str, dict[str, dict[str, Any]]]:
    """(label, delta) of an arm file: ``[env]``, ``[agent]``, ``[run]`` tables and an optional
    ``name`` (default: the file's stem)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise VariantError(f"--arm-file {path}: file not found") from None
    except IsADirectoryError:
        raise VariantError(f"--arm-file {path}: is a directory; give a TOML file of [env]/[agent]/[run] tables") from None
    except OSError as e:
        raise VariantError(f"--arm-file {path}: cannot be read ({e.strerror or e})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise VariantError(f"--arm-file {path}: not valid TOML: {e}") from None
    name = data.pop("name", p.stem)
    data.pop("description", None)
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise VariantError(f"--arm-file {path}: unknown table {unknown[0]!r} (known: name, description, "
                           f"{', '.join(SECTIONS)})")
    for s, table in data.items():
        if not isinstance(table, dict):
            raise VariantError(f"--arm-file {path}: {s} must be a table ([{s}])")
    if not isinstance(name, str) or not name or any(c in name for c in "/ \\+"):
        raise VariantError(f"--arm-file {path}: name must be a word without '/', '+' or spaces, got {name!r}")
    return name, {s: dict(t) for s, t in data.items() if t}


def known_values(proto) -> dict[str, dict[str, list]]:
    """Every value the protocol gives each (section, key), in any table (base, presets, tasks,
    arms, per-task arm deltas, tiers): what types a ``--set`` of that key."""
    out: dict[str, dict[str, list]] = {s: {} for s in SECTIONS}

    def add(delta: dict) -> None:
        for s in SECTIONS:
            for k, v in (delta.get(s) or {}).items():
                out[s].setdefault(k, []).append(v)

    add({s: getattr(proto.base, s) for s in SECTIONS})
    for preset in proto.presets.values():
        add(preset)
    for t in proto.tasks.values():
        add(t.delta)
    for a in proto.arms.values():
        add(a.delta)
        for d in a.task_deltas.values():
            add(d)
    for t in proto.tiers.values():
        add(t.delta)
    return out


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "a list"
    return "a table"


def check_delta(proto, delta: dict[str, dict[str, Any]], where: str) -> None:
    """VariantError (one line, naming ``where`` and the key) for an unknown run key or a value
    whose type differs from the protocol's values of that key."""
    known = known_values(proto)
    for s, table in delta.items():
        for k, v in table.items():
            for x in _numbers(v):
                if not math.isfinite(x):
                    raise VariantError(f"{where}: {s}.{k}: {x!r} is not a finite number")
            if s == "run":
                try:
                    RunSettings.from_table({k: v})
                except RunSettingsError as e:
                    raise VariantError(f"{where}: {e}") from None
                continue
            seen = known[s].get(k, [])
            if not seen:
                continue  # the paper's typed config judges it when the plan is made
            kinds = {_kind(x) for x in seen}
            if _kind(v) not in kinds:
                raise VariantError(f"{where}: {s}.{k}: expected {' or '.join(sorted(kinds))} (as the protocol "
                                   f"gives it, e.g. {seen[0]!r}), got {type(v).__name__} {v!r}")
            if isinstance(v, float) and not v.is_integer() and all(
                    isinstance(x, int) and not isinstance(x, bool) for x in seen):
                raise VariantError(f"{where}: {s}.{k}: expected a whole number, got {v!r}")


def _numbers(v: Any):
    """Every number in a value, lists and tables included."""
    if isinstance(v, bool):
        return
    if isinstance(v, (int, float)):
        yield v
    elif isinstance(v, (list, tuple)):
        for x in v:
            yield from _numbers(x)
    elif isinstance(v, dict):
        for x in v.values():
            yield from _numbers(x)


def format_value(v: Any) -> str:
    """The value as the arm's name writes it: the shorter of 0.0003 and 3e-4, true, [1,2]."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)  # nan, inf: refused by check_delta, but a name never fails
    if isinstance(v, float):
        plain = repr(v)
        mantissa, _, exp = f"{v:.12e}".partition("e")
        mantissa = mantissa.rstrip("0").rstrip(".")
        sci = f"{mantissa}e{int(exp)}"
        return sci if len(sci) < len(plain) else plain
    if isinstance(v, (list, dict)):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def label_of(delta: dict[str, dict[str, Any]], proto) -> str:
    """``key=value`` parts, sorted by section.key; a key is written SECTION.KEY where another
    section has a key of the same name."""
    known = known_values(proto)
    names: dict[str, set[str]] = {}
    for s in SECTIONS:
        for k in set(known[s]) | (set(RunSettings.keys()) if s == "run" else set()) | set(delta.get(s, {})):
            names.setdefault(k, set()).add(s)
    parts = []
    for s in SECTIONS:
        for k in sorted(delta.get(s, {})):
            shown = k if len(names.get(k, ())) <= 1 else f"{s}.{k}"
            parts.append(f"{shown}={format_value(delta[s][k])}".replace("/", "_").replace(" ", ""))
    return "+".join(parts)


def from_cli(proto, sets: list[str], arm_file: str | None) -> Variant | None:
    """The variant of ``--set``s and an ``--arm-file`` (its values first, the ``--set``s over
    them), validated against ``proto``; None when neither was given."""
    if not sets and not arm_file:
        return None
    delta: dict[str, dict[str, Any]] = {}
    source: list[str] = []
    file_label = ""
    if arm_file:
        file_label, file_delta = read_arm_file(arm_file)
        check_delta(proto, file_delta, f"--arm-file {arm_file}")
        for s, t in file_delta.items():
            delta.setdefault(s, {}).update(t)
        source.append(f"--arm-file {arm_file}")
    set_delta: dict[str, dict[str, Any]] = {}
    for text in sets:
        s, k, v = parse_set(text)
        if k in set_delta.get(s, {}):
            raise VariantError(f"--set {text}: {s}.{k} is set twice (once is enough; the last would win)")
        check_delta(proto, {s: {k: v}}, f"--set {text}")
        set_delta.setdefault(s, {})[k] = v
        source.append(f"--set {text}")
    for s, t in set_delta.items():
        delta.setdefault(s, {}).update(t)
    if not any(delta.values()):
        raise VariantError(f"--arm-file {arm_file}: changes nothing (no [env], [agent] or [run] values)")
    label = "+".join(x for x in (file_label, label_of(set_delta, proto) if set_delta else "") if x)
    delta = {s: dict(sorted(delta[s].items())) for s in SECTIONS if delta.get(s)}
    return Variant(delta, label, tuple(source))
