"""Bad input is one line and exit 2: the parser that raises instead of printing usage, the
error it raises, the exit codes of DESIGN.md, and the two argument parsers every command shares."""

from __future__ import annotations

import argparse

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


def parse_seeds(items: list[str] | None) -> tuple[int, ...] | None:
    if not items:
        return None
    out: list[int] = []
    for it in items:
        try:
            out += parse(it)
        except ValueError as e:
            raise UsageError(f"bad --seeds {it!r}: {e}") from None
    if any(s < 0 for s in out):
        raise UsageError(f"seeds must be >= 0, got {items}")
    return tuple(out)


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
