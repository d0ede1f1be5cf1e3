"""Session set-up shared by every test file."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: compiles (or loads) the simulated plant's kernels in a process of its own
PLANT_WARM_UP = "from sim.plant import Plant; Plant(seed=0).step([0.0] * 6)"


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> None:
    """Compile every numba kernel once, first, and write numba's disk cache, so that a daemon
    a test starts loads the kernels instead of compiling them inside its start-up deadline (a
    fresh checkout has no cache; the first daemon test in CI then timed out after 30 s). The
    plant's kernels compile in a second process while this one compiles the controller's
    (about half each of 30-45 s on this machine's two cores); a controller driving the plant
    then runs once on the cached kernels."""
    from motiond.config import load_config
    from motiond.controller import Controller
    from motiond.lockstep import Lockstep

    plant = subprocess.Popen([sys.executable, "-c", PLANT_WARM_UP], cwd=ROOT)
    try:
        Controller(load_config(None))  # its warm-up runs every controller kernel
    finally:
        code = plant.wait(timeout=600)
    assert code == 0, f"the plant's kernels did not compile (exit {code})"
    Lockstep(load_config(None), seed=0).step()
