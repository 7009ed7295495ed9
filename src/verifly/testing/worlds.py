"""Random worlds that probe the guarantee where it is easiest to break, and a quick flight.

`safety_world(seed, route)` makes a small scenario whose obstacles sit where the
box-to-grid rule and the drone's reach are tested hardest: inside the box of operation,
straddling a face, as slabs 0-150 cm past a face, 1 cm thin between grid points, touching
and close enough to merge, and as a wall whose end the path must turn round at speed;
with random `box_safety_scaling`, `safety_margin`, `merging_distance`, grids of 25 to
200 cm and drone radii below and above the grid step, starts and goals on boundary rows.
`route` adds the mission's features: `plain`, `battery`, `known_drone` or `wind`.

`fly_builtin` flies a scenario in the built-in simulator as a sweep task does (un-paced,
the controller's synchronous twin, so a flight costs a fraction of a second), which the
suite's property test and `bash run bench --safety` share. Neither decides what counts as
safe: the test and the benchmark measure that themselves, from `trajectory.jsonl`.
"""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import TYPE_CHECKING

from verifly.errors import ScenarioError
from verifly.jsondata import JsonObject

if TYPE_CHECKING:
    from verifly.controller.result import MissionResult
    from verifly.engines.base import Engine
    from verifly.scenario import Scenario
    from verifly.triples import Index3

ROUTES = ("plain", "battery", "known_drone", "wind")
ALPHAS = (25, 50, 75, 100, 150, 200)


def _box(lo: list[float], hi: list[float], name: str) -> JsonObject:
    return {"name": name, "min": [round(v, 1) for v in lo], "max": [round(v, 1) for v in hi]}


def _obstacles(rng: random.Random, origin: list[float], upper: list[float], alpha: float,
               n: list[int], radius: float) -> list[JsonObject]:  # fmt: skip
    """Boxes of every kind the rule must get right (module doc), named for the scene."""
    out: list[JsonObject] = []

    def name(kind: str) -> str:
        return f"TemplateCube_{kind}_{len(out)}"

    def inside_point(axis: int) -> float:
        return origin[axis] + rng.uniform(0, (n[axis] - 1) * alpha)

    span = [u - o for o, u in zip(origin, upper, strict=True)]
    # A wall across y at some x, open at one end: the path turns round it.
    wx = inside_point(0)
    gap = rng.choice([True, False])
    y_lo = origin[1] - alpha if gap else origin[1] + 3 * alpha
    y_hi = upper[1] - 3 * alpha if gap else upper[1] + alpha
    out.append(_box([wx, y_lo, origin[2] - 100], [wx + rng.uniform(1, alpha), y_hi,
                                                   upper[2] + 100], name("wall")))  # fmt: skip
    for _ in range(rng.randint(0, 2)):  # inside
        c = [inside_point(a) for a in range(3)]
        h = [rng.uniform(1, alpha) for _ in range(3)]
        out.append(_box([c[a] - h[a] for a in range(3)], [c[a] + h[a] for a in range(3)],
                        name("inside")))  # fmt: skip
    for _ in range(rng.randint(1, 2)):  # slabs 0-150 cm past a face, or straddling one
        axis, high = rng.choice([0, 1, 1, 1, 2]), rng.random() < 0.5
        # Often nearer than the drone's radius: a slab the boundary row must keep clear of.
        gap_cm = rng.choice([rng.uniform(0, radius), rng.uniform(0, 150)])
        whole = rng.random() < 0.6  # along the whole face, or a part of it
        lo = [origin[a] - alpha if whole else inside_point(a) - span[a] / 3 for a in range(3)]
        hi = [upper[a] + alpha if whole else lo[a] + rng.uniform(alpha, span[a]) for a in range(3)]
        straddle = rng.random() < 0.25
        depth = rng.uniform(1, 200)
        if high:
            lo[axis] = upper[axis] - (depth / 2 if straddle else -gap_cm)
            hi[axis] = lo[axis] + depth
        else:
            hi[axis] = origin[axis] + (depth / 2 if straddle else -gap_cm)
            lo[axis] = hi[axis] - depth
        out.append(_box(lo, hi, name("face")))
    if rng.random() < 0.6:  # 1 cm thin, between grid points
        axis = rng.randrange(3)
        c = [inside_point(a) for a in range(3)]
        k = rng.randrange(max(1, n[axis] - 1))
        c[axis] = origin[axis] + (k + rng.uniform(0.2, 0.8)) * alpha
        lo = [c[a] - (0.5 if a == axis else rng.uniform(alpha / 2, alpha * 2)) for a in range(3)]
        hi = [c[a] + (0.5 if a == axis else rng.uniform(alpha / 2, alpha * 2)) for a in range(3)]
        out.append(_box(lo, hi, name("thin")))
    if rng.random() < 0.6:  # two touching boxes, or two close enough to merge
        c = [inside_point(a) for a in range(3)]
        h = [rng.uniform(5, alpha) for _ in range(3)]
        out.append(_box([c[a] - h[a] for a in range(3)], [c[a] + h[a] for a in range(3)],
                        name("pair")))  # fmt: skip
        axis = rng.randrange(3)
        shift = [0.0, 0.0, 0.0]
        shift[axis] = 2 * h[axis] if rng.random() < 0.5 else rng.uniform(0, 40)
        out.append(_box([c[a] - h[a] + shift[a] for a in range(3)],
                        [c[a] + h[a] + shift[a] for a in range(3)], name("pair")))  # fmt: skip
    return out


def safety_world(seed: int, route: str = "plain") -> JsonObject:
    """A random scenario (a mapping, as TOML parses it) for `route` (module doc)."""
    if route not in ROUTES:
        raise ValueError(f"route must be one of {ROUTES}, got {route!r}")
    rng = random.Random(seed)
    alpha = float(rng.choice(ALPHAS))
    n = [rng.randint(6, 10), rng.randint(6, 9), rng.randint(2, 4)]
    origin = [rng.randrange(-300, 300, 10) * 1.0, rng.randrange(-300, 300, 10) * 1.0, 0.0]
    upper = [o + (k + rng.uniform(0.0, 0.9)) * alpha for o, k in zip(origin, n, strict=True)]
    radius = rng.choice([15.0, 30.0, 45.0, alpha * rng.uniform(0.3, 1.4)])
    radius = round(min(radius, 80.0), 1)

    def point(ix: int, iy: int) -> list[float]:
        return [origin[0] + ix * alpha, origin[1] + iy * alpha, origin[2]]

    y_start = rng.choice([0, n[1] - 1, rng.randrange(n[1])])  # boundary rows, often
    y_goal = rng.choice([0, n[1] - 1, rng.randrange(n[1])])
    start, goal = point(0, y_start), point(n[0] - 1, y_goal)
    data: JsonObject = {
        "name": f"safety_{route}_{seed}",
        "description": "a random world probing the box-to-grid rule at the box's faces",
        "discretization_factor": alpha,
        "x_0": origin[0], "y_0": origin[1], "z_0": origin[2],
        "x_max": upper[0], "y_max": upper[1], "z_max": upper[2],
        "start_x": start[0], "start_y": start[1], "start_z": start[2],
        "goal_x": goal[0], "goal_y": goal[1], "goal_z": goal[2],
        "box_safety_scaling": round(rng.uniform(1.0, 1.15), 3),
        "safety_margin": round(rng.uniform(0.0, 30.0), 1),
        "objects": _obstacles(rng, origin, upper, alpha, n, radius),
        "sim": {"clock_speed": 20.0, "drone_radius": radius},
        # A time step: one grid move rest to rest, the settle, and the reaction at 20x.
        "fly": {"velocity": 5.0, "poll_interval": 0.2,
                "step_duration": round(2.0 * alpha / 500.0 + 0.6, 2), "mission_timeout": 1500.0,
                "merging_distance": round(rng.choice([0.0, rng.uniform(0, 150)]), 1)},
        "planning": {"timeout": 60},
    }  # fmt: skip
    if route == "battery":
        data["battery"] = {"capacity": 4 * sum(n) + 10, "warn_level": 0, "land_level": 0}
    elif route == "known_drone":
        iy = rng.randrange(n[1])
        # Grid points apart enough for two bodies of the radius and their tracking.
        apart = math.ceil((2 * radius + 20.0) / alpha)
        data["other_drones"] = [{
            "name": "other", "mode": "known", "safety_distance": apart,
            "grid_path": [[n[0] // 2, iy, n[2] - 1], [n[0] // 2, iy, n[2] - 1]],
        }]  # fmt: skip
    elif route == "wind":
        data["wind"] = {"success": round(rng.uniform(0.85, 0.98), 3), "drift": "perpendicular"}
    return data


def load_safety_world(seed: int, route: str = "plain") -> Scenario | None:
    """The scenario of `safety_world`, with obstacles over the start, the goal or the
    other drone left out; None when the world is not a valid scenario at all."""
    from verifly.discovery import mission_world
    from verifly.scenario import scenario_from_dict
    from verifly.world import Box

    data = safety_world(seed, route)
    keep: list[JsonObject] = []
    for obj in data["objects"]:
        trial = {**data, "objects": [*keep, obj]}
        try:
            sc = scenario_from_dict(trial, source=data["name"])
        except ScenarioError:
            continue  # it covers the start or the goal
        world = mission_world(sc)
        world.add_object(Box(obj["min"], obj["max"]))
        points = [world.start_index, world.goal_index]
        points += [tuple(p) for d in data.get("other_drones", []) for p in d["grid_path"]]
        if all(world.is_free(p) for p in points):  # type: ignore[arg-type]
            keep.append(obj)
    try:
        return scenario_from_dict({**data, "objects": keep}, source=data["name"])
    except ScenarioError:
        return None


def fly_builtin(
    scenario: Scenario,
    folder: Path,
    engine: Engine,
    *,
    seed: int = 0,
    gusts: bool = True,
    drift_log: list[tuple[Index3, Index3, Index3]] | None = None,
    clock_speed: float | None = None,
) -> MissionResult:
    """One mission in the built-in simulator over loopback, un-paced (module doc).

    With `gusts` and a `[wind]` section the pilot's moves drift as the model says; each
    drift (from, intended, actual grid point) is appended to `drift_log`. A scenario with
    `[[events]]` flies threaded and paced, as `verifly fly` flies it: the synchronous twin
    cannot see a box that appears during a move it flies un-paced.
    """
    from verifly.controller import MissionOptions, client_factory, run_mission
    from verifly.discovery import mission_world
    from verifly.sim import Scene, Simulator
    from verifly.simclient import ClientFactory
    from verifly.testing.gusts import Gusts, gusty_factory

    speed = clock_speed or scenario.sim.clock_speed
    lockstep = not scenario.events
    sim = Simulator(
        Scene.from_scenario(scenario), port=0, clock_speed=speed, out_dir=folder,
        unpaced=lockstep, keep_samples=False,
    )  # fmt: skip
    sim.start()
    try:
        rpc = scenario.fly.rpc_timeout
        factory: ClientFactory
        if gusts and scenario.wind is not None:
            drifts = Gusts(mission_world(scenario), scenario.wind, seed)
            factory = gusty_factory("127.0.0.1", sim.port, drifts, rpc_timeout=rpc)
        else:
            factory = client_factory("127.0.0.1", sim.port, rpc_timeout=rpc)
        opts = MissionOptions(
            clock_speed=speed, threaded=not lockstep, figure=False, trajectory_from_sim=True,
            traffic_seed=seed,
        )  # fmt: skip
        result = run_mission(scenario, client_factory=factory, engine=engine, out_dir=folder,
                             options=opts)  # fmt: skip
    finally:
        sim.stop()
    if drift_log is not None and gusts and scenario.wind is not None:
        drift_log.extend(drifts.drifts)
    return result
