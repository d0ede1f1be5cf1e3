"""``motiond host moog|telemetry``: a UDP host adapter, one client of a running daemon
(docs/hosts.md).

Binds ``--listen`` (default: the config's ``hosts.<kind>_listen``, loopback), reads packets only
from ``hosts.<kind>_allowed_hosts``, connects to the daemon like ``motiond client`` (``--connect``,
``--prefix``, ``zenoh.client_session``) and runs until SIGINT/SIGTERM or ``--duration``; on the
way out it parks the platform if its session goes on, and prints its counters (JSON with
``--json``). Refuses to start when ``hosts.<kind>_enabled`` is false.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from types import FrameType
from typing import Any

from motiond.commands import CommandError, add_command, load_config_arg

#: how often the counters are printed while running (s)
REPORT_PERIOD = 5.0


def _run(args: argparse.Namespace) -> int:
    from motiond.commands.client_cmd import _endpoint
    from motiond.edge.client import Client, ClientError
    from motiond.hosts.common import DaemonLink, HostAdapter

    config = load_config_arg(args)
    kind: str = args.kind
    hosts = config.hosts
    if not getattr(hosts, f"{kind}_enabled"):
        raise CommandError(
            f"hosts.{kind}_enabled is false in this config: enable it (with "
            f"hosts.{kind}_allowed_hosts) to run the {kind} host interface"
        )
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    name = args.name or getattr(hosts, f"{kind}_name")
    endpoint = args.connect or _endpoint(config.zenoh.listen)
    prefix = args.prefix or config.zenoh.prefix
    try:
        client = Client(endpoint, prefix, name, session=config.zenoh.client_session)
    except (ClientError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    link = DaemonLink(client)
    adapter: HostAdapter
    try:
        if kind == "moog":
            from motiond.hosts.moog import MoogHost

            adapter = MoogHost(config, link, args.listen)
        else:
            from motiond.hosts.telemetry import TelemetryInput

            adapter = TelemetryInput(config, link, args.listen)
    except (OSError, ValueError) as exc:
        link.close()
        raise CommandError(f"--listen: {exc}") from None
    done = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        done.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    adapter.start()
    _print(args, {"event": "started", "kind": kind, "listen": adapter.address, "client": name})
    end = time.monotonic() + args.duration if args.duration is not None else None
    try:
        while not done.wait(
            REPORT_PERIOD if end is None else min(REPORT_PERIOD, end - time.monotonic())
        ):
            if end is not None and time.monotonic() >= end:
                break
            _print(args, {"event": "statistics", **adapter.statistics()})
    finally:
        adapter.stop()
        if link.active:
            try:
                link.client.park()
            except ClientError as exc:
                print(f"motiond host {kind}: park on the way out: {exc}", file=sys.stderr)
        _print(args, {"event": "stopped", **adapter.statistics()})
        link.close()
    return 0


def _print(args: argparse.Namespace, record: dict[str, Any]) -> None:
    if args.json:
        print(json.dumps(record), flush=True)
    else:
        print(" ".join(f"{k}={v}" for k, v in record.items()), flush=True)


def register(sub: Any) -> None:
    """Add the ``host`` group."""
    group: argparse.ArgumentParser = sub.add_parser(
        "host", help="a UDP host interface (Moog-compatible, or game telemetry) as a client"
    )
    inner = group.add_subparsers(dest="host_kind", metavar="KIND", required=True)
    for kind, text in (
        ("moog", "the Moog-6DOF2000E-compatible host interface (DOF, length and MDA modes)"),
        ("telemetry", "per-axis acceleration and rate telemetry through the cueing"),
    ):
        parser = add_command(inner, kind, _run, text)
        parser.set_defaults(kind=kind)
        parser.add_argument(
            "--listen", metavar="ADDR:PORT", help=f"default: the config's hosts.{kind}_listen"
        )
        parser.add_argument(
            "--connect",
            metavar="ENDPOINT",
            help="the daemon's Zenoh endpoint (default: the config's zenoh.listen)",
        )
        parser.add_argument("--prefix", help="the daemon's key prefix (default: zenoh.prefix)")
        parser.add_argument("--name", help=f"client name (default: hosts.{kind}_name)")
        parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
