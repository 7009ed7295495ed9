"""The audit against a simulator that keeps no record for us (a real AirSim's case).

The controller then lists every object of the scene at the start, whatever its name, and
every object the listing gains in flight, and measures clearance from its own readings.
Here `verifly sim` stands in for AirSim: its trajectory goes to a folder of its own, and
the controller is told it must record the scene itself.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from verifly.controller import MissionOptions, client_factory, run_mission
from verifly.engines.resolve import make_engine
from verifly.scenario import scenario_from_dict
from verifly.sim import Scene, Simulator

LAMP = Path(__file__).parent / "data" / "close_boxes_lamp.toml"


def test_the_audit_lists_the_whole_scene_itself(tmp_path: Path) -> None:
    data = tomllib.loads(LAMP.read_text(encoding="utf-8"))
    for o in data["objects"]:
        if o["name"] == "Lamp_1":  # off the path: discovery ignores it, the audit must not
            o["min"], o["max"] = [900, 100, 0], [1000, 200, 300]
    data["events"] = [{
        "at": 0.3, "relative_to": "takeoff", "action": "spawn", "name": "Lamp_2",
        "min": [300, 800, 0], "max": [360, 860, 250],
    }]  # fmt: skip
    sc = scenario_from_dict(data, source="lamp_airsim")
    with Simulator(
        Scene.from_scenario(sc), port=0, clock_speed=10.0, out_dir=tmp_path / "sim"
    ) as sim:
        result = run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=make_engine("storm"),
            out_dir=tmp_path / "fly",
            options=MissionOptions(clock_speed=10.0, figure=False, trajectory_from_sim=False),
        )
    assert result.outcome == "goal", result.message
    events = [json.loads(x) for x in (tmp_path / "fly" / "events.jsonl").read_text().splitlines()]
    listed = next(e for e in events if e["kind"] == "scene" and e["action"] == "listed")
    assert {o["name"] for o in listed["objects"]} >= {"Lamp_1", "TemplateCube_Rounded_a"}
    appeared = [e for e in events if e["kind"] == "scene" and e["action"] == "appeared"]
    assert [o["name"] for e in appeared for o in e["objects"]] == ["Lamp_2"]
    assert appeared[0]["sim_ns"] is not None and appeared[0]["sim_ns"] >= 0.3e9 - 1
    summary = json.loads((tmp_path / "fly" / "summary.json").read_text())
    audit = summary["audit"]
    assert audit["source"] == "telemetry" and audit["objects"] >= 4 and not audit["unsafe"]
    # The clearance is measured from the controller's own readings, against every box.
    boxes = {o["name"]: (o["min"], o["max"]) for o in listed["objects"]}
    boxes.update({o["name"]: (o["min"], o["max"]) for e in appeared for o in e["objects"]})
    start = sc.start
    best = math.inf
    for line in (tmp_path / "fly" / "trajectory.jsonl").read_text().splitlines():
        pos = json.loads(line)["pos"]  # NED metres from the start
        p = (start[0] + 100 * pos[0], start[1] + 100 * pos[1], start[2] - 100 * pos[2])
        for lo, hi in boxes.values():
            gap = [max(lo[k] - p[k], 0.0, p[k] - hi[k]) for k in range(3)]
            best = min(best, math.sqrt(sum(g * g for g in gap)) / 100.0)
    assert summary["min_clearance_m"] <= best + 1e-9
    assert best >= sc.sim.drone_radius / 100.0
