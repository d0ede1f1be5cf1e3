"""A generic per-axis UDP telemetry input for game and sim rigs (docs/hosts.md):
``motiond host telemetry``, SimTools / FlyPT style, through the cueing.

One datagram is one of:

- a binary sample, little-endian float32: 6 numbers (24 bytes) surge, sway, heave acceleration
  (m/s^2, vehicle frame x forward, y left, z up, without gravity: 0 at rest), roll, pitch, yaw
  rate (rad/s); or 9 numbers (36 bytes): the same and the vehicle's roll, pitch, yaw (rad),
  with which gravity through the vehicle's tilt joins the specific force;
- a text line (ASCII, at most 256 bytes): the same 6 or 9 numbers separated by spaces, commas
  or semicolons, or one command word: ``engage``, ``park``, ``stop``, ``reset``.

Samples move the platform only while the adapter's session goes on (after ``engage``).
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.config.schema import Config
from motiond.cueing.common import CueingInputError
from motiond.cueing.stream import CueingStream, specific_force
from motiond.hosts.common import DaemonLink, HostAdapter

Array = NDArray[np.float64]

SAMPLE = struct.Struct("<6f")
SAMPLE_WITH_ATTITUDE = struct.Struct("<9f")
TEXT_MAX = 256
COMMANDS = ("engage", "park", "stop", "reset")
FIELDS = (
    "surge",
    "sway",
    "heave",
    "roll_rate",
    "pitch_rate",
    "yaw_rate",
    "roll",
    "pitch",
    "yaw",
)
_SEPARATORS = re.compile(r"[\s,;]+")


@dataclass(frozen=True, slots=True)
class TelemetrySample:
    """Acceleration without gravity (m/s^2), angular rate (rad/s), attitude (rad) or None."""

    acceleration: Array
    angular_velocity: Array
    attitude: Array | None


def encode_sample(values: list[float] | tuple[float, ...]) -> bytes:
    """A binary sample of 6 or 9 numbers (what a sender sends)."""
    layout = SAMPLE if len(values) == 6 else SAMPLE_WITH_ATTITUDE
    return layout.pack(*(float(v) for v in values))


def _sample(values: list[float]) -> TelemetrySample | str:
    for name, value in zip(FIELDS, values, strict=False):
        if not math.isfinite(value):
            return f"{name}: not finite ({value!r})"
    attitude = np.array(values[6:9]) if len(values) == 9 else None
    return TelemetrySample(np.array(values[0:3]), np.array(values[3:6]), attitude)


def decode(data: bytes) -> TelemetrySample | str:
    """A sample, a command word (``str`` in :data:`COMMANDS`), or the reason the datagram is
    malformed (as ``"malformed: ..."``). Never raises."""
    if len(data) in (SAMPLE.size, SAMPLE_WITH_ATTITUDE.size) and not _is_text(data):
        layout = SAMPLE if len(data) == SAMPLE.size else SAMPLE_WITH_ATTITUDE
        return _sample(list(layout.unpack(data)))
    if len(data) > TEXT_MAX:
        return f"malformed: {len(data)} bytes: neither a sample (24 or 36 bytes) nor a text line"
    try:
        text = data.decode("ascii").strip()
    except UnicodeDecodeError:
        return f"malformed: {len(data)} bytes of binary: a sample is 24 or 36 bytes"
    word = text.lower()
    if word in COMMANDS:
        return word
    parts = [p for p in _SEPARATORS.split(text) if p]
    if len(parts) not in (6, 9):
        return (
            f"malformed: expected 6 or 9 numbers or one of {', '.join(COMMANDS)}, got {text[:40]!r}"
        )
    values: list[float] = []
    for i, part in enumerate(parts):
        try:
            values.append(float(part))
        except ValueError:
            return f"malformed: {FIELDS[i]}: {part[:20]!r} is not a number"
    sample = _sample(values)
    return f"malformed: {sample}" if isinstance(sample, str) else sample


def _is_text(data: bytes) -> bool:
    """A datagram of printable ASCII (a text line that happens to be 24 or 36 bytes long)."""
    return all(32 <= b < 127 or b in (9, 10, 13) for b in data)


class TelemetryInput(HostAdapter):
    """The telemetry input: one client of the daemon, named ``hosts.telemetry_name``."""

    def __init__(self, config: Config, link: DaemonLink, listen: str | None = None) -> None:
        hosts = config.hosts
        super().__init__(
            "telemetry",
            listen or hosts.telemetry_listen,
            hosts.telemetry_allowed_hosts,
            link,
            config,
        )
        self.cueing = CueingStream(config, hosts.telemetry_rate_hz)
        link.on_engaged = self.cueing.restart

    def handle(self, data: bytes, address: tuple[Any, ...]) -> None:
        """Decode; a command word goes to the daemon, a sample through the cueing."""
        item = decode(data)
        if isinstance(item, str):
            if item in COMMANDS:
                if self.link.request(item):
                    self.counters["accepted"] += 1
                else:
                    self.counters["ignored"] += 1
            else:
                self.malformed(item.removeprefix("malformed: "), address)
            return
        if not self.link.active:
            self.counters["ignored"] += 1
            return
        try:
            pose, velocity = self.cueing.step(
                specific_force(item.acceleration, item.attitude), item.angular_velocity
            )
        except CueingInputError as exc:
            self.malformed(str(exc), address)
            return
        if self.send_pose(pose, velocity):
            self.counters["accepted"] += 1
