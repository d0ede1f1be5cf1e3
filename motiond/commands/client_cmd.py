"""``motiond client ACTION``: talk to a running daemon over Zenoh (docs/zenoh.md).

``engage --name N``, ``pose X Y Z ROLL PITCH YAW --name N [--rate HZ] [--sine AXIS AMP
FREQ]`` (engages as N, then streams m and degrees, neutral-relative, until Ctrl-C), ``park``,
``stop``, ``reset``, ``status``, ``watch``, ``record`` (a flight recording now), ``fault NAME
[KEY=VALUE ...]``, ``clear``, ``identify --name N`` (engages as N, runs the load
identification maneuver, prints the estimate). Every action takes ``--connect ENDPOINT`` and ``--prefix`` (default: the config's ``zenoh``
section); the config's ``zenoh.client_session`` is merged into the client's Zenoh session
(a lab network's certificates and user/password).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from motiond.commands import CommandError, add_command, emit, load_config_arg, parse_pose
from motiond.edge.protocol import AXES

#: the daemon holds after 100 ms without a command (docs/parameters.md): stream faster than that
RATE_MIN, RATE_MAX = 20.0, 1000.0


def _endpoint(listen: str) -> str:
    """A connectable endpoint for a listening one (``0.0.0.0`` and ``[::]`` mean loopback)."""
    return listen.replace("/0.0.0.0:", "/127.0.0.1:").replace("/[::]:", "/[::1]:")


@contextmanager
def _client(args: argparse.Namespace, name: str | None = None) -> Iterator[Any]:
    from motiond.edge.client import Client, ClientError

    config = load_config_arg(args)
    endpoint = args.connect or _endpoint(config.zenoh.listen)
    prefix = args.prefix or config.zenoh.prefix
    try:
        with Client(endpoint, prefix, name, session=config.zenoh.client_session) as client:
            yield client
    except ClientError as exc:
        raise CommandError(str(exc)) from None
    except ValueError as exc:
        raise CommandError(str(exc)) from None


def _until(duration: float | None) -> Callable[[], bool]:
    """A predicate that says when to stop: after ``duration`` s, or never (Ctrl-C)."""
    end = math.inf if duration is None else time.monotonic() + duration
    return lambda: time.monotonic() >= end


def _number(value: Any) -> str:
    """A state number for people: 4 significant digits; JSON null (non-finite) as ``-``."""
    return "-" if value is None else f"{value:.4g}"


def _deg(values: list[float]) -> str:
    return " ".join(f"{math.degrees(v):+.2f}" for v in values)


def _print_event(args: argparse.Namespace, event: dict[str, Any]) -> None:
    text = f"event {event.get('kind')} t {event.get('t', 0.0):.3f} s: {event.get('reason')}"
    emit(args, event, text)
    sys.stdout.flush()


def _simple(action: str) -> Callable[[argparse.Namespace], int]:
    def handler(args: argparse.Namespace) -> int:
        with _client(args) as client:
            reply = getattr(client, action)()
        emit(args, reply, f"{action}: ok, mode {reply.get('mode', '?')}")
        return 0

    return handler


def _engage(args: argparse.Namespace) -> int:
    with _client(args, args.name) as client:
        reply = client.engage(identify=args.identify)
        emit(args, reply, f"engage: ok, mode {reply.get('mode', '?')}")
        # the daemon watches this client's liveliness token: keep it until Ctrl-C
        print(
            f"engaged as {args.name!r}: keep this running; Ctrl-C releases the platform "
            "(it holds, then parks)",
            file=sys.stderr,
        )
        done = _until(args.duration)
        try:
            while not done():
                time.sleep(0.1)
        except KeyboardInterrupt:
            pass
    return 0


def _sine(args: argparse.Namespace) -> tuple[int, float, float] | None:
    if args.sine is None:
        return None
    axis_name, amp_text, freq_text = args.sine
    if axis_name not in AXES:
        raise CommandError(f"--sine: axis {axis_name!r}: expected one of {', '.join(AXES)}")
    try:
        amplitude, frequency = float(amp_text), float(freq_text)
    except ValueError:
        raise CommandError(
            f"--sine: AMP and FREQ must be numbers, got {amp_text} {freq_text}"
        ) from None
    if not (math.isfinite(amplitude) and math.isfinite(frequency) and frequency > 0.0):
        raise CommandError("--sine: AMP must be finite and FREQ a positive number of Hz")
    axis = AXES.index(axis_name)
    return axis, math.radians(amplitude) if axis >= 3 else amplitude, frequency


def _pose(args: argparse.Namespace) -> int:
    base = parse_pose(args.pose)
    sine = _sine(args)
    if not RATE_MIN <= args.rate <= RATE_MAX:
        raise CommandError(
            f"--rate: expected {RATE_MIN:g} to {RATE_MAX:g} Hz (the daemon holds after 100 ms "
            f"without a command), got {args.rate:g}"
        )
    with _client(args, args.name) as client:

        def on_event(event: dict[str, Any]) -> None:
            kinds = ("reject", "clamp", "mode", "trip", "client_lost", "identification")
            if event.get("kind") in kinds:
                _print_event(args, event)

        client.subscribe_events(on_event)
        # only the engaged client's commands move the platform
        reply = client.engage(identify=args.identify)
        emit(args, reply, f"engage: ok, mode {reply.get('mode', '?')}")
        what = "a sine" if sine is not None else "the pose"
        print(f"streaming {what} at {args.rate:g} Hz; Ctrl-C stops", file=sys.stderr)
        period = 1.0 / args.rate
        done = _until(args.duration)
        pose, velocity = base.copy(), np.zeros(6)
        start = time.monotonic()
        deadline = start
        sent = 0
        try:
            while not done():
                if sine is None:
                    client.send_pose(base)
                else:
                    axis, amplitude, frequency = sine
                    w = 2.0 * math.pi * frequency
                    stamp = time.time()  # the time the pose is for, on the stamps' clock
                    t = time.monotonic() - start
                    pose[axis] = base[axis] + amplitude * math.sin(w * t)
                    velocity[axis] = amplitude * w * math.cos(w * t)
                    client.send_pose(pose, velocity, stamp=stamp)
                sent += 1
                deadline += period
                delay = deadline - time.monotonic()
                if delay > 0.0:
                    time.sleep(delay)
                else:
                    deadline = time.monotonic()
        except KeyboardInterrupt:
            pass
    emit(args, {"sent": sent}, f"sent {sent} pose commands")
    return 0


def _load_text(load: dict[str, Any]) -> str:
    """The state's ``identification`` object in one line for people (kg, cm, kg m²)."""
    com = load.get("com") or [None] * 3
    com_std = load.get("com_std") or [None] * 3
    inertia = load.get("inertia") or [None] * 3

    def cm(value: Any) -> str:
        return "-" if value is None else f"{100 * value:+.1f}"

    return (
        f"load {load.get('status')}: mass {_number(load.get('mass'))} ± "
        f"{_number(load.get('mass_std'))} kg, CoM x y z {' '.join(cm(c) for c in com)} ± "
        f"{' '.join('-' if c is None else f'{100 * c:.1f}' for c in com_std)} cm, inertia "
        f"{' '.join(_number(i) for i in inertia)} kg m2, friction "
        f"{_number(load.get('friction'))} ± {_number(load.get('friction_std'))} N "
        f"[{load.get('friction_status', '-')}] (applied mass "
        f"{_number(load.get('applied_mass'))} kg)"
    )


#: s to wait for the identification's verdict beyond engaging (the maneuver is a few s)
IDENTIFY_WAIT = 60.0


#: s to wait for a state that shows the maneuver over: the verdict event is sent at once, the
#: state at its own rate (docs/zenoh.md)
STATE_AFTER_VERDICT = 2.0


def _state_after_the_maneuver(client: Any) -> dict[str, Any]:
    """The first state whose ``identification.maneuver`` is false (the last one after
    ``STATE_AFTER_VERDICT`` s)."""
    deadline = time.monotonic() + STATE_AFTER_VERDICT
    while True:
        state: dict[str, Any] = client.status()
        if state.get("identification", {}).get("maneuver") is False:
            return state
        if time.monotonic() > deadline:
            return state
        time.sleep(0.02)


def _identify(args: argparse.Namespace) -> int:
    done = threading.Event()
    result: dict[str, Any] = {}
    with _client(args, args.name) as client:

        def on_event(event: dict[str, Any]) -> None:
            if event.get("kind") in ("mode", "trip", "client_lost", "identification"):
                _print_event(args, event)
            if event.get("kind") == "identification" and event.get("maneuver") in (
                "done",
                "interrupted",
            ):
                result.update(event)
                done.set()

        client.subscribe_events(on_event)
        reply = client.engage(identify=True)
        emit(args, reply, f"engage: ok, mode {reply.get('mode', '?')}; identifying")
        try:
            if not done.wait(args.timeout):
                raise CommandError(
                    f"no identification verdict within {args.timeout:g} s (see the daemon's log)"
                )
        except KeyboardInterrupt:
            return 130
        state = _state_after_the_maneuver(client)
    load = state.get("identification", {})
    emit(args, {"identification": load, "event": result}, _load_text(load))
    print(
        "the platform holds, then parks, now that this client has gone (the estimate is "
        "forgotten at park); to use it, engage with identify and stream: `motiond client "
        "pose ... --identify`",
        file=sys.stderr,
    )
    return 0


def _status(args: argparse.Namespace) -> int:
    with _client(args) as client:
        s = client.status()
    loop = s.get("loop", {})
    pose = s.get("pose", [0.0] * 6)
    text = "\n".join(
        [
            f"mode {s.get('mode')}  isolation {'on' if s.get('isolation') else 'off'}  "
            f"trips {', '.join(s.get('trips', [])) or '-'}",
            f"pose x y z {pose[0]:+.4f} {pose[1]:+.4f} {pose[2]:+.4f} m  "
            f"roll pitch yaw {_deg(pose[3:])} deg",
            f"supply {s.get('supply_pressure', 0.0) / 1e6:.2f} MPa  "
            f"fluid {s.get('fluid_temperature_c', 0.0):.1f} °C  cond(J) {_number(s.get('condition'))}",
            f"loop {loop.get('rate_hz')} Hz  period error p99 "
            f"{(loop.get('period_error_p99_s') or 0.0) * 1e6:.0f} us  compute p50 "
            f"{(loop.get('compute_p50_s') or 0.0) * 1e6:.0f} us  overruns {loop.get('overruns')}",
            _load_text(s.get("identification", {})),
            f"clients {', '.join(s.get('bridge', {}).get('clients', [])) or '-'}  "
            f"holder {s.get('bridge', {}).get('authority', {}).get('holder') or '-'}  "
            f"denied {s.get('bridge', {}).get('denied_commands', 0)} commands, "
            f"{s.get('bridge', {}).get('denied_requests', 0)} requests",
        ]
    )
    emit(args, s, text)
    return 0


def _watch(args: argparse.Namespace) -> int:
    if not args.rate > 0.0:
        raise CommandError(f"--rate: expected a positive number of Hz, got {args.rate:g}")
    interval = 1.0 / args.rate
    lock = threading.Lock()
    last = [-math.inf]
    closed = threading.Event()  # the reader of stdout has gone (`| head -1`)

    def on_state(state: dict[str, Any]) -> None:
        if closed.is_set():
            return
        now = time.monotonic()
        with lock:
            if now - last[0] < interval:
                return
            last[0] = now
        p = state.get("pose") or [0.0] * 6
        text = (
            f"t {state.get('t', 0.0):9.3f} s  {state.get('mode', '?'):8s} "
            f"x y z {p[0]:+.4f} {p[1]:+.4f} {p[2]:+.4f} m  rpy {_deg(p[3:])} deg  "
            f"supply {(state.get('supply_pressure') or 0.0) / 1e6:.2f} MPa"
        )
        try:
            emit(args, state, text)
            sys.stdout.flush()
        except BrokenPipeError:
            closed.set()

    def on_event(event: dict[str, Any]) -> None:
        if closed.is_set():
            return
        try:
            _print_event(args, event)
            sys.stdout.flush()
        except BrokenPipeError:
            closed.set()

    with _client(args) as client:
        client.subscribe_state(on_state)
        client.subscribe_events(on_event)
        done = _until(args.duration)
        try:
            while not done() and not closed.is_set():
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
    if closed.is_set():
        raise BrokenPipeError  # the command line ends quietly (motiond.cli)
    return 0


def _value(text: str) -> Any:
    """A KEY=VALUE value: JSON when it parses (numbers, true, lists), else the string."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def _record(args: argparse.Namespace) -> int:
    with _client(args) as client:
        reply = client.call("srv/record")
    emit(
        args,
        reply,
        f"record: {reply.get('path')} ({reply.get('seconds', 0.0):.1f} s; the daemon writes it "
        "in the background)",
    )
    return 0


def _fault(args: argparse.Namespace) -> int:
    params: dict[str, Any] = {}
    for item in args.params:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise CommandError(f"fault parameter {item!r}: expected KEY=VALUE")
        params[key] = _value(value)
    if "fault" in params:
        raise CommandError("fault parameter 'fault': the name is given as NAME")
    with _client(args) as client:
        reply = client.inject_fault(args.name, **params)
    emit(args, reply, f"fault {args.name}: injected")
    return 0


def _clear(args: argparse.Namespace) -> int:
    with _client(args) as client:
        reply = client.clear_faults()
    emit(args, reply, "faults cleared")
    return 0


def _connection(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        help="the daemon's Zenoh endpoint (default: the config's zenoh.listen)",
    )
    parser.add_argument("--prefix", help="the daemon's key prefix (default: zenoh.prefix)")
    return parser


def register(sub: Any) -> None:
    """Add the ``client`` group."""
    group: argparse.ArgumentParser = sub.add_parser(
        "client", help="talk to a running daemon over Zenoh", description=__doc__.splitlines()[0]
    )
    inner = group.add_subparsers(dest="client_command", metavar="ACTION", required=True)

    engage = _connection(
        add_command(inner, "engage", _engage, "engage as --name and keep the client alive")
    )
    engage.add_argument(
        "--name", required=True, help="client name the daemon watches (liveliness token)"
    )
    engage.add_argument("--duration", type=float, metavar="S", help="stay engaged S s")
    engage.add_argument(
        "--identify", action="store_true", help="run the load identification maneuver at neutral"
    )

    pose = _connection(
        add_command(inner, "pose", _pose, "engage as --name, stream a pose (m, deg) until Ctrl-C")
    )
    pose.add_argument(
        "pose", nargs="*", metavar="POSE", help="X Y Z ROLL PITCH YAW (m, deg), neutral-relative"
    )
    pose.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="default 50")
    pose.add_argument(
        "--sine",
        nargs=3,
        metavar=("AXIS", "AMP", "FREQ"),
        help="add AMP (m or deg) sin(2 pi FREQ t) on AXIS (x y z roll pitch yaw)",
    )
    pose.add_argument(
        "--name", required=True, help="client name to engage as (the command key names it)"
    )
    pose.add_argument("--duration", type=float, metavar="S", help="stop after S s")
    pose.add_argument(
        "--identify",
        action="store_true",
        help="identify the load at neutral first (the stream is not executed meanwhile)",
    )
    identify = _connection(
        add_command(
            inner, "identify", _identify, "engage as --name, identify the load, print the estimate"
        )
    )
    identify.add_argument("--name", required=True, help="client name to engage as")
    identify.add_argument(
        "--timeout", type=float, default=IDENTIFY_WAIT, metavar="S", help="default 60"
    )

    for action, text in (
        ("park", "park (boarding pose), then safe"),
        ("stop", "stop in place (holding)"),
        ("reset", "clear latched trips"),
    ):
        _connection(add_command(inner, action, _simple(action), text))
    _connection(add_command(inner, "status", _status, "print the daemon's state"))
    watch = _connection(add_command(inner, "watch", _watch, "print state and events until Ctrl-C"))
    watch.add_argument("--rate", type=float, default=5.0, metavar="HZ", help="state lines/s")
    watch.add_argument("--duration", type=float, metavar="S", help="stop after S s")
    _connection(add_command(inner, "record", _record, "write a flight recording (MCAP) now"))
    fault = _connection(add_command(inner, "fault", _fault, "inject a simulated-plant fault"))
    fault.add_argument("name", metavar="NAME")
    fault.add_argument("params", nargs="*", metavar="KEY=VALUE")
    _connection(add_command(inner, "clear", _clear, "clear the simulated plant's faults"))
