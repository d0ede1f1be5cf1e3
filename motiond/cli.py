"""The ``motiond`` command line: one subcommand module per group, found by name.

Every subcommand takes ``--config FILE`` and ``--json``. Errors are one line on stderr and a
non-zero exit (2 for bad input; ``fk`` uses 3 for "did not converge"), never a traceback
(set ``MOTIOND_DEBUG=1`` to see one).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from motiond.commands import CommandError

# group modules, each with ``register(subparsers)``; imported when the CLI starts
COMMAND_MODULES = (
    "motiond.commands.config_cmd",
    "motiond.commands.analysis",
    "motiond.commands.sim_cmd",
    "motiond.commands.run_cmd",
    "motiond.commands.client_cmd",
    "motiond.commands.certs_cmd",
    "motiond.commands.watchdog_cmd",
    "motiond.commands.recorder_cmd",
    "motiond.commands.cue_cmd",
    "motiond.commands.host_cmd",
    "motiond.commands.view_cmd",
    "motiond.commands.report_cmd",
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser."""
    parser = argparse.ArgumentParser(prog="motiond", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``motiond`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.handler(args))
        sys.stdout.flush()  # here, so that a closed pipe is caught below, not at exit
        return code
    except BrokenPipeError:  # `motiond client status | head -1`: the reader has gone
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's last flush goes nowhere
        return 0
    except CommandError as exc:
        print(f"motiond {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        if os.environ.get("MOTIOND_DEBUG"):
            raise
        print(
            f"motiond {args.command}: internal error: {type(exc).__name__}: {exc}", file=sys.stderr
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
