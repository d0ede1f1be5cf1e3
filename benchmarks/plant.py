"""Real-time factor of the simulated plant at the 1 kHz control period (issue #3 item 6).

Three runs of the compiled plant, each timing ``Plant.step`` alone (the test controller's
own work is outside the timer): holding the neutral pose, tracking a heave and yaw sine with
a proportional length loop, and a full-spool retraction into the blind-end cushion and stop
(the stiff case: small V, many sub-steps). Baseline in the same run: the numpy reference
path on the tracking run. Prints median and p99 step times, mean sub-steps and the
real-time factor (simulated time / wall time).

    python benchmarks/plant.py [--seconds S]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from motiond.kinematics import inverse_kinematics
from sim.plant import Plant

Array = NDArray[np.float64]


HOLD_TARGET: dict[str, Array] = {}


def hold(plant: Plant, k: int) -> Array:
    return np.asarray(np.clip(5.0 * (HOLD_TARGET["neutral"] - plant.state.lengths), -1.0, 1.0))


def track(plant: Plant, k: int) -> Array:
    t = k * plant.period
    g = plant.model.geometry
    target = g.to_base(
        np.array([0.0, 0.0, 0.3 * np.sin(np.pi * t), 0.0, 0.0, 0.17 * np.sin(2 * np.pi * t)])
    )
    return np.asarray(np.clip(5.0 * (inverse_kinematics(g, target) - plant.state.lengths), -1, 1))


def retract(plant: Plant, k: int) -> Array:
    return -np.ones(6)


def run(
    name: str, controller: Callable[[Plant, int], Array], seconds: float, compiled: bool = True
) -> float:
    plant = Plant(compiled=compiled)
    g = plant.model.geometry
    HOLD_TARGET["neutral"] = inverse_kinematics(g, g.neutral)
    plant.step(np.zeros(6), True)  # compile / warm up
    steps = int(seconds / plant.period)
    times = np.empty(steps)
    substeps = np.empty(steps)
    for k in range(steps):
        command = controller(plant, k)
        t0 = time.perf_counter_ns()
        plant.step(command, True)
        times[k] = (time.perf_counter_ns() - t0) * 1e-9
        substeps[k] = plant.substeps
    rtf = float(steps * plant.period / times.sum())
    print(
        f"{name:34s} median {np.median(times) * 1e6:7.1f} us  p99 {np.percentile(times, 99) * 1e6:7.1f} us"
        f"  substeps {substeps.mean():5.2f} (max {int(substeps.max()):3d})  RTF {rtf:6.1f}"
    )
    return rtf


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run")
    args = parser.parse_args()
    print(f"plant step at 1 kHz, {args.seconds:g} s simulated per run (compiled kernel)")
    run("hold neutral (P loop)", hold, args.seconds)
    fast = run("track heave+yaw sine (P loop)", track, args.seconds)
    run("full-spool retraction into stop", retract, min(args.seconds, 2.0))
    slow = run("baseline: numpy path, tracking", track, min(args.seconds, 0.5), compiled=False)
    print(f"compiled / numpy real-time factor on the tracking run: {fast / slow:.1f}x")
    print(f"target RTF >= 10: {'met' if fast >= 10 else 'NOT met'} ({fast:.1f})")


if __name__ == "__main__":
    main()
