"""One JSON schema for `verifly plan --json`, `verifly check --json` and summary.json.

Every bundled scenario's plan and check output is validated against the shipped schema
(`verifly/data/plan.schema.json`), and the keys the schema defines once are recomputed
here from the plan's own path and waits: `moves` from the path, `time_steps` as moves
plus waits, `value` as the quantity `objective` names. One flown mission's summary.json
is validated too, its `plan` being the first plan in the same shape.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from verifly.cli.main import main
from verifly.controller import MissionOptions, client_factory, run_mission
from verifly.engines.resolve import make_engine
from verifly.planning.schema import schema, validate
from verifly.scenario import load_scenario
from verifly.scenarios import bundled_names, resolve
from verifly.sim import Scene, Simulator


def _moves(path: list[list[int]]) -> int:
    return sum(1 for a, b in zip(path, path[1:], strict=False) if a != b)


@pytest.mark.parametrize("name", bundled_names())
def test_plan_json_of_every_bundled_scenario_fits_the_schema(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plan", name, "--json", "--out", str(tmp_path)]) == 0
    d = json.loads(capsys.readouterr().out)
    validate(d, "plan")
    assert json.loads((tmp_path / "plan.json").read_text()) == d
    assert d["reachable"] and d["moves"] == d["length"] == _moves(d["path"])
    if d["kind"] in ("wind", "prob_drone", "composed"):
        # A composed policy is over the whole composed state: rows in extra.state_policy.
        rows = d["extra"]["state_policy"] if d["kind"] == "composed" else d["policy"]
        assert d["waits"] is None and rows
        # The composed value is Pmax; the policy's own probability attains it (1e-6).
        value = d["pmax"] if d["kind"] == "composed" else d["probability"]
        assert d["value"] == value and 0.0 < d["probability"] <= d["pmax"] + 1e-9
        if d["kind"] == "composed":
            assert d["probability"] == pytest.approx(d["pmax"], abs=1e-6)
        assert d["time_steps"] == len(d["path"]) - 1
        assert d["objective"].startswith("max probability")
        return
    assert d["time_steps"] == d["moves"] + sum(d["waits"])
    assert d["expected_moves"] == d["time_steps"] and d["probability"] == 1.0
    times = [d["times"][0] + i + sum(d["waits"][:i]) for i in range(len(d["path"]))]
    assert d["times"] == times and d["policy"] is None
    if d["kind"] == "mission":
        assert d["value"] == d["time_steps"] and d["objective"].startswith("min time steps")
        assert (d["battery_capacity"] is None) == ("s.t. battery" not in d["objective"])
    else:
        assert d["value"] == d["moves"] and d["objective"] == "min moves"


@pytest.mark.parametrize("name", bundled_names())
def test_check_json_of_every_bundled_scenario_fits_the_schema(
    name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["check", name, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    validate(d, "check")
    assert d["free_points"] <= d["grid_points"] == d["grid"][0] * d["grid"][1] * d["grid"][2]


def test_the_schema_rejects_what_it_does_not_define(tmp_path: Path, capsys) -> None:
    assert main(["plan", "demo", "--json", "--out", str(tmp_path)]) == 0
    d = json.loads(capsys.readouterr().out)
    for bad in (
        {**d, "moves": "39"},
        {**d, "surprise": 1},
        {k: v for k, v in d.items() if k != "objective"},
    ):
        with pytest.raises(jsonschema.ValidationError):
            validate(bad, "plan")
    jsonschema.Draft202012Validator.check_schema(schema())


@pytest.mark.timeout(90)
def test_summary_of_a_flown_mission_fits_the_schema(tmp_path: Path) -> None:
    sc = load_scenario(resolve("battery_costs"))
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=10.0, out_dir=tmp_path) as sim:
        result = run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=make_engine("storm"),
            out_dir=tmp_path,
            options=MissionOptions(clock_speed=10.0, trajectory_from_sim=True),
        )
    assert result.outcome == "goal", result.message
    summary = json.loads((tmp_path / "summary.json").read_text())
    validate(summary, "summary")
    plan = summary["plan"]
    validate(plan, "plan")
    assert plan["kind"] == "mission" and plan["policy"] is None
    assert summary["expected_moves"] == plan["expected_moves"] == plan["time_steps"]
    assert summary["time_steps"] == plan["time_steps"]  # flown on the plan's clock
