"""The protocol's ``run`` table, typed: what the loop and the trainers read besides env and agent.

The resolved table stays plain data in the manifest (it is what ``settings_hash`` hashes, so a
run recorded before this type existed resumes and reports as it did); :meth:`RunSettings.of`
reads it into the frozen dataclass below, and ``protocols.load`` refuses a key that is not one
of its fields, naming the file and the key, as it does for the other tables.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any


def did_you_mean(name: str, known) -> str:
    """``"; did you mean 'lr'?"`` naming the closest of ``known`` to a mistyped ``name``, or ``""``."""
    close = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


class RunSettingsError(ValueError):
    """A ``run`` table holds an unknown key, a value of the wrong type or one out of its range."""


MAX_FRAMES = 10**10
"""The most env steps a run can plan (``protocols.MAX_BUDGET``): the top of every frame count."""


MAX_UTD = 10_000
"""The most gradient updates per env step any schedule may ask for."""


def ranged(default: Any, lo: float, hi: float) -> Any:
    """A field whose numbers must lie in ``[lo, hi]`` (NaN and inf never do): the range is
    declared beside the type and the docstring, as ``metadata["range"]``, and checked on load by
    :func:`check_range` (here, and for the agent and env configs by ``harness.configs``)."""
    return field(default=default, metadata={"range": (lo, hi)})


def format_bound(x: float) -> str:
    """1, 0.99, 65536, 1e10: a range's end as a person writes it."""
    if float(x).is_integer() and abs(x) < 1e6:
        return str(int(x))
    mantissa, _, exp = f"{x:g}".partition("e")
    return mantissa + (f"e{int(exp)}" if exp else "")


def range_problem(value: Any, bounds: tuple[float, float] | None) -> str | None:
    """Why a number is refused (not finite, or outside ``bounds``), or None when it fits; the
    message names the value and the allowed range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if not math.isfinite(value):
        return f"{value!r} is not a finite number"
    if bounds is None:
        return None
    lo, hi = bounds
    if not lo <= value <= hi:
        return f"{value!r} is outside the allowed range [{format_bound(lo)}, {format_bound(hi)}]"
    return None


@dataclass(frozen=True)
class RunSettings:
    """Every key a protocol's ``run`` table may set, with its one default."""

    eval_every_frames: int = ranged(10_000, 1, MAX_FRAMES)
    """Env steps between evaluations (the first is at 0, the last at the budget)."""
    eval_episodes: int = ranged(10, 1, 1000)
    """Episodes per evaluation."""
    checkpoint_every_frames: int = ranged(100_000, 1, MAX_FRAMES)
    """Env steps between checkpoints (taken at the next episode boundary)."""
    checkpoint_every_s: float = ranged(600.0, 0, 1e7)
    """Seconds of work between checkpoints as well (taken at the next episode boundary), so a kill
    loses at most about this much whatever the budget; 0 turns the time-based ones off. Set only
    where a protocol or test wants another value: the default is not in any resolved table, so
    adding this field changed no settings hash."""
    train_log_every_frames: int = ranged(2_000, 1, MAX_FRAMES)
    """Env steps between train.csv rows."""
    seed_frames: int = ranged(0, 0, MAX_FRAMES)
    """Env steps before the first gradient update (a parallel collector's warm-up)."""
    random_steps: int = ranged(0, 0, MAX_FRAMES)
    """Env steps of uniform random actions at the start of training (see ``random_phase``)."""
    update_order: str = "before_env_step"
    """Where a training step's gradient updates fall (:class:`harness.offpolicy.OffPolicyTrainer`).
    "before_env_step": act, update on the replay so far, step the env, store the transition; the
    first update at env_steps >= seed_frames (facebookresearch/drqv2 ``train.py``: act, ``if not
    seed_until_step: agent.update``, ``train_env.step``). "after_store": act, step the env, store,
    then update, the first update once the replay holds more than seed_frames transitions
    (watchernyu/REDQ ``train_redq_sac.py`` and DroQ's ``OriginalREDQCodebase/main.py``:
    ``store_data`` then ``train``, which does nothing while ``replay size <= delay_update_steps``).
    Both take the same number of updates by a given env step; "after_store" lets the newest
    transition into them and acts on the policy they produced."""
    random_phase: str = "lt"
    """Which agent steps take uniform random actions: "lt" those with agent_steps < random_steps
    (random_steps of them); "le" those with agent_steps <= random_steps (random_steps + 1), as the
    official REDQ/DroQ ``get_exploration_action`` samples while ``replay size <= start_steps``."""
    episode_seeds: str = "each"
    """How the off-policy trainer's episodes are seeded. "each": every training episode's reset
    from (root seed, episode index) and every evaluation episode's from (root seed, evaluation,
    episode), so a resumed run replays a straight one exactly. "first": each env (train, eval)
    is seeded at its first reset only and later resets continue its own stream, as the official
    REDQ/DroQ loop seeds ``env`` and ``test_env`` once (it also reseeds them every epoch, which
    this does not); a run resumed from a checkpoint then starts the env streams afresh."""
    discount: float = ranged(0.99, 0, 1)
    """The return's discount factor."""
    n_step: int = ranged(1, 1, 1000)
    """Steps of the bootstrapped return stored in the replay."""
    replay_size: int = ranged(1_000_000, 1, MAX_FRAMES)
    """Transitions the replay keeps (never more than the budget can fill)."""
    replay_short_tails: bool = False
    """:class:`agents.replay.ReplayConfig` ``short_tails`` (False: the official sampling)."""
    replay_open_episode: bool = True
    """:class:`agents.replay.ReplayConfig` ``open_episode``: True draws from the episode being
    collected as it is written (DrQ's, RAD's, REDQ's and DroQ's ring buffers); False only from
    episodes that have ended (DrQ-v2's ``replay_buffer.py``). Set only where a protocol wants
    False, so adding this field changed no settings hash."""
    num_collectors: int = ranged(3, 1, 256)
    """Parallel collector processes (DroQ's driving tasks)."""
    utd_schedule: tuple[tuple[int, int], ...] | None = None
    """``[[env_steps, utd], ...]``: the update-to-data ratio from each env step on; None keeps
    the agent's fixed ``utd``."""
    eval_random_baseline: bool = True
    """Lidar: also evaluate random rays under the same mapper."""
    eval_roc: bool = True
    """Lidar: log the reconstruction's ROC figures at each evaluation."""

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def of(cls, settings: dict[str, Any]) -> "RunSettings":
        """The typed run table of a run's resolved settings (``{"env": ..., "agent": ..., "run": ...}``)."""
        return cls.from_table(settings["run"])

    @classmethod
    def from_table(cls, table: dict[str, Any]) -> "RunSettings":
        unknown = sorted(set(table) - set(cls.keys()))
        if unknown:
            raise RunSettingsError(f"unknown run setting {unknown[0]!r}{did_you_mean(unknown[0], cls.keys())} "
                                   f"(known: {', '.join(cls.keys())})")
        values = {}
        for f in dataclasses.fields(cls):
            if f.name in table:
                values[f.name] = _typed(f.name, table[f.name], f.default)
                problem = range_problem(values[f.name], f.metadata.get("range"))
                if problem:
                    raise RunSettingsError(f"{f.name}: {problem}")
        return cls(**values)

    def replay_transitions(self, budget_transitions: int) -> int:
        """Transitions the replay can ever hold: ``replay_size``, or fewer when the budget is shorter."""
        return min(int(self.replay_size), int(budget_transitions))

    def replay_capacity(self, budget_transitions: int, shortest_episode: int) -> int:
        """Ring slots for :meth:`replay_transitions`: one more per episode (its first observation)
        and two spare; ``shortest_episode`` (transitions) bounds how many episodes there can be."""
        transitions = self.replay_transitions(budget_transitions)
        return transitions + -(-transitions // max(1, int(shortest_episode))) + 2


CHOICES: dict[str, tuple[str, ...]] = {
    "update_order": ("before_env_step", "after_store"),
    "random_phase": ("lt", "le"),
    "episode_seeds": ("each", "first"),
}
"""The values a string run setting may take."""


def _typed(name: str, value: Any, default: Any) -> Any:
    if name == "utd_schedule":
        if value is None:
            return None
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, (list, tuple)) and len(x) == 2 for x in value):
            raise RunSettingsError(f"{name}: expected [[env_steps, utd], ...], got {value!r}")
        out = []
        for pair in value:
            for x, bounds, what in zip(pair, ((0, MAX_FRAMES), (0, MAX_UTD)), ("env_steps", "utd")):
                if isinstance(x, bool) or not isinstance(x, (int, float)) or (math.isfinite(x) and x != int(x)):
                    raise RunSettingsError(f"{name}: {what} must be a whole number, got {x!r}")
                problem = range_problem(x, bounds)
                if problem:
                    raise RunSettingsError(f"{name}: {what} {problem}")
            out.append((int(pair[0]), int(pair[1])))
        return tuple(out)
    kind = type(default)
    if kind is str:
        choices = CHOICES.get(name)
        if not isinstance(value, str) or (choices and value not in choices):
            raise RunSettingsError(f"{name}: expected one of {', '.join(choices or ['a string'])}, got {value!r}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise RunSettingsError(f"{name}: expected a boolean, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RunSettingsError(f"{name}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise RunSettingsError(f"{name}: {value!r} is not a finite number")
    if kind is int:
        if value != int(value):
            raise RunSettingsError(f"{name}: expected a whole number, got {value!r}")
        return int(value)
    return float(value)
