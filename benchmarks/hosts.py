"""The live inputs' per-sample cost, sans I/O (docs/hosts.md), against the pose command's in the
same run.

Per call, medians and p99 over ``--calls`` calls after a warm-up, in this process:

- baseline: ``Authority.decide`` of a full pose command (what the bridge runs per pose);
- ``Authority.decide_vehicle`` of a full vehicle command (the same checks for a vehicle);
- ``VehicleCueing.pose_command`` (the classical cueing step and the pose command: the rest of
  the bridge's per-vehicle work), and the same with ``--algorithm optimal``;
- the Moog adapter's packet work without sockets: ``decode_command`` + ``encode_response``;
- the telemetry decoder, binary and text.

Ratios are over the baseline. The config run is the embedded default (``--config`` to change).

    python benchmarks/hosts.py [--calls N] [--config FILE] [--json]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from motiond.config import load_config
from motiond.cueing.stream import CueingStream, VehicleCueing
from motiond.edge.authority import Authority
from motiond.edge.protocol import VehicleCommand
from motiond.hosts import moog, telemetry


def measure(call: Callable[[], Any], calls: int) -> dict[str, float]:
    """Median and p99 of one call (µs), after calls // 10 warm-up calls."""
    for _ in range(max(calls // 10, 10)):
        call()
    times = np.empty(calls)
    clock = time.perf_counter
    for i in range(calls):
        t0 = clock()
        call()
        times[i] = clock() - t0
    return {
        "median_us": float(np.median(times) * 1e6),
        "p99_us": float(np.percentile(times, 99) * 1e6),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--config", metavar="FILE")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    config = load_config(args.config)
    calls = args.calls
    pose_payload = json.dumps(
        {
            "pose": [0.1, 0, -0.05, 0, 0.02, 0.1],
            "velocity": [0.2, 0, 0, 0, 0, 0],
            "stamp": 1765700000.123,
            "token": "tok",
        }
    ).encode()
    vehicle_payload = json.dumps(
        {
            "specific_force": [1.2, 0.0, 9.81],
            "angular_velocity": [0.0, 0.0, 0.05],
            "attitude": [0.0, -0.02, 1.3],
            "stamp": 1765700000.123,
            "token": "tok",
        }
    ).encode()
    authority = Authority()
    authority.update(1, "alice", "tok")
    rows: dict[str, dict[str, float]] = {}
    rows["decide (pose, baseline)"] = measure(
        lambda: authority.decide("alice", pose_payload, 1.0, config.envelope), calls
    )
    rows["decide_vehicle"] = measure(
        lambda: authority.decide_vehicle("alice", vehicle_payload, 1.0), calls
    )
    sample = authority.decide_vehicle("alice", vehicle_payload, 1.0)
    assert isinstance(sample, VehicleCommand)
    for algorithm in ("classical", "optimal"):
        cueing = VehicleCueing(config)
        if algorithm == "optimal":
            cueing.stream = CueingStream(config, config.hosts.vehicle_rate_hz, "optimal")
        n = calls if algorithm == "classical" else max(calls // 20, 200)
        rows[f"VehicleCueing.pose_command ({algorithm})"] = measure(
            functools.partial(cueing.pose_command, sample), n
        )
    packet = moog.encode_command(moog.MCW.NEW_POSITION, [0.0, 0.02, 0.0, 0.03, 0.0, 0.0])
    rows["moog decode_command + encode_response"] = measure(
        lambda: (moog.decode_command(packet), moog.encode_response(0, 0, 0xA3, [0.0] * 6)), calls
    )
    binary = telemetry.encode_sample([1.0, 0.0, 0.0, 0.0, 0.0, 0.1])
    rows["telemetry decode (binary)"] = measure(lambda: telemetry.decode(binary), calls)
    rows["telemetry decode (text)"] = measure(lambda: telemetry.decode(b"1.0 0 0 0 0 0.1\n"), calls)
    base = rows["decide (pose, baseline)"]["median_us"]
    for row in rows.values():
        row["ratio"] = row["median_us"] / base
    if args.json:
        print(json.dumps({"config": args.config or "embedded default", "rows": rows}))
    else:
        print(f"config: {args.config or 'embedded default'}; {calls} calls per row")
        print(f"{'what':44} {'median µs':>10} {'p99 µs':>10} {'ratio':>7}")
        for name, row in rows.items():
            print(f"{name:44} {row['median_us']:10.2f} {row['p99_us']:10.2f} {row['ratio']:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
