"""A Moog-6DOF2000E-compatible UDP host interface (docs/hosts.md): ``motiond host moog``.

The layout is the one the public MCIS host program's ``MOOG6DOF2000E.h`` gives (command and
response words; units, signs and the feedback-type bit are not in it and are ours, see
docs/hosts.md). Every word is big-endian, 32 bits:

- command, 32 bytes: the motion command word (MCW, uint32), then six float32 in the order
  roll, pitch, heave, surge, yaw, lateral, then a spare word;
- response, 40 bytes: latched fault data, discrete I/O information, machine state
  information (uint32 each), then six float32 feedback words in the command's order, then a
  spare word.

Three command modes, chosen by their MCW while not engaged: DOF (the six words are a
neutral-relative pose: m and rad, our frame: surge x forward, lateral y left, heave z up),
length (the six words are actuator lengths 1-6, joint to joint, m, in word order) and MDA
(the host sends the vehicle's motion and our cueing runs here: roll, pitch, yaw rate in rad/s,
heave, surge, lateral acceleration in m/s^2 without gravity, vehicle frame). Each packet from
an allowed host is answered with a response (at the host's rate).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.config.schema import Config
from motiond.cueing.common import CueingInputError
from motiond.cueing.stream import CueingStream, specific_force
from motiond.hosts.common import SESSION_MODES, DaemonLink, HostAdapter

Array = NDArray[np.float64]

COMMAND = struct.Struct(">I6fI")
RESPONSE = struct.Struct(">III6fI")
#: the word order of the six floats, and where each goes in our pose [x, y, z, roll, pitch, yaw]
WORDS = ("roll", "pitch", "heave", "surge", "yaw", "lateral")
TO_POSE = (3, 4, 2, 0, 5, 1)


class MCW(IntEnum):
    """Motion command words."""

    DISABLE = 220
    PARK = 210
    LOW_LIM_ENABLE = 200
    LOW_LIM_DISABLE = 190
    ENGAGE = 180
    START = 175
    LENGTH_MODE = 172
    DOF_MODE = 170
    RESET = 160
    INHIBIT = 150
    MDA_MODE = 140
    NEW_POSITION = 130


class MachineState(IntEnum):
    """Encoded machine states (bits 0-3 of the machine state word)."""

    POWER_UP = 0x0
    IDLE = 0x1
    STANDBY = 0x2
    ENGAGED = 0x3
    PARKING = 0x7
    FAULT1 = 0x8
    FAULT2 = 0x9
    FAULT3 = 0xA
    DISABLED = 0xB
    INHIBITED = 0xC


#: command mode bits (5-6) of the machine state word, by our mode name
CMD_MODE = {"length": 0x00, "dof": 0x20, "mda": 0x40}
#: bit 7 of the machine state word: set when the feedback words are DOF (a pose), clear for
#: actuator lengths (ours: the header names the bit, not its values)
FEEDBACK_DOF = 0x80

FAULT_ESTOP = 0x8000
FAULT_SNUBBER = 0x4000
FAULT_ACT_RUNAWAY = 0x2000
FAULT_BATTERY = 0x1000
FAULT_LOW_IDLE_RATE = 0x0800
FAULT_MOTOR_THERMAL = 0x0400
FAULT_CMD_RANGE_ERR = 0x0200
FAULT_INVALID_FRAME = 0x0100
FAULT_WATCHDOG = 0x0080
FAULT_LIMIT_SWITCH = 0x0040
FAULT_DRIVE_BUS = 0x0020
FAULT_AMPLIFIER = 0x0010
FAULT_COMM = 0x0008
FAULT_HOMING = 0x0004
FAULT_ENVELOPE = 0x0002
FAULT_TORQUE_MON = 0x0001

INFO_ESTOP_SENSE = 0x80
INFO_AMP_ENABLE_CMD = 0x40
INFO_BASE_AT_HOME = 0x01

#: the daemon's trips (safety.rules.TRIP_NAMES) as latched-fault bits, by nearest meaning
TRIP_BITS = {
    "chicken_switch": FAULT_ESTOP,
    "watchdog_lost": FAULT_WATCHDOG,
    "watchdog_trip": FAULT_WATCHDOG,
    "output_stale": FAULT_WATCHDOG,
    "actuator_limit": FAULT_LIMIT_SWITCH,
    "platform_limit": FAULT_ENVELOPE,
    "singularity": FAULT_ENVELOPE,
    "fk_failure": FAULT_ENVELOPE,
    "tracking_error": FAULT_ACT_RUNAWAY,
    "supply_pressure_high": FAULT_DRIVE_BUS,
    "supply_pressure_low": FAULT_DRIVE_BUS,
    "supply_reading": FAULT_DRIVE_BUS,
    "pressure_reading": FAULT_DRIVE_BUS,
    "isolation_lost": FAULT_DRIVE_BUS,
    "fluid_level": FAULT_DRIVE_BUS,
    "pressure_filter": FAULT_DRIVE_BUS,
    "pilot_filter": FAULT_DRIVE_BUS,
    "spool_feedback": FAULT_AMPLIFIER,
    "spool_command_invalid": FAULT_AMPLIFIER,
    "fluid_temperature": FAULT_MOTOR_THERMAL,
    "temperature_reading": FAULT_MOTOR_THERMAL,
    "transducer_stale": FAULT_HOMING,
    "transducer_range": FAULT_HOMING,
    "transducer_rate": FAULT_HOMING,
    "bad_frame": FAULT_COMM,
    "sample_stamp": FAULT_COMM,
    "bus_off": FAULT_COMM,
    "bus_error_passive": FAULT_COMM,
}


@dataclass(frozen=True, slots=True)
class MoogCommand:
    """A decoded command packet: its word and the six floats in word order."""

    mcw: MCW
    words: tuple[float, float, float, float, float, float]


def encode_command(mcw: int, words: tuple[float, ...] | list[float]) -> bytes:
    """A 32-byte command packet (what a host sends)."""
    return COMMAND.pack(mcw, *(float(w) for w in words), 0)


def decode_command(data: bytes) -> MoogCommand | str:
    """A command packet, or the reason it is malformed (size, unknown word, a non-finite
    number in a NEW_POSITION). Never raises."""
    if len(data) != COMMAND.size:
        return f"packet is {len(data)} bytes, expected {COMMAND.size}"
    mcw, *values, _spare = COMMAND.unpack(data)
    try:
        word = MCW(mcw)
    except ValueError:
        return f"unknown motion command word {mcw}"
    floats = tuple(float(v) for v in values)
    if word is MCW.NEW_POSITION:
        for name, value in zip(WORDS, floats, strict=True):
            if not math.isfinite(value):
                return f"{name}: not finite ({value!r})"
    return MoogCommand(word, floats)  # type: ignore[arg-type]


def encode_response(faults: int, io: int, state: int, feedback: list[float] | Array) -> bytes:
    """A 40-byte response packet."""
    return RESPONSE.pack(faults, io, state, *(float(v) for v in feedback), 0)


def decode_response(data: bytes) -> dict[str, Any]:
    """A response packet as its fields (``state``: the encoded machine state; ``mode``: the
    command-mode bits; ``feedback``: the six floats in word order)."""
    faults, io, word, *feedback, _spare = RESPONSE.unpack(data)
    return {
        "faults": faults,
        "io": io,
        "state_word": word,
        "state": MachineState(word & 0x0F),
        "mode": word & 0x60,
        "feedback_dof": bool(word & FEEDBACK_DOF),
        "feedback": feedback,
    }


def pose_from_words(words: tuple[float, ...] | Array) -> Array:
    """Our pose vector ``[x, y, z, roll, pitch, yaw]`` from the six words in word order."""
    pose = np.empty(6)
    for i, slot in enumerate(TO_POSE):
        pose[slot] = words[i]
    return pose


def words_from_pose(pose: Array | list[float]) -> list[float]:
    """The six words in word order from a pose vector."""
    return [float(pose[slot]) for slot in TO_POSE]


def trip_bits(trips: list[str]) -> int:
    """The latched-fault bits of the daemon's active trips."""
    bits = 0
    for name in trips:
        bits |= TRIP_BITS.get(name, FAULT_TORQUE_MON)  # an unmapped trip is still a fault
    return bits


class MoogHost(HostAdapter):
    """The Moog-compatible host interface: one client of the daemon, named ``hosts.moog_name``.

    Command words: ``DOF_MODE``, ``LENGTH_MODE``, ``MDA_MODE`` (only while no session goes on,
    ours or another client's; else ignored), ``ENGAGE`` / ``START`` (engage), ``NEW_POSITION`` (the six words
    in the current mode: one pose to the daemon), ``PARK`` and ``DISABLE`` (park), ``INHIBIT``
    (stop: hold in place), ``RESET`` (the daemon's reset, and our latched bits cleared),
    ``LOW_LIM_ENABLE`` / ``LOW_LIM_DISABLE`` (accepted, no effect here). While a session of
    ours goes on, every packet but PARK, DISABLE and INHIBIT carries a pose: NEW_POSITION its
    own, the others the last one sent (neutral after engage), so the host's packets are the
    command stream and its silence makes the daemon hold, then park.
    """

    def __init__(self, config: Config, link: DaemonLink, listen: str | None = None) -> None:
        hosts = config.hosts
        super().__init__(
            "moog", listen or hosts.moog_listen, hosts.moog_allowed_hosts, link, config
        )
        self.mode = "dof"
        self.latched = 0  # our own latched bits: invalid frame, command range, comms
        self.cueing = CueingStream(config, hosts.moog_rate_hz)
        self._geometry = config.geometry.geometry()
        self._guess = self._geometry.neutral.copy()
        self._length_range = (config.actuators.length_min, config.actuators.length_max)
        self._last_pose = np.zeros(6)  # what the platform holds while the host sends other words
        link.on_engaged = self._engaged

    def _engaged(self) -> None:
        """A new session: the cueing from neutral, the held pose neutral."""
        self.cueing.restart()
        self._last_pose = np.zeros(6)

    # -- packets ------------------------------------------------------------------------------

    def handle(self, data: bytes, address: tuple[Any, ...]) -> None:
        """Decode, act, answer."""
        command = decode_command(data)
        if isinstance(command, str):
            self.latched |= FAULT_INVALID_FRAME
            self.malformed(command, address)
        else:
            self._act(command, address)
        self.reply(self.response(), address)

    def _act(self, command: MoogCommand, address: tuple[Any, ...]) -> None:
        link, word = self.link, command.mcw
        if word is MCW.NEW_POSITION:
            self._new_position(command.words, address)
            return
        if link.active and word not in (MCW.PARK, MCW.DISABLE, MCW.INHIBIT):
            # the host's packets are the stream: another word holds the last pose, so that
            # the pose stream goes stale only when the host stops sending
            self.send_pose(self._last_pose)
        if word in (MCW.DOF_MODE, MCW.LENGTH_MODE, MCW.MDA_MODE):
            mode = {MCW.DOF_MODE: "dof", MCW.LENGTH_MODE: "length", MCW.MDA_MODE: "mda"}[word]
            state = link.fresh_state()
            engaged = link.active or (state is not None and state.get("mode") in SESSION_MODES)
            if engaged and mode != self.mode:
                self.counters["ignored"] += 1  # a mode changes only while nobody is engaged
                return
            self.mode = mode
        elif word in (MCW.ENGAGE, MCW.START):
            if not link.request("engage"):
                self.counters["ignored"] += 1
                return
        elif word in (MCW.PARK, MCW.DISABLE):
            state = link.fresh_state()
            daemon_mode = state.get("mode") if state else None
            if (not link.active and daemon_mode in ("parking", "safe")) or not link.request("park"):
                self.counters["ignored"] += 1
                return
        elif word is MCW.INHIBIT:
            if not link.request("stop"):
                self.counters["ignored"] += 1
                return
        elif word is MCW.RESET:
            self.latched = 0
            if not link.request("reset"):
                self.counters["ignored"] += 1
                return
        else:  # LOW_LIM_ENABLE / LOW_LIM_DISABLE: nothing here
            self.counters["ignored"] += 1
            return
        self.counters["accepted"] += 1

    def _new_position(self, words: tuple[float, ...], address: tuple[Any, ...]) -> None:
        if self.mode == "dof":
            pose = pose_from_words(words)
            velocity = None
        elif self.mode == "length":
            result = self._pose_of_lengths(np.array(words, dtype=np.float64))
            if isinstance(result, str):
                self.latched |= FAULT_CMD_RANGE_ERR
                self.counters["out_of_range"] += 1
                self.last_malformed = result
                return
            pose, velocity = result, None
        else:
            roll_rate, pitch_rate, heave, surge, yaw_rate, lateral = words
            if not self.link.active:
                self.counters["ignored"] += 1
                return
            try:
                pose, velocity = self.cueing.step(
                    specific_force(np.array([surge, lateral, heave])),
                    np.array([roll_rate, pitch_rate, yaw_rate]),
                )
            except CueingInputError as exc:
                self.latched |= FAULT_CMD_RANGE_ERR
                self.counters["out_of_range"] += 1
                self.last_malformed = str(exc)
                return
        if self.check_pose(pose) is not None:
            self.latched |= FAULT_CMD_RANGE_ERR
        if self.send_pose(pose, velocity):
            self._last_pose = pose
            self.counters["accepted"] += 1

    def _pose_of_lengths(self, lengths: Array) -> Array | str:
        """Forward kinematics of six actuator lengths (m), neutral-relative, or the reason."""
        from motiond.kinematics.forward import solve_forward

        lo, hi = self._length_range
        for i, length in enumerate(lengths):
            if not lo <= length <= hi:
                return f"actuator {i + 1}: {length:.4g} m is outside {lo:g}..{hi:g} m"
        solution = solve_forward(self._geometry, lengths, self._guess)
        if not solution.converged:
            return f"the lengths have no pose (FK residual {solution.residual:.3g} m)"
        self._guess = solution.pose
        return np.asarray(self._geometry.to_relative(solution.pose), dtype=np.float64)

    # -- the response -------------------------------------------------------------------------

    def machine_state(self, state: dict[str, Any] | None) -> MachineState:
        """The daemon's mode (and whether we hold the platform) as a Moog machine state."""
        if state is None:
            return MachineState.POWER_UP if self.link.state is None else MachineState.FAULT2
        mode = state.get("mode")
        if mode == "fault":
            return MachineState.FAULT2 if state.get("isolation") else MachineState.FAULT3
        if mode == "parking":
            return MachineState.PARKING
        if mode in ("engaging", "engaged", "holding"):
            if not self.link.active:
                return MachineState.INHIBITED  # someone else's session
            return MachineState.STANDBY if mode == "engaging" else MachineState.ENGAGED
        return MachineState.IDLE

    def response(self) -> bytes:
        """The response packet from the daemon's latest state."""
        state = self.link.fresh_state()
        faults = self.latched
        io = 0
        feedback = [0.0] * 6
        if state is None:
            if self.link.state is not None:
                faults |= FAULT_COMM  # the daemon is gone or frozen
        else:
            trips = state.get("trips") or []
            faults |= trip_bits([str(t) for t in trips])
            if "chicken_switch" in trips:
                io |= INFO_ESTOP_SENSE
            if state.get("isolation"):
                io |= INFO_AMP_ENABLE_CMD
            if state.get("mode") == "safe":
                io |= INFO_BASE_AT_HOME
            if self.mode == "length":
                lengths = state.get("lengths")
                if isinstance(lengths, list) and len(lengths) == 6:
                    feedback = [float(v) if v is not None else math.nan for v in lengths]
            else:
                pose = state.get("pose")
                if isinstance(pose, list) and len(pose) == 6:
                    feedback = words_from_pose([v if v is not None else math.nan for v in pose])
        word = int(self.machine_state(state)) | CMD_MODE[self.mode]
        if self.mode != "length":
            word |= FEEDBACK_DOF
        return encode_response(faults, io, word, feedback)
