"""``motiond sim run`` and ``motiond sim force-speed``, and the scenario format."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from motiond.cli import main
from motiond.config.schema import PSI, Config
from sim.scenario import ScenarioError, parse_scenario, run_scenario


def test_force_speed_json_at_2500_psi(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "force-speed", "--supply-psi", "2500", "--points", "11"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["supply_pressure"] == pytest.approx(2500 * PSI)
    limit = out["without_damping"]["speed_at_force_limit"]
    assert limit["extend"] == pytest.approx(1.1, abs=0.05)  # §3.3
    assert limit["retract"] == pytest.approx(-1.3, abs=0.05)  # §3.3
    curve = out["with_damping"]
    assert len(curve["speeds"]) == 11
    # the force falls with speed along the curve on each side (Figs. 3.26-3.29)
    forces = np.array(curve["forces"])
    speeds = np.array(curve["speeds"])
    assert np.all(np.diff(forces[speeds > 0]) < 0) and np.all(np.diff(forces[speeds < 0]) < 0)


def test_force_speed_rejects_bad_pressure(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "force-speed", "--supply-psi", "-1"]) == 2
    assert "positive" in capsys.readouterr().err


def test_sim_run_writes_csv_and_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "duration: 0.3\nseed: 3\nevents:\n"
        "  - {t: 0.0, spool: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]}\n"
        "  - {t: 0.1, fault: valve_stuck, actuator: 1, position: 0.0}\n"
        "  - {t: 0.2, isolation: false}\n"
        "output: out.csv\n"
    )
    assert main(["sim", "run", str(scenario), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 300
    table = np.loadtxt(tmp_path / "out.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "out.csv").read_text().splitlines()[0].split(",")
    assert table.shape == (300, len(header))
    t = table[:, header.index("t")]
    lengths = table[:, [header.index(f"lengths_{i}") for i in range(1, 7)]]
    assert t[-1] == pytest.approx(0.3)
    # actuator 1's spool stuck at 0.1 s, isolation off at 0.2 s: it moves less than the others
    assert lengths[-1, 0] - lengths[0, 0] < lengths[-1, 1] - lengths[0, 1]
    assert np.allclose(lengths[-1], lengths[-2], atol=5e-4)  # locked
    npz = tmp_path / "out.npz"
    assert main(["sim", "run", str(scenario), "--output", str(npz)]) == 0
    with np.load(npz) as data:
        assert data["lengths"].shape == (300, 6)
        assert np.allclose(data["lengths"], lengths, atol=1e-9)  # same seed, same run


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({}, "duration is required"),
        ({"duration": 1, "colour": 1}, "unknown key"),
        ({"duration": 1, "events": [{"t": 0, "fault": "gremlins"}]}, "unknown fault"),
        ({"duration": 1, "events": [{"t": 0, "fault": "valve_stuck", "actuator": 9}]}, "actuator"),
        ({"duration": 1, "events": [{"t": 0, "spool": [1, 2]}]}, "6 finite numbers"),
        ({"duration": 1, "events": [{"t": 0, "clear": "gremlins"}]}, "clear"),
    ],
)
def test_bad_scenarios_are_rejected(data: object, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(data)


def test_held_pose_scenario_reaches_the_pose() -> None:
    scenario = parse_scenario(
        {"duration": 1.5, "events": [{"t": 0.0, "hold_pose": [0, 0, 0.05, 0, 0, 2], "gain": 5.0}]}
    )
    series = run_scenario(Config(), scenario)
    final = series["pose"][-1]
    assert final[2] == pytest.approx(0.05, abs=2e-3)
    assert np.degrees(final[5]) == pytest.approx(2.0, abs=0.2)
