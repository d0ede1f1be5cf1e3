"""Shared pieces of the command-line subcommands: config, poses, output, errors."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class CommandError(Exception):
    """A user-facing error: printed as one line, exits with ``exit_code``."""

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def add_common(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` and ``--json``, which every subcommand takes."""
    parser.add_argument(
        "--config", metavar="FILE", help="YAML config (default: the thesis simulator)"
    )
    parser.add_argument("--json", action="store_true", help="print JSON")


def add_command(
    sub: Any, name: str, handler: Callable[[argparse.Namespace], int], help_text: str
) -> argparse.ArgumentParser:
    """A subcommand with the common options and its handler."""
    parser: argparse.ArgumentParser = sub.add_parser(name, help=help_text, description=help_text)
    add_common(parser)
    parser.set_defaults(handler=handler)
    return parser


def load_config_arg(args: argparse.Namespace) -> Any:
    """The effective config from ``--config`` (or the defaults); errors become CommandError."""
    from motiond.config import ConfigError, load_config

    try:
        return load_config(getattr(args, "config", None))
    except ConfigError as exc:
        raise CommandError(str(exc)) from exc


def parse_six(values: Sequence[str], name: str, what: str) -> Array:
    """Six finite numbers (``what`` names them in the error), or a one-line error."""
    if len(values) != 6:
        raise CommandError(f"{name}: expected 6 numbers {what}, got {len(values)}")
    out = np.empty(6)
    for i, text in enumerate(values):
        try:
            out[i] = float(text)
        except ValueError:
            raise CommandError(f"{name}: {text!r} is not a number") from None
        if not math.isfinite(out[i]):
            raise CommandError(f"{name}: {text!r} is not finite")
    return out


def parse_pose(values: Sequence[str], name: str = "pose") -> Array:
    """``X Y Z ROLL PITCH YAW`` (m, m, m, deg, deg, deg) into a pose vector (m, rad)."""
    out = parse_six(values, name, "X Y Z ROLL PITCH YAW")
    out[3:] = np.radians(out[3:])
    return out


def pose_for_output(pose: Array) -> list[float]:
    """A pose vector (m, rad) as a list in m and degrees."""
    return [float(v) for v in pose[:3]] + [float(np.degrees(v)) for v in pose[3:]]


def emit(args: argparse.Namespace, payload: dict[str, Any], text: str) -> None:
    """Print ``payload`` as JSON with ``--json``, else the human-readable ``text``."""
    if getattr(args, "json", False):
        print(json.dumps(payload))
    else:
        print(text)
