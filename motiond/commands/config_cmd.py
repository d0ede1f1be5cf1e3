"""``motiond config check FILE`` and ``motiond config show``."""

from __future__ import annotations

import argparse
import json
from typing import Any

import yaml

from motiond.commands import CommandError, add_common, emit, load_config_arg


def _check(args: argparse.Namespace) -> int:
    from motiond.config import ConfigError, load_config

    try:
        load_config(args.file)
    except ConfigError as exc:
        raise CommandError(str(exc)) from exc
    emit(args, {"ok": True, "file": args.file}, f"{args.file}: ok")
    return 0


def _show(args: argparse.Namespace) -> int:
    from motiond.config import config_to_mapping

    mapping = config_to_mapping(load_config_arg(args))
    if args.json:
        print(json.dumps(mapping))
    else:
        print(yaml.safe_dump(mapping, sort_keys=False), end="")
    return 0


def register(sub: Any) -> None:
    """Add the ``config`` group."""
    group: argparse.ArgumentParser = sub.add_parser("config", help="check or show a config")
    inner = group.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    check = inner.add_parser("check", help="validate a YAML config file")
    check.add_argument("file", metavar="FILE")
    check.add_argument("--json", action="store_true", help="print JSON")
    check.set_defaults(handler=_check)
    show = inner.add_parser("show", help="print the effective config in SI units")
    add_common(show)
    show.set_defaults(handler=_show)
