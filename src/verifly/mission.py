"""Missions with the deterministic models of issue 5: battery, cost areas, known drones.

`plan_mission` is `planner.plan_path` grown up: the model (`build_mission_model`) adds
to the drone's movement and obstacles whatever parts the scenario turns on, each from
its own module (`model.battery`, `model.costs`, `model.known_drone`). Every
time-consuming action (a move, a `[noop]` owed in a cost area, a `[wait]` for another
drone) is one time step, and the objective is the fewest steps to the goal,
`R{"time"}min=? [ F "goal" ]`. The scheduler's run, one valuation per step, gives the
path, how many wait steps follow each path point, the time step of each point and the
battery left on arrival: what the controller needs to fly it on the same clock.

With no feature on it delegates to `plan_path`, so plain scenarios plan exactly as
before; with a stochastic one (wind, a probabilistic drone) to `verifly.stochastic`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from verifly.engines.base import Engine, EngineResult, PrismModel
from verifly.errors import EngineError, InputError, VeriflyError
from verifly.model.battery import BATTERY_VAR, Battery
from verifly.model.costs import NOOP, CostArea, CostAreas, area_points, wait_steps_at
from verifly.model.encodings import PositionOf, blocked_boxes, to_prism_model
from verifly.model.known_drone import KnownDrone, KnownDrones
from verifly.model.parts import (
    LEAN_NAMES,
    OBJECTIVE,
    REACHABILITY,
    BlockedTargets,
    Goal,
    GridMovement,
    MoveReward,
    Objective,
)
from verifly.model.program import Command, Fragment, Module, Part, Variable, assemble
from verifly.moves import MOVE_ACTIONS, WAIT, move_between
from verifly.planner import CheckResult, Plan, _Clock, _ned, _timings, plan_path
from verifly.scenario import BatterySettings, CostAreaSpec, OtherDroneSpec, Scenario
from verifly.world import Box, Index3, World

TIME_OBJECTIVE = 'R{"time"}min=? [ F "goal" ]'


@dataclass(frozen=True)
class MissionFeatures:
    """The mission models a scenario turns on (each off when its section is absent)."""

    battery: BatterySettings | None = None
    cost_areas: tuple[CostAreaSpec, ...] = ()
    known_drones: tuple[OtherDroneSpec, ...] = ()
    stochastic: tuple[str, ...] = ()  # what needs verifly.stochastic, e.g. ("wind",)
    scenario: Scenario | None = field(default=None, compare=False, repr=False)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> MissionFeatures:
        stochastic = ["wind"] if scenario.wind is not None else []
        stochastic += [
            f"probabilistic drone {d.name}"
            for d in scenario.other_drones
            if d.mode == "probabilistic"
        ]
        return cls(
            battery=scenario.battery,
            cost_areas=tuple(scenario.cost_areas),
            known_drones=tuple(d for d in scenario.other_drones if d.mode == "known"),
            stochastic=tuple(stochastic),
            scenario=scenario,
        )

    @property
    def empty(self) -> bool:
        """No model feature at all: the plain fewest-moves planner applies."""
        return not (self.battery or self.cost_areas or self.known_drones or self.stochastic)

    @property
    def names(self) -> tuple[str, ...]:
        out = ["battery"] if self.battery else []
        out += ["cost_areas"] if self.cost_areas else []
        out += [f"known drone {d.name}" for d in self.known_drones]
        return (*out, *self.stochastic)

    def without_battery(self) -> MissionFeatures:
        return replace(self, battery=None)


@dataclass(frozen=True)
class MissionPlan(Plan):
    """A `Plan` with its schedule: wait steps after, and time step at, each path point.

    `times[i]` is the step at which the drone arrives at `path[i]` (`times[0]` is the
    start step); it then hovers `waits[i]` steps before the next move, so
    `times[i+1] = times[i] + waits[i] + 1`. `time_steps` is moves plus waits (the
    objective). `probability` is of reaching the goal safely: 1.0 or 0.0 here.
    """

    waits: tuple[int, ...] = ()
    times: tuple[int, ...] = ()
    time_steps: int | None = None
    start_step: int = 0
    battery_capacity: int | None = None
    battery_start: int | None = None
    battery_left: int | None = None
    battery_limited: bool = False
    probability: float = 0.0
    expected_moves: float | None = None
    features: tuple[str, ...] = ()

    @classmethod
    def from_plan(cls, plan: Plan, *, start_step: int = 0, **extra: Any) -> MissionPlan:
        """A plain plan as a mission plan: no waits, one step per move."""
        fields = {k: getattr(plan, k) for k in Plan.__dataclass_fields__}
        n = len(plan.path)
        return cls(
            **fields,
            waits=(0,) * n,
            times=tuple(start_step + i for i in range(n)),
            time_steps=plan.length,
            start_step=start_step,
            probability=1.0 if plan.reachable else 0.0,
            expected_moves=float(plan.length) if plan.length is not None else None,
            **extra,
        )

    def timeline(self) -> tuple[Index3, ...]:
        """The drone's grid point at every time step from the start step to arrival."""
        out: list[Index3] = []
        for p, w in zip(self.path, self.waits, strict=True):
            out.extend([p] * (w + 1))
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        d["waits"], d["times"], d["features"] = (
            list(self.waits),
            list(self.times),
            list(self.features),
        )
        return d


# -- the model ---------------------------------------------------------------------------


def cost_areas_of(world: World, specs: Sequence[CostAreaSpec]) -> tuple[CostArea, ...]:
    """The areas that hold at least one grid point, as grid boxes."""
    out = []
    for i, spec in enumerate(specs):
        points = area_points(world.grid, Box(spec.min, spec.max))
        if points is not None:
            out.append(CostArea(points, spec.wait_steps, spec.name or f"cost_area_{i}"))
    return tuple(out)


def known_drones_of(specs: Sequence[OtherDroneSpec]) -> tuple[KnownDrone, ...]:
    return tuple(
        KnownDrone(tuple(tuple(p) for p in d.grid_path), d.safety_distance, d.name)  # type: ignore[misc]
        for d in specs
    )


def _level(features: MissionFeatures, battery_level: int | None) -> int | None:
    if features.battery is None:
        if battery_level is not None:
            raise ValueError("a battery level was given but the mission has no battery")
        return None
    level = features.battery.capacity if battery_level is None else int(battery_level)
    if not 0 <= level <= features.battery.capacity:
        raise ValueError(f"battery level {level} outside 0..{features.battery.capacity}")
    return level


def _time_actions(areas: Sequence[CostArea], drones: Sequence[KnownDrone]) -> tuple[str, ...]:
    return (*MOVE_ACTIONS, *((NOOP,) if areas else ()), *((WAIT,) if drones else ()))


def mission_parts(
    world: World,
    features: MissionFeatures,
    *,
    start: Index3,
    battery_level: int | None,
    start_step: int,
    movement: Part | None = None,
    goal: Part | None = None,
) -> list[Part]:
    """Movement, obstacles, the features' parts, goal and rewards (no properties)."""
    areas = cost_areas_of(world, features.cost_areas)
    drones = known_drones_of(features.known_drones)
    level = _level(features, battery_level)
    parts: list[Part] = [
        movement or GridMovement(world.shape, start),
        BlockedTargets(tuple(blocked_boxes(world)), world.shape),
    ]
    if areas:
        parts.append(CostAreas(areas, world.shape, hold_actions=(WAIT,) if drones else ()))
    if drones:
        parts.append(KnownDrones(drones, start_step, actions=_time_actions(areas, ())))
    actions = _time_actions(areas, drones)
    if features.battery is not None and level is not None:
        parts.append(Battery(features.battery.capacity, level, actions))
    parts += [
        goal or Goal.at(world.goal_index, LEAN_NAMES),
        MoveReward(MOVE_ACTIONS),
        MoveReward(actions, structure="time"),
    ]
    return parts


def _header(world: World, features: MissionFeatures, kind: str, start: Index3) -> list[str]:
    return [
        f"verifly {kind} model, lean encoding (written by verifly; opens in PRISM 4.x)",
        f"grid {world.shape[0]} x {world.shape[1]} x {world.shape[2]} points, "
        f"{world.grid.alpha:g} cm apart; x north, y east, z up",
        f"start {start}, goal {world.goal_index}; {world.object_count} object(s)",
        f"features: {', '.join(features.names) or 'none'}",
        f"objective: {TIME_OBJECTIVE}, reward 1 per move or wait step",
    ]


def _point(world: World, p: Sequence[int] | None, what: str) -> Index3:
    q = tuple(int(c) for c in p)  # type: ignore[union-attr]
    if len(q) != 3 or not world.grid.contains(q):  # type: ignore[arg-type]
        raise ValueError(f"{what} {q} is outside the grid {world.shape}")
    return q  # type: ignore[return-value]


def build_mission_model(
    world: World,
    features: MissionFeatures,
    *,
    start: Index3 | None = None,
    battery_level: int | None = None,
    start_step: int = 0,
    name: str = "mission_model",
) -> PrismModel:
    """The fewest-time-steps model from `start` (default: the world's start) to the goal."""
    s = _point(world, world.start_index if start is None else start, "start")
    parts = mission_parts(
        world, features, start=s, battery_level=battery_level, start_step=start_step
    )
    parts.append(Objective((TIME_OBJECTIVE, OBJECTIVE, REACHABILITY)))
    program = assemble(parts, header=_header(world, features, "mission", s))
    return to_prism_model(
        program,
        name=name,
        names=LEAN_NAMES,
        meta={
            "kind": "mission",
            "encoding": "lean",
            "start": s,
            "goal": world.goal_index,
            "start_step": start_step,
            "battery_level": _level(features, battery_level),
            "features": features.names,
        },
    )


# -- planning ----------------------------------------------------------------------------


def _plan_stochastic(
    world: World,
    features: MissionFeatures,
    *,
    start: Index3 | None,
    battery_level: int | None,
    engine: Engine,
    workdir: Path,
    timeout: float,
    encoding: str | None = None,
) -> Any:
    try:
        from verifly import stochastic
    except ModuleNotFoundError as exc:
        if exc.name != "verifly.stochastic":
            raise
        stochastic = None  # type: ignore[assignment]
    fn = getattr(stochastic, "plan_stochastic", None)
    if fn is None:
        raise VeriflyError(
            f"planning with {', '.join(features.stochastic)} is not available yet "
            "(verifly.stochastic.plan_stochastic is missing)"
        )
    if features.scenario is None:
        raise ValueError("stochastic features need MissionFeatures.from_scenario(scenario)")
    return fn(
        world,
        features.scenario,
        start=start,
        engine=engine,
        workdir=workdir,
        timeout=timeout,
        battery_level=battery_level,
        **({"encoding": encoding} if encoding else {}),
    )


def _schedule(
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


def _note(message: str, features: MissionFeatures) -> str:
    """Drop Storm's deadlock note where deadlocks are by design (empty battery, cornered)."""
    if (features.battery or features.known_drones) and "deadlock state(s)" in message:
        return "; ".join(m for m in message.split("; ") if "deadlock state(s)" not in m)
    return message


def _plan_fields(
    encoding: str,
    s: Index3,
    goal: Index3,
    start_step: int,
    features: MissionFeatures,
    level: int | None,
) -> dict[str, Any]:
    """The `MissionPlan` fields every route fills the same way."""
    return dict(
        encoding=encoding,
        kind="mission",
        start=s,
        goal=goal,
        start_step=start_step,
        battery_capacity=features.battery.capacity if features.battery else None,
        battery_start=level,
        features=features.names,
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


def plan_mission(
    world: World,
    features: MissionFeatures,
    *,
    start: Index3 | None = None,
    battery_level: int | None = None,
    start_step: int = 0,
    engine: Engine,
    workdir: Path,
    timeout: float = 120.0,
    encoding: str = "lean",
) -> MissionPlan:
    """The fewest-time-steps plan to the goal, with its schedule and battery.

    `start` (default: the world's start) with `battery_level` (default: full) and
    `start_step` (the other drones' clock) is where a re-plan starts from. When the goal
    is out of reach only because of the battery, the plan says so (`battery_limited`,
    and a message with the steps the fastest way needs).
    """
    if features.stochastic:
        return _plan_stochastic(  # type: ignore[no-any-return]
            world,
            features,
            start=start,
            battery_level=battery_level,
            engine=engine,
            workdir=workdir,
            timeout=timeout,
            encoding="explicit" if explicit_applies(features, engine, encoding) else None,
        )
    if features.empty:
        if battery_level is not None:
            raise ValueError("a battery level was given but the mission has no battery")
        kind = "basic" if start is None else "new_path"
        plan = plan_path(
            world,
            start=start,
            engine=engine,
            encoding=encoding,
            kind=kind,
            workdir=workdir,
            timeout=timeout,
        )
        return MissionPlan.from_plan(plan, start_step=start_step)
    if explicit_applies(features, engine, encoding):
        return _plan_mission_explicit(
            world,
            features,
            start=start,
            battery_level=battery_level,
            start_step=start_step,
            engine=engine,
            workdir=Path(workdir),
            timeout=timeout,
        )
    if encoding == "explicit":
        raise InputError(
            f"the explicit encoding has no {', '.join(features.names)} with engine "
            f"{engine.name}; use the lean encoding"
        )
    if encoding == "auto":
        encoding = "lean"  # the mission parts exist in the lean text encoding only
    if encoding != "lean":
        raise InputError(
            f"the {encoding} encoding has no {', '.join(features.names)}; use the lean encoding"
        )
    clock = _Clock()
    s = _point(world, world.start_index if start is None else start, "start")
    goal = world.goal_index
    level = _level(features, battery_level)
    model = build_mission_model(
        world, features, start=s, battery_level=level, start_step=start_step
    )
    generate = clock.total()
    common = _plan_fields("lean", s, goal, start_step, features, level)

    def unreachable(message: str, result: EngineResult | None, **more: Any) -> MissionPlan:
        return MissionPlan(
            reachable=False,
            length=None,
            path=(),
            path_ned=(),
            engine=result.engine if result else engine.name,
            states=result.states if result else 0,
            transitions=result.transitions if result else 0,
            timings=_timings(result, generate, clock.total()),
            model_file=str(Path(workdir) / f"{model.name}.pm"),
            precision=result.precision if result else "",
            value=result.value if result else math.inf,
            message=message,
            **common,
            **more,
        )

    problems = [what for what, p in (("start", s), ("goal", goal)) if not world.is_free(p)]
    if problems:
        model.write(Path(workdir))
        return unreachable(f"{' and '.join(problems)} inside an obstacle: nothing to check", None)
    for d in known_drones_of(features.known_drones):
        if d.too_close(s, start_step):
            model.write(Path(workdir))
            return unreachable(
                f"the start {s} is within the safety distance ({d.safety_distance}) of "
                f"drone {d.name!r} at {d.at(start_step)} at step {start_step}",
                None,
            )

    result = engine.solve(model, workdir=Path(workdir), timeout=clock.left(timeout))
    if not result.finite:
        message = _note(result.message, features) or "no safe path to the goal"
        if features.battery is not None:
            free = build_mission_model(
                world,
                features.without_battery(),
                start=s,
                start_step=start_step,
                name="mission_model_no_battery",
            )
            other = engine.solve(free, workdir=Path(workdir), timeout=clock.left(timeout))
            if other.finite:
                return unreachable(
                    f"goal out of reach on the battery: the fastest way takes "
                    f"{other.value:.0f} steps, the battery has {level} "
                    f"(capacity {features.battery.capacity})",
                    result,
                    battery_limited=True,
                )
        return unreachable(message, result)

    position = PositionOf(LEAN_NAMES)
    positions = [position(v) for v in result.run]
    if not positions or positions[0] != s or positions[-1] != goal:
        raise EngineError(
            f"{result.engine}'s strategy from {s} stops at {positions[-1] if positions else None}, "
            f"not at the goal {goal}, though it says the goal is {result.value:g} steps away"
        )
    path, waits, times = _schedule(positions, start_step)
    steps = len(positions) - 1
    message = _note(result.message, features)
    if abs(result.value - steps) > 1e-3 * max(1.0, steps):
        message = (message + "; " if message else "") + (
            f"the run takes {steps} steps but the engine's value is {result.value:g}"
        )
    battery_left = int(result.run[-1][BATTERY_VAR]) if level is not None else None
    return MissionPlan(
        reachable=True,
        length=len(path) - 1,
        path=tuple(path),
        path_ned=tuple(_ned(world, p) for p in path),
        engine=result.engine,
        states=result.states,
        transitions=result.transitions,
        timings=_timings(result, generate, clock.total()),
        model_file=str(Path(workdir) / f"{model.name}.pm"),
        precision=result.precision,
        value=result.value,
        message=message,
        waits=tuple(waits),
        times=tuple(times),
        time_steps=steps,
        battery_left=battery_left,
        probability=1.0,
        expected_moves=float(len(path) - 1),
        **common,
    )


# -- the explicit route: Storm on numpy-built models --------------------------------------


def explicit_applies(features: MissionFeatures, engine: Engine, encoding: str = "auto") -> bool:
    """Whether the mission goes to the engine as a numpy-built model: the engine declares
    the explicit route that exists for the mission's features (`mission_needs`; known
    drones together with cost areas have none) and `encoding` allows it."""
    from verifly.engines.resolve import mission_needs

    return engine.capabilities.route(mission_needs(features, encoding)) == "explicit"


def _plan_mission_explicit(
    world: World,
    features: MissionFeatures,
    *,
    start: Index3 | None,
    battery_level: int | None,
    start_step: int,
    engine: Engine,
    workdir: Path,
    timeout: float,
) -> MissionPlan:
    """`plan_mission` on the battery-free weighted grid model (see `storm_explicit_mission`).

    The mission's PRISM text (with the battery and the wait counter) is still written to
    `workdir`: it is the model a user opens; the explicit one is equivalent (a test).
    """
    from verifly.engines.storm_explicit_mission import solve_costs
    from verifly.model.explicit_costs import entry_costs
    from verifly.wavefront import FreeSpace

    clock = _Clock()
    s = _point(world, world.start_index if start is None else start, "start")
    goal = world.goal_index
    level = _level(features, battery_level)
    model = build_mission_model(
        world, features, start=s, battery_level=level, start_step=start_step
    )
    model_path, _ = model.write(workdir)
    generate = clock.total()
    space = FreeSpace.from_blocked(world.blocked)
    if features.known_drones:
        return _plan_known_drones_explicit(
            world, features, space, s, level, start_step, str(model_path), clock, generate,
            timeout, engine, model,
        )  # fmt: skip
    areas = cost_areas_of(world, features.cost_areas)
    cost = entry_costs(space, areas, space.flat(goal))
    left = clock.left(timeout)
    result = engine.solve_explicit(
        model, "costs", lambda ex: solve_costs(ex, space, cost, s, goal, timeout=left),
        timeout=left,
    )  # fmt: skip
    t = result.timings
    timings = {
        "generate": generate + t.get("bfs", 0.0),
        "build": t.get("build", 0.0) + t.get("load", 0.0),
        "check": t.get("check", 0.0) + t.get("check_lower", 0.0) + t.get("run", 0.0),
        "total": clock.total(),
    }
    common = dict(
        _plan_fields("explicit", s, goal, start_step, features, level),
        engine=result.engine,
        states=result.states,
        transitions=result.transitions,
        timings=timings,
        model_file=str(model_path),
    )
    steps = round(result.value) if result.finite else None
    battery_note = ""
    if level is not None and steps is not None:
        holds = steps <= level
        battery_note = _battery_note(steps, level)
        result.certificate["battery"] = (
            f"value {steps} {'<=' if holds else '>'} charge {level}: certified on the "
            "model without the battery (the battery only drains)"
        )
    precision = result.precision + battery_note
    if steps is None or (level is not None and steps > level):
        limited = steps is not None
        message = (
            f"goal out of reach on the battery: the fastest way takes {steps} steps, the "
            f"battery has {level} (capacity {features.battery.capacity})"  # type: ignore[union-attr]
            if limited
            else result.message or "no safe path to the goal"
        )
        return MissionPlan(
            reachable=False, length=None, path=(), path_ned=(), precision=precision,
            value=math.inf, message=message, battery_limited=limited, **common,
        )  # fmt: skip
    path = tuple(result.path)
    waits = [0] * len(path)
    for i in range(1, len(path) - 1):
        waits[i] = int(cost[space.flat(path[i])]) - 1
    times = [start_step]
    for w in waits[:-1]:
        times.append(times[-1] + w + 1)
    if times[-1] - start_step != steps:
        raise EngineError(f"the plan's schedule takes {times[-1] - start_step} steps, not {steps}")
    return MissionPlan(
        reachable=True,
        length=len(path) - 1,
        path=path,
        path_ned=tuple(_ned(world, p) for p in path),
        precision=precision,
        value=float(steps),
        message=result.message,
        waits=tuple(waits),
        times=tuple(times),
        time_steps=steps,
        battery_left=level - steps if level is not None else None,
        probability=1.0,
        expected_moves=float(len(path) - 1),
        **common,
    )


def _plan_known_drones_explicit(
    world: World,
    features: MissionFeatures,
    space: Any,
    s: Index3,
    level: int | None,
    start_step: int,
    model_file: str,
    clock: _Clock,
    generate: float,
    timeout: float,
    engine: Engine,
    model: PrismModel,
) -> MissionPlan:
    """Known drones on the time-expanded numpy model (`storm_explicit_mission`)."""
    from verifly.engines.storm_explicit_mission import solve_known_drones

    goal = world.goal_index
    drones = list(known_drones_of(features.known_drones))
    common = dict(_plan_fields("explicit", s, goal, start_step, features, level),
                  engine="storm", model_file=model_file)  # fmt: skip

    def done(out: dict[str, Any] | None) -> dict[str, float]:
        t = out["timings"] if out else {}
        return {"generate": generate + t.get("bfs", 0.0),
                "build": t.get("build", 0.0) + t.get("load", 0.0),
                "check": t.get("check", 0.0) + t.get("run", 0.0), "total": clock.total()}  # fmt: skip

    def unreachable(message: str, out: dict[str, Any] | None, **more: Any) -> MissionPlan:
        return MissionPlan(reachable=False, length=None, path=(), path_ned=(),
                           states=out["states"] if out else 0,
                           transitions=out["transitions"] if out else 0, timings=done(out),
                           precision=out["precision"] if out else "", value=math.inf,
                           message=message, **common, **more)  # fmt: skip

    problems = [what for what, p in (("start", s), ("goal", goal)) if not world.is_free(p)]
    if problems:
        return unreachable(f"{' and '.join(problems)} inside an obstacle: nothing to check", None)
    for d in drones:
        if d.too_close(s, start_step):
            return unreachable(
                f"the start {s} is within the safety distance ({d.safety_distance}) of "
                f"drone {d.name!r} at {d.at(start_step)} at step {start_step}", None)  # fmt: skip
    left = clock.left(timeout)
    out = engine.solve_explicit(
        model, "known_drones",
        lambda _ex: solve_known_drones(space, drones, s, goal, start_step=start_step,
                                       timeout=left),
        timeout=left,
    )  # fmt: skip
    steps = out["steps"]
    precision = out["precision"]
    if steps is not None:
        precision += _battery_note(steps, level)
    if steps is None:
        return unreachable("no safe path to the goal", out)
    if level is not None and steps > level:
        return unreachable(
            f"goal out of reach on the battery: the fastest way takes {steps} steps, the "
            f"battery has {level} (capacity {features.battery.capacity})",  # type: ignore[union-attr]
            out, battery_limited=True)  # fmt: skip
    path, waits, times = _schedule(out["positions"], start_step)
    return MissionPlan(
        reachable=True, length=len(path) - 1, path=tuple(path),
        path_ned=tuple(_ned(world, p) for p in path), states=out["states"],
        transitions=out["transitions"], timings=done(out), precision=precision,
        value=float(steps), waits=tuple(waits), times=tuple(times), time_steps=steps,
        battery_left=level - steps if level is not None else None, probability=1.0,
        expected_moves=float(len(path) - 1), **common,
    )  # fmt: skip


# -- the check model -----------------------------------------------------------------------


def flight_actions(
    world: World, features: MissionFeatures, path: Sequence[Index3], waits: Sequence[int]
) -> list[str]:
    """The action of every time step flying `path` with `waits`: moves, owed `[noop]`s
    (the cost area's wait steps on entering a point), then voluntary `[wait]`s."""
    if len(waits) != len(path):
        raise ValueError(f"{len(waits)} wait counts for {len(path)} path points")
    areas = cost_areas_of(world, features.cost_areas)
    out: list[str] = [WAIT] * int(waits[0]) if path else []
    for p, q, w in zip(path, path[1:], waits[1:], strict=False):
        out.append(move_between(p, q).action)
        owed = min(int(w), wait_steps_at(areas, q))
        out += [NOOP] * owed + [WAIT] * (int(w) - owed)
    return out


@dataclass(frozen=True)
class Script:
    """Holds the drone to a given sequence of actions: `k` counts the steps taken.

    Every action of `alphabet` is in the module, those never taken as `[a] false`: an
    action a module does not know is not constrained by it.
    """

    actions: tuple[str, ...]
    alphabet: tuple[str, ...] = ()
    var: str = "k"
    module: str = "script"

    def fragment(self) -> Fragment:
        n = len(self.actions)
        commands = [
            Command(a, f"{self.var}={i}", f"({self.var}'={i + 1})")
            for i, a in enumerate(self.actions)
        ]
        commands += [Command(a, "false") for a in self.alphabet if a not in self.actions]
        return Fragment(
            comment=f"The flight held to {n} given steps; {self.var} = steps taken.",
            modules=(Module(self.module, (Variable(self.var, 0, n, 0),), tuple(commands)),),
        )


def build_mission_check_model(
    world: World,
    features: MissionFeatures,
    path: Sequence[Index3],
    waits: Sequence[int] | None = None,
    *,
    battery_level: int | None = None,
    start_step: int = 0,
    name: str = "mission_check_model",
) -> PrismModel:
    """Can the drone still fly `path` with `waits` from `start_step` on `battery_level`?

    The mission model held to the plan's actions: obstacles, battery, cost areas and
    other drones all still apply, so it fails where the world changed under the plan.
    """
    pts = [_point(world, p, "path point") for p in path]
    if not pts:
        raise ValueError("a path needs at least one point")
    actions = flight_actions(world, features, pts, waits or [0] * len(pts))
    for a in actions:
        if a == WAIT and not features.known_drones:
            raise ValueError("the plan waits voluntarily, but no other drone is present")
    parts = mission_parts(
        world,
        features,
        start=pts[0],
        battery_level=battery_level,
        start_step=start_step,
        goal=Goal(f"k={len(actions)}"),
    )
    areas = cost_areas_of(world, features.cost_areas)
    drones = known_drones_of(features.known_drones)
    parts.insert(0, Script(tuple(actions), _time_actions(areas, drones)))
    parts.append(Objective((REACHABILITY, TIME_OBJECTIVE)))
    program = assemble(parts, header=_header(world, features, "mission check", pts[0]))
    return to_prism_model(
        program,
        name=name,
        names=LEAN_NAMES,
        meta={"kind": "mission_check", "start": pts[0], "goal": pts[-1], "steps": len(actions)},
    )


def check_mission(
    world: World,
    features: MissionFeatures,
    path: Sequence[Index3],
    waits: Sequence[int] | None = None,
    *,
    battery_level: int | None = None,
    start_step: int = 0,
    engine: Engine,
    workdir: Path,
    timeout: float = 120.0,
) -> CheckResult:
    """Whether the rest of a mission plan still flies: `reached` and `blocked_at` are
    path indices, as for `planner.check_path`."""
    clock = _Clock()
    pts = [_point(world, p, "path point") for p in path]
    w = list(waits) if waits is not None else [0] * len(pts)
    model = build_mission_check_model(
        world, features, pts, w, battery_level=battery_level, start_step=start_step
    )
    generate = clock.total()
    # Path index reached after each number of steps taken.
    index_after = [0]
    for i, wi in enumerate(w):
        if i > 0:
            index_after.append(i)
        index_after += [i] * int(wi)
    common: dict[str, Any] = dict(
        path=tuple(pts), model_file=str(Path(workdir) / f"{model.name}.pm")
    )
    unsafe = [d for d in known_drones_of(features.known_drones) if d.too_close(pts[0], start_step)]
    if not world.is_free(pts[0]) or unsafe:
        model.write(Path(workdir))
        return CheckResult(
            ok=False,
            reached=-1,
            blocked_at=0,
            engine=engine.name,
            states=0,
            transitions=0,
            timings=_timings(None, generate, clock.total()),
            precision="",
            message="the path's first point is inside an obstacle"
            if not world.is_free(pts[0])
            else f"the path's first point is too close to drone {unsafe[0].name!r}",
            **common,
        )
    result = engine.solve(model, workdir=Path(workdir), timeout=clock.left(timeout))
    taken = max((int(v.get("k", 0)) for v in result.run), default=0)
    ok = taken == len(index_after) - 1 and result.value > 0.5
    reached = index_after[taken]
    blocked_at = None
    if not ok:
        # The step that fails moves on to the next point, or waits at this one.
        blocked_at = index_after[taken + 1] if taken + 1 < len(index_after) else reached
    return CheckResult(
        ok=ok,
        reached=reached,
        blocked_at=blocked_at,
        engine=result.engine,
        states=result.states,
        transitions=result.transitions,
        timings=_timings(result, generate, clock.total()),
        precision=result.precision,
        message=result.message,
        **common,
    )


def plan_summary(plan: Any) -> Mapping[str, Any]:
    """The keys `verifly plan --json` adds, whatever planner produced `plan`."""
    return {
        "probability": getattr(plan, "probability", None),
        "expected_moves": getattr(plan, "expected_moves", None),
        "battery_left": getattr(plan, "battery_left", None),
    }
