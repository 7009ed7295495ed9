"""Stress: the world updater fed hundreds of scene changes per second while the drone flies.

The test changes the simulator's scene directly (spawn, move, destroy of up to ten
cubes, never within a few metres of the drone, its start or its goal) as fast as it can,
a fixed number of changes (not for a wall time: a loaded machine makes fewer in it),
then clears them. First it puts one cube across the path ahead, so some change cuts the
path however the random ones fall (on a quiet machine they all missed it). The mission must still end at the goal, leave no
thread behind, and log every change it saw: replaying the logged world events gives
exactly the world it ended with.
"""

from __future__ import annotations

import json
import math
import random
import threading
import time
from pathlib import Path

import pytest

from verifly.controller import MissionOptions, client_factory, run_mission
from verifly.engines.resolve import make_engine
from verifly.scenario import scenario_from_dict
from verifly.sim import Scene, SceneBox, Simulator

pytestmark = pytest.mark.timeout(90)

CLOCK = 8.0
CHANGES = 300  # scene changes the stressor makes while the drone flies
START = (500.0, 1000.0, 200.0)
GOAL = (2500.0, 1000.0, 200.0)
CUT = "Cube_cut"  # 14 m along the 20 m path: the random changes alone may all miss it


def small_scenario():  # type: ignore[no-untyped-def]
    return scenario_from_dict({
        "name": "stress",
        "discretization_factor": 100,
        "x_0": 0, "y_0": 0, "z_0": 0, "x_max": 3000, "y_max": 2000, "z_max": 1000,
        "start_x": START[0], "start_y": START[1], "start_z": START[2],
        "goal_x": GOAL[0], "goal_y": GOAL[1], "goal_z": GOAL[2],
        "fly": {"poll_interval": 0.05, "object_pattern": "Cube_.*"},
    })  # fmt: skip


def ned(p_cm: tuple[float, float, float]) -> tuple[float, float, float]:
    return ((p_cm[0] - START[0]) / 100, (p_cm[1] - START[1]) / 100, -(p_cm[2] - START[2]) / 100)


def test_many_changes_per_second_while_flying(tmp_path: Path) -> None:
    sc = small_scenario()
    rng = random.Random(11)
    stop = threading.Event()
    made: dict[str, int] = {"changes": 0}
    names = [f"Cube_s{i}" for i in range(10)]
    keep_clear = [ned(START), ned(GOAL)]

    def stressor(sim: Simulator) -> None:
        # Start once the drone has a command, i.e. flies.
        while not stop.is_set() and not sim.state().moving_command:
            time.sleep(0.001)
        with sim.world.lock:  # one cube across the path ahead: a cut whatever the timing
            sim.world.spawn(CUT, SceneBox(CUT, (14.0, 0.0, 0.0), (1.0, 1.0, 1.0)))
        while not stop.is_set() and made["changes"] < CHANGES:
            drone = sim.state().position
            name = rng.choice(names)
            centre = (rng.uniform(-4, 24), rng.uniform(-5, 5), rng.uniform(-6, 0))
            size = (rng.uniform(0.5, 3), rng.uniform(0.5, 3), rng.uniform(0.5, 3))
            if any(math.dist(centre, p) < 5.0 for p in (drone, *keep_clear)):
                continue
            with sim.world.lock:
                if name in sim.world.objects and rng.random() < 0.3:
                    sim.world.destroy(name)
                elif name in sim.world.objects:
                    sim.world.move_object(name, centre)
                else:
                    sim.world.spawn(name, SceneBox(name, centre, size))
            made["changes"] += 1
            time.sleep(0.002)
        with sim.world.lock:  # clear the way so the mission can end at the goal
            for n in (*names, CUT):
                sim.world.destroy(n)
            made["cleared_ns"] = sim.world.clock.now_ns

    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=CLOCK, out_dir=tmp_path) as sim:
        worker = threading.Thread(target=stressor, args=(sim,), name="test-stressor")
        worker.start()
        try:
            result = run_mission(
                sc,
                client_factory=client_factory("127.0.0.1", sim.port),
                engine=make_engine("storm"),
                out_dir=tmp_path,
                options=MissionOptions(
                    clock_speed=CLOCK,
                    trajectory_from_sim=True,
                    hold_timeout=600.0,
                    mission_timeout=1200.0,
                ),
            )
        finally:
            stop.set()
            worker.join(10)
    assert not worker.is_alive()
    assert result.outcome == "goal", result.message
    left = [t.name for t in threading.enumerate() if t.name.startswith("verifly-")]
    assert left == [], left

    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert [e["seq"] for e in events] == list(range(len(events))) and len(events) == result.events
    world = [e for e in events if e["kind"] == "world"]
    assert made["changes"] == CHANGES  # it really was stressed ...
    assert len(world) > 20  # ... and the watcher saw many of the changes (polling coalesces)
    # Every change the world took is in the log: one version per change, and replaying
    # the logged changes gives the world the mission ended with.
    discovered = next(e for e in events if e["kind"] == "discovered")
    applied = [e for e in world if e["action"] != "ignored"]
    ground = [e for e in events if e["kind"] == "ground"]  # the layers below the start
    assert result.world_version == discovered["count"] + len(ground) + len(applied)
    live = {o["name"] for o in discovered["objects"]} | ({"ground"} if ground else set())
    for e in applied:
        if e["action"] == "removed":
            live.remove(e["name"])
        else:
            live.add(e["name"])
    assert sorted(live) == result.objects
    # If the scene was cleared well before the drone arrived (when the watcher stops), the
    # watcher must have seen it: a second of simulated time is 20 of its polls or more.
    # Simulator time stamps (integer ns): the take-off's stamp plus the arrival's sim_ns.
    takeoff = next(e for e in events if e["kind"] == "takeoff")
    arrived_ns = takeoff["stamp_ns"] + next(e for e in events if e["kind"] == "arrival")["sim_ns"]
    if "cleared_ns" in made and made["cleared_ns"] + 1_000_000_000 <= arrived_ns:
        assert result.objects == ["ground"]
    assert result.replans >= 1  # some changes did cut the path
    # Each check and re-plan in the log names a model that exists.
    for e in events:
        if e["kind"] in ("check", "replan", "hold"):
            assert Path(e["model_file"]).exists()
