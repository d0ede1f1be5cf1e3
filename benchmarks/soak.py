"""Soak: the embedded default with one 100 Hz client for N minutes, timing trips counted (target 0).

``motiond run`` on the built-in default config (no ``--config``: what a new user runs), one
client process (this one) engages and streams a slow multi-axis sine with velocities at
100 Hz, as a desktop cueing client would, for ``--minutes``. Every trip, ``isolation_lost``,
stale stream or lost client is counted from the daemon's events; after a trip the client
resets and engages again, so one trip does not end the soak. Printed: the config run, the
minutes streamed, the counts by kind, the loop's overruns and period-error p99, and the
client's own send jitter (the 2-core machine is shared, so a late send shows here).

    python benchmarks/soak.py [--minutes 10] [--config FILE]

Run by hand, never in CI (it takes as long as asked).
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _configs import describe_config
from _daemon import DaemonProcess
from latency import come_to_rest, stop_daemon

from motiond.edge.client import Client, ClientError

STREAM_RATE = 100.0  # Hz
#: (pose index, amplitude SI, frequency Hz): well inside Table 1.2 on every axis
MOTION = ((0, 0.05, 0.3), (2, 0.04, 0.5), (5, math.radians(5.0), 0.2))


def engage(c: Client, timeout: float = 30.0) -> bool:
    """Reset (a latched trip) and engage as ``soak``; True once ``engaged``."""
    try:
        if c.status().get("trips"):
            c.reset()
        c.engage("soak")
    except Exception as exc:
        print(f"engage: {exc}", file=sys.stderr)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if c.status().get("mode") == "engaged":
            return True
        time.sleep(0.1)
    return False


def minute(c: Client, last: dict[str, float]) -> str:
    """The loop since the last call (``last``: the time and overrun count then, updated): the
    overruns against the deadlines in between, and the compute p50 and period error p99 of
    the last 10 s (the state's ``loop``)."""
    try:
        loop = c.status().get("loop") or {}
    except ClientError as exc:
        return f"loop: no status ({str(exc)[:40]})"
    now, overruns = time.monotonic(), float(loop.get("overruns", 0))
    deadlines = (now - last.get("t", now)) * float(loop.get("rate_hz", 1000.0))
    new = overruns - last.get("overruns", 0.0)
    last["t"], last["overruns"] = now, overruns
    share = f" ({new / deadlines:.1%})" if deadlines > 0 else ""
    return (
        f"overruns {new:.0f} of {deadlines:.0f} deadlines{share}, compute p50 "
        f"{loop.get('compute_p50_s', 0.0) * 1e6:.0f} us, period error p99 "
        f"{loop.get('period_error_p99_s', 0.0) * 1e6:.0f} us (last 10 s)"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="minutes streamed")
    parser.add_argument("--config", type=Path, default=None, help="default: the embedded one")
    args = parser.parse_args()
    print(f"soak: config {describe_config(args.config)}", flush=True)
    events: list[dict[str, Any]] = []
    modes: collections.Counter[str] = collections.Counter()
    send_late: list[float] = []
    engages = 0
    errors: collections.Counter[str] = collections.Counter()
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmpdir:
        d = DaemonProcess(args.config, Path(tmpdir) / "soak.log")
        summary: dict[str, Any] = {}
        streamed = 0.0
        try:
            with Client(d.endpoint) as c:
                c.subscribe_events(events.append)
                c.subscribe_state(lambda s: modes.update([str(s.get("mode"))]))
                if not engage(c):
                    print("the first engage failed", file=sys.stderr)
                engages += 1
                start = time.monotonic()
                end = start + args.minutes * 60.0
                next_t = start
                pose = [0.0] * 6
                velocity = [0.0] * 6
                last_report = start
                last_loop: dict[str, float] = {"t": start}
                while True:
                    now = time.monotonic()
                    stamp = time.time()  # the time the pose is for, on the stamps' clock
                    if now >= end:
                        break
                    send_late.append(now - next_t)
                    t = now - start
                    for i, amp, f in MOTION:
                        w = 2.0 * math.pi * f
                        pose[i] = amp * math.sin(w * t)
                        velocity[i] = amp * w * math.cos(w * t)
                    try:
                        c.send_pose(pose, velocity, stamp=stamp)
                    except ClientError as exc:  # e.g. not engaged right after a trip
                        errors[f"send: {str(exc)[:60]}"] += 1
                    next_t += 1.0 / STREAM_RATE
                    if next_t < now - 0.5:  # a long stall: do not send a burst to catch up
                        next_t = now
                    if now - last_report > 60.0:
                        last_report = now
                        n = sum(1 for e in events if e.get("kind") == "trip")
                        print(f"  {t / 60:.1f} min: trips {n}, {minute(c, last_loop)}", flush=True)
                    if modes and now - start > 1.0 and int(t * STREAM_RATE) % 100 == 0:
                        try:
                            st = c.status()
                        except ClientError as exc:  # "loop not responding": a stall, counted
                            errors[f"status: {str(exc)[:40]}"] += 1
                            st = {}
                        if st.get("mode") in ("fault", "safe", "holding"):
                            come_to_rest(c, 0.3)
                            engages += 1
                            engage(c)
                    delay = next_t - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                streamed = time.monotonic() - start
                come_to_rest(c)
        finally:
            summary = stop_daemon(d, "soak")
    kinds: collections.Counter[str] = collections.Counter()
    for e in events:
        kind = str(e.get("kind"))
        if kind == "trip":
            kinds[f"trip {e.get('name')}"] += 1
        elif kind in ("client_lost", "warning"):
            kinds[f"{kind}: {e.get('reason')}"] += 1
        elif kind == "mode" and e.get("to") == "holding":
            kinds[f"holding: {e.get('reason')}"] += 1
    trips = sum(v for k, v in kinds.items() if k.startswith("trip "))
    late = np.array(send_late) if send_late else np.zeros(1)
    print(f"soak: {streamed / 60:.1f} min streamed at {STREAM_RATE:g} Hz, engages {engages}")
    print(f"soak: trips {trips} (target 0)")
    for k, v in sorted(kinds.items()):
        print(f"  {v:5d}  {k}")
    print(
        f"soak: loop overruns {summary.get('overruns')} / {summary.get('cycles')} cycles, "
        f"period error p99 {summary.get('period_error_p99_s', math.nan) * 1e6:.0f} us, "
        f"p99.9 {summary.get('period_error_p999_s', math.nan) * 1e6:.0f} us (last 70 s)"
    )
    print(
        f"soak: client send lateness p50 {np.percentile(late, 50) * 1e3:.2f} ms, "
        f"p99 {np.percentile(late, 99) * 1e3:.2f} ms, max {late.max() * 1e3:.1f} ms"
    )
    print(f"soak: states seen by mode {dict(modes)}")
    print(f"soak: client errors {dict(errors) or 0}")
    print(
        "soak: load average (1, 5, 15 min) at start "
        + ", ".join(f"{v:.1f}" for v in load_start)
        + ", at end "
        + ", ".join(f"{v:.1f}" for v in os.getloadavg())
    )
    return 0 if trips == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
