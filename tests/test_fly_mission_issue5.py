"""End to end: the mission features' scenarios flown by the controller in the built-in simulator.

Battery and cost areas (`battery_costs`), another drone on a known path (`known_drone`),
wind (`wind`, over a fixed set of seeds). The figures are computed here from the
simulator's own trajectory file (both vehicles), never copied from the controller:
battery left against capacity minus the steps flown, the hover at the cost-area point
against its wait steps, the separation of the two drones against the safety distance.
`pytest -s` prints them.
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
from verifly.scenarios import resolve
from verifly.sim import Scene, Simulator, read_trajectory
from verifly.world import unreal_to_ned

pytestmark = pytest.mark.timeout(60)

CLOCK = 10.0


def fly(sc: Scenario, out: Path, *, clock: float = CLOCK, **kw: Any) -> MissionResult:
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=clock, out_dir=out) as sim:
        opts = MissionOptions(clock_speed=clock, trajectory_from_sim=True, **kw)
        return run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=make_engine("storm"),
            out_dir=out,
            options=opts,
        )


def events(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


def sim_records(out: Path) -> list[dict[str, Any]]:
    lines = (out / "trajectory.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def grid_ned(sc: Scenario, p: tuple[int, int, int], vehicle_start_cm: tuple[float, ...]) -> tuple:
    """A grid point in a vehicle's own NED frame (metres from its start)."""
    return unreal_to_ned(sc.grid.point(p), tuple(vehicle_start_cm))  # type: ignore[arg-type]


def test_battery_and_cost_area_hover_and_battery_left(tmp_path: Path) -> None:
    sc = load_scenario(resolve("battery_costs"))
    result = fly(sc, tmp_path)
    assert result.outcome == "goal", result.message
    assert result.mode == "timed" and result.replans == 0
    evs = events(tmp_path)
    plan = next(e for e in evs if e["kind"] == "plan")
    steps_event = next(e for e in evs if e["kind"] == "steps")
    t0, dt = steps_event["t0_ns"], steps_event["step_ns"]  # integer ns
    capacity = sc.battery.capacity  # type: ignore[union-attr]

    # Moves flown, from the simulator's record (the first two commands are the take-off's
    # hold and the move to the start point, where the step clock starts).
    records = sim_records(tmp_path)
    moves = [
        r
        for r in records
        if r.get("event") == "command" and r.get("vehicle") == "SimpleFlight"
        if r.get("command") == "moveToPosition"
    ][2:]
    dones = [
        r
        for r in records
        if r.get("event") == "done" and r.get("command") == "moveToPosition" and r["ok"]
    ]
    assert len(moves) == plan["length"] == result.steps
    steps_flown = -((t0 - dones[-1]["ns"]) // dt)  # arrival's time step (ceiling, integers)
    assert steps_flown == result.time_steps == plan["time_steps"]
    assert result.battery_left == capacity - steps_flown == plan["battery_left"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["battery_left"] == result.battery_left
    arrival = next(e for e in evs if e["kind"] == "arrival")
    assert arrival["battery_left"] == result.battery_left

    # The hover: at every path point with waits, the drone stays within 0.1 m for at
    # least `waits` whole steps (and less than one step more: it moves on on time).
    samples = read_trajectory(tmp_path / "trajectory.jsonl")["SimpleFlight"]
    path, waits = plan["path"], plan["waits"]
    hovered = []
    for p, w in zip(path, waits, strict=True):
        if w == 0:
            continue
        target = grid_ned(sc, tuple(p), sc.start)
        near = [s.ns for s in samples if math.dist(s.pos, target) <= 0.1]
        dwell = max(near) - min(near)  # type: ignore[type-var, operator]
        hovered.append((tuple(p), w, dwell / 1e9))
        assert w * dt <= dwell <= (w + 1) * dt + 300_000_000, (p, w, dwell, dt)
    assert hovered and result.waits == sum(waits)
    print(
        f"\nbattery_costs: capacity {capacity}, {result.steps} moves + {result.waits} waits "
        f"= {steps_flown} steps, battery left {result.battery_left}; step {dt / 1e9:.3f} s; "
        f"hovered {[(p, w, round(d, 2)) for p, w, d in hovered]} (point, waits, seconds)"
    )


def test_known_drone_flown_on_the_same_clock_keeps_the_safety_distance(tmp_path: Path) -> None:
    sc = load_scenario(resolve("known_drone"))
    other = sc.other_drones[0]
    result = fly(sc, tmp_path)
    assert result.outcome == "goal", result.message
    assert result.mode == "timed"
    evs = events(tmp_path)
    plan = next(e for e in evs if e["kind"] == "plan")
    assert plan["waits"][0] > 0  # the plan waits for the crosser: flown as a hover
    traj = read_trajectory(tmp_path / "trajectory.jsonl")
    ours, theirs = traj["SimpleFlight"], traj[other.name]
    # The other drone flew its whole route, one grid point per step.
    end = grid_ned(sc, tuple(other.grid_path[-1]), sc.grid.point(tuple(other.grid_path[0])))
    assert math.dist(theirs[-1].pos, end) <= 0.1
    offset = unreal_to_ned(sc.grid.point(tuple(other.grid_path[0])), sc.start)
    times = sorted({s.ns for s in ours} | {s.ns for s in theirs})  # type: ignore[type-var]
    t_end = ours[-1].ns
    sep, when = min(
        (
            math.dist(
                position_at(ours, t),
                tuple(a + b for a, b in zip(position_at(theirs, t), offset, strict=True)),
            ),
            t,
        )
        for t in times
        if t <= t_end  # type: ignore[operator]
    )
    safety_m = other.safety_distance * sc.discretization_factor / 100.0
    print(
        f"\nknown_drone: min separation {sep:.3f} m at t={when / 1e9:.2f} s, safety distance "
        f"{safety_m:.1f} m; {result.steps} moves, {result.waits} waits"
    )
    assert sep > safety_m


def test_wind_policy_over_seeds(tmp_path: Path) -> None:
    sc = load_scenario(resolve("wind"))
    seeds = range(6)
    rows = []
    for seed in seeds:
        out = tmp_path / f"seed{seed}"
        r = fly(sc, out, gust_seed=seed)
        rows.append((seed, r.outcome, r.steps, r.drifts, r.replans, r.off_policy, r.probability))
    print("\nwind (seed, outcome, moves, drifts, replans, off-policy):")
    for row in rows:
        print("  ", row[:6])
    p = rows[0][6]
    n = len(rows)
    ok = sum(1 for r in rows if r[1] == "goal")
    lengths = [r[2] for r in rows if r[1] == "goal"]
    print(
        f"  success {ok}/{n} = {ok / n:.2f} vs guaranteed {p:.4f}; moves "
        f"{min(lengths)}..{max(lengths)}, mean {sum(lengths) / len(lengths):.1f}"
    )
    # Failures allowed: the smallest k with P(more than k failures) < 1% at probability p.
    allowed = next(
        k
        for k in range(n + 1)
        if sum(math.comb(n, j) * (1 - p) ** j * p ** (n - j) for j in range(k + 1, n + 1)) < 0.01
    )
    assert n - ok <= allowed
    # At least one drift the policy absorbed without a re-plan.
    assert any(r[1] == "goal" and r[3] > 0 and r[4] == 0 and r[5] == 0 for r in rows)
