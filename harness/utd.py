"""Update-to-data schedules, once for every trainer: ``((env_steps_from, utd), ...)`` (DroQ's study,
its section 5.3: high UTD early, low late), the utd in force at an env step, and the gradient
updates a run plans (off-policy: per agent step; parallel collectors: per collection round)."""

from __future__ import annotations

from collections.abc import Sequence


def validate_schedule(schedule: Sequence[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    """A schedule is ((env_steps_from, utd), ...): starts at 0, strictly increasing, utd >= 0."""
    sched = tuple((int(s), int(u)) for s, u in schedule)
    if not sched or sched[0][0] != 0:
        raise ValueError(f"a UTD schedule must start at env step 0, got {schedule!r}")
    for (s0, _), (s1, _) in zip(sched, sched[1:]):
        if s1 <= s0:
            raise ValueError(f"UTD schedule steps must increase strictly, got {schedule!r}")
    if any(u < 0 for _, u in sched):
        raise ValueError(f"UTD values must be >= 0, got {schedule!r}")
    return sched


def utd_at(env_steps: int, schedule: Sequence[tuple[int, int]]) -> int:
    """Updates per collection round once ``env_steps`` env steps are collected: the utd of the
    last entry whose ``env_steps_from`` is <= env_steps (e.g. [(0, 20), (50_000, 1)])."""
    utd = 0
    for start, u in validate_schedule(schedule):
        if env_steps < start:
            break
        utd = u
    return utd


def planned_updates(budget: int, seed_frames: int, action_repeat: int, rate: tuple[int, int],
                    schedule: tuple[tuple[int, int], ...] | None) -> int:
    """Gradient updates a run of ``budget`` env steps takes: ``rate`` = (steps per ``update`` call,
    agent steps between calls) after the seed frames; under a UTD schedule, the utd in force at
    each env step t = seed_frames..budget-1 (before t's env step once env_steps >= seed_frames, or
    after storing t's transition once the replay holds more than seed_frames: the same steps)."""
    if schedule is None:
        per_call, every = rate
        steps = -(-budget // action_repeat)  # agent steps
        return max(0, steps - seed_frames // action_repeat) // every * per_call
    bounds = [s for s, _ in schedule] + [budget]
    total = 0
    for (s0, u), s1 in zip(schedule, bounds[1:]):
        lo, hi = max(s0, seed_frames), min(s1, budget)
        total += max(0, hi - lo) * u
    return total


def collection_updates(budget: int, warmup_steps: int, num_collectors: int,
                       schedule: tuple[tuple[int, int], ...]) -> int:
    """Updates of the parallel-collector trainer: a round of the ``a`` collectors ends at env steps
    a, 2a, ..., up to the first at or past the budget, and takes the utd in force there, once the
    warm-up is over: those rounds counted per schedule entry."""
    a = num_collectors
    last = -(-budget // a) * a
    ends = [s for s, _ in schedule[1:]] + [last + 1]
    return sum(u * _multiples(a, max(s0, warmup_steps, a), min(s1, last + 1)) for (s0, u), s1 in zip(schedule, ends))


def _multiples(a: int, lo: int, hi: int) -> int:
    """How many multiples of ``a`` lie in [lo, hi)."""
    return max(0, -(-hi // a) - -(-lo // a))
