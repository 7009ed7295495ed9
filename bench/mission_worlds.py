"""Mission-model benchmark worlds (issue 13): the demo world with a battery and a cost
area, a known drone, a probabilistic patrol drone, and wind worlds with two walls.

Each is a `(World, Scenario)` pair built from the shipped demo scenario or from a plain
box, so `plan_mission` / `plan_stochastic` see them exactly as a user's scenario file.
`small=True` gives a smaller version of the same layout (for the fly tests).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from verifly.scenario import Scenario, scenario_from_dict
from verifly.world import World

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "scenarios" / "demo.toml"


def _scenario(data: dict[str, Any]) -> Scenario:
    return scenario_from_dict(data, source="bench", base_dir=ROOT / "scenarios")


def demo_data() -> dict[str, Any]:
    """The demo scenario as the dict a TOML file gives."""
    import tomllib

    return tomllib.loads(DEMO.read_text(encoding="utf-8"))


def battery_costs(capacity: int = 120) -> tuple[World, Scenario]:
    """Demo world, battery `capacity`, a cost area two points thick across the route.

    The area (grid x 55..56, every y and z, 3 wait steps) cannot be flown round: the
    fewest steps are the 39 moves plus 2 x 3 waits = 45.
    """
    data = demo_data()
    data["battery"] = {"capacity": capacity}
    data["cost_areas"] = [
        {"name": "across", "min": [5450, -100, -100], "max": [5650, 5400, 3000], "wait_steps": 3}
    ]
    sc = _scenario(data)
    return World.from_scenario(sc), sc


WORLDS = {"battery_costs": battery_costs}
