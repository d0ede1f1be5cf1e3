"""The flight recorder: ring, MCAP files and their schemas, trips in lockstep, the CLI, the daemon."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jsonschema
import numpy as np
import pytest
import yaml

from motiond.config import load_config
from motiond.controller import ControllerState
from motiond.edge.client import Client
from motiond.edge.protocol import STATE_FIELDS, Event, LoadSnapshot, load_to_dict
from motiond.identification import FRICTION_STATUSES
from motiond.lockstep import Lockstep
from motiond.recorder import (
    EVENTS_TOPIC,
    FIELD_NAMES,
    FIELDS,
    LOG_TOPIC,
    MODE_NAMES,
    STATE_TOPIC,
    VECTOR_FIELDS,
    FlightRecorder,
    StateRing,
    event_schema,
    log_schema,
    read_info,
    read_states,
    state_arrays,
    state_schema,
    write_atomic,
)
from safety.modes import Mode

ROOT = Path(__file__).resolve().parents[1]


class FakeController:
    """What the recorder reads from a controller, set from a cycle number ``k``."""

    def __init__(self) -> None:
        self.state = ControllerState()
        self.modes = SimpleNamespace(mode=Mode.SAFE, latched={})
        self.active_trips: list[Any] = []

    def set_cycle(self, k: int) -> None:
        st = self.state
        base = np.arange(6, dtype=np.float64)
        for j, name in enumerate(VECTOR_FIELDS):
            getattr(st, name)[:] = k + 0.01 * j + 0.001 * base
        st.pressure_diff[2] = math.nan if k % 7 == 3 else st.pressure_diff[2]
        st.supply_pressure = 1.3e7 + k
        st.fluid_temperature_c = 40.0 + 0.5 * k
        st.isolation = k % 2 == 0
        st.fk_iterations = k % 5
        st.fk_residual = math.inf if k % 11 == 4 else 1e-9 * k
        st.condition = 7.0 + k
        self.modes.mode = list(Mode)[k % len(Mode)]
        self.modes.latched = {"chicken_switch": None, "fk_failure": None} if k % 3 == 0 else {}
        self.active_trips = [SimpleNamespace(name="a_rule_added_later")] if k % 4 == 0 else []
        st.identification_status = "rejected: excitation too low" if k % 2 else "applied"
        st.identification_reason_code = 4 if k % 2 else 0
        st.identification_reason_value = 3162.0 if k % 2 else math.nan
        st.identified_mass = 250.0 + k
        st.identified_mass_std = 0.5
        st.identified_com[:] = [0.1, -0.01, 0.001 * k]
        st.identified_com_std[:] = 0.002
        st.identified_inertia[:] = [30.0, 31.0, 40.0 + k]
        st.identified_inertia_std[:] = 0.1
        st.identified_friction = 300.0 - k
        st.identified_friction_std = 3162.0 if k % 2 else 5.0
        st.identification_residual = 40.0
        st.applied_mass = 350.0
        st.applied_com[:] = [0.1, 0.0, 0.0]
        st.applied_inertia[:] = [31.0, 32.0, 41.0]
        st.identification_maneuver = k % 5 == 0
        st.identification_friction_status = FRICTION_STATUSES[k % 3]
        st.identification_leg_speed[:] = 0.001 * k + 0.01 * base
        st.identification_leg_stroke[:] = 0.0001 * k + 0.001 * base


def expected_row(k: int) -> dict[str, Any]:
    """The message the recorder should write for cycle ``k`` of FakeController (t = k/100)."""
    c = FakeController()
    c.set_cycle(k)
    st = c.state
    row: dict[str, Any] = {name: getattr(st, name).tolist() for name in VECTOR_FIELDS}
    row["pressure_diff"] = [None if math.isnan(v) else v for v in row["pressure_diff"]]
    row.update(
        t=k / 100.0,
        stamp=1.7e9 + k / 100.0,
        seq=k,
        mode=c.modes.mode.value,
        supply_pressure=st.supply_pressure,
        fluid_temperature_c=st.fluid_temperature_c,
        isolation=st.isolation,
        trips=["chicken_switch", "fk_failure"] if k % 3 == 0 else [],
        active_trips=["other"] if k % 4 == 0 else [],
        fk_iterations=st.fk_iterations,
        fk_residual=None if math.isinf(st.fk_residual) else st.fk_residual,
        condition=st.condition,
        overran=k % 13 == 0,
    )
    row["identification"] = load_to_dict(
        LoadSnapshot(
            status=st.identification_status.partition(":")[0],
            reason_code=st.identification_reason_code,
            reason_value=st.identification_reason_value,
            mass=st.identified_mass,
            mass_std=st.identified_mass_std,
            com=st.identified_com,
            com_std=st.identified_com_std,
            inertia=st.identified_inertia,
            inertia_std=st.identified_inertia_std,
            friction=st.identified_friction,
            friction_std=st.identified_friction_std,
            residual=st.identification_residual,
            applied_mass=st.applied_mass,
            applied_com=st.applied_com,
            applied_inertia=st.applied_inertia,
            maneuver=st.identification_maneuver,
            friction_status=st.identification_friction_status,
            leg_speed=st.identification_leg_speed,
            leg_stroke=st.identification_leg_stroke,
        )
    )
    return row


def feed(recorder: FlightRecorder, cycles: range) -> FakeController:
    c = FakeController()
    for k in cycles:
        c.set_cycle(k)
        recorder.capture(k / 100.0, 1.7e9 + k / 100.0, c, k % 13 == 0)  # type: ignore[arg-type]
    return c


def test_ring_wrap_keeps_exactly_the_last_cycles_in_order(tmp_path: Path) -> None:
    """Refuses a request before any cycle; captures 1000 cycles into a recorder keeping 0.5 s
    at 100 Hz (the ring wraps 4 times), requests a recording and compares its states with the
    last 50 captured cycles."""
    rec = FlightRecorder(100.0, 0.5, tmp_path)
    assert rec.ring.capacity < 1000
    empty = rec.request()
    assert empty["ok"] is False and "no cycles" in empty["error"]
    feed(rec, range(1000))
    reply = rec.request()
    assert reply["ok"] and reply["cycles"] == 50
    assert rec.failures == []
    assert rec.written == [Path(reply["path"])]
    states = read_states(reply["path"])
    assert [s["seq"] for s in states] == list(range(950, 1000))
    for s in states:
        assert s == expected_row(s["seq"])


def test_ring_reports_rows_the_writer_may_have_lost() -> None:
    """Asks a full ring for all its rows: the one the loop could be writing is dropped and
    counted, the rest come back in order."""
    ring = StateRing(10)
    c = FakeController()
    for k in range(25):
        c.set_cycle(k)
        ring.capture(float(k), float(k), c, False)  # type: ignore[arg-type]
    rows = ring.copy_rows(15, 25)
    assert rows.lost == 1
    assert rows.first == 16
    assert rows.columns["seq"].tolist() == list(range(16, 25))
    assert rows.columns["t"].tolist() == [float(k) for k in range(16, 25)]
    assert ring.copy_rows(20, 25).lost == 0


class ListLog:
    """A structlog-like logger that keeps its lines."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str, dict[str, Any]]] = []

    def __getattr__(self, level: str) -> Any:
        return lambda event, **kw: self.lines.append((level, event, kw))


def test_writer_process_reads_the_shared_ring_and_a_lost_one_is_replaced(tmp_path: Path) -> None:
    """Starts the recorder with its writer process, records twice (the second time after
    killing the process: written by the recorder's thread instead, with a warning), checks
    both files against the captured cycles, and that close() removes the shared memory."""
    log = ListLog()
    rec = FlightRecorder(100.0, 0.3, tmp_path, log=log)
    feed(rec, range(100))
    rec.start()
    try:
        name = rec.ring.name
        assert name is not None and Path("/dev/shm", name).exists()
        feed(rec, range(100, 400))
        first = rec.request()
        assert rec.flush(60.0) and rec.failures == []
        assert [s["seq"] for s in read_states(first["path"])] == list(range(370, 400))
        writer = rec._writer
        assert writer is not None
        writer.process.kill()
        writer.process.join(10.0)
        feed(rec, range(400, 450))
        second = rec.request()
        assert rec.flush(60.0) and rec.failures == []
        states = read_states(second["path"])
        assert [s["seq"] for s in states] == list(range(420, 450))
        assert states[-1] == expected_row(449)
        assert any(
            level == "warning" and "writer process lost" in kw["reason"]
            for level, _e, kw in log.lines
        )
        assert sum(event == "recording written" for _l, event, _k in log.lines) == 2
    finally:
        rec.close()
    assert not Path("/dev/shm", name).exists()
    assert rec.ring.name is None
    feed(rec, range(450, 460))  # still capturing, in private memory
    assert rec.ring.count == 460


def test_trips_write_after_their_window_join_it_and_can_be_switched_off(tmp_path: Path) -> None:
    """Two trips 0.1 s apart with after_trip 0.3 s at 100 Hz give one file named after both,
    written 30 cycles after the first and ending there; after_trip 0 writes at once; with
    on_trip off a trip writes nothing."""
    rec = FlightRecorder(100.0, 0.5, tmp_path / "a", after_trip=0.3)
    feed(rec, range(100))
    rec.event(Event(0.99, "trip", "chicken switch", {"name": "chicken_switch"}))
    feed(rec, range(100, 110))
    rec.event(Event(1.09, "trip", "fk", {"name": "fk_failure"}))
    feed(rec, range(110, 129))
    assert rec.written == []
    feed(rec, range(129, 131))
    [path] = rec.written
    assert path.name.endswith("-trip-chicken_switch+fk_failure.mcap")
    states = read_states(path)
    assert [s["seq"] for s in states] == list(range(50, 130))
    info = read_info(path)
    assert [e["values"]["name"] for e in info.trips] == ["chicken_switch", "fk_failure"]

    at_once = FlightRecorder(100.0, 0.5, tmp_path / "b", after_trip=0.0)
    feed(at_once, range(60))
    at_once.event(Event(0.59, "trip", "chicken switch", {"name": "chicken_switch"}))
    [path] = at_once.written
    assert read_states(path)[-1]["seq"] == 59

    off = FlightRecorder(100.0, 0.5, tmp_path / "c", on_trip=False, after_trip=0.0)
    feed(off, range(60))
    off.event(Event(0.59, "trip", "chicken switch", {"name": "chicken_switch"}))
    feed(off, range(60, 200))
    assert off.written == [] and not (tmp_path / "c").exists()
    assert [e.kind for e in off.events] == ["trip"]


def test_mcap_decodes_with_every_field_and_the_captured_values(tmp_path: Path) -> None:
    """Writes 30 cycles (with NaN and inf among the inputs) and events, reads the file back
    with the mcap reader and compares every field of every state, and the events."""
    rec = FlightRecorder(100.0, 10.0, tmp_path, config={"loop": {"rate_hz": 100.0}})
    feed(rec, range(30))
    rec.event(Event(0.05, "mode", "engage requested", {"from": "safe", "to": "engaging"}))
    rec.event(Event(0.2, "warning", "filter", {"name": "pressure_filter"}))
    path = Path(rec.request()["path"])
    info = read_info(path)
    assert info.channels == {STATE_TOPIC: 30, EVENTS_TOPIC: 2, LOG_TOPIC: 2}
    assert info.schemas[STATE_TOPIC] == "motiond.State"
    assert info.schemas[LOG_TOPIC] == "foxglove.Log"
    assert info.start_ns == round((1.7e9 + 0.0) * 1e9)
    assert info.end_ns == round((1.7e9 + 0.29) * 1e9)
    assert [e["reason"] for e in info.events] == ["engage requested", "filter"]
    assert info.events[0]["values"] == {"from": "safe", "to": "engaging"}
    meta = info.metadata["motiond.recording"]
    assert meta["cause"] == "request" and meta["cycles"] == "30" and meta["lost_cycles"] == "0"
    assert json.loads(info.metadata["motiond.config"]["json"]) == {"loop": {"rate_hz": 100.0}}
    states = read_states(path)
    assert len(states) == 30
    for k, s in enumerate(states):
        assert list(s) == [*FIELD_NAMES, "identification"]
        assert s == expected_row(k)
    arrays = state_arrays(states)
    assert math.isnan(arrays["pressure_diff"][3, 2])
    assert arrays["pose"].shape == (30, 6)
    assert list(arrays["mode"][:6]) == list(MODE_NAMES)


def _foxglove_readable(schema: dict[str, Any], where: str = "") -> None:
    """The constraints of Foxglove's JSON-schema reader: objects with properties, one type
    (a string) per field, array items of one type."""
    assert schema.get("type") == "object", where
    assert isinstance(schema.get("properties"), dict), where
    for name, sub in schema["properties"].items():
        kind = sub.get("type")
        assert isinstance(kind, str) and kind != "null", f"{where}.{name}: {kind!r}"
        if kind == "object":
            _foxglove_readable(sub, f"{where}.{name}")
        if kind == "array":
            item = sub["items"].get("type")
            assert isinstance(item, str) and item != "null", f"{where}.{name}[]: {item!r}"


def test_json_schemas_validate_the_messages_and_suit_foxglove(tmp_path: Path) -> None:
    """Validates every message of a recording without non-finite values against its channel's
    JSON schema, checks that a wrong type is refused, that the schema covers every field of the
    published state object, and that the schemas use only what Foxglove's reader accepts."""
    rec = FlightRecorder(100.0, 10.0, tmp_path)
    c = FakeController()
    for k in range(40):
        c.set_cycle(k)
        c.state.pressure_diff[:] = -6.5e6
        c.state.fk_residual = 1e-9
        rec.capture(k / 100.0, 1.7e9 + k / 100.0, c, False)  # type: ignore[arg-type]
    rec.event(Event(0.1, "trip", "chicken switch [1] pressed", {"name": "chicken_switch"}))
    path = rec.request()["path"]
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        validators = {
            ch.topic: jsonschema.Draft202012Validator(
                json.loads(summary.schemas[ch.schema_id].data)
            )
            for ch in summary.channels.values()
        }
        counts: dict[str, int] = {}
        for _schema, channel, message in reader.iter_messages():
            data = json.loads(message.data)
            validators[channel.topic].validate(data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {STATE_TOPIC: 40, EVENTS_TOPIC: 1, LOG_TOPIC: 1}
    good = read_states(path)[0]
    for name, bad in (("pose", [0.0] * 5), ("mode", "flying"), ("isolation", 1), ("seq", 1.5)):
        with pytest.raises(jsonschema.ValidationError):
            validators[STATE_TOPIC].validate({**good, name: bad})
    with pytest.raises(jsonschema.ValidationError):
        validators[STATE_TOPIC].validate({k: v for k, v in good.items() if k != "trips"})
    with pytest.raises(jsonschema.ValidationError):
        validators[STATE_TOPIC].validate(
            {**good, "identification": {**good["identification"], "mass": "heavy"}}
        )
    schema = state_schema()
    assert set(schema["required"]) == {f.name for f in FIELDS} | {"identification"}
    # every field of the state object but the loop's figures
    assert set(STATE_FIELDS) - {"loop"} <= set(schema["properties"])
    assert set(schema["properties"]["identification"]["properties"]) == set(good["identification"])
    assert all(schema["properties"][f.name]["description"] for f in FIELDS)
    for s in (schema, event_schema(), log_schema()):
        _foxglove_readable(s)


def test_a_failing_writer_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Injects a failure in the middle of the MCAP writer: no recording, no temp file, the
    failure is reported; a file already at the path is left as it was."""
    import motiond.recorder as recorder_module

    def broken(stream: Any, *args: Any, **kwargs: Any) -> None:
        stream.write(b"\x89MCAP0\r\n partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(recorder_module, "write_mcap", broken)
    rec = FlightRecorder(100.0, 1.0, tmp_path)
    feed(rec, range(20))
    reply = rec.request()
    assert reply["ok"]
    assert not Path(reply["path"]).exists()
    assert list(tmp_path.iterdir()) == []
    assert len(rec.failures) == 1 and "No space left" in rec.failures[0]
    assert rec.written == []

    existing = tmp_path / "kept.mcap"
    existing.write_bytes(b"old")

    def half(stream: Any) -> None:
        stream.write(b"new, half")
        raise RuntimeError("writer died")

    with pytest.raises(RuntimeError):
        write_atomic(existing, half)
    assert existing.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["kept.mcap"]


def test_capture_allocates_nothing_that_outlives_it() -> None:
    """Traces allocations over 5000 captures (with and without latched trips): net growth
    under 1 kB in all (one kept object per call would be 80 kB or more), under 4 kB at the
    peak."""
    ring = StateRing(1000)
    c = FakeController()
    c.set_cycle(3)  # trips latched and active
    for _ in range(2000):  # wrap once, warm every path
        ring.capture(1.0, 2.0, c, False)  # type: ignore[arg-type]
    for latched in ({"chicken_switch": None, "fk_failure": None}, {}):
        c.modes.latched = latched
        tracemalloc.start()
        try:
            before, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            for _ in range(5000):
                ring.capture(1.0, 2.0, c, True)  # type: ignore[arg-type]
            after, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert after - before < 1024, (after - before, latched)
        assert peak - before < 4096, (peak - before, latched)


# --- a trip in lockstep, and the CLI on its recording ---------------------------------------


@pytest.fixture(scope="module")
def trip_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Lockstep, float]:
    """A lockstep run at 250 Hz: engaged, holding a pose, then a chicken switch."""
    directory = tmp_path_factory.mktemp("recordings")
    default = load_config(None)
    config = dataclasses.replace(default, loop=dataclasses.replace(default.loop, rate_hz=250.0))
    ls = Lockstep(config, seed=3)
    assert ls.engage(timeout=20.0)
    rec = FlightRecorder(250.0, 1.0, directory, after_trip=0.2)
    ls.recorder = rec
    pose = np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
    ls.run(lambda t: (pose, None), 1.5, command_period=0.01)
    assert rec.written == []
    ls.driver.inject_fault("switch", {"name": "chicken_switch_1", "state": True})
    injected = ls.t
    assert ls.run_until(lambda s: bool(rec.written), 2.0)
    assert rec.failures == []
    return rec.written[0], ls, injected


def test_a_trip_in_lockstep_writes_a_recording_that_shows_it(
    trip_recording: tuple[Path, Lockstep, float],
) -> None:
    """Runs the trip fixture and reads its file: named after the trip, 1 s before and 0.2 s
    after it, the trip event and the fault mode in it, the last state with the trip latched
    and the valves off, the state before the injection engaged and isolated."""
    path, ls, injected = trip_recording
    assert "trip-chicken_switch" in path.name
    states = read_states(path)
    assert len(states) == 250 + 50
    last = states[-1]
    assert last["trips"] == ["chicken_switch"]
    assert last["mode"] == "fault" and last["isolation"] is False
    assert last["spool_command"] == [0.0] * 6
    before = [s for s in states if s["t"] < injected - 1e-9]
    assert before and all(s["mode"] == "engaged" and s["isolation"] for s in before)
    assert before[-1]["pose"][2] == pytest.approx(0.05, abs=0.005)
    tripped = next(s for s in states if s["trips"])
    assert tripped["t"] - injected <= 2 / 250 + 1e-9  # the next sample, that cycle's output
    assert tripped["isolation"] is False
    info = read_info(path)
    assert [e["values"]["name"] for e in info.trips] == ["chicken_switch"]
    assert info.trips[0]["t"] == pytest.approx(tripped["t"])
    assert info.metadata["motiond.recording"]["reasons"] == "chicken_switch"
    # every state equals what the controller computed (the lockstep's own recording)
    rec = ls.recording
    by_t = {round(t, 9): i for i, t in enumerate(rec.t)}
    for s in states[-20:]:
        i = by_t[round(s["t"], 9)]
        assert s["pose"] == rec.pose[i].tolist()
        assert s["lengths"] == rec.lengths[i].tolist()
        assert s["spool_command"] == rec.spool[i].tolist()
        assert s["mode"] == rec.mode[i]


def _motiond(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "motiond.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )


def test_recorder_cli_shows_lists_and_plots_the_trip(
    trip_recording: tuple[Path, Lockstep, float], tmp_path: Path
) -> None:
    """Runs `motiond recorder show --json`, `list --json` and `plot --png` on the trip's file
    and a clear error on a file that is not MCAP."""
    path = trip_recording[0]
    shown = _motiond("recorder", "show", str(path), "--json")
    assert shown.returncode == 0, shown.stderr
    info = json.loads(shown.stdout)
    assert info["channels"][STATE_TOPIC] == 300
    assert [t["values"]["name"] for t in info["trips"]] == ["chicken_switch"]
    assert info["duration_s"] == pytest.approx(299 / 250, abs=1e-6)
    listed = _motiond("recorder", "list", str(path.parent), "--json")
    assert listed.returncode == 0, listed.stderr
    [row] = json.loads(listed.stdout)["recordings"]
    assert row["cause"] == "trip: chicken_switch" and row["size"] == path.stat().st_size
    png = tmp_path / "trip.png"
    plotted = _motiond("recorder", "plot", str(path), "--png", str(png))
    assert plotted.returncode == 0, plotted.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    bad = _motiond("recorder", "show", str(junk))
    assert bad.returncode == 2
    assert "junk.mcap" in bad.stderr and "Traceback" not in bad.stderr


# --- the daemon over Zenoh --------------------------------------------------------------------


@pytest.mark.timeout(120)
def test_daemon_srv_record_returns_the_path_of_a_valid_file(tmp_path: Path) -> None:
    """Starts `motiond run` with recordings in a temp directory, asks `motiond client record`,
    polls for the file it names and reads it (about 2 s of states at 250 Hz, every field);
    then presses a chicken switch through sim/fault and reads the trip's recording."""
    from test_daemon import free_port, wait_for, wait_until_up

    config = tmp_path / "daemon.yaml"
    doc = yaml.safe_load((ROOT / "tests" / "configs" / "daemon.yaml").read_text())
    doc["loop"] = {"rate_hz": 250}
    doc["recorder"] = {"seconds": 2.0, "after_trip": 0.2, "directory": str(tmp_path / "rec")}
    config.write_text(yaml.safe_dump(doc))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = (tmp_path / "daemon.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "motiond.cli", "run", "--config", str(config), "--listen", endpoint],
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=tmp_path,
    )
    try:
        wait_until_up(SimpleNamespace(proc=proc, endpoint=endpoint, log=tmp_path / "daemon.log"))
        done = _motiond("client", "record", "--connect", endpoint, "--json")
        assert done.returncode == 0, done.stderr
        reply = json.loads(done.stdout)
        assert reply["ok"] is True
        path = Path(reply["path"])
        assert path.parent == tmp_path / "rec" and path.name.endswith("-request.mcap")
        wait_for(path.exists, 30.0, f"{path} to be written")
        states = read_states(path)
        assert 1 <= len(states) <= 500 and len(states) == reply["cycles"]
        assert all(list(s) == [*FIELD_NAMES, "identification"] for s in states)
        assert states[-1]["mode"] == "safe" and states[-1]["isolation"] is False
        seqs = [s["seq"] for s in states]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
        stamps = [s["stamp"] for s in states]
        assert abs(stamps[-1] - time.time()) < 60.0
        assert os.listdir(path.parent) == [path.name]

        with Client(endpoint) as client:
            client.inject_fault("switch", name="chicken_switch_1", state=True)
        trip_files = lambda: sorted(path.parent.glob("*-trip-chicken_switch.mcap"))  # noqa: E731
        wait_for(lambda: bool(trip_files()), 30.0, "the trip's recording")
        tripped = read_states(trip_files()[0])
        assert tripped[-1]["trips"] == ["chicken_switch"] and tripped[-1]["mode"] == "fault"
        assert tripped[0]["trips"] == []
        assert [e["values"]["name"] for e in read_info(trip_files()[0]).trips] == ["chicken_switch"]
    finally:
        proc.terminate()
        try:
            code = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
            log.close()
    assert code == 0, (tmp_path / "daemon.log").read_text()[-3000:]
    assert "recording written" in (tmp_path / "daemon.log").read_text()


def test_a_recording_that_cannot_start_never_raises_into_the_loop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Makes naming a file fail: a request answers ok false with the reason, a trip counts a
    failure, and capturing goes on."""
    import motiond.recorder as recorder_module

    def broken(stamp: float, cause: str) -> str:
        raise OSError(2, "cwd is gone")

    monkeypatch.setattr(recorder_module, "recording_name", broken)
    rec = FlightRecorder(100.0, 0.5, tmp_path, after_trip=0.0)
    feed(rec, range(10))
    reply = rec.request()
    assert reply["ok"] is False and "cwd is gone" in reply["error"]
    rec.event(Event(0.09, "trip", "chicken switch", {"name": "chicken_switch"}))
    assert len(rec.failures) == 1 and "cwd is gone" in rec.failures[0]
    feed(rec, range(10, 20))
    assert rec.ring.count == 20 and rec.written == []


def test_only_the_newest_recordings_are_kept(tmp_path: Path) -> None:
    """With keep 3, five requested recordings leave the newest three of the recorder's files;
    files of other names in the directory stay; keep 0 deletes nothing."""
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "other.mcap").write_bytes(b"")
    rec = FlightRecorder(100.0, 0.2, tmp_path, keep=3)
    paths = []
    for k in range(5):
        feed(rec, range(100 * k, 100 * k + 50))
        reply = rec.request()
        assert reply["ok"], reply
        paths.append(Path(reply["path"]))
    assert len(set(paths)) == 5
    assert sorted(tmp_path.glob("motiond-*.mcap")) == sorted(paths[2:])
    assert (tmp_path / "notes.txt").exists() and (tmp_path / "other.mcap").exists()
    every = FlightRecorder(100.0, 0.2, tmp_path, keep=0)
    feed(every, range(1000, 1050))
    assert every.request()["ok"]
    assert len(list(tmp_path.glob("motiond-*.mcap"))) == 4
    with pytest.raises(ValueError, match="keep"):
        FlightRecorder(100.0, 0.2, tmp_path, keep=-1)


def test_the_identification_is_recorded_every_cycle(tmp_path: Path) -> None:
    """A recorder fed every cycle of a lockstep run (default config: identification on) for
    engage and 3 s of the tour demo: each state carries the controller's identification as
    published, the last one the controller's own status, estimate and friction status; a
    state before any solution records its NaNs as null."""
    from motiond.demos import DEMOS

    tour = DEMOS["tour"][0]
    ls = Lockstep(load_config(None))
    rec = FlightRecorder(1000.0, 3.0, tmp_path)
    c = FakeController()  # a fresh state: nothing estimated yet
    rec.capture(0.0, 0.0, c, False)  # type: ignore[arg-type]
    first = read_states(rec.request()["path"])[0]["identification"]
    assert first["status"] == "nominal" and first["mass"] is None
    assert first["friction_status"] == "none" and first["leg_speed_rms"] == [None] * 6
    rec = FlightRecorder(1000.0, 3.0, tmp_path)
    ls.recorder = rec
    assert ls.engage(10.0)
    ls.run(tour, 3.0, command_period=0.01)
    states = read_states(rec.request()["path"])
    st = ls.controller.state
    last = states[-1]["identification"]
    assert st.identification_status == "applied"
    assert last["status"] == "applied"
    assert last["mass"] == st.identified_mass and last["mass_std"] == st.identified_mass_std
    assert last["com"] == st.identified_com.tolist()
    assert last["friction"] == st.identified_friction
    assert last["friction_status"] == st.identification_friction_status
    assert last["leg_speed_rms"] == st.identification_leg_speed.tolist()
    assert last["applied_mass"] == st.applied_mass
    masses = {s["identification"]["mass"] for s in states}
    assert len(masses) > 10  # a new solution every 50 ms, recorded as it came
