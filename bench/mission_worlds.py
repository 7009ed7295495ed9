"""Mission-model benchmark worlds: the demo world with a battery and a cost
area, a known drone, a probabilistic patrol drone, and wind worlds with two walls.

Each is a `(World, Scenario)` pair built from the shipped demo scenario or from a plain
box, so `planning.plan` sees them exactly as a user's scenario file.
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


def box_data(
    shape: tuple[int, int, int], start: tuple[int, int, int], goal: tuple[int, int, int]
) -> dict[str, Any]:
    """A scenario dict of an empty box of `shape` grid points, 1 m apart."""
    data: dict[str, Any] = {"name": "bench", "discretization_factor": 100,
                            "x_0": 0, "y_0": 0, "z_0": 0}  # fmt: skip
    for axis, n, a, b in zip("xyz", shape, start, goal, strict=True):
        data[f"{axis}_max"] = 100 * n
        data[f"start_{axis}"] = 100 * a
        data[f"goal_{axis}"] = 100 * b
    data["objects"] = []
    return data


def wind(n: int = 50, success: float = 0.9) -> tuple[World, Scenario]:
    """n^3 points, two walls across the way (every y, up to 5 points below the top).

    The drone flies from (2, n/2, 1) to (n-3, n/2, 1) over both walls; a move succeeds
    with `success`, else drifts to one of the four points at right angles.
    """
    h = n // 2
    data = box_data((n, n, n), (2, h, 1), (n - 3, h, 1))
    for i, x in enumerate((n // 3, 2 * n // 3)):
        data["objects"].append({"name": f"TemplateCube_Rounded_wall{i}",
                                "min": [100 * x - 25, -100, -100],
                                "max": [100 * x + 25, 100 * n, 100 * (n - 6) + 25]})  # fmt: skip
    data["wind"] = {"success": success, "drift": "perpendicular"}
    sc = _scenario(data)
    return World.from_scenario(sc), sc


def crosser_route(x: int, z: int, y_from: int, y_to: int, hover: int) -> list[list[int]]:
    """Hover `hover` steps at (x, y_from, z), then one point a step along y to y_to."""
    step = 1 if y_to >= y_from else -1
    ys = [y_from] * hover + list(range(y_from, y_to + step, step))
    return [[x, y, z] for y in ys]


def known_drone(small: bool = False) -> tuple[World, Scenario]:
    """Demo world; a drone crosses the route along grid x = 55 at the height of the flight.

    It hovers at (55, 52, 2) for 14 steps, then flies to (55, 28, 2), one point a step,
    safety distance 1: it passes where the plain plan is about when it gets there.
    """
    data = demo_data()
    data["other_drones"] = [{"name": "crosser", "mode": "known", "safety_distance": 1,
                             "grid_path": crosser_route(55, 2, 52, 28, 14)}]  # fmt: skip
    sc = _scenario(data)
    return World.from_scenario(sc), sc


def patrol() -> tuple[World, Scenario]:
    """Demo world; a probabilistic patrol drone on a 40-point route across the way.

    Along grid x = 55 at the flight's height from y = 52 to y = 13, one point a step
    when it advances (0.7), else it hovers (0.2) or is blown to a neighbour for a step
    (0.1); safety distance 1.
    """
    data = demo_data()
    data["other_drones"] = [{"name": "patrol", "mode": "probabilistic", "safety_distance": 1,
                             "p_advance": 0.7, "p_hover": 0.2, "p_drift": 0.1,
                             "grid_path": crosser_route(55, 2, 52, 13, 0)}]  # fmt: skip
    sc = _scenario(data)
    return World.from_scenario(sc), sc


def stochastic32() -> tuple[World, Any]:
    """`bench/bench_stochastic.py`'s 32 x 32 x 2 case (a 63-point diagonal route)."""
    from bench_stochastic import case

    world, scenario, _ = case(32)
    return world, scenario


WORLDS = {
    "stochastic32": stochastic32,
    "patrol": patrol,
    "known_drone": known_drone,
    "battery_costs": battery_costs,
    "wind50": lambda: wind(50),
    "wind100": lambda: wind(100),
}
