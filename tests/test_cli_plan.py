"""`verifly plan`, driven through the real entry point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from verifly.cli.main import main

KEYS = {
    "reachable",
    "length",
    "path",
    "path_ned",
    "engine",
    "states",
    "transitions",
    "timings",
    "model_file",
}

WALLED = """
name = "walled"
discretization_factor = 100
x_0 = 0
y_0 = 0
z_0 = 0
x_max = 600
y_max = 400
z_max = 200
start_x = 0
start_y = 0
start_z = 0
goal_x = 500
goal_y = 300
goal_z = 100

# A wall through the whole box: it blocks grid x = 2..4.
[[objects]]
min = [290, -100, -100]
max = [310, 500, 300]
"""


def test_json_demo(tmp_path: Path, capsys) -> None:
    code = main(["plan", "demo", "--json", "--out", str(tmp_path / "run")])
    out = capsys.readouterr().out
    assert code == 0
    data = json.loads(out)  # exactly one JSON object
    assert set(data) >= KEYS
    assert data["reachable"] is True and data["engine"] == "storm"
    assert data["length"] == len(data["path"]) - 1 == 39
    assert data["path"][0] == [40, 51, 2] and data["path"][-1] == [70, 42, 2]
    assert len(data["path_ned"]) == len(data["path"])
    assert {"build", "check", "total"} <= set(data["timings"])
    assert Path(data["model_file"]).is_file()
    assert Path(data["model_file"]).parent == tmp_path / "run"
    assert json.loads((tmp_path / "run" / "plan.json").read_text())["length"] == 39


def test_seed_encoding_text_output(tmp_path: Path, capsys) -> None:
    code = main(["plan", "demo", "--encoding", "seed", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert "39 moves" in out and "seed encoding" in out


def test_unreachable_exit_3(tmp_path: Path, capsys) -> None:
    scenario = tmp_path / "walled.toml"
    scenario.write_text(WALLED)
    code = main(["plan", str(scenario), "--json", "--out", str(tmp_path / "run")])
    data = json.loads(capsys.readouterr().out)
    assert code == 3
    assert data["reachable"] is False and data["length"] is None and data["path"] == []


def test_bad_scenario_exit_2(tmp_path: Path, capsys) -> None:
    scenario = tmp_path / "bad.toml"
    scenario.write_text(WALLED.replace("discretization_factor = 100", "discretization_factor = -1"))
    code = main(["plan", str(scenario), "--out", str(tmp_path / "run")])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "discretization_factor" in lines[0]
    assert "Traceback" not in captured.err


def test_missing_scenario_exit_2(tmp_path: Path, capsys) -> None:
    assert main(["plan", str(tmp_path / "nope.toml")]) == 2
    assert "file not found" in capsys.readouterr().err


def test_never_overwrites_user_files(tmp_path: Path, capsys) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "model.pm").write_text("my own model\n")
    assert main(["plan", "demo", "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert (out / "model.pm").read_text() == "my own model\n"
    assert Path(data["model_file"]).parent.parent == out


def test_default_out_is_under_runs(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["plan", "demo", "--json"]) == 0
    assert main(["plan", "demo", "--json"]) == 0
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2 and all(r.name.startswith("plan-") for r in runs)


@pytest.mark.parametrize("engine", ["nope"])
def test_bad_engine_flag(engine: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["plan", "demo", "--engine", engine])
    assert exc.value.code == 2


def test_auto_encoding_is_explicit_for_storm_and_for_its_wrappers(capsys, tmp_path):
    from verifly.engines.storm.engine import StormEngine
    from verifly.planning import auto_encoding
    from verifly.testing.faulty import FaultyEngine

    assert auto_encoding(StormEngine()) == "explicit"
    # A wrapper passes the declaration through: same route, so faults hit the default.
    assert auto_encoding(FaultyEngine(StormEngine())) == "explicit"
    assert main(["plan", "demo", "--json", "--out", str(tmp_path / "run")]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["encoding"] == "explicit" and data["engine"] == "storm"
    assert "lower bound" in data["precision"]
