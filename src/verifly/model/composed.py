"""The mission's one PRISM program for any mix of its features, and a line per feature.

`build_composed_model` reads a `Mission`'s five features (battery, cost areas, known
drones, probabilistic drones, wind; several drones of each mode) and writes the one
PRISM program of the mission: the deterministic mission model of
`verifly.model.missions` when nothing is random, the stochastic composition of
`verifly.model.stochastic_composition` otherwise. `describe` is what `verifly check`
prints: what the model contains, one line per feature; `objective` / `objective_text`
say what its value is the value of.

No combination is refused: every mix is one MDP with a stated objective. What can still
be refused is input that makes no sense (a battery level outside its capacity), raised as
`ValueError` by the parts.
"""

from __future__ import annotations

from collections.abc import Sequence

from verifly.model.features import Mission
from verifly.model.missions import (
    TIME_OBJECTIVE,
    battery_level_of,
    build_mission_model,
    cost_areas_of,
    known_drones_of,
)
from verifly.model.prism_model import PrismModel
from verifly.model.stochastic import GOAL_PROPERTY, drone_chain
from verifly.model.stochastic_composition import (
    Composition,
    ProbDrone,
    Wind,
    build_stochastic_composition,
)
from verifly.triples import index3
from verifly.world import Index3, World

DETERMINISTIC_OBJECTIVE = "min_time_steps"
STOCHASTIC_OBJECTIVE = "max_probability_then_min_expected_time_steps"


def objective(mission: Mission) -> str:
    """The objective's name: a probability when something is random, else time steps."""
    return STOCHASTIC_OBJECTIVE if mission.stochastic else DETERMINISTIC_OBJECTIVE


def objective_text(mission: Mission) -> str:
    """The objective in words, with the property checked."""
    if mission.stochastic:
        return (
            f"{GOAL_PROPERTY} (reach the goal with charge left, no crash, no conflict), "
            "then the fewest expected time steps among the policies that attain it"
        )
    return f"{TIME_OBJECTIVE}: the fewest time steps (moves and waits)" + (
        ", subject to the battery" if mission.battery else ""
    )


def prob_drones(
    mission: Mission, world: World, progress: Sequence[int] | None = None
) -> tuple[ProbDrone, ...]:
    """The probabilistic drones' chains; `progress`: the route index each has reached."""
    drones = mission.probabilistic_drones
    if progress is not None and len(progress) != len(drones):
        raise ValueError(f"{len(progress)} progress values for {len(drones)} probabilistic drones")
    free = (~world.blocked).tolist()
    out = []
    for i, d in enumerate(drones):
        route = tuple((int(p[0]), int(p[1]), int(p[2])) for p in d.grid_path)
        k = int(progress[i]) if progress is not None else 0
        if not 0 <= k < len(route):
            raise ValueError(f"drone {d.name!r}: progress {k} outside 0..{len(route) - 1}")
        chain = drone_chain(route, free, world.shape, d.p_advance, d.p_hover, d.p_drift)
        out.append(ProbDrone(route, tuple(tuple(o) for o in chain), d.safety_distance, d.name, k))
    return tuple(out)


def describe(mission: Mission, world: World, *, battery_level: int | None = None) -> list[str]:
    """What the model contains, one line per feature, then the objective."""
    lines = []
    stochastic = mission.stochastic
    if mission.battery is not None:
        level = mission.battery.capacity if battery_level is None else battery_level
        spent = "move, drift, wait and noop" if stochastic else "move and wait step"
        lines.append(
            f"battery: b in 0..{mission.battery.capacity}, {level} at the start, one unit per "
            f"{spent}; nothing but [halt] at 0"
        )
    if mission.cost_areas:
        areas = cost_areas_of(world, mission.cost_areas)
        listed = ", ".join(f"{a.name} {a.wait_steps}" for a in areas) or "none on the grid"
        lines.append(
            f"cost areas: {len(mission.cost_areas)} ({listed} wait steps); entering a point "
            "owes the largest wait of the areas holding it, flown as [noop] steps"
        )
    for d in mission.known_drones:
        what = "a conflict that fails the run" if stochastic else "forbidden"
        lines.append(
            f"known drone {d.name}: {len(d.grid_path)}-point route on the shared clock t, "
            f"safety {d.safety_distance}; a step ending within it of the drone, or "
            f"swapping with it, is {what}"
        )
    for j, d in enumerate(mission.probabilistic_drones, 1):
        lines.append(
            f"probabilistic drone {d.name}: module other{j}, progress k{j} on a "
            f"{len(d.grid_path)}-point route"
            + (" and its point" if mission.wind is not None else "")
            + f"; advances {d.p_advance:g}, "
            f"hovers {d.p_hover:g}, drifts {d.p_drift:g} per step; within "
            f"{d.safety_distance} after a step is a crash"
        )
    if mission.wind is not None:
        w = mission.wind
        lines.append(
            f"wind: a move succeeds with {w.success:g}, else drifts {w.drift}"
            + (f" along {tuple(w.direction)}" if w.direction is not None else "")
            + "; a drift off the grid or into an obstacle is a crash; hovering is not blown"
        )
    lines.append(f"objective: {objective_text(mission)}")
    return lines


def build_composed_model(
    world: World,
    mission: Mission,
    *,
    start: Index3 | None = None,
    battery_level: int | None = None,
    start_step: int = 0,
    progress: Sequence[int] | None = None,
    name: str = "composed_model",
) -> PrismModel:
    """The mission's one PRISM program from `start` (default: the world's start).

    A re-plan gives where it stands: `battery_level`, `start_step` (the known drones'
    clock) and `progress` (each probabilistic drone's route index, default 0).
    """
    s = index3(world.start_index if start is None else start)
    if not world.grid.contains(s):
        raise ValueError(f"start {s} is outside the grid {world.shape}")
    level = battery_level_of(mission, battery_level)
    if not mission.stochastic:
        return build_mission_model(
            world, mission, start=s, battery_level=level, start_step=start_step, name=name
        )
    w = mission.wind
    wind = None
    if w is not None:
        direction = index3(w.direction) if w.direction is not None else None
        wind = Wind(w.success, w.drift, direction)
    battery = (mission.battery.capacity, level) if mission.battery and level is not None else None
    parts = Composition(
        start=s,
        wind=wind,
        areas=cost_areas_of(world, mission.cost_areas),
        known=known_drones_of(mission.known_drones),
        prob=prob_drones(mission, world, progress),
        battery=battery,
        start_step=start_step,
    )
    return build_stochastic_composition(world, parts, features=mission.names, name=name)


def composition_summary(mission: Mission) -> dict[str, object]:
    """JSON-ready: features, objective, stochastic."""
    return {
        "features": list(mission.names),
        "objective": objective(mission),
        "objective_text": objective_text(mission),
        "stochastic": mission.stochastic,
    }
