"""The models of a `planning.Mission`: the time-step model, its check model, the policy model.

* `build_mission_model`: the drone's movement and obstacles plus whatever parts the
  mission turns on, each from its own module (`battery`, `costs`, `known_drone`). Every
  time-consuming action (a move, a `[noop]` owed in a cost area, a `[wait]` for another
  drone) is one time step; the objective is the fewest steps to the goal,
  `R{"time"}min=? [ F "goal" ]`.
* `build_mission_check_model`: the same model held to a plan's actions (`Script`), so it
  fails where the world changed under the plan.
* `build_stochastic_model`: wind or one probabilistic drone (`stochastic`), after
  refusing the combinations not modelled yet.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from verifly.errors import InputError
from verifly.model.battery import Battery
from verifly.model.costs import NOOP, CostArea, CostAreas, area_points, wait_steps_at
from verifly.model.encodings import blocked_boxes, model_header, to_prism_model
from verifly.model.known_drone import WAIT, KnownDrone, KnownDrones
from verifly.model.parts import (
    LEAN_NAMES,
    MOVE_ACTIONS,
    OBJECTIVE,
    REACHABILITY,
    BlockedTargets,
    Goal,
    GridMovement,
    MoveReward,
    Objective,
    move_between,
)
from verifly.model.prism_model import PrismModel
from verifly.model.program import Command, Fragment, Module, Part, Variable, assemble
from verifly.model.stochastic import build_prob_drone_model, build_wind_model
from verifly.scenario import CostAreaSpec, OtherDroneSpec
from verifly.world import Box, Index3, World

if TYPE_CHECKING:
    from verifly.model.features import Mission

TIME_OBJECTIVE = 'R{"time"}min=? [ F "goal" ]'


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
        KnownDrone(tuple(_index(p) for p in d.grid_path), d.safety_distance, d.name) for d in specs
    )


def _index(p: Sequence[int]) -> Index3:
    return (int(p[0]), int(p[1]), int(p[2]))


def battery_level_of(mission: Mission, battery_level: int | None) -> int | None:
    """The charge a plan starts on: full by default, None without a battery."""
    if mission.battery is None:
        if battery_level is not None:
            raise ValueError("a battery level was given but the mission has no battery")
        return None
    level = mission.battery.capacity if battery_level is None else int(battery_level)
    if not 0 <= level <= mission.battery.capacity:
        raise ValueError(f"battery level {level} outside 0..{mission.battery.capacity}")
    return level


def time_actions(areas: Sequence[CostArea], drones: Sequence[KnownDrone]) -> tuple[str, ...]:
    """The actions that take one time step: moves, owed `[noop]`s, voluntary `[wait]`s."""
    return (*MOVE_ACTIONS, *((NOOP,) if areas else ()), *((WAIT,) if drones else ()))


def mission_parts(
    world: World,
    mission: Mission,
    *,
    start: Index3,
    battery_level: int | None,
    start_step: int,
    movement: Part | None = None,
    goal: Part | None = None,
) -> list[Part]:
    """Movement, obstacles, the features' parts, goal and rewards (no properties)."""
    areas = cost_areas_of(world, mission.cost_areas)
    drones = known_drones_of(mission.known_drones)
    level = battery_level_of(mission, battery_level)
    parts: list[Part] = [
        movement or GridMovement(world.shape, start),
        BlockedTargets(tuple(blocked_boxes(world)), world.shape),
    ]
    if areas:
        parts.append(CostAreas(areas, world.shape, hold_actions=(WAIT,) if drones else ()))
    if drones:
        parts.append(KnownDrones(drones, start_step, actions=time_actions(areas, ())))
    actions = time_actions(areas, drones)
    if mission.battery is not None and level is not None:
        parts.append(Battery(mission.battery.capacity, level, actions))
    parts += [
        goal or Goal.at(world.goal_index, LEAN_NAMES),
        MoveReward(MOVE_ACTIONS),
        MoveReward(actions, structure="time"),
    ]
    return parts


def _header(world: World, mission: Mission, kind: str, start: Index3) -> list[str]:
    return [
        *model_header(world, f"{kind} model, lean encoding", start, world.goal_index),
        f"features: {', '.join(mission.names) or 'none'}",
        f"objective: {TIME_OBJECTIVE}, reward 1 per move or wait step",
    ]


def grid_point(world: World, p: Sequence[int], what: str) -> Index3:
    """`p` as a grid index inside the world's grid (ValueError naming `what` otherwise)."""
    q = tuple(int(c) for c in p)
    if len(q) != 3 or not world.grid.contains((q[0], q[1], q[2])):
        raise ValueError(f"{what} {q} is outside the grid {world.shape}")
    return (q[0], q[1], q[2])


def build_mission_model(
    world: World,
    mission: Mission,
    *,
    start: Index3 | None = None,
    battery_level: int | None = None,
    start_step: int = 0,
    name: str = "mission_model",
) -> PrismModel:
    """The fewest-time-steps model from `start` (default: the world's start) to the goal."""
    s = grid_point(world, world.start_index if start is None else start, "start")
    parts = mission_parts(
        world, mission, start=s, battery_level=battery_level, start_step=start_step
    )
    parts.append(Objective((TIME_OBJECTIVE, OBJECTIVE, REACHABILITY)))
    program = assemble(parts, header=_header(world, mission, "mission", s))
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
            "battery_level": battery_level_of(mission, battery_level),
            "features": mission.names,
        },
    )


# -- the check model -----------------------------------------------------------------------


def flight_actions(
    world: World, mission: Mission, path: Sequence[Index3], waits: Sequence[int]
) -> list[str]:
    """The action of every time step flying `path` with `waits`: moves, owed `[noop]`s
    (the cost area's wait steps on entering a point), then voluntary `[wait]`s."""
    if len(waits) != len(path):
        raise ValueError(f"{len(waits)} wait counts for {len(path)} path points")
    areas = cost_areas_of(world, mission.cost_areas)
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
    mission: Mission,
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
    pts = [grid_point(world, p, "path point") for p in path]
    if not pts:
        raise ValueError("a path needs at least one point")
    actions = flight_actions(world, mission, pts, waits or [0] * len(pts))
    if WAIT in actions and not mission.known_drones:
        raise ValueError("the plan waits voluntarily, but no other drone is present")
    parts = mission_parts(
        world,
        mission,
        start=pts[0],
        battery_level=battery_level,
        start_step=start_step,
        goal=Goal(f"k={len(actions)}"),
    )
    areas = cost_areas_of(world, mission.cost_areas)
    drones = known_drones_of(mission.known_drones)
    parts.insert(0, Script(tuple(actions), time_actions(areas, drones)))
    parts.append(Objective((REACHABILITY, TIME_OBJECTIVE)))
    program = assemble(parts, header=_header(world, mission, "mission check", pts[0]))
    return to_prism_model(
        program,
        name=name,
        names=LEAN_NAMES,
        meta={"kind": "mission_check", "start": pts[0], "goal": pts[-1], "steps": len(actions)},
    )


# -- the policy models -----------------------------------------------------------------------


def stochastic_unsupported(mission: Mission) -> list[str]:
    """What a wind / probabilistic-drone mission has that its models do not combine yet."""
    out = []
    probabilistic = mission.probabilistic_drones
    if mission.wind is not None and probabilistic:
        out.append("wind together with a probabilistic drone")
    if len(probabilistic) > 1:
        out.append("more than one probabilistic drone")
    if mission.known_drones and (probabilistic or mission.wind is not None):
        out.append("known-path drones")
    if mission.battery is not None:
        out.append("a battery")
    if mission.cost_areas:
        out.append("cost areas")
    return out


def build_stochastic_model(
    world: World, mission: Mission, *, start: Index3 | None = None, encoding: str | None = None
) -> tuple[PrismModel, str, tuple[Index3, ...]]:
    """The mission's policy model, its kind ("wind" / "prob_drone") and the other drone's
    route. `encoding` is the other-drone encoding (`progress`, default, or `product`)."""
    unsupported = stochastic_unsupported(mission)
    if unsupported:
        raise InputError(
            f"{mission.source}: wind / probabilistic-drone planning does not support "
            f"{', '.join(unsupported)} yet"
        )
    if mission.wind is not None:
        w = mission.wind
        model = build_wind_model(
            world,
            success=w.success,
            drift=w.drift,
            direction=_index(w.direction) if w.direction is not None else None,
            start=start,
        )
        return model, "wind", ()
    if not mission.probabilistic_drones:
        raise InputError(f"{mission.source}: no [wind] and no probabilistic other drone")
    d = mission.probabilistic_drones[0]
    route = tuple(_index(p) for p in d.grid_path)
    model = build_prob_drone_model(
        world,
        route=route,
        p_advance=d.p_advance,
        p_hover=d.p_hover,
        p_drift=d.p_drift,
        safety_distance=d.safety_distance,
        start=start,
        encoding=encoding or "progress",
    )
    return model, "prob_drone", route
