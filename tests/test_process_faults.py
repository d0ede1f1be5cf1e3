"""The process-level rows of the fault battery (issue #7 item 5; docs/safety.md, test id PF).

The plant runs in its own process (``motiond sim daq``, the simulated CAN DAQ), so it keeps
running while the process under test is stopped or killed; the daemon (``motiond run``, the
``can`` driver) starts its watchdog and bridge processes. Each row stops (SIGSTOP) or kills
(SIGKILL) one of them while the platform is engaged and streamed, and observes the valves on
the bench bus itself: a python-can handle of the test's own decodes every DAQ_Sample
(``DAQ_IsolationEnergised``, ``DAQ_DeadmanDropped``, ``DAQ_CommandTimeout``, the six lengths),
CTL_SpoolCommand and WDG_IsolationEnable frame with cantools. Each row checks its reaction,
its deadline, and that nothing unsafe happened: every spool command on the bus finite and
within ±1, every measured length within the stroke.

Timing: tests/configs/hil.yaml's widened profile (heartbeat 500 ms, DAQ dead-man 1000 ms),
with ``timing.output_timeout`` widened from 500 ms to 1500 ms here so that the DAQ's own
command timeout cannot be what drops the valves when the controller stops (the watchdog must).
Deadlines are the profile's figure plus :data:`MARGIN` for this VM's stalls and for the
capture's receive lag (the test's clock is the capture's receive time); the measured
reactions are printed.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import time
from collections.abc import Iterator
from typing import Any

import pytest
from _processes import COMMAND, ENABLE, SAMPLE, Bench, Capture, engage, pid_gone, recover
from test_daemon import Streamer, mode_of, wait_for

from motiond.config import load_config
from motiond.edge.client import Client, ClientError

pytestmark = pytest.mark.timeout(300)

#: the widened test profile (tests/configs/hil.yaml) plus this file's output timeout
OVERRIDES: dict[str, Any] = {"timing": {"output_timeout": 1.5}}
#: s added to every deadline: the VM's stalls (load 8-10) and the capture's receive lag
MARGIN = 0.3
#: the pose streamed when a row injects (m, rad): off neutral, so a move would show
POSE = [0.02, -0.01, 0.03, 0.0, math.radians(1.0), 0.0]
#: m: how far a leg may move while the valves are off and nobody engaged
HELD = 0.002

#: trips this VM's stalls can cause on an idle daemon (the widened bus checks)
STALL_TRIPS = {"bad_frame", "transducer_stale", "sample_stamp", "output_stale"}

REACTIONS: dict[str, float] = {}


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bench]:
    b = Bench(tmp_path_factory.mktemp("pf"), OVERRIDES)
    try:
        yield b
    finally:
        b.close()
        if REACTIONS:
            print("\nprocess-level reactions (s):", REACTIONS)


def restart(bench: Bench) -> None:
    """End the daemon (SIGTERM, or whatever is left of it) and start a fresh one."""
    kids = list(bench.children().values())
    if bench.daemon.poll() is None:
        bench.daemon.send_signal(signal.SIGTERM)
    bench.daemon.wait(timeout=60)
    wait_for(lambda: all(pid_gone(p) for p in kids), 20.0, "the daemon's helpers to exit")
    bench.start_daemon()


@pytest.fixture
def fresh(bench: Bench) -> Bench:
    """The bench with a daemon whose watchdog and bridge both run (restarted if a row took
    one away)."""
    alive = bench.daemon.poll() is None and set(bench.children()) == {"watchdog", "bridge"}
    if not alive:
        restart(bench)
    return bench


def limits(bench: Bench) -> tuple[float, float]:
    cfg = load_config(bench.config)
    return cfg.actuators.length_min, cfg.actuators.length_max


def timing(bench: Bench) -> Any:
    return load_config(bench.config).timing


def check_safe(bench: Bench, cap: Capture, t0: float, t1: float = math.inf) -> None:
    """Nothing unsafe on the bus in ``[t0, t1]``: spool commands finite and within ±1, every
    length within the stroke (± 1 mm), and frames of both kinds were seen."""
    lo, hi = limits(bench)
    commands = cap.decoded(COMMAND, t0, t1)
    samples = cap.decoded(SAMPLE, t0, t1)
    assert commands and samples, (len(commands), len(samples))
    for _, sig in commands:
        spools = [sig[f"CTL_Spool{k}"] for k in range(1, 7)]
        assert all(-1.0 <= s <= 1.0 for s in spools), spools  # NaN fails here too
    for _, sig in samples:
        lengths = [sig[f"DAQ_Length{k}"] for k in range(1, 7)]
        assert all(lo - 1e-3 <= x <= hi + 1e-3 for x in lengths), lengths


def lengths_at(cap: Capture, t0: float, t1: float) -> list[list[float]]:
    return [[sig[f"DAQ_Length{k}"] for k in range(1, 7)] for _, sig in cap.decoded(SAMPLE, t0, t1)]


#: the lock has settled when no length spans more than this (m) over SETTLE_WINDOW (s)
SETTLE_SPREAD = 5e-5
SETTLE_WINDOW = 0.3


def lock_settled(cap: Capture) -> bool:
    """The last SETTLE_WINDOW of samples (at least 10) span at most SETTLE_SPREAD per leg."""
    now = time.monotonic()
    rows = lengths_at(cap, now - SETTLE_WINDOW, now)
    return len(rows) >= 10 and all(
        max(leg) - min(leg) <= SETTLE_SPREAD for leg in zip(*rows, strict=True)
    )


@contextlib.contextmanager
def streamed(c: Client, cap: Capture, attempts: int = 4) -> Iterator[None]:
    """Engage, stream :data:`POSE` until the platform is there and the bus shows the valves
    energised; the stream runs until the block ends. A trip on the way (this VM stalls past
    the widened profile at times), or a hold or park (the stream paused past its staleness), is
    reset and the whole taken again, at most ``attempts``."""
    last = ""
    for _ in range(attempts):
        # a previous row's park (or a lost client's) ends first: engage from safe or fault
        wait_for(lambda: _mode(c) in ("safe", "fault"), 60.0, "safe or fault")
        try:
            engage(c)
        except AssertionError as exc:  # tripped on the way, its own 3 times
            last = str(exc)
            continue
        streamer = _Stream(c, POSE).__enter__()
        try:

            def reached() -> bool:
                try:
                    status = c.status()
                except ClientError:  # "loop not responding": a VM stall, it may recover
                    return False
                if status["mode"] == "fault":
                    raise _TrippedError(str(status["trips"]))
                if status["mode"] in ("holding", "parking"):  # the stream paused past its
                    raise _TrippedError(f"mode {status['mode']}")  # staleness on the VM
                pose = status["pose"]
                return all(abs(p - q) < 0.003 for p, q in zip(pose, POSE, strict=True))

            try:
                wait_for(reached, 20.0, "the streamed pose")
                cap.wait_first(SAMPLE, "DAQ_IsolationEnergised", 1, time.monotonic(), 5.0)
                if mode_of(c) != "engaged":
                    raise _TrippedError(str(c.status()["trips"]))
            except _TrippedError as exc:
                last = str(exc)
                continue
            yield
            return
        finally:
            streamer.__exit__(None, None, None)
    raise AssertionError(f"tripped while engaging and streaming, {attempts} times: {last}")


class _Stream(Streamer):
    """:class:`Streamer` that goes on through a trip (the client not engaged for a while)."""

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            with contextlib.suppress(ClientError):
                self.client.send_pose(self.pose)
            next_t += self.period
            self._stop.wait(max(next_t - time.monotonic(), 0.0))


class _TrippedError(Exception):
    """The daemon tripped while :func:`streamed` was engaging."""


def _mode(c: Client) -> str | None:
    """The mode, or None while the daemon does not answer (a stall)."""
    try:
        return mode_of(c)
    except ClientError:
        return None


def log_events(bench: Bench, event: str) -> list[dict[str, Any]]:
    return [e for e in bench.events() if e.get("event") == event]


def wait_log(bench: Bench, predicate: Any, timeout: float, what: str) -> float:
    """Poll the daemon's log until an entry satisfies ``predicate``; the time it was seen."""
    wait_for(lambda: any(predicate(e) for e in bench.events()), timeout, what)
    return time.monotonic()


def test_controller_stopped_the_watchdog_drops_the_valves(fresh: Bench) -> None:
    """Engaged and streamed, SIGSTOP of the daemon: the watchdog sends enable 0 and the DAQ
    de-energises (its own command timeout not expired, no dead-man latch) within the
    heartbeat; after SIGCONT the daemon is in ``fault``; the bus stayed safe."""
    bench = fresh
    tm = timing(bench)
    with Client(bench.endpoint) as c, Capture(bench.options) as cap, streamed(c, cap):
        t0 = time.monotonic()
        os.kill(bench.daemon.pid, signal.SIGSTOP)
        try:
            t_off = cap.wait_first(SAMPLE, "DAQ_IsolationEnergised", 0, t0, 10.0)
            t_enable = cap.wait_first(ENABLE, "WDG_Enable", 0, t0, 5.0)
            time.sleep(0.1)
        finally:
            os.kill(bench.daemon.pid, signal.SIGCONT)
        sample = next(s for t, s in cap.decoded(SAMPLE, t_off) if t >= t_off)
        assert sample["DAQ_CommandTimeout"] == 0 and sample["DAQ_DeadmanDropped"] == 0, sample
        reaction = t_off - t0
        REACTIONS["controller SIGSTOP -> isolation"] = round(reaction, 3)
        assert reaction <= tm.heartbeat_timeout + MARGIN, reaction
        assert t_enable - t0 <= tm.heartbeat_timeout + MARGIN, t_enable - t0
        wait_for(lambda: _mode(c) == "fault", 10.0, "fault after SIGCONT")
        status = c.status()
        assert status["isolation"] is False
        assert {"watchdog_trip", "isolation_lost", "output_stale"} & set(status["trips"]), status
        check_safe(bench, cap, t0 - 1.0)
        recover(c)


def test_controller_killed_isolates_and_a_restart_comes_up_safe(fresh: Bench) -> None:
    """Engaged and streamed, SIGKILL of the daemon: the DAQ de-energises within the heartbeat,
    the helpers exit; once the locked platform has settled, a restarted daemon comes up
    ``safe`` with the valves off, and over 2 s without ``engage`` asks for no isolation and
    the measured lengths stay where the lock left them."""
    bench = fresh
    tm = timing(bench)
    with Capture(bench.options) as cap:
        with Client(bench.endpoint) as c, streamed(c, cap):
            kids = list(bench.children().values())
            t0 = time.monotonic()
            os.kill(bench.daemon.pid, signal.SIGKILL)
            t_off = cap.wait_first(SAMPLE, "DAQ_IsolationEnergised", 0, t0, 10.0)
        bench.daemon.wait(timeout=10)
        reaction = t_off - t0
        REACTIONS["controller SIGKILL -> isolation"] = round(reaction, 3)
        assert reaction <= tm.heartbeat_timeout + MARGIN, reaction
        wait_for(lambda: all(pid_gone(p) for p in kids), 20.0, "the helpers to exit")
        wait_for(lambda: lock_settled(cap), 10.0, "the locked platform to settle")
        t_locked = time.monotonic()
        locked = lengths_at(cap, t_locked - 0.2, t_locked)[-1]
        bench.start_daemon()
        t_up = time.monotonic()
        with Client(bench.endpoint) as c:
            status = c.status()
            assert status["isolation"] is False, status
            time.sleep(2.0)
            status = c.status()
        t_end = time.monotonic()
        entries = bench.events()
        startup = next(e for e in entries if "driver" in e)
        assert startup["mode"] == "safe", startup  # the startup line: up `safe`
        moves = [e["to"] for e in entries if e.get("event") == "mode"]
        assert not {"engaging", "engaged", "holding", "parking"} & set(moves), moves
        # a VM stall may trip the bus checks of the idle daemon (fault): still not moving
        assert status["mode"] == "safe" or set(status["trips"]) <= STALL_TRIPS, status
        requests = [s["CTL_IsolationRequest"] for _, s in cap.decoded(COMMAND, t_up, t_end)]
        assert requests and not any(requests), "the restarted daemon asked for isolation"
        energised = [s["DAQ_IsolationEnergised"] for _, s in cap.decoded(SAMPLE, t_locked)]
        assert not any(energised)
        moved = max(
            abs(x - y)
            for row in lengths_at(cap, t_locked, t_end)
            for x, y in zip(row, locked, strict=True)
        )
        assert moved <= HELD, moved
        check_safe(bench, cap, t0 - 1.0)


def _watchdog_row(bench: Bench, sig: signal.Signals) -> None:
    """Stop or kill the watchdog while engaged: the valves drop within the dead-man, the
    daemon goes to ``fault`` (``watchdog_lost``) and refuses ``engage`` and ``reset``."""
    tm = timing(bench)
    with Client(bench.endpoint) as c, Capture(bench.options) as cap:
        with streamed(c, cap):
            watchdog = bench.children()["watchdog"]
            t0 = time.monotonic()
            os.kill(watchdog, sig)
            try:
                t_off = cap.wait_first(SAMPLE, "DAQ_IsolationEnergised", 0, t0, 10.0)
                wait_for(lambda: _mode(c) == "fault", 10.0, "fault")
                refusals = []
                for _ in range(3):
                    with pytest.raises(ClientError) as reset_refused:
                        c.reset()
                    with pytest.raises(ClientError) as engage_refused:
                        c.engage("pf")
                    refusals += [str(reset_refused.value), str(engage_refused.value)]
                    time.sleep(0.2)
                # watchdog_lost latches when it trips with the valves on; when they dropped
                # first (the DAQ's dead-man, a stall's trip) it blocks engage and reset
                trips = c.status()["trips"]
                assert "watchdog_lost" in trips or all("watchdog" in r for r in refusals), (
                    trips,
                    refusals,
                )
                assert not any(
                    s["DAQ_IsolationEnergised"] for _, s in cap.decoded(SAMPLE, t_off + 0.01)
                )
            finally:
                if sig == signal.SIGSTOP:
                    os.kill(watchdog, signal.SIGCONT)
        reaction = t_off - t0
        REACTIONS[f"watchdog {sig.name} -> isolation"] = round(reaction, 3)
        sample = next(s for t, s in cap.decoded(SAMPLE, t_off) if t >= t_off)
        REACTIONS[f"watchdog {sig.name}: by the DAQ dead-man"] = sample["DAQ_DeadmanDropped"]
        assert reaction <= tm.deadman_timeout + MARGIN, reaction
        check_safe(bench, cap, t0 - 1.0)
        if sig == signal.SIGSTOP:  # a watchdog is back: the daemon can be reset and engaged
            recover(c, 20.0)
            with streamed(c, cap):
                assert c.status()["isolation"] is True


def test_watchdog_stopped_drops_the_valves_and_faults(fresh: Bench) -> None:
    """SIGSTOP of the watchdog while engaged: valves off within the dead-man, ``fault``
    (``watchdog_lost``), engage and reset refused; after SIGCONT reset and engage work."""
    _watchdog_row(fresh, signal.SIGSTOP)


def test_watchdog_killed_drops_the_valves_and_faults(fresh: Bench) -> None:
    """SIGKILL of the watchdog while engaged: valves off within the dead-man, ``fault``
    (``watchdog_lost``), engage and reset refused while no watchdog runs."""
    _watchdog_row(fresh, signal.SIGKILL)


def _bridge_row(bench: Bench, sig: signal.Signals) -> None:
    """Stop or kill the bridge while engaged and streamed: the daemon holds (valves still on),
    then parks, and ends ``safe``; its log has the reason."""
    tm = timing(bench)
    cfg = load_config(bench.config)
    with Capture(bench.options) as cap:
        with Client(bench.endpoint) as c, streamed(c, cap):
            bridge = bench.children()["bridge"]
            start = len(bench.events())
            t0 = time.monotonic()
            os.kill(bridge, sig)

            def new(pred: Any) -> Any:
                return lambda: any(pred(e) for e in bench.events()[start:])

            try:
                wait_for(new(lambda e: e.get("to") == "holding"), 10.0, "holding")
                t_hold = time.monotonic()
                wait_for(new(lambda e: e.get("to") == "parking"), 20.0, "parking")
                t_park = time.monotonic()
                assert any(
                    s["DAQ_IsolationEnergised"] for _, s in cap.decoded(SAMPLE, t_hold, t_park)
                ), "the valves dropped while holding"
                wait_for(new(lambda e: e.get("to") == "safe"), 90.0, "safe after the park")
            finally:
                if sig == signal.SIGSTOP:
                    os.kill(bridge, signal.SIGCONT)
        REACTIONS[f"bridge {sig.name} -> holding"] = round(t_hold - t0, 3)
        REACTIONS[f"bridge {sig.name} -> parking"] = round(t_park - t0, 3)
        entries = bench.events()[start:]
        if sig == signal.SIGKILL:
            lost = [e for e in entries if "helper_lost" in str(e.get("name", ""))]
            assert lost, entries[-10:]
            deadline = 10 / cfg.loop.rate_hz + tm.heartbeat_timeout  # 10 cycles, then a poll
        else:
            assert any("stale" in str(e.get("reason", "")) for e in entries), entries[-10:]
            deadline = cfg.limits.command_stale_time
        assert t_hold - t0 <= deadline + 1.0, t_hold - t0  # + the log poll and the VM's stalls
        assert t_park - t_hold >= cfg.limits.holding_time - 0.5, t_park - t_hold
        assert not any(e.get("event") == "trip" for e in entries), entries
        check_safe(bench, cap, t0 - 1.0)
    if sig == signal.SIGSTOP:  # the bridge runs again: reachable, safe
        with Client(bench.endpoint) as c:
            wait_for(lambda: _mode(c) == "safe", 20.0, "reachable and safe")


def test_bridge_stopped_holds_then_parks(fresh: Bench) -> None:
    """SIGSTOP of the bridge while engaged: the command stream goes stale, hold (valves on),
    park, safe; no trip; after SIGCONT the daemon answers again."""
    _bridge_row(fresh, signal.SIGSTOP)


def test_bridge_killed_holds_then_parks(fresh: Bench) -> None:
    """SIGKILL of the bridge while engaged: ``helper_lost`` in the log, hold (valves on),
    park, safe; no trip."""
    _bridge_row(fresh, signal.SIGKILL)
