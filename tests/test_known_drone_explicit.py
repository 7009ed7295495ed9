"""Known drones on the explicit (time-expanded) route, against every schedule.

The oracle tries every schedule: every sequence of steps (a unit move into a free point
of the grid, or a wait) of length 0, 1, 2, ... until one reaches the goal, a step being
allowed when it keeps the rules of `test_mission_oracle.Mission.step_ok` (not ending
within a drone's safety distance of its next point, no swapping places). Exhaustive,
so only on small grids; the PRISM text in Storm covers somewhat larger ones.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fly_helpers import fly_to_goal, small_scenario
from oracles import STEPS
from test_mission_oracle import Mission, schedule_problems, to_verifly
from verifly import planning
from verifly.engines.storm.engine import StormEngine

Point = tuple[int, int, int]


def every_schedule(m: Mission, longest: int) -> int | None:
    """Fewest steps over every schedule of at most `longest` steps (None: none arrives)."""
    blocked = m.blocked
    options = [*STEPS, (0, 0, 0)]
    for d in m.drones:
        route, safety = d
        if max(abs(a - b) for a, b in zip(m.start, m.other_at(route, m.start_step),
                                           strict=True)) <= safety:  # fmt: skip
            return None

    def arrives(p: Point, step: int, left: int) -> bool:
        if p == m.goal:
            return True
        if left == 0:
            return False
        for d in options:
            q = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
            if not all(0 <= c < n for c, n in zip(q, m.shape, strict=True)) or blocked[q]:
                continue
            if m.step_ok(p, q, step) and arrives(q, step + 1, left - 1):
                return True
        return False

    for length in range(longest + 1):
        if arrives(m.start, m.start_step, length):
            return length
    return None


def random_mission(rng: np.random.Generator, shape: Point) -> Mission:
    boxes = []
    for _ in range(int(rng.integers(0, 3))):
        lo = [float(rng.integers(0, n)) * 100 - 25 for n in shape]
        boxes.append((tuple(lo), tuple(a + 50 for a in lo)))
    free = [p for p in np.ndindex(shape)]
    start = free[int(rng.integers(len(free)))]
    goal = free[int(rng.integers(len(free)))]
    drones = []
    for _ in range(int(rng.integers(1, 3))):
        here = [int(rng.integers(0, n)) for n in shape]
        route = [tuple(here)]
        for _ in range(int(rng.integers(2, 8))):
            axis = int(rng.integers(0, 3))
            here[axis] = int(np.clip(here[axis] + rng.choice([-1, 0, 1]), 0, shape[axis] - 1))
            route.append(tuple(here))
        drones.append((route, int(rng.integers(0, 2))))
    m = Mission(shape, start, goal, boxes=boxes, drones=drones,  # type: ignore[arg-type]
                start_step=int(rng.integers(0, 3)))  # fmt: skip
    return m


@pytest.mark.parametrize("case", range(16))
def test_small_grids_match_every_schedule(case: int, tmp_path: Path) -> None:
    rng = np.random.default_rng(9100 + case)
    m = random_mission(rng, ((4, 3, 1), (3, 3, 2), (5, 2, 1), (4, 4, 1))[case % 4])
    if m.blocked[m.start] or m.blocked[m.goal]:
        m.boxes = []
    want = every_schedule(m, longest=9)
    world, features = to_verifly(m)
    plan = planning.plan(world, features, engine=StormEngine(), workdir=tmp_path,
                        step=m.start_step, encoding="auto")  # fmt: skip
    assert Path(plan.model_file).exists()
    if want is None:
        # Nothing within 9 steps: then the plan, if any, takes longer, and still flies.
        assert not plan.reachable or plan.time_steps > 9  # type: ignore[operator]
    else:
        assert plan.reachable and plan.encoding == "explicit", plan.message
        assert plan.time_steps == want, (m, plan.path, plan.waits)
    if plan.reachable:
        assert schedule_problems(m, plan.path, plan.waits, plan.times) == []


@pytest.mark.parametrize("case", range(6))
def test_explicit_and_prism_text_agree_in_storm(case: int, tmp_path: Path) -> None:
    rng = np.random.default_rng(9600 + case)
    m = random_mission(rng, (7, 6, 2))
    m.level = None if case % 2 else 14
    world, features = to_verifly(m)
    kw = dict(engine=StormEngine(), step=m.start_step)
    explicit = planning.plan(world, features, workdir=tmp_path / "e", encoding="auto", **kw)  # type: ignore[arg-type]
    text = planning.plan(world, features, workdir=tmp_path / "t", encoding="lean", **kw)  # type: ignore[arg-type]
    assert explicit.encoding == "explicit" and text.encoding == "lean"
    assert (explicit.reachable, explicit.time_steps, explicit.battery_limited) == (
        text.reachable, text.time_steps, text.battery_limited), (m, explicit.message)  # fmt: skip
    if explicit.reachable:
        assert schedule_problems(m, explicit.path, explicit.waits, explicit.times) == []


SMALL_KNOWN_DRONE = small_scenario(
    "known_drone_small",
    size=(1400, 900, 300),
    start=(100, 800, 100),
    goal=(1300, 500, 100),
    objects=[("TemplateCube_Rounded_tower", (300, 100, -100), (500, 400, 300))],
    extra="""
[[other_drones]]
name = "crosser"
mode = "known"
safety_distance = 1
grid_path = [[8, 8, 1], [8, 8, 1], [8, 8, 1], [8, 8, 1], [8, 8, 1], [8, 7, 1], [8, 6, 1],
             [8, 5, 1], [8, 4, 1], [8, 3, 1], [8, 2, 1], [8, 1, 1], [8, 0, 1]]
""",
)


def test_verifly_fly_small_known_drone_world(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The bench's crossing drone in small: planned time-expanded, flown on the clock."""
    plan, _ = fly_to_goal(tmp_path, capsys, SMALL_KNOWN_DRONE, "mission_model.pm")
    route = [(8, 8, 1)] * 5 + [(8, y, 1) for y in range(7, -1, -1)]
    m = Mission((14, 9, 3), (1, 8, 1), (13, 5, 1), boxes=[((300, 100, -100), (500, 400, 300))],
                drones=[(route, 1)])  # fmt: skip
    assert schedule_problems(m, [tuple(p) for p in plan["path"]], plan["waits"],
                             plan["times"]) == []  # fmt: skip
