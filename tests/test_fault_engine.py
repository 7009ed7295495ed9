"""Engine faults and obstacles dropped on the path: hold, plan again, never fly an
unchecked plan; a move into a new obstacle is cut short in time."""

from __future__ import annotations

import dataclasses
import math
import random
import threading
from pathlib import Path
from typing import Any

import pytest

from test_fault_link import SEEDS, events, no_mission_threads, storm
from test_fault_link import fly as fly_link
from verifly.engines.base import Engine, EngineResult, PrismModel
from verifly.errors import InputError
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.sim import SceneBox, Simulator
from verifly.testing.faulty import FaultyEngine, from_spec

pytestmark = pytest.mark.timeout(120)
WALL_CLOCK = 10.0  # demo_fly's wall leaves a full-speed drone about 1 s (see test_fly_e2e)
AHEAD = 6.5  # m from the drone to the inserted cube's centre


def fly(*args: Any, **kw: Any) -> Any:
    """test_fault_link's flight with a 2 s reply bound: these tests are about the engine,
    and a loaded host has taken over 0.5 s (the link tests' bound) to answer a call."""
    kw.setdefault("rpc_timeout", 2.0)
    return fly_link(*args, **kw)


def wall() -> Any:
    """demo_fly with its wall, forcing a re-plan: here it appears 0.2 s after take-off
    (not 1 s), 9 m ahead of the drone, so these tests are about the engine, not about
    how fast a loaded host reacts at 10x (test_fly_e2e flies the scenario's own 1 s)."""
    scenario = load_scenario(resolve("demo_fly"))
    (event,) = scenario.events
    return dataclasses.replace(scenario, events=(event.model_copy(update={"at": 0.2}),))


def unchecked(result: Any) -> int:
    """Moves made on a path id that never passed the trust check (from the events)."""
    evs = events(result)
    bad = [e for e in evs if e["kind"] == "error" and e.get("what") == "untrusted_plan"]
    return len(bad)


def test_engine_fails_during_a_replan_then_recovers(tmp_path: Path) -> None:
    flown_unchecked = 0
    for seed in SEEDS[:2]:
        engine = FaultyEngine(storm(), fail_kinds=("new_path",), seed=seed)
        engine.toggle(True)
        timers: list[threading.Timer] = []

        def on_event(
            e: Any, state: Any, engine: FaultyEngine = engine, timers: list = timers
        ) -> None:
            d = e.to_dict()
            if d["kind"] == "failsafe" and d["failsafe"] == "engine" and not timers:
                t = threading.Timer(0.3, engine.toggle, args=(None,))
                t.start()
                timers.append(t)

        result, _ = fly(
            tmp_path / f"s{seed}",
            scenario=wall(),
            engine=engine,
            on_event=on_event,
            clock=WALL_CLOCK,
        )
        for t in timers:
            t.join()
        fs = [e for e in events(result) if e["kind"] == "failsafe" and e["failsafe"] == "engine"]
        assert result.outcome == "goal", result.message
        assert any(e["action"] == "hold" for e in fs)
        assert any(e["action"] == "recovered" for e in fs)
        assert result.replans >= 1 and engine.failures >= 1
        flown_unchecked += unchecked(result)
        no_mission_threads()
    print(f"\n[figure] engine failing during re-plans: unchecked plans flown {flown_unchecked}")
    assert flown_unchecked == 0


def test_a_replan_that_works_at_once_after_a_failure_reports_the_recovery(tmp_path: Path) -> None:
    # The engine fails the checker's re-plan (the first new_path call), then answers the
    # failsafe's immediate second try: that is the recovery, reported before the goal
    # (not at a later checker round, which may never come).
    engine = FaultyEngine(storm(), fail_kinds=("new_path",), fail_first=1)
    result, _ = fly(tmp_path, scenario=wall(), engine=engine, clock=WALL_CLOCK)
    actions = [
        e["action"] for e in events(result) if e["kind"] == "failsafe" and e["failsafe"] == "engine"
    ]
    assert result.outcome == "goal", result.message
    assert actions[:3] == ["hold", "replanned", "recovered"], actions
    assert engine.failures == 1 and unchecked(result) == 0
    no_mission_threads()


def test_engine_check_fails_but_the_path_is_re_checked_safe(tmp_path: Path) -> None:
    engine = FaultyEngine(storm(), fail_kinds=("check",), fail_rate=1.0)
    result, _ = fly(tmp_path, scenario=wall(), engine=engine, clock=WALL_CLOCK)
    fs = [e for e in events(result) if e["kind"] == "failsafe" and e["failsafe"] == "engine"]
    assert result.outcome == "goal", result.message
    assert fs and {e["action"] for e in fs} <= {"continue", "hold", "replanned", "recovered"}
    assert unchecked(result) == 0


class Corrupt(Engine):
    """An engine whose strategy teleports: its run skips a grid point."""

    name = "corrupt"

    def __init__(self, inner: Engine) -> None:
        self.inner = inner

    def solve(self, model: PrismModel, *, workdir: Path, timeout: float) -> EngineResult:
        res = self.inner.solve(model, workdir=workdir, timeout=timeout)
        if model.name == "model" and len(res.run) > 4:
            del res.run[2]
        return res


def test_a_wrong_first_plan_is_refused_and_nothing_flies(tmp_path: Path) -> None:
    result, sim = fly(tmp_path, engine=Corrupt(storm()))
    kinds = [e["kind"] for e in events(result)]
    assert result.outcome == "engine" and "independent check" in result.message
    assert "plan_refused" in kinds and "takeoff" not in kinds
    assert result.steps == 0 and sim.state().landed


def test_fault_engine_spec() -> None:
    e = from_spec(
        storm(), "fail_after=2,recover_after=5,fail_first=1,slow=0.1,kinds=new_path+check"
    )
    assert e.fail_after == 2 and e.recover_after == 5 and e.fail_kinds == ("new_path", "check")
    assert e.fail_first == 1
    with pytest.raises(InputError, match="unknown item"):
        from_spec(storm(), "explode=1")


def test_obstacle_inserted_on_the_current_path(tmp_path: Path) -> None:
    hold_times, clearances, collisions = [], [], 0
    for seed in SEEDS:
        rng = random.Random(seed)
        at = rng.randint(3, 20)
        box: dict[str, Any] = {}
        done = threading.Event()

        def drop(sim: Simulator, at: int = at, box: dict = box, done: Any = done) -> None:
            # When the drone is `at` m along the x-run of the first path (the simulator's
            # own reading), a 1 m cube AHEAD m further on: beyond the braking horizon of
            # a drone at 5 m/s (2 m, plus a poll and a re-check's reaction at this clock:
            # 4 m), so it must stop before it (see test_fly_segments for drops
            # inside the horizon).
            w = sim.world
            assert w is not None
            while not done.wait(0.0005):
                with w.lock:
                    v = w.vehicle("")
                    x = v.pos[0] - v.start[0]
                    if x >= at:
                        box["ns"] = w.clock.now_ns
                        ahead = (v.start[0] + x + AHEAD, v.start[1], v.pos[2])
                        w.spawn("Cube_inserted", SceneBox("Cube_inserted", ahead, (1.0, 1.0, 1.0)))
                        return

        def setup(sim: Simulator, drop: Any = drop) -> None:
            threading.Thread(target=drop, args=(sim,), name="test-drop", daemon=True).start()

        # A reaction-time test: a slower clock keeps a scheduling hiccup of the loaded
        # 2-core machine from eating the whole simulated reaction time.
        try:
            result, sim = fly(tmp_path / f"s{seed}", setup=setup, clock=10.0)
        finally:
            done.set()
        evs = events(result)
        takeoff = next(e for e in evs if e["kind"] == "takeoff")
        blocked = [e for e in evs if e["kind"] in ("blocked", "guard", "preempt")]
        collisions += bool(sim.events("collision"))
        assert result.outcome == "goal", result.message
        if box and blocked:
            held_ns = takeoff["stamp_ns"] + blocked[0]["sim_ns"] - box["ns"]
            hold_times.append(held_ns / 1e9)  # the figure in seconds; ns are exact
        if result.min_clearance_m is not None:
            clearances.append(result.min_clearance_m)
        no_mission_threads()
    print(
        f"\n[figure] obstacle inserted on the path: insert-to-hold max "
        f"{max(hold_times, default=math.nan):.3f} s (sim), minimum clearance "
        f"{min(clearances, default=math.nan):.2f} m, collisions {collisions}"
    )
    assert collisions == 0
    assert hold_times and max(hold_times) < 2.0
