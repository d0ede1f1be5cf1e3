"""The embedded default exactly as a user runs it: no --config, no widened timing."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_daemon import ROOT, free_port


@pytest.mark.parametrize("cache", ["warm", "cold"])
def test_the_embedded_default_runs_a_demo_and_parks_without_a_trip(
    tmp_path: Path, cache: str
) -> None:
    """``motiond run --demo thesis-step-x`` on the default config (its own 100 / 200 / 50 ms
    timing profile, its watchdog process, its bridge process): exit 0, the modes safe ->
    engaging -> engaged -> parking -> safe, and no trip event. ``cold``: with numba's cache
    in an empty folder, as on a fresh machine (every kernel compiles in this run)."""
    env = dict(os.environ)
    if cache == "cold":
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")
    log = tmp_path / "daemon.log"
    with log.open("w") as out:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "motiond.cli",
                "run",
                "--demo",
                "thesis-step-x",
                "--listen",
                f"tcp/127.0.0.1:{free_port()}",
            ],
            stdout=subprocess.DEVNULL,
            stderr=out,
            cwd=tmp_path,  # flight recordings, if any, land here
            env=env,
            timeout=300,
        )
    events = []
    for line in log.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            events.append(json.loads(line))
    trips = [e for e in events if e.get("event") == "trip"]
    modes = [e.get("to") for e in events if e.get("event") == "mode"]
    assert proc.returncode == 0, log.read_text()[-2000:]
    assert trips == [], trips
    assert modes == ["engaging", "engaged", "parking", "safe"], modes
    assert ROOT.exists()
