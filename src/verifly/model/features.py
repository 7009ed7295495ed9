"""`Mission`: every feature a plan takes into account, in one object.

The scenario's battery, cost areas, other drones (known routes or probabilistic) and
wind. `planning.choose` reads it to decide the model and the objective; the model
builders (`verifly.model.missions` for one feature family at a time,
`verifly.model.composed` for any mix) read it to write the model. It lives with the
model builders, below the planner that hands it down (`verifly.planning.Mission` is this)
and the engine resolver that matches it to an engine's declaration.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from verifly.scenario import (
    BatterySettings,
    CostAreaSpec,
    OtherDroneSpec,
    Scenario,
    WindModelSettings,
)


@dataclass(frozen=True)
class Mission:
    """The mission features a scenario turns on (each off when empty / None).

    `source` names the scenario file in messages about what cannot be combined.
    """

    battery: BatterySettings | None = None
    cost_areas: tuple[CostAreaSpec, ...] = ()
    known_drones: tuple[OtherDroneSpec, ...] = ()
    probabilistic_drones: tuple[OtherDroneSpec, ...] = ()
    wind: WindModelSettings | None = None
    source: str = "the mission"

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Mission:
        return cls(
            battery=scenario.battery,
            cost_areas=tuple(scenario.cost_areas),
            known_drones=tuple(d for d in scenario.other_drones if d.mode == "known"),
            probabilistic_drones=tuple(
                d for d in scenario.other_drones if d.mode == "probabilistic"
            ),
            wind=scenario.wind,
            source=str(scenario.source),
        )

    @property
    def stochastic(self) -> bool:
        """Something moves at random: the plan is a policy, the objective a probability."""
        return self.wind is not None or bool(self.probabilistic_drones)

    @property
    def stochastic_features(self) -> tuple[str, ...]:
        """The features that make moves uncertain, wind first."""
        out = ["wind"] if self.wind is not None else []
        return (*out, *(f"probabilistic drone {d.name}" for d in self.probabilistic_drones))

    @property
    def empty(self) -> bool:
        """No model feature at all: the plain fewest-moves plan applies."""
        return not (self.battery or self.cost_areas or self.known_drones or self.stochastic)

    @property
    def names(self) -> tuple[str, ...]:
        """Every feature on, as models, plans and events list them."""
        out = ["battery"] if self.battery else []
        out += ["cost_areas"] if self.cost_areas else []
        out += [f"known drone {d.name}" for d in self.known_drones]
        out += [f"probabilistic drone {d.name}" for d in self.probabilistic_drones]
        out += ["wind"] if self.wind is not None else []
        return tuple(out)

    def without_battery(self) -> Mission:
        return replace(self, battery=None)
