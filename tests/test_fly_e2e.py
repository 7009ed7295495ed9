"""End to end: the shipped demo missions against the built-in simulator over loopback.

Each test runs the real controller (three threads, Storm in its child process) against
`verifly.sim.Simulator` at an accelerated clock. Clearance is checked here from the
simulator's own trajectory file, with the box geometry computed from the scenario in the
test, counting each box only from the simulated time it appeared.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path
from typing import Any

import pytest

from verifly.cli.main import main
from verifly.controller import MissionOptions, MissionResult, client_factory, run_mission
from verifly.engines.resolve import make_engine
from verifly.objectfile import read_object_file
from verifly.scenario import Scenario, load_scenario
from verifly.scenarios import resolve
from verifly.sim import Scene, Simulator, read_trajectory
from verifly.world import Box

pytestmark = pytest.mark.timeout(60)

CLOCK = 25.0
# demo_fly_behind's block lands at a fixed simulated time, so a stall of the loaded
# machine costs it clock-speed times as much flight: fly it on a slower clock.
BEHIND_CLOCK = 10.0
# demo_fly's wall appears about 1 s of full-speed flight before the drone could
# no longer stop short of it: a stall of the loaded machine must not eat that at 25x.
WALL_CLOCK = 10.0


def fly(
    name: str, out: Path, *, clock: float = CLOCK, scenario: Scenario | None = None, **kw: Any
) -> MissionResult:
    sc = scenario or load_scenario(resolve(name))
    engine = make_engine("storm")
    on_event = kw.pop("on_event", None)
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=clock, out_dir=out) as sim:
        opts = MissionOptions(clock_speed=clock, trajectory_from_sim=True, **kw)
        return run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=engine,
            out_dir=out,
            options=opts,
            on_event=on_event,
        )


def ned_box(box: Box, start: tuple[float, float, float]) -> tuple[list[float], list[float]]:
    """A scenario box (Unreal cm, z up) in the simulator's NED metres."""
    a = [(box.min[i] - start[i]) / 100.0 for i in range(2)] + [-(box.max[2] - start[2]) / 100.0]
    b = [(box.max[i] - start[i]) / 100.0 for i in range(2)] + [-(box.min[2] - start[2]) / 100.0]
    return a, b


def box_distance(p: tuple[float, ...], lo: list[float], hi: list[float]) -> float:
    gap = [max(lo[i] - p[i], 0.0, p[i] - hi[i]) for i in range(3)]
    return math.sqrt(sum(g * g for g in gap))


def clearance(sc: Scenario, out: Path) -> float:
    """Smallest distance from the flown trajectory to any box present at the time (m)."""
    traj = out / "trajectory.jsonl"
    samples = read_trajectory(traj)["SimpleFlight"]
    spawned: dict[str, int] = {}  # simulator instants, integer ns
    for line in traj.read_text().splitlines():
        obj = json.loads(line)
        if obj.get("event") == "scene" and obj["action"] == "spawn":
            spawned[obj["name"]] = obj["ns"]
    boxes = [(o.box, 0) for o in sc.objects]
    for e in sc.events:
        assert e.action == "spawn" and e.min is not None and e.max is not None
        boxes.append((Box(e.min, e.max), spawned[e.name]))  # each event must have fired
    best = math.inf
    for box, since in boxes:
        lo, hi = ned_box(box, sc.start)
        for s in samples:
            if s.ns >= since:  # type: ignore[operator]
                best = min(best, box_distance(s.pos, lo, hi))
    return best


def events(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


def assert_report(out: Path, result: MissionResult) -> None:
    evs = events(out)  # every line parses
    assert [e["seq"] for e in evs] == list(range(len(evs)))
    assert len(evs) == result.events
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "summary.json").exists() and json.loads((out / "summary.json").read_text())
    assert read_trajectory(out / "trajectory.jsonl")["SimpleFlight"]
    models = sorted((out / "models").glob("*/*.pm"))
    assert models, "no PRISM model kept"
    for pm in models:
        assert pm.with_suffix(".props").exists()
        assert "mdp" in pm.read_text()
    # Every model an event names is in the report folder.
    for e in evs:
        if "model_file" in e:
            assert Path(e["model_file"]).exists()
            assert Path(e["model_file"]).resolve().is_relative_to(out.resolve())


def no_mission_threads() -> None:
    left = [t.name for t in threading.enumerate() if t.name.startswith("verifly-")]
    assert left == [], left


def test_demo_wall_forces_one_replan_over_it(tmp_path: Path) -> None:
    sc = load_scenario(resolve("demo_fly"))
    result = fly("demo_fly", tmp_path, clock=WALL_CLOCK)
    assert result.outcome == "goal", result.message
    assert result.exit_code == 0
    assert result.replans == 1
    evs = events(tmp_path)
    kinds = [e["kind"] for e in evs]
    assert kinds.count("replan") == 1 and "blocked" in kinds and kinds[-2:] == ["released", "audit"]
    replan = next(e for e in evs if e["kind"] == "replan")
    # The new path flies over the 11 m wall (grid z above 11 + margin) ...
    assert max(p[2] for p in replan["path"]) >= 12
    # ... and starts where the drone stopped, ahead of where it took off (no flying back).
    first = next(e for e in evs if e["kind"] == "plan")["path"]
    k = first.index(replan["path"][0])
    assert k > 0
    wall = next(e for e in evs if e["kind"] == "world" and e["action"] == "added")
    assert wall["name"] == "TemplateCube_Rounded_wall"
    assert clearance(sc, tmp_path) > sc.sim.drone_radius / 100.0
    assert_report(tmp_path, result)
    no_mission_threads()


def test_block_where_the_drone_has_been_causes_no_replan(tmp_path: Path) -> None:
    sc = load_scenario(resolve("demo_fly_behind"))
    result = fly("demo_fly_behind", tmp_path, clock=BEHIND_CLOCK)
    assert result.outcome == "goal", result.message
    assert result.replans == 0
    evs = events(tmp_path)
    added = [e for e in evs if e["kind"] == "world" and e["action"] == "added"]
    assert [e["name"] for e in added] == ["TemplateCube_Rounded_behind"]
    checks = [e for e in evs if e["kind"] == "check" and e["seq"] > added[0]["seq"]]
    assert checks and all(c["ok"] for c in checks)  # checked, and still possible
    assert result.steps == next(e for e in evs if e["kind"] == "plan")["length"]
    assert clearance(sc, tmp_path) > sc.sim.drone_radius / 100.0
    assert_report(tmp_path, result)
    no_mission_threads()


def test_synchronous_twin_flies_the_same_mission(tmp_path: Path) -> None:
    result = fly("demo_fly", tmp_path, threaded=False)
    assert result.outcome == "goal", result.message
    assert result.replans == 1
    replan = next(e for e in events(tmp_path) if e["kind"] == "replan")
    assert max(p[2] for p in replan["path"]) >= 12
    no_mission_threads()


def test_voxel_discovery_flies_the_demo_too(tmp_path: Path) -> None:
    result = fly("demo_fly", tmp_path, clock=WALL_CLOCK, discovery="voxel")
    assert result.outcome == "goal", result.message
    assert result.replans == 1
    evs = events(tmp_path)
    assert next(e for e in evs if e["kind"] == "discovered")["source"] == "voxel"
    added = [e for e in evs if e["kind"] == "world"]
    assert [e["action"] for e in added] == ["added"]  # the wall, once; no renaming churn
    assert (tmp_path / "voxels.binvox").exists()


def test_ctrl_c_lands_no_thread_and_reports(tmp_path: Path) -> None:
    def interrupt(e: Any, state: Any) -> None:
        if e.kind == "step" and e.data["index"] >= 4:  # a segment may pass 4
            raise KeyboardInterrupt

    result = fly("demo_fly_behind", tmp_path, on_event=interrupt)
    assert result.outcome == "interrupted" and result.exit_code == 130
    kinds = [e["kind"] for e in events(tmp_path)]
    assert "hovering" in kinds and kinds[-2:] == ["released", "audit"]
    assert (tmp_path / "figure.png").exists()
    no_mission_threads()


def _variant(name: str, events_: list[dict[str, Any]], **extra: Any) -> Scenario:
    """A shipped scenario with other scripted events (written as a TOML file)."""
    from verifly.scenario import scenario_from_dict

    base = load_scenario(resolve(name))
    data: dict[str, Any] = {
        "discretization_factor": base.discretization_factor,
        **{f"{a}_0": v for a, v in zip("xyz", base.origin, strict=True)},
        **{f"{a}_max": v for a, v in zip("xyz", base.upper, strict=True)},
        **{f"start_{a}": v for a, v in zip("xyz", base.start, strict=True)},
        **{f"goal_{a}": v for a, v in zip("xyz", base.goal, strict=True)},
        "objects": [{"name": o.name, "min": list(o.min), "max": list(o.max)} for o in base.objects],
        "events": events_,
        "name": f"{name}_variant",
        **extra,
    }
    return scenario_from_dict(data)


def test_goal_walled_in_mid_flight_is_unreachable_after_the_hold_timeout(tmp_path: Path) -> None:
    cage = {"at": 2.0, "action": "spawn", "name": "TemplateCube_cage",
            "min": [6500, 3700, -100], "max": [7500, 4700, 2900]}  # fmt: skip
    sc = _variant("demo_fly", [cage])
    result = fly("x", tmp_path, scenario=sc, hold_timeout=20.0)
    assert result.outcome == "unreachable" and result.exit_code == 3, result.message
    kinds = [e["kind"] for e in events(tmp_path)]
    assert "hold" in kinds and "hovering" in kinds
    no_mission_threads()


def test_box_dropped_on_the_drone_is_a_collision(tmp_path: Path) -> None:
    # 2 s after take-off the drone is a few metres along y 51 m: cover that whole stretch.
    drop = {"at": 2.0, "action": "spawn", "name": "TemplateCube_drop",
            "min": [3900, 4900, 0], "max": [5000, 5300, 500]}  # fmt: skip
    sc = _variant("demo_fly", [drop])
    result = fly("x", tmp_path, scenario=sc)
    assert result.outcome == "collision" and result.exit_code == 6, result.message
    no_mission_threads()


def test_cli_flies_writes_objects_and_says_where_the_report_is(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, objects = tmp_path / "report", tmp_path / "objects.txt"
    code = main(["fly", "demo_fly_behind", "--out", str(out), "--clock-speed", str(BEHIND_CLOCK),
                 "--write-objects", str(objects)])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert f"report in {out}" in captured.out
    assert (out / "figure.png").exists()
    sc = load_scenario(resolve("demo_fly_behind"))
    assert read_object_file(objects) == [o.box for o in sc.objects]
    # Refuses to overwrite it the next time, before flying.
    code = main(["fly", "demo_fly_behind", "--out", str(tmp_path / "again"),
                 "--write-objects", str(objects)])  # fmt: skip
    assert code == 2
    assert "exists" in capsys.readouterr().err
    no_mission_threads()


def test_cli_lost_connection_is_exit_5(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["fly", "demo_fly", "--airsim", f"127.0.0.1:{port}", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 5
    assert err.strip().splitlines()[-1].startswith("verifly fly: error:")
    no_mission_threads()


def test_cli_against_a_running_simulator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = load_scenario(resolve("demo_fly_behind"))
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=BEHIND_CLOCK) as sim:
        code = main(["fly", "demo_fly_behind", "--airsim", f"127.0.0.1:{sim.port}",
                     "--clock-speed", str(BEHIND_CLOCK), "--out", str(tmp_path), "--json"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    result = json.loads(out.strip().splitlines()[-1])
    assert result["outcome"] == "goal" and result["replans"] == 0
    assert read_trajectory(tmp_path / "trajectory.jsonl")["SimpleFlight"]
    no_mission_threads()
