"""The console script's first code: SIGTERM acts as Ctrl-C from the first instant, and either one
during start-up (the imports of torch, mujoco, ...) exits 130 with one line, not a traceback."""

import signal
import sys

from replicate import standalone


def _as_interrupt(signum, frame):
    raise KeyboardInterrupt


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


if __name__ == "__main__":
    sys.exit(main())
