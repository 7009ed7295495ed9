"""Build a scenario in code, check it and plan it: no TOML file needed.

    python examples/scenario_in_code.py

`verifly.scenario.scenario_from_dict` takes the mapping a scenario file parses to (the
same keys, in Unreal centimetres with z up) and validates it as a file is validated:
every problem is raised at once, in one `ScenarioError`. Here a 12 x 8 x 5 m box with a
wall across it: the drone climbs over.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import verifly
from verifly.scenario import scenario_from_dict


def wall_world() -> dict[str, Any]:
    """A 12 x 8 x 5 grid, 1 m apart, across it a wall 2.5 m high: the way is over it."""
    return {
        "name": "wall_in_code",
        "discretization_factor": 100,
        "x_0": 0, "y_0": 0, "z_0": 0,
        "x_max": 1200, "y_max": 800, "z_max": 500,
        "start_x": 100, "start_y": 400, "start_z": 100,
        "goal_x": 1100, "goal_y": 400, "goal_z": 100,
        "objects": [{"name": "TemplateCube_wall", "min": [550, -50, -50], "max": [650, 850, 250]}],
    }  # fmt: skip


def run(out: Path | None = None) -> verifly.Plan:
    scenario = scenario_from_dict(wall_world(), source="<in code>")  # source: for messages
    report = verifly.check(scenario)
    print(f"{scenario.name}: grid {report.grid}, {report.free_points} of {report.grid_points} free")
    plan = verifly.plan(scenario, out=out)
    top = max(z for _, _, z in plan.path)
    print(f"{plan.moves} moves, climbing to grid z {top} to pass the wall")
    try:
        bad = {**wall_world(), "safety_margin": -1, "sim": {"clock_speed": 0}}
        scenario_from_dict(bad, source="<in code>")
    except verifly.ScenarioError as exc:
        print(f"a bad scenario is refused with every problem: {exc}")
    return plan


def main() -> None:
    run()


if __name__ == "__main__":
    main()
