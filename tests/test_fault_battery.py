"""The battery and out-of-box failsafes, flown in the built-in simulator.

Battery: the bundled `battery_costs` mission (capacity 24, an 18-step plan) with
`[failsafe]` levels set so they fire in flight. The battery is capacity minus the time
steps flown (moves and waits alike); the pilot reports it after every step.

Out of the box: a second client (the test) moves the drone outside the box of
operation with the simulator's own API while the mission flies; the watcher sees it,
the drone holds, and after `out_of_box_hold` the mission re-plans back in (`hold`) or
ends with a landing (`land`).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from verifly.controller import MissionOptions, MissionResult, client_factory, run_mission
from verifly.controller.failsafe import safe_landing
from verifly.discovery import ground_box, mission_world
from verifly.engines.resolve import make_engine
from verifly.scenario import FailsafeSettings, Scenario, load_scenario, scenario_from_dict
from verifly.scenarios import resolve
from verifly.sim import Scene, Simulator
from verifly.world import Box

pytestmark = pytest.mark.timeout(120)

CLOCK = 25.0
STORM = make_engine("storm")


def fly(tmp: Path, sc: Scenario, on_sim: Any = None, **opts: Any) -> MissionResult:
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=CLOCK, out_dir=tmp) as sim:
        worker = None
        if on_sim is not None:
            worker = threading.Thread(target=on_sim, args=(sim,), name="test-pusher")
            worker.start()
        try:
            return run_mission(
                sc,
                client_factory=client_factory("127.0.0.1", sim.port),
                engine=STORM,
                out_dir=tmp,
                options=MissionOptions(
                    clock_speed=CLOCK, trajectory_from_sim=True, figure=False, **opts
                ),
            )
        finally:
            if worker is not None:
                worker.join(10)


def events(result: MissionResult) -> list[dict[str, Any]]:
    return [json.loads(x) for x in Path(result.files["events"]).read_text().splitlines()]


def failsafe_story(result: MissionResult, kind: str) -> list[tuple[Any, ...]]:
    return [
        (e["action"], e.get("level", e.get("position")))
        for e in events(result)
        if e["kind"] == "failsafe" and e["failsafe"] == kind
    ]


def battery_costs(**levels: int) -> Scenario:
    return replace(load_scenario(resolve("battery_costs")), failsafe=FailsafeSettings(**levels))


def test_battery_warns_then_lands(tmp_path: Path) -> None:
    t = time.monotonic()
    result = fly(tmp_path, battery_costs(battery_warn=20, battery_land=10))
    wall = time.monotonic() - t
    story = failsafe_story(result, "battery")
    assert story == [("warn", 20), ("land", 10)]
    assert result.outcome == "error" and "battery at 10" in result.message
    assert result.time_steps == 14 and result.battery_left == 10
    kinds = [e["kind"] for e in events(result)]
    assert "arrival" not in kinds and "landed" in kinds  # landed where it was, not hovering
    landed = next(e for e in events(result) if e["kind"] == "landed")
    assert landed.get("failsafe") == "battery"
    assert result.threads_left == []
    print(
        f"FIGURE battery warn/land: {story} -> outcome {result.outcome} "
        f"({result.message}); {result.time_steps} steps, battery left {result.battery_left}; "
        f"{wall:.1f} s wall"
    )


def test_battery_return_lands_at_the_nearest_safe_landing(tmp_path: Path) -> None:
    # The mission flies on the layer just above the ground: the safe landing is right
    # below the drone, so it lands where the return level finds it.
    t = time.monotonic()
    sc = battery_costs(battery_warn=20, battery_return=16, battery_land=2)
    result = fly(tmp_path, sc)
    wall = time.monotonic() - t
    evs = events(result)
    story = failsafe_story(result, "battery")
    assert [a for a, _ in story] == ["warn", "return", "returning", "landing"]
    assert story[0][1] == 20 and story[1][1] == 16
    returning = next(e for e in evs if e.get("action") == "returning")
    at, to = returning["at"], returning["to"]
    assert to == at and at[2] == 1  # layer 0 is the ground
    landing = next(e for e in evs if e.get("action") == "landing")
    assert landing["at"] == to and landing["level"] == 16
    assert result.outcome == "error" and "battery_return" in result.message
    assert result.time_steps == 8 and result.battery_left == 16
    assert any(e["kind"] == "landed" and e.get("failsafe") == "battery" for e in evs)
    assert result.threads_left == []
    print(
        f"FIGURE battery return: {story} (safe landing {tuple(to)}) -> outcome "
        f"{result.outcome} ({result.message}); {wall:.1f} s wall"
    )


def test_battery_return_descends_from_above_the_ground(tmp_path: Path) -> None:
    # The goal is two layers up and 11 moves away: after 10 steps the drone is at least
    # one layer above the lowest free layer (1: layer 0 is the ground), wherever the
    # plan put its climbs, so the return must fly down before it lands.
    sc = scenario_from_dict({
        "name": "climb", "discretization_factor": 100,
        "x_0": 0, "y_0": 0, "z_0": 0, "x_max": 1200, "y_max": 800, "z_max": 500,
        "start_x": 100, "start_y": 400, "start_z": 100,
        "goal_x": 1000, "goal_y": 400, "goal_z": 300,
        "battery": {"capacity": 30},
        "failsafe": {"battery_warn": 25, "battery_return": 20, "battery_land": 5},
    })  # fmt: skip
    t = time.monotonic()
    result = fly(tmp_path, sc)
    wall = time.monotonic() - t
    evs = events(result)
    story = failsafe_story(result, "battery")
    assert [a for a, _ in story] == ["warn", "return", "returning", "landing"]
    returning = next(e for e in evs if e.get("action") == "returning")
    at, to = returning["at"], returning["to"]
    assert at[2] >= 2 and to == [at[0], at[1], 1]
    # A step event says how it was flown (step, rejoin, return) in `how`.
    down = [e for e in evs if e["kind"] == "step" and e["how"] == "return"]
    assert all(e["point"][:2] == at[:2] and e["seq"] > returning["seq"] for e in down)
    assert [e["point"][2] for e in down] == list(range(at[2] - 1, 0, -1))
    landing = next(e for e in evs if e.get("action") == "landing")
    assert landing["at"] == to and landing["level"] == 20 - len(down)
    assert result.outcome == "error" and "battery_return" in result.message
    assert any(e["kind"] == "landed" and e.get("failsafe") == "battery" for e in evs)
    assert result.threads_left == []
    print(
        f"FIGURE battery return (descent): {story}; from {tuple(at)} down {len(down)} "
        f"layer(s) to {tuple(to)} -> outcome {result.outcome} ({result.message}); "
        f"{wall:.1f} s wall"
    )


def test_safe_landing_is_straight_down_to_the_lowest_free_layer() -> None:
    sc = load_scenario(resolve("battery_costs"))
    world = mission_world(sc)
    world.add_object(ground_box(sc))  # type: ignore[arg-type]
    assert safe_landing(world, (1, 4, 2)) == (1, 4, 1)  # above the ground layer
    assert safe_landing(world, (1, 4, 1)) == (1, 4, 1)  # already there
    bare = mission_world(sc)
    assert safe_landing(bare, (6, 2, 2)) == (6, 2, 0)  # no ground: the bottom layer
    bare.add_object(Box((500.0, 100.0, 0.0), (700.0, 300.0, 20.0)))  # a low roof
    assert safe_landing(bare, (6, 2, 2)) == (6, 2, 2)  # blocked right below: stay


def _now_ns(sim: Simulator) -> int:
    with sim.world.lock:  # type: ignore[union-attr]
        return sim.world.clock.now_ns  # type: ignore[union-attr]


def _push_out(sim: Simulator, where: tuple[float, float, float], hold_ns: int) -> None:
    """Once the drone flies, hold it outside the box for `hold_ns` simulated nanoseconds
    (simulated, like the failsafe's `out_of_box_hold`: the machine's load cannot change
    which of the two is longer). The 20 s wall limits only bound this helper thread."""
    end = time.monotonic() + 20
    while time.monotonic() < end and not sim.state().moving_command:
        time.sleep(0.005)
    stop = _now_ns(sim) + hold_ns
    end = time.monotonic() + 20
    while _now_ns(sim) < stop and time.monotonic() < end:
        with sim.world.lock:  # the simulator's own state: as if a gust blew it there
            v = sim.world.vehicle("")
            v.pos = v.world(where)
            v.vel = (0.0, 0.0, 0.0)
        time.sleep(0.01)


@pytest.mark.parametrize("action", ["land", "hold"])
def test_out_of_box(tmp_path: Path, action: str) -> None:
    sc = replace(
        load_scenario(resolve("battery_costs")),
        battery=None,
        cost_areas=(),
        failsafe=FailsafeSettings(out_of_box_action=action, out_of_box_hold=1.0),  # type: ignore[arg-type]
    )
    # 3 m beyond the box's low-y side (NED y is Unreal y / 100 from the start at y = 4 m).
    outside = (1.0, -7.0, 0.0)
    t = time.monotonic()
    hold_ns = 3_000_000_000  # 3 s simulated: past out_of_box_hold (1 s), then let go
    result = fly(tmp_path, sc, on_sim=lambda sim: _push_out(sim, outside, hold_ns))
    wall = time.monotonic() - t
    story = [a for a, _ in failsafe_story(result, "box")]
    assert story[0] == "hold"
    if action == "land":
        assert "land" in story
        assert result.outcome == "error" and "left the box" in result.message
    else:
        assert "replan" in story  # held out past out_of_box_hold: re-plan back in
        assert result.outcome == "goal", result.message
    assert result.threads_left == []
    print(f"FIGURE out-of-box ({action}): {story} -> outcome {result.outcome}; {wall:.1f} s wall")
