"""The guarantee holds in the scene: random worlds, planned and flown on every route.

Each world (`verifly.testing.worlds`) puts obstacles where the box-to-grid rule is easiest
to get wrong: slabs just past a face, boxes straddling one, 1 cm thin boxes between grid
points, touching and merged boxes, a wall to turn round; with random scaling, margins,
merging distances, grid steps from 25 to 200 cm and drone radii below and above the step.
Every world is flown on the plain, battery, known-drone and wind routes in the built-in
simulator over loopback. The clearance is computed here, from `trajectory.jsonl` and the
scene the simulator wrote into it, with nothing of verifly's own measuring code.

The wind route flies its policy with the model's own drifts injected (seeded): a drift
into a box is a crash the model counts in its probability (checked against an
independent value iteration in `test_wind_beyond_face.py`), so a collision straight after
a drifted move is the model's crash, not a broken guarantee. Every other flight must keep
its clearance.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from verifly.engines.resolve import make_engine
from verifly.scenario import load_scenario
from verifly.scenarios import bundled_names, resolve
from verifly.testing.worlds import ROUTES, fly_builtin, load_safety_world
from verifly.worldbuild import world_for


def scene_clearance(trajectory: Path) -> tuple[float, str | None]:
    """Smallest distance from a recorded position of the drone to any box the scene held
    (world NED, the simulator's own record), checked sample by sample."""
    boxes: dict[str, tuple[list[float], list[float]]] = {}
    starts: dict[str, list[float]] = {}
    best, nearest = math.inf, None
    for line in trajectory.read_text(encoding="utf-8").splitlines():
        rec = json.loads(line)
        if rec.get("event") == "vehicle":
            starts[rec["vehicle"]] = rec["start"]
        elif rec.get("event") == "scene":
            if rec["action"] == "destroy":
                boxes.pop(rec["name"], None)
            else:
                boxes[rec["name"]] = (rec["min"], rec["max"])
        elif "pos" in rec and rec["vehicle"] == "SimpleFlight":
            p = [a + b for a, b in zip(rec["pos"], starts["SimpleFlight"], strict=True)]
            for name, (lo, hi) in boxes.items():
                gap = [max(lo[k] - p[k], 0.0, p[k] - hi[k]) for k in range(3)]
                d = math.sqrt(sum(g * g for g in gap))
                if d < best:
                    best, nearest = d, name
    return best, nearest


def drifted_into_a_box(sc, drifts) -> bool:  # type: ignore[no-untyped-def]
    """An injected drift sent the drone to a point the planner's world blocks, or off the
    grid: the crash the wind model counts. (The injection then flies on: into the box, to
    a point below the ground it never reaches, or outside the box of operation.)"""
    world = world_for(sc)
    return any(not world.is_free(actual) for _here, _intended, actual in drifts)


def check_flight(folder: Path, result, radius_m: float, crash_counted: bool = False) -> None:  # type: ignore[no-untyped-def]
    if crash_counted:  # a crash the model counts (module doc): into a box, or off the grid
        return
    assert result.outcome in ("goal", "unreachable"), (result.outcome, result.message, folder)
    assert result.exit_code in (0, 3)
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    audit = summary["audit"]
    assert audit["unsafe"] is False, audit["reasons"]
    assert audit["source"] == "simulator"
    if result.outcome == "unreachable":
        return
    clearance, nearest = scene_clearance(folder / "trajectory.jsonl")
    assert clearance >= radius_m, f"{clearance:.3f} m from {nearest}, radius {radius_m} ({folder})"
    if math.isfinite(clearance):  # the scene held an object
        assert summary["min_clearance_m"] is not None
        assert summary["min_clearance_m"] <= clearance
    assert summary["max_tracking_error_m"] is not None
    assert summary["max_tracking_error_m"] <= summary["tracking_tolerance_m"] + 1e-9


@pytest.mark.parametrize("route", ROUTES)
@settings(
    max_examples=15, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(0, 10**6))
def test_random_worlds_fly_clear_of_every_scene_object(
    route: str, seed: int, tmp_path_factory
) -> None:  # type: ignore[no-untyped-def]
    """The same 15 worlds (derandomized) on each route, a route a test; the benchmark
    (`bash run bench --safety`) flies 300."""
    sc = load_safety_world(seed, route)
    if sc is None:
        return
    folder = tmp_path_factory.mktemp(f"w{seed}_{route}")
    drifts: list = []  # type: ignore[type-arg]
    result = fly_builtin(sc, folder, make_engine("storm"), seed=seed, drift_log=drifts)
    check_flight(folder, result, sc.sim.drone_radius / 100.0, drifted_into_a_box(sc, drifts))


@pytest.mark.parametrize("name", ["edge_wall", "fine_corner"])
def test_bundled_edge_cases_fly_with_clearance(name: str, tmp_path: Path) -> None:
    sc = load_scenario(resolve(name))
    result = fly_builtin(sc, tmp_path, make_engine("storm"))
    assert result.outcome == "goal", result.message
    check_flight(tmp_path, result, sc.sim.drone_radius / 100.0)
    if name == "edge_wall":  # the boundary row is blocked by the wall outside the box
        plan = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))["plan"]
        assert all(p[1] != 0 for p in plan["path"]), plan["path"]
        assert "TemplateCube_Rounded_outside" in result.objects


@pytest.mark.parametrize("name", bundled_names())
def test_every_bundled_flight_is_audited_and_safe(name: str, tmp_path: Path) -> None:
    sc = load_scenario(resolve(name))
    drifts: list = []  # type: ignore[type-arg]
    result = fly_builtin(sc, tmp_path, make_engine("storm"), clock_speed=10.0, drift_log=drifts)
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert summary["audit"]["source"] == "simulator" and summary["audit"]["samples"] > 0
    assert summary["audit"]["objects"] >= len(sc.objects)
    check_flight(tmp_path, result, sc.sim.drone_radius / 100.0, drifted_into_a_box(sc, drifts))
    if sc.other_drones:
        assert summary["min_separation_m"] is not None
