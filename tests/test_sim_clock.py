"""The controller flies on the simulator's clock: slow and paused simulators.

The built-in simulator is made to run at 30 % of its nominal clock speed
(`Faults.set(sim_speed=0.3)`, as a loaded host or a real AirSim under load does) or is
paused (`simPause`, through the API) while the controller still believes the nominal
speed. Every figure is computed here from the simulator's own trajectory file, for both
vehicles, at the exact step boundaries `t0 + k * step` in the API's integer nanoseconds
(never rounded seconds): at every boundary each drone rests on the grid point its
schedule puts it at (ours: the plan's path with its waits; the other: its route, one
point per step), the two are never within the safety distance, the continuous
separation stays above it, and the battery left is capacity minus the step of arrival.
`pytest -s` prints the figures.
"""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from sim_helpers import position_at
from verifly.controller import MissionOptions, MissionResult, client_factory, run_mission
from verifly.engines.resolve import make_engine
from verifly.scenario import Scenario, load_scenario, scenario_from_dict
from verifly.scenarios import resolve
from verifly.sim import Scene, Simulator, read_trajectory
from verifly.sim.faults import Faults
from verifly.simclient import AirSimClient
from verifly.world import unreal_to_ned

pytestmark = pytest.mark.timeout(120)

NOMINAL = 10.0  # the clock speed the controller is told
SLOW = 0.3  # the fraction of it the simulator runs at
NS = 1_000_000_000
AT_POINT = 0.2  # m: a drone within this of a grid point rests on it


def fly(
    sc: Scenario,
    out: Path,
    *,
    sim_speed: float = 1.0,
    during: Any = None,
    **kw: Any,
) -> MissionResult:
    """Fly `sc` in the built-in simulator at NOMINAL x `sim_speed`; `during(sim, event)`
    runs (on the main thread) for every event."""
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=NOMINAL, out_dir=out) as sim:
        sim.faults.set(sim_speed=sim_speed)
        return run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=make_engine("storm"),
            out_dir=out,
            options=MissionOptions(clock_speed=NOMINAL, trajectory_from_sim=True, **kw),
            on_event=(lambda e, _s: during(sim, e)) if during is not None else None,
        )


def events(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]


def grid_ned(sc: Scenario, p: Any, start_cm: Any) -> tuple[float, float, float]:
    """A grid point in a vehicle's own NED frame (metres from its start)."""
    return unreal_to_ned(sc.grid.point(tuple(p)), tuple(start_cm))  # type: ignore[arg-type]


def check_schedule(sc: Scenario, out: Path, result: MissionResult) -> dict[str, Any]:
    """The schedule's promises, checked on both vehicles' recorded trajectories."""
    evs = events(out)
    plan = next(e for e in evs if e["kind"] == "plan")
    steps = next(e for e in evs if e["kind"] == "steps")
    t0, d = steps["t0_ns"], steps["step_ns"]
    assert isinstance(t0, int) and isinstance(d, int) and d > 0
    path, waits, times = plan["path"], plan["waits"], plan["times"]
    n_steps = plan["time_steps"]
    traj = read_trajectory(out / "trajectory.jsonl")
    ours = traj["SimpleFlight"]
    # Ours: at boundary k it rests on path[i] for times[i] <= k <= times[i] + waits[i].
    at_step = {}
    for p, w, t in zip(path, waits, times, strict=True):
        for k in range(t, t + w + 1):
            at_step[k] = tuple(p)
    assert sorted(at_step) == list(range(times[0], n_steps + 1))
    worst = 0.0
    for k, p in at_step.items():
        off = math.dist(position_at(ours, t0 + k * d), grid_ned(sc, p, sc.start))
        worst = max(worst, off)
        assert off <= AT_POINT, f"step {k}: {off:.2f} m from {p}"
    # Arrival: first at the goal at boundary n_steps, not before (battery = steps flown).
    goal = grid_ned(sc, path[-1], sc.start)
    first = next(
        k for k in range(n_steps + 1) if math.dist(position_at(ours, t0 + k * d), goal) <= AT_POINT
    )
    assert first == n_steps == result.time_steps
    figures: dict[str, Any] = {
        "steps": n_steps,
        "waits": sum(waits),
        "worst_off_point_m": round(worst, 3),
    }
    if sc.battery is not None:
        left = sc.battery.capacity - first
        assert left >= 0 and left == result.battery_left == plan["battery_left"]
        figures["battery_left"] = left
    for other in sc.other_drones:
        theirs = traj[other.name]
        route = [tuple(p) for p in other.grid_path]
        origin = sc.grid.point(route[0])
        offset = unreal_to_ned(origin, sc.start)
        sep_grid = math.inf
        for k in range(n_steps + 1):
            q = route[min(k, len(route) - 1)]
            there = position_at(theirs, t0 + k * d)
            assert math.dist(there, grid_ned(sc, q, origin)) <= AT_POINT, (other.name, k, q)
            p = at_step[k]
            sep_grid = min(sep_grid, max(abs(a - b) for a, b in zip(p, q, strict=True)))
        assert sep_grid > other.safety_distance
        # Continuous: sampled at every recorded instant of either, until we arrived.
        end = t0 + n_steps * d
        instants = sorted({s.ns for s in ours} | {s.ns for s in theirs})  # type: ignore[misc]
        sep_m = min(
            math.dist(
                position_at(ours, t),
                tuple(a + b for a, b in zip(position_at(theirs, t), offset, strict=True)),
            )
            for t in instants
            if t <= end
        )
        safety_m = other.safety_distance * sc.discretization_factor / 100.0
        assert sep_m > safety_m
        figures["separation_grid"] = sep_grid
        figures["separation_m"] = round(sep_m, 3)
        figures["safety_m"] = safety_m
    return figures


def test_sim_speed_fault_is_validated() -> None:
    f = Faults()
    assert f.sim_speed == 1.0
    assert f.set(sim_speed=0.3).sim_speed == 0.3
    for bad in (0, -0.5, 1.5, math.nan, "fast"):
        with pytest.raises(ValueError, match="sim_speed"):
            f.set(sim_speed=bad)  # type: ignore[arg-type]


def test_sim_speed_fault_slows_the_simulator_never_speeds_it() -> None:
    # Upper bound only (the simulator may fall further behind on a loaded machine, never
    # ahead): simulated time <= fraction x nominal x wall time, plus the pacer's backlog.
    sc = load_scenario(resolve("known_drone"))
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=NOMINAL) as sim:
        sim.faults.set(sim_speed=SLOW)
        with sim.world.lock:  # type: ignore[union-attr]
            ns0 = sim.world.clock.now_ns  # type: ignore[union-attr]
        w0 = time.monotonic()
        time.sleep(0.5)
        with sim.world.lock:  # type: ignore[union-attr]
            ns1 = sim.world.clock.now_ns  # type: ignore[union-attr]
        wall = time.monotonic() - w0
    assert 0 < ns1 - ns0 <= (wall + 0.25) * SLOW * NOMINAL * NS


@pytest.mark.parametrize("name", ["known_drone", "battery_costs"])
def test_schedule_holds_on_a_simulator_at_30_percent(tmp_path: Path, name: str) -> None:
    sc = load_scenario(resolve(name))
    result = fly(sc, tmp_path, sim_speed=SLOW)
    assert result.outcome == "goal", result.message
    assert result.mode == "timed" and result.replans == 0
    figures = check_schedule(sc, tmp_path, result)
    # It did run slow: simulated flight time per wall second below 30 % of nominal.
    assert result.sim_time is not None and result.sim_time < SLOW * NOMINAL * result.wall_time
    print(
        f"\n[figure] {name} at {SLOW:.0%} of clock {NOMINAL:g}: {figures}; "
        f"{result.sim_time:.1f} s simulated in {result.wall_time:.1f} s wall"
    )


def _pause_for(sim: Simulator, wall: float, marks: dict[str, int]) -> None:
    """Pause the simulator through the API, for `wall` seconds, then let it run."""
    c = AirSimClient("127.0.0.1", sim.port, rpc_timeout=10.0)
    try:
        c.call("simPause", True)
        marks["paused_ns"] = c.telemetry().stamp_ns
        time.sleep(wall)
        marks["still_ns"] = c.telemetry().stamp_ns
        c.call("simPause", False)
    finally:
        c.close()


def test_paused_simulator_holds_the_schedule_and_the_mission_time_out(tmp_path: Path) -> None:
    sc = load_scenario(resolve("known_drone"))
    pause_wall = 4.0  # 40 simulated seconds at the nominal speed: with the flight's ~33 s, past the time-out below
    marks: dict[str, int] = {}
    workers: list[threading.Thread] = []

    def during(sim: Simulator, e: Any) -> None:
        if e.kind == "step" and e.data.get("index") == 3 and not workers:
            t = threading.Thread(target=_pause_for, args=(sim, pause_wall, marks))
            t.start()
            workers.append(t)

    # The flight needs about 13 steps of about 2.5 s: a 60 s time-out is met only if the
    # pause does not count (simulated time stands still while paused). The simulator runs
    # slow as well (it is paused on a loaded host): a step's slack (about 0.8 s simulated)
    # is then 0.27 s of wall time for the controller to start each move in, not 0.08 s.
    result = fly(sc, tmp_path, sim_speed=SLOW, mission_timeout=60.0, during=during)
    for t in workers:
        t.join(15)
    assert workers and not workers[0].is_alive()
    assert marks["still_ns"] == marks["paused_ns"]  # it really was paused
    assert result.outcome == "goal", result.message
    assert result.sim_time is not None and result.sim_time < 60.0
    figures = check_schedule(sc, tmp_path, result)
    # Nothing moved during the pause; the controller sent no move into it that started
    # early: the schedule check above found both drones on their points at every step.
    print(
        f"\n[figure] known_drone paused {pause_wall:g} s wall mid-flight: {figures}; "
        f"{result.sim_time:.1f} s simulated (mission time-out 60 s)"
    )


def test_hold_time_out_counts_simulated_time_through_a_pause(tmp_path: Path) -> None:
    # The goal is caged in mid-flight: the drone holds, and gives up after hold_timeout
    # simulated seconds. A pause of 3 s wall (60 s at the nominal speed) during the hold
    # must not count: the give-up comes hold_timeout of simulated time after the hold.
    cage = {"at": 2.0, "action": "spawn", "name": "TemplateCube_cage",
            "min": [6500, 3700, -100], "max": [7500, 4700, 2900]}  # fmt: skip
    sc = _demo_with(cage)
    hold_timeout = 20.0
    marks: dict[str, int] = {}
    workers: list[threading.Thread] = []

    def during(sim: Simulator, e: Any) -> None:
        if e.kind == "hold" and not workers:
            t = threading.Thread(target=_pause_for, args=(sim, 3.0, marks))
            t.start()
            workers.append(t)

    result = fly(sc, tmp_path, hold_timeout=hold_timeout, during=during)
    for t in workers:
        t.join(15)
    assert workers and not workers[0].is_alive() and marks["still_ns"] == marks["paused_ns"]
    assert result.outcome == "unreachable", result.message
    evs = events(tmp_path)
    hold = next(e for e in evs if e["kind"] == "hold")
    stop = next(e for e in evs if e["kind"] == "stop")
    held_ns = stop["sim_ns"] - hold["sim_ns"]
    assert held_ns >= hold_timeout * NS
    # ... and it gave up after the pause, not during it.
    zero = next(e for e in evs if e["kind"] == "takeoff")["stamp_ns"]
    assert zero + stop["sim_ns"] > marks["paused_ns"]
    print(
        f"\n[figure] hold through a 3 s wall pause: gave up after {held_ns / NS:.2f} s "
        f"simulated (hold_timeout {hold_timeout:g} s)"
    )


def _demo_with(event: dict[str, Any]) -> Scenario:
    """demo_fly with another scripted event (its objects, box and ends unchanged)."""
    base = load_scenario(resolve("demo_fly"))
    data: dict[str, Any] = {
        "discretization_factor": base.discretization_factor,
        **{f"{a}_0": v for a, v in zip("xyz", base.origin, strict=True)},
        **{f"{a}_max": v for a, v in zip("xyz", base.upper, strict=True)},
        **{f"start_{a}": v for a, v in zip("xyz", base.start, strict=True)},
        **{f"goal_{a}": v for a, v in zip("xyz", base.goal, strict=True)},
        "objects": [{"name": o.name, "min": list(o.min), "max": list(o.max)} for o in base.objects],
        "events": [event],
        "name": "demo_fly_caged",
    }
    return scenario_from_dict(data)


def test_timed_flight_at_clock_speed_one(tmp_path: Path) -> None:
    # AirSim's own speed: the estimate is one simulated second per wall second, and the
    # readings still decide. A short timed (battery) mission keeps this a few seconds.
    sc = scenario_from_dict({
        "name": "short_battery", "discretization_factor": 100,
        "x_0": 0, "y_0": 0, "z_0": 0, "x_max": 400, "y_max": 100, "z_max": 100,
        "start_x": 0, "start_y": 0, "start_z": 0, "goal_x": 300, "goal_y": 0, "goal_z": 0,
        "battery": {"capacity": 8},
    })  # fmt: skip
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=1.0, out_dir=tmp_path) as sim:
        result = run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=make_engine("storm"),
            out_dir=tmp_path,
            options=MissionOptions(clock_speed=1.0, trajectory_from_sim=True, figure=False),
        )
    assert result.outcome == "goal", result.message
    assert result.mode == "timed"
    figures = check_schedule(sc, tmp_path, result)
    assert figures["battery_left"] == 8 - 3
    print(f"\n[figure] clock speed 1: {figures}")
