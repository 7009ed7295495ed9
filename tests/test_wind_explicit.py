"""Wind on the explicit route against a numpy value iteration written here.

The oracle builds the wind MDP from the scenario's definition (a commanded move into a
free point succeeds with `success`, else drifts evenly to the moves at right angles
along axes with more than one point, or one point `direction` downwind; a drift into
an obstacle or off the grid crashes; the goal ends the run) as dense numpy arrays, one
(states x states) matrix per move, and iterates: Pmax, then, over the choices within
`tie` (relative) of the best, the fewest expected moves. Nothing of verifly's model
code is used; the returned policy is also run on the oracle's own model.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fly_helpers import fly_to_goal, small_scenario
from stochastic_oracles import policy_value, wind_transitions
from verifly import planning
from verifly.engines.storm.engine import StormEngine, StormPolicyEngine
from verifly.engines.storm.explicit_policy import solve_wind
from verifly.engines.storm.policy import TIE_TOLERANCE
from verifly.planning import Mission
from verifly.scenario import WindModelSettings
from verifly.wavefront import FreeSpace
from verifly.world import Box, Grid, World

DELTAS = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]


def numpy_oracle(
    blocked: np.ndarray,
    start: tuple,
    goal: tuple,
    success: float,
    drift: str = "perpendicular",
    direction: tuple | None = None,
    tie: float = TIE_TOLERANCE,
) -> tuple[float, float]:
    """(Pmax, fewest expected moves among max-probability choices) by value iteration."""
    shape = blocked.shape
    pts = [tuple(int(c) for c in p) for p in np.argwhere(~blocked)]
    index = {p: i for i, p in enumerate(pts)}
    n = len(pts)
    crash = n  # state n: crash; the goal is one of the points, absorbing

    def where(q: tuple) -> int:
        ok = all(0 <= c < s for c, s in zip(q, shape, strict=True)) and not blocked[q]
        return index[q] if ok else crash

    mats, costs = [], []
    for k, d in enumerate(DELTAS):
        axis = k // 2
        if shape[axis] == 1:
            continue
        m = np.zeros((n + 1, n + 1))
        valid = np.zeros(n + 1, dtype=bool)
        for i, p in enumerate(pts):
            q = tuple(a + b for a, b in zip(p, d, strict=True))
            if p == goal or where(q) == crash:
                continue
            valid[i] = True
            if drift == "downwind":
                drifts = [direction]
            else:
                drifts = [e for j, e in enumerate(DELTAS) if j // 2 != axis and shape[j // 2] > 1]
            if success >= 1 or not drifts:
                m[i, where(q)] += 1.0
                continue
            m[i, where(q)] += success
            for e in drifts:
                m[i, where(tuple(a + b for a, b in zip(p, e, strict=True)))] += (1 - success) / len(
                    drifts
                )
        mats.append((m, valid))
        costs.append(1.0)
    g = index[goal]
    v = np.zeros(n + 1)
    v[g] = 1.0
    for _ in range(200_000):
        qs = [np.where(valid, m @ v, -1.0) for m, valid in mats]
        new = np.max(qs, axis=0) if qs else v.copy()
        new[g], new[crash] = 1.0, 0.0
        new = np.maximum(new, 0.0)
        if np.max(np.abs(new - v)) < 1e-15:
            v = new
            break
        v = new
    qs = [np.where(valid, m @ v, -1.0) for m, valid in mats]
    allowed = [
        (q >= v - max(tie, 1e-12) * v) & valid for q, (_, valid) in zip(qs, mats, strict=True)
    ]
    stop = v == 0.0
    stop[g] = stop[crash] = True
    e = np.zeros(n + 1)
    for _ in range(1_000_000):
        cand = [np.where(ok, 1.0 + m @ e, np.inf) for ok, (m, _) in zip(allowed, mats, strict=True)]
        new = np.min(cand, axis=0) if cand else e.copy()
        new[stop] = 0.0
        new[~np.isfinite(new)] = 0.0
        if np.max(np.abs(new - e)) < 1e-12:
            e = new
            break
        e = new
    s = index[start]
    return float(v[s]), float(e[s])


def world_of(blocked: np.ndarray, start: tuple, goal: tuple) -> World:
    grid = Grid(100.0, (0.0, 0.0, 0.0), blocked.shape)  # type: ignore[arg-type]
    world = World(grid, tuple(100.0 * c for c in start), tuple(100.0 * c for c in goal))  # type: ignore[arg-type]
    for p in np.argwhere(blocked):
        corner = tuple(100.0 * float(c) for c in p)
        world.add_object(Box(corner, corner))  # type: ignore[arg-type]
    return world


def scenario(**wind: object) -> SimpleNamespace:
    return SimpleNamespace(source="test", wind=WindModelSettings(**wind), other_drones=(),
                           battery=None, cost_areas=())  # fmt: skip


def random_case(seed: int) -> tuple[np.ndarray, tuple, tuple]:
    rng = np.random.default_rng(seed)
    while True:
        shape = (int(rng.integers(3, 9)), int(rng.integers(3, 9)), int(rng.integers(1, 4)))
        blocked = rng.random(shape) < 0.2
        free = [tuple(int(c) for c in p) for p in np.argwhere(~blocked)]
        if len(free) >= 2:
            a, b = rng.choice(len(free), 2, replace=False)
            return blocked, free[a], free[b]


@pytest.mark.parametrize("case", range(14))
def test_random_worlds_match_the_numpy_oracle(case: int, tmp_path: Path) -> None:
    blocked, start, goal = random_case(4200 + case)
    success = (0.6, 0.8, 0.9)[case % 3]
    drift, direction = ("downwind", ((0, 1, 0), (-1, 0, 0))[case % 2]) if case % 4 == 3 else (
        "perpendicular", None)  # fmt: skip
    if direction is not None and blocked.shape[[abs(c) for c in direction].index(1)] == 1:
        drift, direction = "perpendicular", None
    world = world_of(blocked, start, goal)
    sc = scenario(success=success, drift=drift, direction=direction)
    p = planning.plan(
        world,
        Mission.from_scenario(sc),
        engine=StormEngine(),
        workdir=tmp_path,
        encoding="explicit",
    )
    assert p.encoding == "explicit" and Path(p.model_file).exists()
    want_p, want_e = numpy_oracle(blocked, start, goal, success, drift, direction)
    assert p.pmax == pytest.approx(want_p, abs=1e-6)
    if want_p == 0:
        assert not p.reachable and p.probability == 0.0
        return
    assert p.expected_moves == pytest.approx(want_e, rel=1e-5, abs=1e-5)
    # The policy, run on the test's model, has the probability and moves reported.
    step = wind_transitions(blocked, goal, success, drift, direction)
    own_p, own_e = policy_value(dict(p.policy), start, step)
    assert p.probability == pytest.approx(own_p, abs=1e-8)
    assert p.expected_moves == pytest.approx(own_e, rel=1e-6, abs=1e-6)
    # probability vs pmax: the JSON says how far it may fall short, and it holds.
    d = p.to_dict()
    assert d["pmax_shortfall"] == pytest.approx(max(0.0, p.pmax - p.probability), abs=1e-12)
    assert p.probability <= p.pmax + 1e-9
    assert d["pmax_shortfall"] <= TIE_TOLERANCE * p.expected_moves * p.pmax + 1e-8
    assert "tie" in d["objective"]


@pytest.mark.parametrize("case", range(5))
def test_explicit_and_prism_text_agree_in_storm(case: int, tmp_path: Path) -> None:
    blocked, start, goal = random_case(5300 + case)
    world = world_of(blocked, start, goal)
    sc = scenario(success=0.75)
    explicit = planning.plan(world, Mission.from_scenario(sc), engine=StormEngine(), workdir=tmp_path / "e",
                               encoding="explicit")  # fmt: skip
    text = planning.plan(world, Mission.from_scenario(sc), engine=StormPolicyEngine(isolate=False),
                           workdir=tmp_path / "t", encoding="progress")  # fmt: skip
    assert text.encoding == "wind" and explicit.encoding == "explicit"
    assert explicit.pmax == pytest.approx(text.pmax, abs=1e-8)
    assert explicit.probability == pytest.approx(text.probability, abs=1e-8)
    if text.expected_moves is not None:
        assert explicit.expected_moves == pytest.approx(text.expected_moves, rel=1e-6, abs=1e-6)


def test_policy_attains_pmax_where_no_choice_is_near_a_tie(tmp_path: Path) -> None:
    # A corridor one point wide: one way only, so the policy is the optimum itself.
    blocked = np.zeros((6, 3, 1), bool)
    blocked[1:5, 0, 0] = blocked[1:5, 2, 0] = True
    world = world_of(blocked, (0, 1, 0), (5, 1, 0))
    p = planning.plan(world, Mission.from_scenario(scenario(success=0.9)), engine=StormEngine(), workdir=tmp_path,
                        encoding="explicit")  # fmt: skip
    assert p.probability == pytest.approx(p.pmax, abs=1e-9)
    assert p.to_dict()["pmax_shortfall"] <= 1e-9


def test_region_brackets_pmax_of_the_whole_model() -> None:
    # 9 x 7 x 4, a wall to climb over: a thin tube gives a bracket holding the optimum.
    blocked = np.zeros((9, 7, 4), bool)
    blocked[4, :, :2] = True
    space = FreeSpace.from_blocked(blocked)
    a, b = (1, 3, 1), (7, 3, 1)
    whole = solve_wind(space, a, b, success=0.7, radius=100)
    assert whole.scope.startswith("every point")
    thin = solve_wind(space, a, b, success=0.7, radius=1, gap=1.0)
    assert "within 1 moves" in thin.scope
    assert thin.probability <= whole.pmax + 1e-9  # a policy of the whole model
    assert thin.pmax >= whole.pmax - 1e-9  # an upper bound on it
    assert thin.pmax - thin.probability > whole.pmax - whole.probability
    want, _ = numpy_oracle(blocked, a, b, 0.7)
    assert whole.pmax == pytest.approx(want, abs=1e-6)


SMALL_WIND = small_scenario(
    "wind_small",
    size=(1400, 800, 700),
    start=(200, 400, 100),
    goal=(1100, 400, 100),
    objects=[
        ("TemplateCube_Rounded_wall0", (375, -100, -100), (425, 800, 225)),
        ("TemplateCube_Rounded_wall1", (875, -100, -100), (925, 800, 225)),
    ],
    extra="""
[wind]
success = 0.9
drift = "perpendicular"
""",
)


def test_verifly_fly_small_two_wall_wind_world(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The bench's two-wall wind world in small, flown with seeded drifts injected."""
    fly_to_goal(tmp_path, capsys, SMALL_WIND, "wind_model.pm", "--gust-seed", "3")
