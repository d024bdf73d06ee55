"""Bad input is one line and exit 2: the parser that raises instead of printing usage, the
error it raises, the exit codes of DESIGN.md, and the two argument parsers every command shares."""

from __future__ import annotations

import argparse
import os

from protocols import parse_seeds as parse

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    pass


class HelpShown(Exception):
    """``--help`` (or ``--version``) was answered: the command returns this status without running."""

    def __init__(self, status: int = 0) -> None:
        super().__init__(status)
        self.status = status


class Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting: bad input is UsageError (one line, exit 2),
    ``--help`` is HelpShown (exit 0, nothing run). ``examples`` are printed under the options."""

    def __init__(self, *args, examples: list[str] | None = None, **kwargs) -> None:
        if examples:
            kwargs["epilog"] = "examples:\n" + "\n".join(f"  {e}" for e in examples)
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # one line, exit 2 (argparse prints usage and a second line)
        raise UsageError(message)

    def exit(self, status: int = 0, message: str | None = None):
        if message:
            print(message, end="")
        raise HelpShown(status)


MAX_SEED = 2**31 - 1
"""The largest seed every RNG the runs seed accepts."""
MAX_SEEDS = 1000
"""Seeds one invocation may ask for (a plan of that size still prints within seconds)."""


def parse_seeds(items: list[str] | None) -> tuple[int, ...] | None:
    if not items:
        return None
    out: list[int] = []
    for it in items:
        lo, sep, hi = str(it).strip().partition("-")
        if sep and lo.strip().isdigit() and hi.strip().isdigit() and int(hi) - int(lo) + 1 > MAX_SEEDS:
            raise UsageError(f"--seeds {it}: {int(hi) - int(lo) + 1} seeds; at most {MAX_SEEDS} per invocation")
        try:
            out += parse(it)
        except ValueError as e:
            raise UsageError(f"bad --seeds {it!r}: {e}") from None
        if len(out) > MAX_SEEDS:
            raise UsageError(f"--seeds: {len(out)} or more seeds; at most {MAX_SEEDS} per invocation")
    if any(s < 0 for s in out):
        raise UsageError(f"seeds must be >= 0, got {items}")
    if any(s > MAX_SEED for s in out):
        raise UsageError(f"seeds must be at most {MAX_SEED}, got {max(out)}")
    no_duplicates("--seeds", out)
    return tuple(out)


def no_duplicates(flag: str, items) -> None:
    """Refuse a name or seed given twice (it would name one run directory twice)."""
    seen: set = set()
    for x in items or ():
        if x in seen:
            raise UsageError(f"{flag}: {x} is given twice")
        seen.add(x)


def check_workers(workers: int | None) -> None:
    """Refuse a worker count below 1 or above this machine's cores, at once (a pool of more
    local runs than cores only slows each one, and an absurd count must not be planned for)."""
    if workers is None:
        return
    cores = os.cpu_count() or 1
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    if workers > cores:
        raise UsageError(f"--workers {workers}: this machine has {cores} CPU core(s), so at most {cores} runs at once")


def check_out(path: str) -> None:
    """An --out that every file the run writes (manifests, reports) can name: UTF-8 only."""
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        raise UsageError(f"--out {ascii(path)}: not valid UTF-8; choose a UTF-8 directory name") from None


def resolve_device(device: str) -> str:
    import torch  # heavy: only the commands that run something pay for it

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise UsageError(f"--device {device}: CUDA is not available on this machine")
        return device
    if device != "cpu":
        raise UsageError(f"--device {device!r}: expected auto, cpu or cuda[:i]")
    return device
