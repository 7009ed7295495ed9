"""Which model a mission's features make, its objective, and a line per feature saying so.

`Composition.from_scenario` reads the five features (battery, cost areas, known drones,
probabilistic drones, wind; several drones of each mode). `build_composed_model` is then
the one PRISM program of the mission: the deterministic mission model of
`verifly.model.missions` when nothing is random, the stochastic composition of
`verifly.model.compose` otherwise. `Composition.describe` is what `verifly check` prints:
what the model contains, one line per feature.

No combination is refused: every mix is one MDP with a stated objective. What can still
be refused is input that makes no sense (a battery level outside its capacity), raised as
`ValueError` by the parts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from verifly.model.compose import ProbDrone, Wind, build_stochastic_composition
from verifly.model.missions import TIME_OBJECTIVE, build_mission_model
from verifly.model.missions import cost_areas_of as _cost_areas_of
from verifly.model.missions import known_drones_of as _known_drones_of
from verifly.model.prism_model import PrismModel
from verifly.model.stochastic import GOAL_PROPERTY, drone_chain
from verifly.scenario import (
    BatterySettings,
    CostAreaSpec,
    OtherDroneSpec,
    Scenario,
    WindModelSettings,
)
from verifly.triples import index3
from verifly.world import Index3, World

DETERMINISTIC_OBJECTIVE = "min_time_steps"
STOCHASTIC_OBJECTIVE = "max_probability_then_min_expected_time_steps"

if TYPE_CHECKING:
    from verifly.model.features import Mission


@dataclass(frozen=True)
class Composition:
    """The features of one mission; each is off when empty / None."""

    battery: BatterySettings | None = None
    cost_areas: tuple[CostAreaSpec, ...] = ()
    known: tuple[OtherDroneSpec, ...] = ()
    probabilistic: tuple[OtherDroneSpec, ...] = ()
    wind: WindModelSettings | None = None
    source: str = "scenario"

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Composition:
        return cls(
            battery=scenario.battery,
            cost_areas=tuple(scenario.cost_areas),
            known=tuple(d for d in scenario.other_drones if d.mode != "probabilistic"),
            probabilistic=tuple(d for d in scenario.other_drones if d.mode == "probabilistic"),
            wind=scenario.wind,
            source=scenario.source,
        )

    @property
    def stochastic(self) -> bool:
        """Something moves at random: the plan is a policy, the objective a probability."""
        return self.wind is not None or bool(self.probabilistic)

    @property
    def names(self) -> tuple[str, ...]:
        out = ["battery"] if self.battery else []
        out += ["cost_areas"] if self.cost_areas else []
        out += [f"known drone {d.name}" for d in self.known]
        out += [f"probabilistic drone {d.name}" for d in self.probabilistic]
        out += ["wind"] if self.wind else []
        return tuple(out)

    @property
    def objective(self) -> str:
        return STOCHASTIC_OBJECTIVE if self.stochastic else DETERMINISTIC_OBJECTIVE

    @property
    def objective_text(self) -> str:
        if self.stochastic:
            return (
                f"{GOAL_PROPERTY} (reach the goal with charge left, no crash, no conflict), "
                "then the fewest expected time steps among the policies that attain it"
            )
        return f"{TIME_OBJECTIVE}: the fewest time steps (moves and waits)" + (
            ", subject to the battery" if self.battery else ""
        )

    def mission_features(self) -> Mission:
        """The deterministic features as the schedule planner takes them."""
        from verifly.model.features import Mission

        return Mission(battery=self.battery, cost_areas=self.cost_areas, known_drones=self.known)

    def without_battery(self) -> Composition:
        return Composition(None, self.cost_areas, self.known, self.probabilistic, self.wind,
                           self.source)  # fmt: skip

    def prob_drones(
        self, world: World, progress: Sequence[int] | None = None
    ) -> tuple[ProbDrone, ...]:
        """The probabilistic drones' chains; `progress`: the route index each has reached."""
        if progress is not None and len(progress) != len(self.probabilistic):
            raise ValueError(
                f"{len(progress)} progress values for {len(self.probabilistic)} probabilistic drones"
            )
        free = (~world.blocked).tolist()
        out = []
        for i, d in enumerate(self.probabilistic):
            route = tuple((int(p[0]), int(p[1]), int(p[2])) for p in d.grid_path)
            k = int(progress[i]) if progress is not None else 0
            if not 0 <= k < len(route):
                raise ValueError(f"drone {d.name!r}: progress {k} outside 0..{len(route) - 1}")
            chain = drone_chain(route, free, world.shape, d.p_advance, d.p_hover, d.p_drift)
            out.append(
                ProbDrone(route, tuple(tuple(o) for o in chain), d.safety_distance, d.name, k)
            )
        return tuple(out)

    def describe(self, world: World, *, battery_level: int | None = None) -> list[str]:
        """What the model contains, one line per feature, then the objective."""
        lines = []
        if self.battery is not None:
            level = self.battery.capacity if battery_level is None else battery_level
            spent = "move, drift, wait and noop" if self.stochastic else "move and wait step"
            lines.append(
                f"battery: b in 0..{self.battery.capacity}, {level} at the start, one unit per "
                f"{spent}; nothing but [halt] at 0"
            )
        if self.cost_areas:
            areas = _cost_areas_of(world, self.cost_areas)
            listed = ", ".join(f"{a.name} {a.wait_steps}" for a in areas) or "none on the grid"
            lines.append(
                f"cost areas: {len(self.cost_areas)} ({listed} wait steps); entering a point "
                "owes the largest wait of the areas holding it, flown as [noop] steps"
            )
        for d in self.known:
            what = "a conflict that fails the run" if self.stochastic else "forbidden"
            lines.append(
                f"known drone {d.name}: {len(d.grid_path)}-point route on the shared clock t, "
                f"safety {d.safety_distance}; a step ending within it of the drone, or "
                f"swapping with it, is {what}"
            )
        for j, d in enumerate(self.probabilistic, 1):
            lines.append(
                f"probabilistic drone {d.name}: module other{j}, progress k{j} on a "
                f"{len(d.grid_path)}-point route"
                + (" and its point" if self.wind is not None else "")
                + f"; advances {d.p_advance:g}, "
                f"hovers {d.p_hover:g}, drifts {d.p_drift:g} per step; within "
                f"{d.safety_distance} after a step is a crash"
            )
        if self.wind is not None:
            w = self.wind
            lines.append(
                f"wind: a move succeeds with {w.success:g}, else drifts {w.drift}"
                + (f" along {tuple(w.direction)}" if w.direction is not None else "")
                + "; a drift off the grid or into an obstacle is a crash; hovering is not blown"
            )
        lines.append(f"objective: {self.objective_text}")
        return lines


def _level(c: Composition, battery_level: int | None) -> int | None:
    if c.battery is None:
        if battery_level is not None:
            raise ValueError("a battery level was given but the mission has no battery")
        return None
    level = c.battery.capacity if battery_level is None else int(battery_level)
    if not 0 <= level <= c.battery.capacity:
        raise ValueError(f"battery level {level} outside 0..{c.battery.capacity}")
    return level


def build_composed_model(
    world: World,
    composition: Composition,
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
    level = _level(composition, battery_level)
    if not composition.stochastic:
        return build_mission_model(
            world, composition.mission_features(), start=s, battery_level=level,
            start_step=start_step, name=name,
        )  # fmt: skip
    w = composition.wind
    wind = None
    if w is not None:
        direction = index3(w.direction) if w.direction is not None else None
        wind = Wind(w.success, w.drift, direction)
    battery = (
        (composition.battery.capacity, level) if composition.battery and level is not None else None
    )
    return build_stochastic_composition(
        world,
        start=s,
        wind=wind,
        areas=_cost_areas_of(world, composition.cost_areas),
        known=_known_drones_of(composition.known),
        prob=composition.prob_drones(world, progress),
        battery=battery,
        start_step=start_step,
        features=composition.names,
        name=name,
    )


def composition_summary(composition: Composition) -> dict[str, Any]:
    """JSON-ready: features, objective, stochastic."""
    return {
        "features": list(composition.names),
        "objective": composition.objective,
        "objective_text": composition.objective_text,
        "stochastic": composition.stochastic,
    }
