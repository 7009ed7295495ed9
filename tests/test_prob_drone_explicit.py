"""The probabilistic other drone on the explicit route, against numpy value
iteration written here from the model's definition.

The other drone on route r[0..n-1] at progress k advances to r[k+1] with p_advance,
hovers with p_hover, or with p_drift is blown for one step to a uniformly chosen free
neighbour of r[k] (keeping k); at r[n-1] it stays. We move to a free neighbour or wait;
both step together, and our new point within the safety distance (Chebyshev) of theirs
is a crash; the goal ends the run. States (our point, k), dense numpy matrices per
action, Pmax by value iteration, then the fewest expected steps among the choices
within `tie` of the best (as `verifly.engines.storm.policy` defines the objective).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fly_helpers import fly_to_goal, small_scenario
from test_wind_explicit import world_of
from verifly import planning
from verifly.engines.storm.engine import StormEngine, StormPolicyEngine
from verifly.engines.storm.policy import TIE_TOLERANCE
from verifly.planning import Mission
from verifly.scenario import OtherDroneSpec

ACTIONS = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1), (0, 0, 0)]


def numpy_oracle(blocked, start, goal, route, pa, ph, pd, sd, tie=TIE_TOLERANCE):  # type: ignore[no-untyped-def]
    shape = blocked.shape
    pts = [tuple(int(c) for c in p) for p in np.argwhere(~blocked)]
    n, kk = len(pts), len(route)
    index = {p: i for i, p in enumerate(pts)}
    crash = n * kk

    def free(q):  # type: ignore[no-untyped-def]
        return all(0 <= c < s for c, s in zip(q, shape, strict=True)) and not blocked[q]

    steps = []
    for k in range(kk):
        if k == kk - 1:
            steps.append([(1.0, k, route[k])])
            continue
        nbs = [tuple(a + b for a, b in zip(route[k], d, strict=True)) for d in ACTIONS[:6]]
        nbs = [q for q in nbs if free(q)]
        out = [(pa, k + 1, route[k + 1]), (ph, k, route[k])]
        out += [(pd / len(nbs), k, q) for q in nbs] if nbs else [(pd, k, route[k])]
        steps.append([o for o in out if o[0] > 0])
    mats = []
    for d in ACTIONS:
        m = np.zeros((crash + 1, crash + 1))
        valid = np.zeros(crash + 1, dtype=bool)
        for p in pts:
            q = tuple(a + b for a, b in zip(p, d, strict=True))
            if p == goal or not free(q):
                continue
            for k in range(kk):
                s = index[p] * kk + k
                valid[s] = True
                for prob, k2, o in steps[k]:
                    hit = max(abs(a - b) for a, b in zip(q, o, strict=True)) <= sd
                    m[s, crash if hit else index[q] * kk + k2] += prob
        mats.append((m, valid))
    goal_states = [index[goal] * kk + k for k in range(kk)]
    v = np.zeros(crash + 1)
    v[goal_states] = 1.0
    for _ in range(100_000):
        new = np.max([np.where(ok, m @ v, 0.0) for m, ok in mats], axis=0)
        new[goal_states] = 1.0
        new[crash] = 0.0
        if np.max(np.abs(new - v)) < 1e-14:
            v = new
            break
        v = new
    qs = [np.where(ok, m @ v, -1.0) for m, ok in mats]
    allowed = [(q >= v - max(tie, 1e-12) * v) & ok for q, (_, ok) in zip(qs, mats, strict=True)]
    stop = v == 0.0
    stop[goal_states] = True
    stop[crash] = True
    e = np.zeros(crash + 1)
    for _ in range(1_000_000):
        cand = [np.where(ok, 1.0 + m @ e, np.inf) for ok, (m, _) in zip(allowed, mats, strict=True)]
        new = np.min(cand, axis=0)
        new[stop] = 0.0
        new[~np.isfinite(new)] = 0.0
        if np.max(np.abs(new - e)) < 1e-12:
            e = new
            break
        e = new
    if max(abs(a - b) for a, b in zip(start, route[0], strict=True)) <= sd:
        return 0.0, 0.0
    s0 = index[start] * kk
    return float(v[s0]), float(e[s0])


def random_case(seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    while True:
        shape = (int(rng.integers(3, 7)), int(rng.integers(2, 6)), 1)
        blocked = rng.random(shape) < 0.15
        free = [tuple(int(c) for c in p) for p in np.argwhere(~blocked)]
        if len(free) < 3:
            continue
        a, b = rng.choice(len(free), 2, replace=False)
        here = list(free[int(rng.integers(len(free)))])
        route = [tuple(here)]
        for _ in range(int(rng.integers(2, 7))):
            axis = int(rng.integers(0, 2))
            here[axis] = int(np.clip(here[axis] + rng.choice([-1, 1]), 0, shape[axis] - 1))
            if blocked[tuple(here)]:
                break
            route.append(tuple(here))
        return blocked, free[a], free[b], route, int(rng.integers(0, 2))


def scenario(route, sd):  # type: ignore[no-untyped-def]
    spec = OtherDroneSpec(name="other", grid_path=[list(p) for p in route], mode="probabilistic",
                          p_advance=0.6, p_hover=0.3, p_drift=0.1, safety_distance=sd)  # fmt: skip
    return SimpleNamespace(source="test", wind=None, other_drones=(spec,), battery=None,
                           cost_areas=())  # fmt: skip


@pytest.mark.parametrize("case", range(12))
def test_random_worlds_match_the_numpy_oracle(case: int, tmp_path: Path) -> None:
    blocked, start, goal, route, sd = random_case(7700 + case)
    world = world_of(blocked, start, goal)
    p = planning.plan(world, Mission.from_scenario(scenario(route, sd)), engine=StormEngine(), workdir=tmp_path,
                        encoding="explicit")  # fmt: skip
    want_p, want_e = numpy_oracle(blocked, start, goal, route, 0.6, 0.3, 0.1, sd)
    assert p.encoding == "explicit" and Path(p.model_file).exists()
    assert p.pmax == pytest.approx(want_p, abs=1e-6)
    if want_p == 0:
        assert not p.reachable
        return
    assert p.expected_moves == pytest.approx(want_e, rel=1e-5, abs=1e-5)
    d = p.to_dict()
    assert p.probability <= p.pmax + 1e-9
    assert d["pmax_shortfall"] <= TIE_TOLERANCE * p.expected_moves * p.pmax + 1e-8
    # The policy answers for the start at progress 0, and only moves to free neighbours.
    assert p.next_move(start, 0) is not None or start == goal
    for (at, _k), nxt in p.policy.items():
        assert sum(abs(a - b) for a, b in zip(at, nxt, strict=True)) <= 1
        assert not blocked[nxt]


@pytest.mark.parametrize("case", range(5))
def test_explicit_and_prism_text_agree_in_storm(case: int, tmp_path: Path) -> None:
    blocked, start, goal, route, sd = random_case(8800 + case)
    world = world_of(blocked, start, goal)
    sc = scenario(route, sd)
    explicit = planning.plan(world, Mission.from_scenario(sc), engine=StormEngine(), workdir=tmp_path / "e",
                               encoding="explicit")  # fmt: skip
    text = planning.plan(world, Mission.from_scenario(sc), engine=StormPolicyEngine(isolate=False),
                           workdir=tmp_path / "t", encoding="progress")  # fmt: skip
    assert text.encoding == "progress"
    assert explicit.pmax == pytest.approx(text.pmax, abs=1e-8)
    assert explicit.probability == pytest.approx(text.probability, abs=1e-7)
    if text.expected_moves is not None and explicit.expected_moves is not None:
        assert explicit.expected_moves == pytest.approx(text.expected_moves, rel=1e-5, abs=1e-6)


SMALL_PATROL = small_scenario(
    "patrol_small",
    size=(1200, 900, 300),
    start=(100, 700, 100),
    goal=(1100, 400, 100),
    objects=[("TemplateCube_Rounded_tower", (300, 100, -100), (400, 400, 300))],
    extra="""
[[other_drones]]
name = "patrol"
mode = "probabilistic"
safety_distance = 1
p_advance = 0.7
p_hover = 0.2
p_drift = 0.1
grid_path = [[7, 8, 1], [7, 7, 1], [7, 6, 1], [7, 5, 1], [7, 4, 1], [7, 3, 1], [7, 2, 1],
             [7, 1, 1], [7, 0, 1]]
""",
)


def test_verifly_fly_small_patrol_world(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The bench's patrol drone in small: the policy reads its progress while flying."""
    plan, _ = fly_to_goal(tmp_path, capsys, SMALL_PATROL, "prob_drone_model.pm")
    # Waiting for the patrol to pass is safe for sure: the policy promises 1 and gets there.
    assert plan["probability"] == pytest.approx(1.0, abs=1e-9)
