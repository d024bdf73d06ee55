"""The console script's first code: SIGTERM acts as Ctrl-C from the first instant, and either one
during start-up (the imports of torch, mujoco, ...) exits 130 with one line, not a traceback."""

import signal
import sys

from replicate import standalone


def _as_interrupt(signum, frame):
    raise KeyboardInterrupt


def _forget_interrupts_handled() -> None:
    """CPython marks a KeyboardInterrupt that leaves any ``exec`` of a string as unhandled, even
    one caught further up (dataclasses and namedtuple build their methods that way, so Ctrl-C
    during start-up's imports often lands in one), and ``python -m`` then ends by SIGINT (-2)
    instead of our 130. Each ``exec`` of a string clears the mark as it starts."""
    exec("")


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, _as_interrupt)
    standalone.active = True
    try:
        from replicate.cli import main as cli_main

        return cli_main(argv)
    except KeyboardInterrupt as e:  # cli.main handles its own; this is the start-up's
        print(f"replicate: {str(e) or 'interrupted during start-up'}", file=sys.stderr)
        return 130
    finally:
        standalone.active = False
        _forget_interrupts_handled()  # whatever reached here was handled, or is not an interrupt


if __name__ == "__main__":
    sys.exit(main())
