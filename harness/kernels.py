"""The agent's kernel choices (``agents.kernels``): each option timed on the update's own shapes,
once per machine, device, package versions and threads, cached beside the estimates
(``$REPLICATE_CACHE/kernels.json``, reused on the estimates' terms: younger than
``estimate.CACHE_MAX_AGE_S`` and at a comparable load), and the fastest of those bitwise equal
to the default applied before the run's first step. done.json's ``kernels`` says what ran and why.

``REPLICATE_KERNELS`` overrides: ``default`` runs every default unmeasured;
``adam=foreach,shift=gather`` forces those options (the others are measured as usual).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import statistics
import time
from dataclasses import asdict, dataclass, field

import torch

from agents.kernels import OPTIONS, Choice
from harness import estimate, provenance

ENV = "REPLICATE_KERNELS"
ROUNDS = 5
"""Timed calls of each option, interleaved round by round after one warm-up call each."""


@dataclass(frozen=True)
class Pick:
    option: str
    why: str
    """"fastest" (of those bitwise equal to the default), "default" or "forced" (``REPLICATE_KERNELS``)."""
    ms: dict[str, float] = field(default_factory=dict)
    """Each option's median milliseconds a call, where measured."""
    refused: tuple[str, ...] = ()
    """Options whose results were not bitwise the default's: never picked."""
    note: str = ""
    """Why the default runs unmeasured where the measurement failed (a pick never fails a run)."""
    load: float | None = None
    at: float | None = None
    cached: bool = False


def forced() -> dict[str, str]:
    """``REPLICATE_KERNELS`` parsed: {"*": "default"} or {choice: option}; ValueError, one line,
    names a bad entry (the CLI checks it before any run starts)."""
    text = os.environ.get(ENV, "").strip()
    if not text:
        return {}
    if text == "default":
        return {"*": "default"}
    out = {}
    for part in text.split(","):
        name, eq, option = part.strip().partition("=")
        if not eq or not name.strip() or not option.strip():
            raise ValueError(f"{ENV}={text!r}: expected 'default' or 'choice=option,...', got {part.strip()!r}")
        name, option = name.strip(), option.strip()
        if name not in OPTIONS:
            raise ValueError(f"{ENV}: no kernel choice {name!r} (choices: {', '.join(OPTIONS)})")
        if option not in OPTIONS[name] + ("default",):
            raise ValueError(f"{ENV}: {name} has no option {option!r} (options: {', '.join(OPTIONS[name])}, default)")
        out[name] = option
    return out


_INTS = {1: torch.int8, 2: torch.int16, 4: torch.int32, 8: torch.int64}


def _bits(x: torch.Tensor) -> torch.Tensor:
    """A float tensor's bit patterns, so -0.0 differs from 0.0 and a NaN equals its own bits."""
    return x.view(_INTS[x.element_size()]) if x.is_floating_point() else x


def bitwise_equal(a, b) -> bool:
    return len(a) == len(b) and all(x.dtype == y.dtype and x.shape == y.shape and torch.equal(_bits(x), _bits(y))
                                    for x, y in zip(a, b))


def measure(choice: Choice, rounds: int = ROUNDS) -> Pick:
    """Time every option of ``choice`` (interleaved, so a noisy machine slows them alike) and pick
    the fastest whose outputs, after the same calls, are bitwise the default's."""
    load, at = estimate.load_average(), estimate.now()
    thunks = {o: choice.trial(o) for o in choice.options}
    seconds: dict[str, list[float]] = {o: [] for o in choice.options}
    outputs = {}
    for r in range(rounds + 1):
        for option, thunk in thunks.items():
            t = time.perf_counter()
            outputs[option] = thunk()
            if outputs[option] and outputs[option][0].device.type == "cuda":
                torch.cuda.synchronize()
            if r:
                seconds[option].append(time.perf_counter() - t)
    ms = {o: round(1e3 * statistics.median(s), 4) for o, s in seconds.items()}
    refused = tuple(o for o in choice.options if not bitwise_equal(outputs[o], outputs[choice.default]))
    best = min((o for o in choice.options if o not in refused), key=lambda o: ms[o])
    return Pick(best, "fastest", ms, refused, load=load, at=at)


def cache_key(choice: Choice, device: str) -> str:
    blob = {"machine": provenance.machine(), "versions": provenance.versions(), "threads": torch.get_num_threads(),
            "device": provenance.device_name(device), "choice": choice.name, "options": choice.options,
            "default": choice.default, "shapes": choice.shapes}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:20]


def cache_path():
    return estimate.cache_path().with_name("kernels.json")


def measured(choice: Choice, device: str) -> Pick:
    """``measure``, through the cache."""
    path, key = cache_path(), cache_key(choice, device)
    cache = estimate.read_cache(path)
    entry = cache.get(key)
    if isinstance(entry, dict):
        with contextlib.suppress(TypeError):
            old = Pick(**{**entry, "refused": tuple(entry.get("refused", ())), "cached": True})
            if old.option in choice.options and not estimate.stale_reason(old, estimate.load_average(), estimate.now()):
                return old
    pick = measure(choice)
    cache[key] = {k: v for k, v in asdict(pick).items() if k != "cached"}
    estimate.write_cache(path, cache)
    return pick


def pick(agent, device: str) -> dict[str, dict]:
    """Choose and apply each of ``agent``'s kernel choices; what done.json records ({} for an agent
    that offers none)."""
    if not hasattr(agent, "kernel_choices"):
        return {}
    force = forced()
    picks: dict[str, Pick] = {}
    for choice in agent.kernel_choices():
        want = force.get(choice.name, force.get("*"))
        if want == "default":
            picks[choice.name] = Pick(choice.default, "default")
        elif want is not None:
            picks[choice.name] = Pick(want, "forced")
        else:
            try:
                picks[choice.name] = measured(choice, device)
            except Exception as e:  # e.g. out of memory for the copies: the default is always right
                picks[choice.name] = Pick(choice.default, "default", note=f"could not measure: {type(e).__name__}: {e}")
    agent.use_kernels({name: p.option for name, p in picks.items()})
    return {name: {k: v for k, v in asdict(p).items() if k not in ("load", "at") and v not in ((), {}, "")}
            for name, p in picks.items()}
