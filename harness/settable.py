"""What ``--set SECTION.KEY=VALUE`` can change: every key of a run's ``env``, ``agent`` and ``run``
tables, with the value the run would use and the field's docstring.

A key's value is the resolved table's where the protocol sets it, else the default of the typed
config that reads the section (``Paper.settings_configs``; ``run`` is always
:class:`protocols.settings.RunSettings`). The docstrings are the string literals under each field
of those dataclasses, read from their source, so ``--show-settings`` says what the code says.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap
from dataclasses import dataclass
from functools import cache
from typing import Any

from protocols.settings import RunSettings, did_you_mean  # noqa: F401  (re-exported)

SECTIONS = ("env", "agent", "run")
INJECTED = frozenset({"device", "seed"})
"""Fields the harness fills itself (from ``--device`` and the run's seed): not settable."""


@dataclass(frozen=True)
class Setting:
    section: str
    key: str
    value: Any
    origin: str
    """"protocol" (the resolved table sets it) or "default" (the config's default)."""
    doc: str


@cache
def field_docs(cls) -> dict[str, str]:
    """``{field: docstring}`` of a dataclass and its bases: the string literal that follows each
    annotated field, whitespace collapsed (fields without one are absent)."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, after in zip(body, body[1:] + [None]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                    and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
                out[node.target.id] = " ".join(after.value.value.split())
    return out


def _defaults(cls, injected=frozenset()) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(cls):
        if f.name in INJECTED or f.name in injected:
            continue
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = dataclasses.MISSING  # required: the harness or the protocol gives it
    return out


def configs_of(paper, spec) -> dict[str, tuple[type, frozenset[str]]]:
    """The typed config of each section for ``spec`` (``run``: RunSettings), with the fields the
    harness fills itself. ``Paper.settings_configs`` gives a class, or (class, injected fields)."""
    given = paper.settings_configs(spec) if getattr(paper, "settings_configs", None) else {}
    out = {}
    for s, c in given.items():
        if c is not None:
            out[s] = c if isinstance(c, tuple) else (c, frozenset())
    return {**out, "run": (RunSettings, frozenset())}


def settings_of(paper, spec) -> list[Setting]:
    """Every settable key of ``spec``'s run, sorted by section and key."""
    configs = configs_of(paper, spec)
    out = []
    for s in SECTIONS:
        table = spec.settings.get(s, {})
        cls, injected = configs.get(s, (None, frozenset()))
        defaults = _defaults(cls, injected) if cls is not None else {}
        docs = field_docs(cls) if cls is not None else {}
        for k in sorted(set(table) | set(defaults)):
            if k in table:
                out.append(Setting(s, k, table[k], "protocol", docs.get(k, "")))
            elif defaults[k] is not dataclasses.MISSING:
                out.append(Setting(s, k, defaults[k], "default", docs.get(k, "")))
    return out


def base_value(paper, spec, section: str, key: str) -> tuple[bool, Any]:
    """(known, value): the value ``spec``'s run uses for ``section.key``, where it can be told."""
    table = spec.settings.get(section, {})
    if key in table:
        return True, table[key]
    cls, injected = configs_of(paper, spec).get(section, (None, frozenset()))
    if cls is None:
        return False, None
    d = _defaults(cls, injected).get(key, dataclasses.MISSING)
    return (d is not dataclasses.MISSING), (None if d is dataclasses.MISSING else d)


def same_value(a: Any, b: Any) -> bool:
    """Equal as a run would use them (3e-4 and 0.0003; a list and a tuple of the same items)."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b or (isinstance(a, bool) and isinstance(b, bool) and a == b)
    return a == b


def _shown(v: Any) -> str:
    from protocols.variants import format_value

    if v is None:
        return "none"
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e6:
        return repr(v)
    return format_value(list(v) if isinstance(v, tuple) else v)


DOC_CHARS = 110


def first_sentence(doc: str) -> str:
    """The doc's first sentence, at most DOC_CHARS characters (cut at a word, with "...")."""
    end = doc.find(". ")
    text = doc if end < 0 else doc[:end + 1]
    if len(text) > DOC_CHARS:
        text = text[:DOC_CHARS].rsplit(" ", 1)[0] + " ..."
    return text


def describe(paper, proto, tier: str, arms=None, tasks=None) -> list[str]:
    """``--show-settings``: every settable key of ``tier``'s runs of ``arms`` (default: the tier's)
    on ``tasks``, with its value (per task where the tasks differ), where it comes from and its
    doc. The first arm is listed in full; each other arm by the keys where it differs."""
    from harness.runner import RunSpec

    t = proto.tiers[tier]
    arms, tasks = list(arms or t.arms), list(tasks or t.tasks)
    lines = [f"{proto.name}, tier {tier}: the keys --set SECTION.KEY=VALUE can change, with the value each run "
             "uses", "(default: the config's, the protocol leaves it unset; otherwise the protocol's resolved "
             f"value), on {len(tasks)} task(s): {', '.join(tasks)}"]
    first: dict[tuple[str, str], str] | None = None
    for arm in arms:
        per_key: dict[tuple[str, str], dict[str, Setting]] = {}
        for task in tasks:
            settings = proto.resolve(tier, arm, task).as_dict()
            spec = RunSpec(paper=proto.name, tier=tier, arm=arm, task=task, seed=0, budget=0, settings=settings,
                           settings_hash="", protocol_sha="", run_dir="", learner=proto.arms[arm].learner)
            for s in settings_of(paper, spec):
                per_key.setdefault((s.section, s.key), {})[task] = s
        rows: dict[tuple[str, str], str] = {}
        docs: dict[tuple[str, str], str] = {}
        for k, by_task in sorted(per_key.items(), key=lambda kv: (SECTIONS.index(kv[0][0]), kv[0][1])):
            values = {task: _shown(s.value) for task, s in by_task.items()}
            origins = {s.origin for s in by_task.values()}
            if len(set(values.values())) == 1 and len(values) == len(tasks):
                text = next(iter(values.values()))
            else:
                text = ", ".join(f"{v} ({task})" for task, v in values.items())
            rows[k] = text + ("  (default)" if origins == {"default"} else "")
            docs[k] = first_sentence(next((s.doc for s in by_task.values() if s.doc), ""))
        if first is None:
            lines.append(f"arm {arm}:")
            shown = list(rows)
            first = rows
        else:
            shown = [k for k in rows if first.get(k) != rows[k]]
            lines.append(f"arm {arm}: as {arms[0]}" + (", except:" if shown else ""))
        width = max((len(f"{s}.{k}") for s, k in shown), default=0)
        for s, k in shown:
            lines.append(f"  {f'{s}.{k}':<{width}} = {rows[(s, k)]}")
            if docs[(s, k)]:
                lines.append(f"  {'':<{width}}   {docs[(s, k)]}")
    return lines
