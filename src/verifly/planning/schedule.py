"""Schedule plans: the fewest time steps to the goal with a battery, cost areas, known drones.

The mission model (`verifly.model.missions`) counts every time-consuming action (a
move, a `[noop]` owed in a cost area, a `[wait]` for another drone) as one step. The
scheduler's run, one valuation per step, gives the path, the wait steps after each
point, the step of each point and the battery left on arrival: what the controller
needs to fly it on the same clock. Two routes: the lean PRISM text (any engine), and
Storm on numpy-built models (`verifly.engines.storm.mission`: battery and cost
areas as a weighted grid, known drones time-expanded).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

from verifly.engines.base import Engine, EngineResult, PrismModel
from verifly.errors import EngineError
from verifly.model.battery import BATTERY_VAR
from verifly.model.encodings import PositionOf
from verifly.model.features import Mission
from verifly.model.missions import (
    battery_level_of,
    build_mission_model,
    cost_areas_of,
    grid_point,
    known_drones_of,
)
from verifly.model.parts import LEAN_NAMES
from verifly.planning.common import Clock, blocked_ends, explicit_timings, ned_path, timings
from verifly.planning.result import MIN_TIME_STEPS, MIN_TIME_STEPS_BATTERY, SchedulePlan
from verifly.world import Index3, World

if TYPE_CHECKING:
    import numpy as np

    from verifly.engines.storm.mission import TimedPath
    from verifly.wavefront import FreeSpace


def schedule_of(
    positions: Sequence[Index3], start_step: int
) -> tuple[list[Index3], list[int], list[int]]:
    """Path points, wait steps after each, and arrival step of each, from per-step points."""
    path: list[Index3] = []
    waits: list[int] = []
    times: list[int] = []
    for k, p in enumerate(positions):
        if path and path[-1] == p:
            waits[-1] += 1
        else:
            path.append(p)
            waits.append(0)
            times.append(start_step + k)
    return path, waits, times


def _note(message: str, mission: Mission) -> str:
    """Drop Storm's deadlock note where deadlocks are by design (empty battery, cornered)."""
    if (mission.battery or mission.known_drones) and "deadlock state(s)" in message:
        return "; ".join(m for m in message.split("; ") if "deadlock state(s)" not in m)
    return message


class _Fields(TypedDict):
    """The `SchedulePlan` fields every route fills the same way (`_fields`)."""

    encoding: str
    kind: str
    objective: str
    start: Index3
    goal: Index3
    start_step: int
    battery_capacity: int | None
    battery_start: int | None
    features: tuple[str, ...]


class _Named(_Fields):
    """`_Fields` and the engine and model file of one explicit route."""

    engine: str
    model_file: str


class _Solved(_Named):
    """`_Named` and the size and time of the route's one answer."""

    states: int
    transitions: int
    timings: dict[str, float]


class _Reached(TypedDict):
    reachable: bool
    value: float
    time_steps: int
    battery_left: int | None
    probability: float
    expected_moves: float


def _fields(
    encoding: str, s: Index3, goal: Index3, start_step: int, mission: Mission, level: int | None
) -> _Fields:
    """The `SchedulePlan` fields every route fills the same way."""
    return _Fields(
        encoding=encoding,
        kind="mission",
        objective=MIN_TIME_STEPS_BATTERY if mission.battery else MIN_TIME_STEPS,
        start=s,
        goal=goal,
        start_step=start_step,
        battery_capacity=mission.battery.capacity if mission.battery else None,
        battery_start=level,
        features=mission.names,
    )


def _reached(steps: int, path: Sequence[Index3], level: int | None) -> _Reached:
    """The fields of a plan that reaches the goal in `steps` time steps."""
    return _Reached(
        reachable=True,
        value=float(steps),
        time_steps=steps,
        battery_left=level - steps if level is not None else None,
        probability=1.0,
        expected_moves=float(steps),
    )


def _battery_note(steps: int, level: int | None) -> str:
    """What the drain-only battery bound says about a battery-free optimum of `steps`."""
    if level is None:
        return ""
    return (
        f"; battery: drains one unit per step, never recharged, so the product's optimum "
        f"is the battery-free one ({steps}) when it is <= the charge ({level}): "
        + ("holds" if steps <= level else "fails, goal out of reach")
    )


def _too_close(mission: Mission, s: Index3, start_step: int) -> str:
    for d in known_drones_of(mission.known_drones):
        if d.too_close(s, start_step):
            return (
                f"the start {s} is within the safety distance ({d.safety_distance}) of "
                f"drone {d.name!r} at {d.at(start_step)} at step {start_step}"
            )
    return ""


def _out_of_charge(steps: float, level: int | None, mission: Mission) -> str:
    capacity = mission.battery.capacity if mission.battery else None
    return (
        f"goal out of reach on the battery: the fastest way takes {steps:.0f} steps, the "
        f"battery has {level} (capacity {capacity})"
    )


@dataclass(frozen=True)
class _Start:
    """Where a plan starts, and the mission's PRISM text from there (both routes)."""

    s: Index3
    goal: Index3
    level: int | None  # the charge at the start (None: no battery)
    start_step: int
    model: PrismModel
    clock: Clock


def plan(
    world: World,
    mission: Mission,
    *,
    start: Index3 | None,
    battery_level: int | None,
    start_step: int,
    engine: Engine,
    workdir: Path,
    timeout: float,
    explicit: bool = False,
) -> SchedulePlan:
    """The fewest-time-steps plan, on the lean PRISM text of the mission model or, with
    `explicit`, on Storm's numpy-built twin (`engines.storm.mission`).

    When the goal is out of reach only because of the battery, the plan says so
    (`battery_limited`, and a message with the steps the fastest way needs).
    """
    clock = Clock()
    s = grid_point(world, world.start_index if start is None else start, "start")
    level = battery_level_of(mission, battery_level)
    model = build_mission_model(world, mission, start=s, battery_level=level, start_step=start_step)
    at = _Start(s, world.goal_index, level, start_step, model, clock)
    route = _plan_explicit if explicit else _plan_text
    return route(world, mission, at, engine, workdir, timeout)


def _plan_text(
    world: World, mission: Mission, at: _Start, engine: Engine, workdir: Path, timeout: float
) -> SchedulePlan:
    """The plan on the lean PRISM text, by any engine."""
    s, goal, level, clock = at.s, at.goal, at.level, at.clock
    generate = clock.total()
    common = _fields("lean", s, goal, at.start_step, mission, level)
    model_file = str(workdir / f"{at.model.name}.pm")

    def unreachable(
        message: str, result: EngineResult | None, battery_limited: bool = False
    ) -> SchedulePlan:
        return SchedulePlan(
            reachable=False, path=(), path_ned=(),
            engine=result.engine if result else engine.name,
            states=result.states if result else 0,
            transitions=result.transitions if result else 0,
            timings=timings(result, generate, clock.total()), model_file=model_file,
            precision=result.precision if result else "",
            value=result.value if result else math.inf, message=message, **common,
            battery_limited=battery_limited,
        )  # fmt: skip

    problem = blocked_ends(world, s, goal) or _too_close(mission, s, at.start_step)
    if problem:
        at.model.write(workdir)
        return unreachable(problem, None)
    result = engine.solve(at.model, workdir=workdir, timeout=clock.left(timeout))
    if not result.finite:
        message = _note(result.message, mission) or "no safe path to the goal"
        other = _without_battery(world, mission, at, engine, workdir, timeout)
        if other is not None and other.finite:
            message = _out_of_charge(other.value, level, mission)
            return unreachable(message, result, battery_limited=True)
        return unreachable(message, result)
    steps_at = _run_to_goal(result, s, goal)
    path, waits, times = schedule_of(steps_at, at.start_step)
    steps = len(steps_at) - 1
    message = _note(result.message, mission)
    if abs(result.value - steps) > 1e-3 * max(1.0, steps):
        message = (message + "; " if message else "") + (
            f"the run takes {steps} steps but the engine's value is {result.value:g}"
        )
    reached = _reached(steps, path, level)
    if level is not None:
        reached["battery_left"] = int(result.run[-1][BATTERY_VAR])
    reached["value"] = result.value
    return SchedulePlan(
        path=tuple(path), path_ned=ned_path(world, path), engine=result.engine,
        states=result.states, transitions=result.transitions,
        timings=timings(result, generate, clock.total()), model_file=model_file,
        precision=result.precision, message=message, waits=tuple(waits),
        times=tuple(times), **reached, **common,
    )  # fmt: skip


def _without_battery(
    world: World, mission: Mission, at: _Start, engine: Engine, workdir: Path, timeout: float
) -> EngineResult | None:
    """The same mission without its battery (None: it has none), to tell a goal out of
    reach on the charge from one out of reach at all."""
    if mission.battery is None:
        return None
    free = build_mission_model(
        world,
        mission.without_battery(),
        start=at.s,
        start_step=at.start_step,
        name="mission_model_no_battery",
    )
    return engine.solve(free, workdir=workdir, timeout=at.clock.left(timeout))


def _run_to_goal(result: EngineResult, s: Index3, goal: Index3) -> list[Index3]:
    """The points of the engine's run, one a time step, checked to go from `s` to `goal`."""
    position = PositionOf(LEAN_NAMES)
    steps_at = [position(v) for v in result.run]
    if not steps_at or steps_at[0] != s or steps_at[-1] != goal:
        raise EngineError(
            f"{result.engine}'s strategy from {s} stops at {steps_at[-1] if steps_at else None}, "
            f"not at the goal {goal}, though it says the goal is {result.value:g} steps away"
        )
    return steps_at


def _plan_explicit(
    world: World, mission: Mission, at: _Start, engine: Engine, workdir: Path, timeout: float
) -> SchedulePlan:
    """The plan on the battery-free weighted grid model, or the time-expanded one past
    known drones (`engines.storm.mission`).

    The mission's PRISM text (with the battery and the wait counter) is still written to
    `workdir`: it is the model a user opens; the explicit one is equivalent (a test).
    """
    from verifly.engines.storm.mission import solve_costs
    from verifly.model.explicit.costs import entry_costs
    from verifly.wavefront import FreeSpace

    s, goal, level, clock = at.s, at.goal, at.level, at.clock
    model_path, _ = at.model.write(workdir)
    generate = clock.total()
    space = FreeSpace.from_blocked(world.blocked)
    if mission.known_drones:
        return _known_drones_explicit(
            world, mission, space, s, level, at.start_step, at.model, str(model_path), clock,
            generate, timeout, engine,
        )  # fmt: skip
    cost = entry_costs(space, cost_areas_of(world, mission.cost_areas), space.flat(goal))
    left = clock.left(timeout)
    result = engine.solve_explicit(
        at.model,
        "costs",
        lambda ex: solve_costs(ex, space, cost, s, goal, timeout=left),
        timeout=left,
    )
    common: dict[str, Any] = dict(
        _fields("explicit", s, goal, at.start_step, mission, level),
        engine=result.engine,
        states=result.states,
        transitions=result.transitions,
        timings=explicit_timings(result.timings, generate, clock.total()),
        model_file=str(model_path),
    )
    steps = round(result.value) if result.finite else None
    precision = result.precision
    if level is not None and steps is not None:
        precision += _battery_note(steps, level)
        result.certificate["battery"] = (
            f"value {steps} {'<=' if steps <= level else '>'} charge {level}: certified on "
            "the model without the battery (the battery only drains)"
        )
    if steps is None or (level is not None and steps > level):
        limited = steps is not None
        message = (
            _out_of_charge(steps, level, mission)
            if steps is not None
            else result.message or "no safe path to the goal"
        )
        return SchedulePlan(
            reachable=False, path=(), path_ned=(), precision=precision, value=math.inf,
            message=message, battery_limited=limited, **common,
        )  # fmt: skip
    path = tuple(result.path)
    waits, times = _cost_schedule(space, cost, path, at.start_step, steps)
    return SchedulePlan(
        path=path, path_ned=ned_path(world, path), precision=precision,
        message=result.message, waits=tuple(waits), times=tuple(times),
        **_reached(steps, path, level), **common,
    )  # fmt: skip


def _cost_schedule(
    space: FreeSpace, cost: np.ndarray, path: tuple[Index3, ...], start_step: int, steps: int
) -> tuple[list[int], list[int]]:
    """The waits a cost area owes after each point of `path` and the step of each point."""
    waits = [0] * len(path)
    for i in range(1, len(path) - 1):
        waits[i] = int(cost[space.flat(path[i])]) - 1
    times = [start_step]
    for w in waits[:-1]:
        times.append(times[-1] + w + 1)
    if times[-1] - start_step != steps:
        raise EngineError(f"the plan's schedule takes {times[-1] - start_step} steps, not {steps}")
    return waits, times


def _known_drones_explicit(
    world: World,
    mission: Mission,
    space: FreeSpace,
    s: Index3,
    level: int | None,
    start_step: int,
    model: PrismModel,
    model_file: str,
    clock: Clock,
    generate: float,
    timeout: float,
    engine: Engine,
) -> SchedulePlan:
    """Known drones on the time-expanded numpy model (`engines.storm.mission`)."""
    from verifly.engines.storm.mission import solve_known_drones

    goal = world.goal_index
    common: _Named = {**_fields("explicit", s, goal, start_step, mission, level),
                      "engine": "storm", "model_file": model_file}  # fmt: skip

    def took(out: TimedPath | None) -> dict[str, float]:
        return explicit_timings(out["timings"] if out else {}, generate, clock.total())

    def unreachable(
        message: str, out: TimedPath | None, battery_limited: bool = False
    ) -> SchedulePlan:
        return SchedulePlan(reachable=False, path=(), path_ned=(),
                            states=out["states"] if out else 0,
                            transitions=out["transitions"] if out else 0, timings=took(out),
                            precision=out["precision"] if out else "", value=math.inf,
                            message=message, battery_limited=battery_limited,
                            **common)  # fmt: skip

    problem = blocked_ends(world, s, goal) or _too_close(mission, s, start_step)
    if problem:
        return unreachable(problem, None)
    drones = list(known_drones_of(mission.known_drones))
    left = clock.left(timeout)
    out = engine.solve_explicit(
        model, "known_drones",
        lambda _ex: solve_known_drones(space, drones, s, goal, start_step=start_step,
                                       timeout=left),
        timeout=left,
    )  # fmt: skip
    steps = out["steps"]
    if steps is None:
        return unreachable("no safe path to the goal", out)
    precision = out["precision"] + _battery_note(steps, level)
    if level is not None and steps > level:
        return unreachable(_out_of_charge(steps, level, mission), out, battery_limited=True)
    path, waits, times = schedule_of(out["positions"], start_step)
    return SchedulePlan(
        path=tuple(path), path_ned=ned_path(world, path), states=out["states"],
        transitions=out["transitions"], timings=took(out), precision=precision,
        waits=tuple(waits), times=tuple(times), **_reached(steps, path, level), **common,
    )  # fmt: skip
