"""``motiond cue FILE.csv|FILE.mcap|SCENARIO``: a vehicle trace through the cueing into the platform, offline.

The trace (a CSV, format in :mod:`motiond.cueing.scenarios`, or a shipped scenario's name) goes
through the configured cueing (or ``--algorithm``) into the simulated plant in lockstep, the
poses streamed at the trace's rate (``--no-plant``: the commanded motion is scored instead).
Prints the scores (``--json`` as JSON); ``--plot FILE.png`` draws vehicle vs platform specific
force and angular rate, perceived motion, and workspace use (needs the ``report`` extra);
``--output FILE.csv`` writes the per-sample series.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from motiond.commands import CommandError, add_command, emit, load_config_arg


def register(sub: Any) -> None:
    """Add ``cue``."""
    from motiond.cueing.scenarios import SCENARIOS

    parser = add_command(sub, "cue", _cue, "a vehicle trace through the cueing into the platform")
    parser.add_argument(
        "trace",
        metavar="FILE.csv|FILE.mcap|SCENARIO",
        help=f"a trace file or one of: {', '.join(SCENARIOS)}",
    )
    parser.add_argument("--algorithm", choices=("classical", "optimal"), help="default: config")
    parser.add_argument("--duration", type=float, metavar="S", help="only the first S seconds")
    parser.add_argument("--rate-hz", type=float, default=100.0, help="scenario sample rate")
    parser.add_argument("--no-plant", action="store_true", help="score the commands, no plant")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the run (matplotlib)")
    parser.add_argument("--output", metavar="FILE.csv", help="per-sample series")
    parser.add_argument("--seed", type=int, default=0, help="plant sensor-noise seed")


def _load_trace(args: argparse.Namespace) -> Any:
    from motiond.cueing.scenarios import SCENARIOS, TraceError, read_csv, read_mcap, scenario

    if not (math.isfinite(args.rate_hz) and 10.0 <= args.rate_hz <= 1000.0):
        raise CommandError("--rate-hz: expected 10 .. 1000")
    try:
        if args.trace in SCENARIOS:
            trace = scenario(args.trace, args.rate_hz)
        elif args.trace.endswith(".mcap"):
            trace = read_mcap(args.trace)
        elif args.trace.endswith(".csv") or Path(args.trace).exists():
            trace = read_csv(args.trace)
        else:
            raise CommandError(
                f"{args.trace}: neither a .csv or .mcap file nor a scenario"
                f" ({', '.join(SCENARIOS)})"
            )
    except TraceError as exc:
        raise CommandError(str(exc)) from None
    if args.duration is not None:
        if not (math.isfinite(args.duration) and args.duration > 0.0):
            raise CommandError("--duration: expected a positive number of seconds")
        trace = trace.head(args.duration)
    return trace


def _cue(args: argparse.Namespace) -> int:
    from motiond.cueing.common import CueingInputError
    from motiond.cueing.run import CHANNELS, run_trace, scores

    config = load_config_arg(args)
    trace = _load_trace(args)
    try:
        run = run_trace(config, trace, args.algorithm, plant=not args.no_plant, seed=args.seed)
    except CueingInputError as exc:
        raise CommandError(str(exc)) from None
    result = scores(run)
    if args.output:
        _write_series(run, args.output)
    if args.plot:
        plot_run(run, args.plot)
    lines = [
        f"{result['scenario']}: {result['algorithm']} cueing, {result['duration_s']:.1f} s, "
        + ("simulated plant" if run.plant else "commands only (no plant)"),
        f"{'channel':<8}{'cue':>5}{'err rms':>10}{'err peak':>10}{'corr':>7}",
    ]
    channels = result["channels"]
    assert isinstance(channels, dict)
    for name in CHANNELS:
        c = channels[name]
        corr = "-" if c["correlation"] is None else f"{c['correlation']:.2f}"
        lines.append(
            f"{name:<8}{'yes' if c['cue'] else 'no':>5}{c['error_rms']:>10.3f}"
            f"{c['error_peak']:>10.3f}{corr:>7}"
        )
    used = result["workspace_used_percent"]
    assert isinstance(used, list)
    lines.append(
        f"tilt rate peak {result['tilt_rate_peak_deg_s']:.2f} deg/s; workspace used "
        + " ".join(f"{v:.0f}%" for v in used)
        + f"; step p50 {result['step_ms_p50']:.3f} ms, p99 {result['step_ms_p99']:.3f} ms"
        + ("" if result["stayed_engaged"] else "; THE PLATFORM LEFT ENGAGED")
    )
    emit(args, result, "\n".join(lines))
    return 0


def _write_series(run: Any, path: str) -> None:
    import numpy as np

    names = (
        ["t"]
        + [f"vehicle_{c}" for c in ("f_x", "f_y", "f_z")]
        + [f"vehicle_{c}" for c in ("w_x", "w_y", "w_z")]
        + [f"command_{c}" for c in ("x", "y", "z", "roll", "pitch", "yaw")]
        + [f"platform_{c}" for c in ("x", "y", "z", "roll", "pitch", "yaw")]
        + [f"platform_{c}" for c in ("f_x", "f_y", "f_z", "w_x", "w_y", "w_z")]
    )
    table = np.column_stack(
        [
            run.trace.t,
            run.vehicle_force,
            run.trace.angular_velocity,
            run.command,
            run.platform_pose,
            run.platform_force,
            run.platform_rate,
        ]
    )
    try:
        np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    except OSError as exc:
        raise CommandError(f"{path}: {exc.strerror or exc}") from None


def plot_run(run: Any, path: str) -> None:
    """Four panels: specific force, angular rate, perceived (vehicle vs platform), workspace use."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise CommandError("--plot needs matplotlib: pip install 'motiond[report]'") from None
    import numpy as np

    t = run.trace.t
    fig, axes = plt.subplots(5, 1, figsize=(10, 14), sharex=True)
    colours = ("tab:blue", "tab:orange", "tab:green")
    g = np.array([0.0, 0.0, 9.80665])
    for j, c in enumerate(colours):
        axis = "xyz"[j]
        axes[0].plot(t, run.vehicle_force[:, j] - g[j], color=c, ls="--")
        axes[0].plot(t, run.platform_force[:, j] - g[j], color=c, label=axis)
        axes[1].plot(t, np.degrees(run.trace.angular_velocity[:, j]), color=c, ls="--")
        axes[1].plot(t, np.degrees(run.platform_rate[:, j]), color=c, label=axis)
        axes[2].plot(t, run.perceived_vehicle[:, j], color=c, ls="--")
        axes[2].plot(t, run.perceived_platform[:, j], color=c, label=axis)
        axes[3].plot(t, np.degrees(run.perceived_vehicle[:, 3 + j]), color=c, ls="--")
        axes[3].plot(t, np.degrees(run.perceived_platform[:, 3 + j]), color=c, label=axis)
    axes[0].set_ylabel("specific force - g (m/s²)")
    axes[1].set_ylabel("angular rate (°/s)")
    axes[2].set_ylabel("perceived f - g (m/s²)")
    axes[3].set_ylabel("perceived rate (°/s)")
    for ax in axes[:4]:
        ax.legend(loc="upper right", title="dashed: vehicle", ncol=3)
    for j, name in enumerate(("x", "y", "z", "roll", "pitch", "yaw")):
        axes[4].plot(t, 100.0 * run.platform_pose[:, j] / run.box[j], label=name)
    axes[4].set_ylabel("workspace used (% of box)")
    axes[4].set_xlabel("t (s)")
    axes[4].legend(loc="upper right", ncol=6)
    fig.suptitle(f"{run.trace.name}: {run.algorithm} cueing")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=90)
    except OSError as exc:
        raise CommandError(f"{path}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
