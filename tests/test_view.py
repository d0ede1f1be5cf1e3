"""The live view, session recordings and their replay (docs/view.md), against a real daemon."""

from __future__ import annotations

import asyncio
import json
import re
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_daemon import Daemon, free_port, wait_until_up

from motiond.config import Config
from motiond.recorder import (
    COMMANDS_TOPIC,
    EVENTS_TOPIC,
    LOG_TOPIC,
    SCENE_TOPIC,
    STATE_TOPIC,
    TRANSFORMS_TOPIC,
    published_state_schema,
    read_info,
    read_states,
)
from motiond.view import Scene, ViewGeometry, leg_use, quaternion

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

ROOT = Path(__file__).resolve().parents[1]
REQUIRED = published_state_schema()["required"]


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    d = Daemon(tmp_path_factory.mktemp("view-daemon"))
    try:
        wait_until_up(d)
        yield d
    finally:
        d.stop()


def _motiond(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "motiond.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


async def _collect(
    port: int, topics: list[str], seconds: float, connect_timeout: float = 30.0
) -> tuple[dict[str, Any], dict[str, dict[str, Any]], dict[str, list[tuple[int, bytes]]]]:
    """Connect as a Foxglove WebSocket client, subscribe to ``topics`` and gather their
    messages for ``seconds``: (serverInfo, advertised channels by topic, messages by topic)."""
    deadline = time.monotonic() + connect_timeout
    while True:
        try:
            ws = await websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]
            )
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    info: dict[str, Any] = {}
    channels: dict[str, dict[str, Any]] = {}
    got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
    by_sub: dict[int, str] = {}
    subscribed = False
    end = time.monotonic() + seconds + connect_timeout
    collect_until: float | None = None
    async with ws:
        while time.monotonic() < end and (
            collect_until is None or time.monotonic() < collect_until
        ):
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    info = msg
                elif msg["op"] == "advertise":
                    for ch in msg["channels"]:
                        channels[ch["topic"]] = ch
                if not subscribed and all(t in channels for t in topics):
                    subs = [{"id": i, "channelId": channels[t]["id"]} for i, t in enumerate(topics)]
                    by_sub = {i: t for i, t in enumerate(topics)}
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    subscribed = True
            elif frame[0] == 0x01:
                sub_id, stamp = struct.unpack_from("<IQ", frame, 1)
                got[by_sub[sub_id]].append((stamp, bytes(frame[13:])))
                if collect_until is None:
                    collect_until = time.monotonic() + seconds
    return info, channels, got


def _messages(path: Path, topic: str) -> list[dict[str, Any]]:
    from mcap.reader import make_reader

    with path.open("rb") as stream:
        return [json.loads(m.data) for _s, _c, m in make_reader(stream).iter_messages([topic])]


def test_scene_puts_the_platform_joints_where_the_legs_lengths_say() -> None:
    """Builds the scene geometry at a tilted pose: the distances from the base joints to the
    platform joints it draws equal inverse kinematics' lengths; the quaternion matches
    R = Rz Ry Rx; stroke use is 0 at l_min and 1 at l_max and NaN for a null length."""
    from motiond.kinematics.rotation import rotation_matrix
    from motiond.kinematics.stewart import inverse_kinematics

    config = Config()
    g = ViewGeometry.from_config(config)
    scene = Scene(g)
    pose = np.array([0.1, -0.05, 0.2, 0.1, -0.2, 0.3])
    joints = scene.platform_joints(pose)
    lengths = np.linalg.norm(joints - g.base_joints, axis=1)
    expected = inverse_kinematics(
        config.geometry.geometry(), config.geometry.geometry().to_base(pose)
    )
    np.testing.assert_allclose(lengths, expected, atol=1e-9)
    x, y, z, w = quaternion(0.1, -0.2, 0.3)
    R = rotation_matrix(0.1, -0.2, 0.3)
    Rq = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    np.testing.assert_allclose(Rq, R, atol=1e-12)
    use = leg_use(g, {"lengths": [g.length_min, g.length_max, *[g.length_min] * 4]}, "stroke")
    assert use[0] == 0.0 and use[1] == 1.0
    assert np.all(np.isnan(leg_use(g, {"lengths": [None] * 6}, "stroke")))


def test_view_serves_scene_and_state_at_the_configured_rate(daemon: Daemon, tmp_path: Path) -> None:
    """Starts `motiond view --rate 20` against the daemon, subscribes with a WebSocket client
    for 3 s and checks: no client capability advertised; the scene and transforms are
    foxglove protobuf channels with messages; every state carries every field and the states
    are 1/20 s apart on the daemon's clock (median), and no second of the daemon's clock holds
    more than 21 of them (the view's schedule may take a state up to half a period early after
    a late one, never a burst)."""
    port = free_port()
    log = (tmp_path / "view.log").open("wb")
    view = subprocess.Popen(
        [sys.executable, "-m", "motiond.cli", "view", "--connect", daemon.endpoint, "--port",
         str(port), "--rate", "20", "--duration", "120"],
        stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
    )  # fmt: skip
    try:
        topics = [STATE_TOPIC, SCENE_TOPIC, TRANSFORMS_TOPIC]
        info, channels, got = asyncio.run(_collect(port, topics, 3.0))
    finally:
        view.terminate()
        view.wait(timeout=30)
        log.close()
    assert view.returncode == 0, (tmp_path / "view.log").read_text()
    assert info.get("capabilities", []) == [], info
    assert channels[SCENE_TOPIC]["schemaName"] == "foxglove.SceneUpdate"
    assert channels[SCENE_TOPIC]["encoding"] == "protobuf"
    assert channels[TRANSFORMS_TOPIC]["schemaName"] == "foxglove.FrameTransforms"
    assert EVENTS_TOPIC in channels and LOG_TOPIC in channels
    states = [json.loads(data) for _stamp, data in got[STATE_TOPIC]]
    assert len(states) >= 20, len(states)
    for s in states:
        assert all(name in s for name in REQUIRED), sorted(set(REQUIRED) - set(s))
    dt = np.diff([s["t"] for s in states])
    assert 0.045 <= float(np.median(dt)) <= 0.07, dt
    t = np.array([s["t"] for s in states])
    per_second = np.searchsorted(t, t + 1.0, side="left") - np.arange(t.size)
    assert int(per_second.max()) <= 21, (int(per_second.max()), dt)
    assert len(got[SCENE_TOPIC]) >= 20 and all(len(d) > 100 for _s, d in got[SCENE_TOPIC])
    assert len(got[TRANSFORMS_TOPIC]) >= 20


def test_record_then_show_plot_and_replay_into_the_view(daemon: Daemon, tmp_path: Path) -> None:
    """Records the daemon for 2 s (`motiond record`), reads the file (`recorder show`, the
    reader), plots it, then replays it into `motiond view --replay` and receives its states
    over WebSocket in order."""
    path = tmp_path / "session.mcap"
    done = _motiond("record", str(path), "--connect", daemon.endpoint, "--duration", "2", "--json")
    assert done.returncode == 0, done.stderr
    out = done.stdout
    summary = json.loads(out)
    assert summary["size"] == path.stat().st_size > 0
    info = read_info(path)
    assert info.schemas[STATE_TOPIC] == "motiond.PublishedState"
    assert info.schemas[SCENE_TOPIC] == "foxglove.SceneUpdate"
    assert COMMANDS_TOPIC in info.channels  # empty here: another peer's puts reach only the daemon
    states = read_states(path)
    assert 100 <= len(states) <= 260, len(states)  # 100 Hz state rate for 2 s
    assert all(all(name in s for name in REQUIRED) for s in states)
    assert 40 <= info.channels[SCENE_TOPIC] <= 70  # 30 Hz scenes
    assert info.metadata["motiond.session"]["source"] == daemon.endpoint
    shown = _motiond("recorder", "show", str(path), "--json")
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout)["channels"][STATE_TOPIC] == len(states)
    pytest.importorskip("matplotlib")
    plotted = _motiond("recorder", "plot", str(path), "--png", str(tmp_path / "s.png"))
    assert plotted.returncode == 0, plotted.stderr
    assert (tmp_path / "s.png").stat().st_size > 0

    port = free_port()
    view = subprocess.Popen(
        [sys.executable, "-m", "motiond.cli", "view", "--replay", str(path), "--port", str(port),
         "--rate", "100", "--speed", "0.5", "--hold"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )  # fmt: skip
    try:
        _info, _channels, got = asyncio.run(_collect(port, [STATE_TOPIC, SCENE_TOPIC], 1.5))
    finally:
        view.terminate()
        view.wait(timeout=30)
    replayed = [json.loads(d) for _s, d in got[STATE_TOPIC]]
    assert len(replayed) >= 20
    seqs = [s["seq"] for s in replayed]
    assert seqs == sorted(seqs)
    recorded = {s["seq"] for s in states}
    assert set(seqs) <= recorded
    assert len(got[SCENE_TOPIC]) >= 20


def test_layout_opens_panels_on_topics_the_view_serves() -> None:
    """Reads docs/view-layout.json: every panel in its layout tree is configured, and every
    topic or message path it names is one the view serves, with a field the state has."""
    doc = json.loads((ROOT / "docs" / "view-layout.json").read_text())
    panels: list[str] = []

    def walk(node: Any) -> None:
        if isinstance(node, str):
            panels.append(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(doc["layout"])
    assert sorted(panels) == sorted(doc["configById"])
    assert any(p.startswith("3D!") for p in panels) and any(p.startswith("Plot!") for p in panels)
    served = {STATE_TOPIC, SCENE_TOPIC, TRANSFORMS_TOPIC, EVENTS_TOPIC, LOG_TOPIC}
    text = json.dumps(doc["configById"])
    paths = re.findall(r'"(/motiond/[a-z_]+)(?:\.([a-z_]+))?', text)
    assert paths
    for topic, field in paths:
        assert topic in served, topic
        if field:
            assert field in published_state_schema()["properties"], field


@pytest.mark.parametrize(("rate", "expected"), [(30.0, 300), (100.0, 1000), (250.0, 1000)])
def test_view_keeps_the_configured_rate_of_a_jittered_100_hz_stream(
    rate: float, expected: int
) -> None:
    """Offers 10 s of states at 100 Hz with up to 2 ms of jitter on their `t` to a ViewServer
    (port 0, nobody connected): 30 Hz keeps 300 (not every 4th state: 250), 100 Hz and 250 Hz
    keep every state; a state with a non-finite or missing `t` is dropped and counted."""
    from motiond.view import ViewServer

    server = ViewServer(Scene(ViewGeometry.from_config(Config())), rate_hz=rate, port=0)
    try:
        rng = np.random.default_rng(3)
        pose = [0.0] * 6
        kept = 0
        for k in range(1000):
            t = k * 0.01 + float(rng.uniform(0.0, 0.002))
            kept += server.offer_state({"t": t, "stamp": 1.7e9 + t, "pose": pose, "setpoint": pose})
        assert abs(kept - expected) <= 2, kept
        assert server.published == kept
        assert not server.offer_state({"t": float("nan")}) and not server.offer_state({})
        assert server.dropped == 2
    finally:
        server.close()


def test_session_writer_keeps_commands_but_never_their_token(tmp_path: Path) -> None:
    """Writes a state, an event and a pose command with a token through SessionWriter and
    reads them back: the command keeps its client, pose and seq, and has no token; the event
    is on /motiond/events and /motiond/log; an unknown event kind becomes a warning."""
    from motiond.recorder import SessionWriter

    path = tmp_path / "s.mcap"
    with path.open("wb") as stream:
        writer = SessionWriter(stream)
        state = {"t": 1.0, "stamp": 1.7e9, "seq": 3, "pose": [0.0] * 6}
        log_time = writer.add_state(state)
        assert log_time == 1_700_000_000_000_000_000
        writer.add_command("alice", {"pose": [0.1] * 6, "seq": 9, "token": "s3cret"}, log_time)
        writer.add_event(
            {"t": 1.0, "kind": "trip", "reason": "chicken switch", "name": "x"}, log_time
        )
        writer.add_event({"t": 1.0, "kind": "bogus", "reason": "?"}, log_time)
        writer.finish({"source": "test"})
    commands = _messages(path, COMMANDS_TOPIC)
    assert commands == [{"client": "alice", "pose": [0.1] * 6, "seq": 9}]
    events = _messages(path, EVENTS_TOPIC)
    assert [e["kind"] for e in events] == ["trip", "warning"]
    assert events[0]["values"] == {"name": "x"} and "bogus" in events[1]["reason"]
    assert len(_messages(path, LOG_TOPIC)) == 2
    assert b"s3cret" not in path.read_bytes()
