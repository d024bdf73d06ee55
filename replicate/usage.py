"""Bad input is one line and exit 2: the parser that raises instead of printing usage, the
error it raises, the exit codes of DESIGN.md, and the two argument parsers every command shares."""

from __future__ import annotations

import argparse

from protocols import parse_seeds as parse

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    pass


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse prints usage and a second line)
        raise UsageError(message)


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
