"""Wind: the policy's probability and expected moves against an independent optimum.

Each world is small enough for `stochastic_oracles.wind_optimum`, value iteration over
its explicit states written in the test. Pmax agrees to 1e-6, expected moves to 1e-5
(1e-4 on the bundled world), and the returned policy, followed on the test's own model
(`policy_value`), has exactly the probability and expected moves reported: that checks
the mapping from Storm's scheduler back to moves, which agreeing numbers alone do not.
The same models go through PRISM where it is installed.

The oracle used to share the engine's blind spot: both ranked choices strictly by
probability, and on the bundled world the strictly best policy circles for a 1e-7 gain
(see `verifly.engines.storm.policy`), so they agreed on 73 expected moves, within the
1e-2 the bundled test allowed. The test now also flies the policy with every move
succeeding and wants a straight path.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from stochastic_oracles import (
    bfs_length,
    has_safe_move,
    policy_value,
    wind_optimum,
    wind_transitions,
)
from verifly import planning
from verifly.engines.storm.engine import StormPolicyEngine
from verifly.engines.storm.policy import TIE_TOLERANCE
from verifly.planning import Mission, next_move
from verifly.scenario import WindModelSettings, load_scenario
from verifly.scenarios import resolve
from verifly.world import Box, Grid, World

ENGINE = StormPolicyEngine(isolate=False)


def world_of(blocked: np.ndarray, start: tuple, goal: tuple) -> World:
    shape = blocked.shape
    grid = Grid(100.0, (0.0, 0.0, 0.0), shape)  # type: ignore[arg-type]
    world = World(grid, tuple(100.0 * c for c in start), tuple(100.0 * c for c in goal))  # type: ignore[arg-type]
    for p in np.argwhere(blocked):
        corner = tuple(100.0 * float(c) for c in p)
        world.add_object(Box(corner, corner))  # a degenerate box blocks exactly its point
    assert (world.blocked == blocked).all()
    return world


def scenario(**wind: object) -> SimpleNamespace:
    return SimpleNamespace(
        source="test", wind=WindModelSettings(**wind), other_drones=(), battery=None,
        cost_areas=(),
    )  # fmt: skip


def plan(world: World, tmp_path: Path, **wind: object):  # type: ignore[no-untyped-def]
    return planning.plan(
        world,
        Mission.from_scenario(scenario(**wind)),
        engine=ENGINE,
        workdir=tmp_path,
        timeout=60,
        encoding="progress",
    )


def test_downwind_off_the_grid_by_hand(tmp_path: Path) -> None:
    # A 3 x 1 x 1 line blown towards y (a flat axis): every drift leaves the grid.
    world = world_of(np.zeros((3, 1, 1), bool), (0, 0, 0), (2, 0, 0))
    p = plan(world, tmp_path, success=0.8, drift="downwind", direction=(0, 1, 0))
    assert p.probability == pytest.approx(0.64, abs=1e-6)
    assert p.expected_moves == pytest.approx(1.8, abs=1e-6)  # 1 + 0.8
    assert p.path == ((0, 0, 0), (1, 0, 0), (2, 0, 0))


def test_corridor_by_hand(tmp_path: Path) -> None:
    # Goal at the end of a one-point-wide corridor of 3 moves: a drift inside it crashes.
    blocked = np.zeros((5, 3, 1), bool)
    blocked[1:4, 0, 0] = blocked[1:4, 2, 0] = True
    world = world_of(blocked, (1, 1, 0), (4, 1, 0))
    p = plan(world, tmp_path, success=0.9)
    assert p.probability == pytest.approx(0.9**3, abs=1e-6)
    assert p.expected_moves == pytest.approx(1 + 0.9 + 0.81, abs=1e-6)
    assert next_move(p.policy, (1, 1, 0)) == (2, 1, 0)


def random_worlds(n: int, seed: int = 5) -> list[tuple[np.ndarray, tuple, tuple]]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        shape = (int(rng.integers(3, 10)), int(rng.integers(3, 10)), int(rng.integers(1, 3)))
        blocked = rng.random(shape) < 0.2
        free = [tuple(int(c) for c in p) for p in np.argwhere(~blocked)]
        if len(free) < 2:
            continue
        a, b = rng.choice(len(free), 2, replace=False)
        out.append((blocked, free[a], free[b]))
    return out


@pytest.mark.parametrize("case", range(12))
@pytest.mark.parametrize("drift", ["perpendicular", "downwind"])
def test_random_worlds_match_the_oracle(case: int, drift: str, tmp_path: Path) -> None:
    blocked, start, goal = random_worlds(12)[case]
    success = (0.6, 0.75, 0.9)[case % 3]
    direction = ((0, 1, 0), (-1, 0, 0), (0, 0, 1))[case % 3] if drift == "downwind" else None
    world = world_of(blocked, start, goal)
    p = plan(world, tmp_path, success=success, drift=drift, direction=direction)
    want_p, want_e = wind_optimum(blocked, start, goal, success, drift, direction)
    assert p.pmax == pytest.approx(want_p, abs=1e-6)
    if want_p > 0:
        assert p.reachable
        assert p.expected_moves == pytest.approx(want_e, rel=1e-5, abs=1e-5)
        assert_policy_is_what_it_says(p, blocked, success, drift, direction)
    else:
        assert not p.reachable and p.expected_moves is None
        assert p.probability == pytest.approx(0.0, abs=1e-9)


def assert_policy_is_what_it_says(  # type: ignore[no-untyped-def]
    p, blocked: np.ndarray, success: float, drift: str = "perpendicular", direction=None
) -> None:
    """The policy, run on the test's model, has the reported value; it gives up <= tie."""
    step = wind_transitions(blocked, p.goal, success, drift, direction)
    own_p, own_e = policy_value(dict(p.policy), p.start, step)
    assert p.probability == pytest.approx(own_p, abs=1e-8)
    assert p.expected_moves == pytest.approx(own_e, rel=1e-6, abs=1e-6)
    assert p.probability <= p.pmax + 1e-8
    assert p.probability >= p.pmax * (1 - TIE_TOLERANCE * p.expected_moves) - 1e-8


def test_bundled_wind_scenario(tmp_path: Path) -> None:
    sc = load_scenario(resolve("wind"))
    world = World.from_scenario(sc)
    p = planning.plan(
        world,
        Mission.from_scenario(sc),
        engine=ENGINE,
        workdir=tmp_path,
        timeout=60,
        encoding="progress",
    )
    want_p, want_e = wind_optimum(
        world.blocked,
        world.start_index,
        world.goal_index,
        sc.wind.success,  # type: ignore[union-attr]
    )
    assert p.pmax == pytest.approx(want_p, abs=1e-6)
    assert p.expected_moves == pytest.approx(want_e, rel=1e-4)
    assert p.expected_moves < 30  # the strict order circled: 73
    assert_policy_is_what_it_says(p, world.blocked, sc.wind.success)  # type: ignore[union-attr]
    assert p.probability > 0.8**7 + 0.5  # far better than the corridor
    assert all(not (3 <= x <= 9 and y == 5) for x, y, _ in p.path)  # not through it
    d = p.to_dict()
    assert {"probability", "expected_moves", "policy", "path", "reachable"} <= d.keys()
    # Every point the policy can reach has its move, and the move is to a free neighbour.
    for row in d["policy"]:
        a, b = row["at"], row["next"]
        assert sum(abs(i - j) for i, j in zip(a, b, strict=True)) == 1
        assert world.is_free(tuple(b))


def test_bundled_wind_flies_straight_when_every_move_succeeds(tmp_path: Path) -> None:
    # Among equally probable choices only fewest expected moves keeps the policy from going
    # round in circles, (1,7) <-> (2,7), waiting for a drift.
    sc = load_scenario(resolve("wind"))
    world = World.from_scenario(sc)
    p = planning.plan(
        world,
        Mission.from_scenario(sc),
        engine=ENGINE,
        workdir=tmp_path,
        timeout=60,
        encoding="progress",
    )
    # The shortest way that never stands where every move can crash (the corridor: the
    # straight way is 11 moves through it, round the walls 17).
    safe = has_safe_move(wind_transitions(world.blocked, world.goal_index, 0.8), world.blocked)
    shortest = bfs_length(world.blocked, world.start_index, world.goal_index, safe)
    assert shortest == 17
    here, flown = world.start_index, [world.start_index]
    while here != world.goal_index and len(flown) <= shortest + 4:
        nxt = next_move(p.policy, here)
        assert nxt is not None, f"no move at {here}"
        assert nxt not in flown, f"revisits {nxt} after {flown}"
        here = nxt
        flown.append(here)
    assert here == world.goal_index, flown
    assert len(flown) - 1 <= shortest + 2  # round the walls, one point clear of them
    assert tuple(flown) == p.path  # the likeliest run is this one


def test_strict_order_circles_on_the_bundled_world(tmp_path: Path) -> None:
    # Why `tie` exists: with tie=0 (strict, within the solver's precision) the optimum
    # really is to circle; the oracle finds the same with its own strict order.
    sc = load_scenario(resolve("wind"))
    world = World.from_scenario(sc)
    strict = StormPolicyEngine(isolate=False, tie=0.0)
    p = planning.plan(
        world,
        Mission.from_scenario(sc),
        engine=strict,
        workdir=tmp_path,
        timeout=60,
        encoding="progress",
    )
    want_e = wind_optimum(world.blocked, world.start_index, world.goal_index, 0.8, tie=0.0)[1]
    assert p.expected_moves > 70 and want_e > 70
    assert p.probability > plan(world, tmp_path / "tie", success=0.8).probability


def test_policy_follows_a_drift(tmp_path: Path) -> None:
    # After a drift the controller asks again from where the drone is: no re-plan.
    sc = load_scenario(resolve("wind"))
    world = World.from_scenario(sc)
    p = planning.plan(
        world,
        Mission.from_scenario(sc),
        engine=ENGINE,
        workdir=tmp_path,
        timeout=60,
        encoding="progress",
    )
    here = p.path[1]
    drifted = next(
        q
        for q in p.policy
        if q != here and sum(abs(a - b) for a, b in zip(q, p.path[0], strict=True)) == 1
    )
    assert next_move(p.policy, drifted) is not None
    assert next_move(p.policy, world.goal_index) is None


@pytest.mark.prism
def test_prism_agrees(needs_prism: str, tmp_path: Path) -> None:
    from verifly.engines.prism.engine import PrismEngine
    from verifly.model.stochastic import build_wind_model

    for blocked, start, goal in random_worlds(4, seed=11):
        world = world_of(blocked, start, goal)
        model = build_wind_model(world, success=0.75)
        res = PrismEngine(needs_prism).solve(model, workdir=tmp_path / str(start), timeout=120)
        assert res.value == pytest.approx(wind_optimum(blocked, start, goal, 0.75)[0], abs=1e-6)
