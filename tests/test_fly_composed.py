"""End to end: the four bundled scenarios that combine features, flown by the
controller in the built-in simulator (loopback, the real cosysairsim client, clock 10x).

`wind_battery`, `patrol_costs` and `everything` are composed policies (flown by
`strategies.composed`: one decision per time step from the whole state observed);
`known_battery_costs` has nothing random and is flown as a schedule. The figures are
recomputed here from what the simulator recorded, never copied from the controller:

* battery left = capacity minus the time steps spent, the arrival's time step read off
  the simulator's stamp of the last move's end on the mission's step clock (moves,
  drifts and waits all count), checked against the plan's promise (never below 0; the
  schedule's exact figure);
* separations to every other drone at every step boundary (both at rest), from both
  vehicles' samples in `trajectory.jsonl`, against each drone's safety distance.

A stochastic flight may fail with the probability the plan leaves (`everything`: 0.17):
each scenario is flown over seeds 0.. until one reaches the goal, at most `TRIES`, and
every flight that does not reach it must end in a collision the trajectory shows.
`pytest -s` prints the figures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from sim_helpers import position_at
from verifly.controller import MissionOptions, MissionResult, client_factory, run_mission
from verifly.engines.resolve import make_engine
from verifly.scenario import Scenario, load_scenario
from verifly.scenarios import bundled_names, resolve
from verifly.sim import Scene, Simulator, read_trajectory
from verifly.world import unreal_to_ned

pytestmark = pytest.mark.timeout(240)

CLOCK = 10.0
TRIES = 3
NAMES = ("wind_battery", "patrol_costs", "known_battery_costs", "everything")
AT_REST = 0.2  # sample this fraction of a step before each boundary: every drone at rest


def fly(sc: Scenario, out: Path, seed: int) -> MissionResult:
    kw: dict[str, Any] = {"gust_seed": seed} if sc.wind is not None else {}
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=CLOCK, out_dir=out) as sim:
        opts = MissionOptions(clock_speed=CLOCK, trajectory_from_sim=True, traffic_seed=seed, **kw)
        return run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=make_engine("storm"),
            out_dir=out,
            options=opts,
        )


def events(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


def steps_spent(out: Path) -> tuple[int, int, int]:
    """(time steps to the end of our last move, step ns, t0 ns), from the simulator's
    record of its `moveToPosition` ends and the step clock the flight announced."""
    evs = events(out)
    clock = next(e for e in evs if e["kind"] == "steps")
    t0, dt = clock["t0_ns"], clock["step_ns"]
    records = [json.loads(x) for x in (out / "trajectory.jsonl").read_text().splitlines() if x]
    ends = [
        r["ns"]
        for r in records
        if r.get("event") == "done" and r.get("command") == "moveToPosition"
        if r.get("vehicle", "SimpleFlight") == "SimpleFlight" and r["ok"]
    ]
    return -((t0 - ends[-1]) // dt), dt, t0  # the step the last move ended in (ceiling)


def separations(sc: Scenario, out: Path, steps: int, dt: int, t0: int) -> dict[str, int]:
    """Per other drone, the least Chebyshev grid distance at the step boundaries 1..steps
    (sampled `AT_REST` of a step before each), both vehicles in our NED frame."""
    traj = read_trajectory(out / "trajectory.jsonl")
    ours = traj["SimpleFlight"]
    alpha = sc.grid.alpha / 100.0
    out_d: dict[str, int] = {}
    for d in sc.other_drones:
        theirs = traj[d.name]
        offset = unreal_to_ned(sc.grid.point(tuple(d.grid_path[0])), sc.start)
        least = math.inf
        for k in range(1, steps + 1):
            ns = t0 + k * dt - round(AT_REST * dt)
            a = position_at(ours, ns)
            b = tuple(p + o for p, o in zip(position_at(theirs, ns), offset, strict=True))
            least = min(least, max(round(abs(p - q) / alpha) for p, q in zip(a, b, strict=True)))
        out_d[d.name] = int(least)
    return out_d


def test_the_four_are_bundled() -> None:
    assert set(NAMES) <= set(bundled_names())


@pytest.mark.parametrize("name", NAMES)
def test_composed_scenario_flies_to_the_goal(name: str, tmp_path: Path) -> None:
    sc = load_scenario(resolve(name))
    rows = []
    for seed in range(TRIES):
        out = tmp_path / f"seed{seed}"
        r = fly(sc, out, seed)
        steps, dt, t0 = steps_spent(out)
        seps = separations(sc, out, steps, dt, t0)
        plan = next(e for e in events(out) if e["kind"] == "plan")
        rows.append((seed, r.outcome, r.steps, r.waits, r.drifts, steps, r.battery_left, seps))
        close = {d.name: seps[d.name] <= d.safety_distance for d in sc.other_drones}
        if r.outcome != "goal":
            # Only what the plan's probability leaves: a conflict, and the trajectory shows it.
            assert r.outcome == "collision" and any(close.values()), (r.outcome, r.message)
            continue
        assert not any(close.values()), seps  # every other drone kept at its distance
        assert r.time_steps == steps and r.steps + r.waits == steps
        if sc.battery is not None:
            assert r.battery_left == sc.battery.capacity - steps >= 0
            summary = json.loads((out / "summary.json").read_text())
            assert summary["battery_left"] == r.battery_left
        if sc.wind is not None or any(d.mode == "probabilistic" for d in sc.other_drones):
            assert r.mode == "composed" and r.off_policy == 0
            assert plan["probability"] > 0.5
        else:  # nothing random: the schedule, exactly
            assert r.mode == "timed" and steps == plan["time_steps"]
            assert r.battery_left == plan["battery_left"]
        break
    print(f"\n{name} (seed, outcome, moves, waits, drifts, steps, battery left, separations):")
    for row in rows:
        print("  ", row)
    assert rows[-1][1] == "goal", rows


def test_a_replan_mid_flight_has_a_row_for_the_state_the_pilot_builds(tmp_path: Path) -> None:
    """Off the policy the pilot asks for a new plan from its point, at the step that plan
    starts and on the battery left then: the new policy starts where the pilot stands
    (the known drone's clock at that step, the charge left, the patrol drone's progress
    as seen), so its first state has a row (a clock started at 0 would hold that charge
    only at step 0)."""
    from verifly.controller.strategies.composed import Observed, action_at, rows_of, state_of
    from verifly.model.features import Mission
    from verifly.planning import plan as plan_mission
    from verifly.world import World

    sc = load_scenario(resolve("everything"))
    world, mission = World.from_scenario(sc), Mission.from_scenario(sc)
    engine = make_engine("storm")
    first = plan_mission(world, mission, engine, workdir=tmp_path / "first")
    here, step = tuple(first.path[2]), 4  # two steps late: two hovered
    cap = sc.battery.capacity  # type: ignore[union-attr]
    route = [tuple(p) for p in sc.other_drones[0].grid_path]  # patrol, seen two along
    seen = Observed(progress={"patrol": 2}, points={"patrol": route[2]})  # type: ignore[dict-item]
    state = state_of(mission, here, step, cap, seen)  # type: ignore[arg-type]
    assert state["t"] == step and state["b"] == cap - step and state["k1"] == 2
    again = plan_mission(world, mission, engine, start=here, step=step,  # type: ignore[arg-type]
                         battery_level=cap - step, progress=[2],
                         workdir=tmp_path / "again")  # fmt: skip
    assert again.kind == "composed" and again.reachable and again.extra["start_step"] == step
    assert action_at(rows_of(again), state) is not None


def test_a_step_hovered_on_a_park_point_pays_its_wait(tmp_path: Path) -> None:
    """A move that lands after the next step began (a loaded host) leaves that step
    hovered; on a park point, with a wait owed, the model's only hover is `[noop]`, so
    the booked hover pays the wait. The state the pilot then builds has a row in the
    first policy (without it the pilot kept `w=1`, left the policy and spent the battery
    on a re-plan). The oracle is Storm's own policy: the row must be there."""
    from types import SimpleNamespace

    from verifly.controller.state import MissionClock, MissionState
    from verifly.controller.strategies.composed import ComposedStrategy, action_at, rows_of
    from verifly.controller.timing import StepClock
    from verifly.model.costs import wait_steps_at
    from verifly.model.features import Mission
    from verifly.model.missions import cost_areas_of
    from verifly.planning import plan as plan_mission
    from verifly.world import World

    sc = load_scenario(resolve("everything"))
    world, mission = World.from_scenario(sc), Mission.from_scenario(sc)
    first = plan_mission(world, mission, make_engine("storm"), workdir=tmp_path / "first")
    here = tuple(first.path[1])
    owed = wait_steps_at(cost_areas_of(world, sc.cost_areas), here)
    assert owed == 1 and tuple(first.path[2]) == here  # the plan enters the park, then noops

    clock = MissionClock(clock_speed=CLOCK)
    state = MissionState(world, tuple(tuple(p) for p in first.path), clock=clock)
    step = 2_495_000_000
    state.step_clock, state.plan, state.time_step = StepClock(t0=0, duration=step), first, 1
    state.pilot_point = here
    ctx = SimpleNamespace(features=mission, battery_capacity=sc.battery.capacity)  # type: ignore[union-attr]
    pilot = SimpleNamespace(state=state, ctx=ctx, spend=lambda: None)
    pilot.battery_left = lambda k=None: ctx.battery_capacity - (state.time_step if k is None else k)
    flight = ComposedStrategy()
    flight.seen.owed = owed  # as `landed` leaves it on entering the park point
    patrol = sc.other_drones[0]
    flight.seen.progress, flight.seen.points = (
        {patrol.name: 0},
        {patrol.name: tuple(patrol.grid_path[0])},
    )
    clock.observe(2 * step + step // 2)  # the move landed halfway through step 2
    with state.cond:
        flight._catch_up(pilot)  # type: ignore[arg-type]
        built = flight.composed_state(pilot, here)  # type: ignore[arg-type]
    assert state.time_step == 2 and built["w"] == 0 and built["b"] == sc.battery.capacity - 2  # type: ignore[union-attr]
    assert action_at(rows_of(first), built) is not None, built
    unpaid = dict(built, w=owed)
    assert action_at(rows_of(first), unpaid) is None  # the state the old booking built
