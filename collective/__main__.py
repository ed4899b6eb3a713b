"""``python -m collective`` is the ``collective`` command."""

import signal
import sys


def run() -> int:
    """The command, from the first import on: Ctrl-C while the command line's modules
    load (a tenth of a second or so) ends it quietly, as it does later."""
    try:
        from collective.cli import main
    except KeyboardInterrupt:
        return 128 + signal.SIGINT
    return main()


if __name__ == "__main__":
    sys.exit(run())
