"""`verifly fly --fault-engine SPEC`: the resolved engine wrapped in `FaultyEngine`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from verifly.cli.main import main

pytestmark = pytest.mark.timeout(120)


def test_every_call_failing_ends_as_an_engine_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["fly", "battery_costs", "--fault-engine", "fail_after=0", "--json",
            "--clock-speed", "25", "--out", str(tmp_path / "run")]  # fmt: skip
    code = main(argv)
    out = json.loads(capsys.readouterr().out)
    assert code == 4 and out["outcome"] == "engine"
    assert "fault injected" in out["message"]
    print(f"FIGURE fault-engine cli: fail_after=0 -> exit {code}, {out['message']}")


def test_bad_spec_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["fly", "battery_costs", "--fault-engine", "explode=1",
                 "--out", str(tmp_path / "run")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "--fault-engine 'explode=1'" in err and "Traceback" not in err


def test_fault_sim_speed_flies_the_mission_on_the_slower_clock(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["fly", "known_drone", "--fault-sim-speed", "0.5", "--json",
            "--clock-speed", "10", "--out", str(tmp_path / "run")]  # fmt: skip
    code = main(argv)
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["outcome"] == "goal", out["message"]
    # Told 10, run at 5: simulated flight time per wall second stays below 5.
    assert out["sim_time"] < 0.5 * 10 * out["wall_time"]


@pytest.mark.parametrize("bad", ["0", "1.5", "nan", "-1"])
def test_bad_fault_sim_speed_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], bad: str
) -> None:
    code = main(["fly", "known_drone", "--fault-sim-speed", bad, "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "--fault-sim-speed" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
