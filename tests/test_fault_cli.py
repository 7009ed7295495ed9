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


def _drill(folder: Path) -> dict[tuple[str, str], dict]:
    data = json.loads((folder / "fault_engine.json").read_text(encoding="utf-8"))
    return {(r["model"], r["route"]): r for r in data["routes"]}


def test_the_fault_drill_flies_the_default_explicit_route(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Wrapping the engine must not change the route: with Storm the first plan of the
    plain `demo` goes to the numpy-built grid model, as without `--fault-engine`.

    (Before the wrapper passed the engine's declaration through, `--fault-engine`
    silently planned on the lean PRISM text, so the default route was never faulted.)
    """
    out = tmp_path / "run"
    argv = ["fly", "demo", "--fault-engine", "seed=1", "--json", "--clock-speed", "25",
            "--out", str(out)]  # fmt: skip
    code = main(argv)
    result = json.loads(capsys.readouterr().out)
    assert code == 0 and result["outcome"] == "goal", result["message"]
    routes = _drill(out)
    assert routes[("model", "explicit:grid")]["calls"] == 1
    assert ("model", "text") not in routes  # the first plan never went to the text
    # Path checks stay on the text route (the Pmax check model has no explicit twin).
    assert all(r == "text" for (m, r) in routes if m == "check_model")
    print(f"FIGURE fault drill routes on demo: {sorted(routes)}")


def test_faults_hit_the_explicit_mission_route(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`battery_costs` plans on the explicit cost route; every call there fails."""
    out = tmp_path / "run"
    argv = ["fly", "battery_costs", "--fault-engine", "fail_after=0", "--json",
            "--clock-speed", "25", "--out", str(out)]  # fmt: skip
    assert main(argv) == 4
    capsys.readouterr()
    routes = _drill(out)
    costs = routes[("mission_model", "explicit:costs")]
    assert costs["calls"] >= 1 and costs["faults"] == costs["calls"]
    assert [k for k in routes if k[1] == "text"] == []
