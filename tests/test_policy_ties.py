"""The flown policy keeps its promise `pmax - probability <= pmax_precision`.

Oracles written here or in the stochastic test modules, none of verifly's model code:
Pmax and the fewest expected moves under the old relative-tie rule by numpy value
iteration on the test's own dense models; the returned policy run on the test's own
model (its probability and expected moves); and a linear program over occupation
measures (scipy) for the best probability any policy, randomised ones included, can
have within a budget of expected moves.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.sparse import csr_matrix

from stochastic_oracles import CRASH, GOAL, MOVE_DELTAS, add, inside, policy_value, wind_transitions
from test_prob_drone_explicit import numpy_oracle as drone_oracle
from test_wind_explicit import numpy_oracle as wind_oracle
from test_wind_explicit import scenario as wind_scenario
from test_wind_explicit import world_of
from verifly import planning
from verifly.engines.storm.engine import StormEngine, StormPolicyEngine
from verifly.engines.storm.ties import attain, tie_schedule
from verifly.scenario import load_scenario
from verifly.scenarios import bundled_names, resolve
from verifly.world import World

ROUTES = {"explicit": "explicit", "text": None}


def stochastic_scenarios() -> list[str]:
    """The bundled single-feature stochastic scenarios (wind alone, one probabilistic drone
    alone), the ones this file's oracles model; the ones that combine features have theirs
    in `test_compose_combinations` (the 32 on/off mixes) and `test_compose_scenarios`."""
    out = []
    for name in bundled_names():
        sc = load_scenario(resolve(name))
        prob = [d for d in sc.other_drones if d.mode == "probabilistic"]
        alone = not (sc.battery or sc.cost_areas or len(sc.other_drones) > len(prob))
        if alone and (sc.wind is not None) != (len(prob) == 1):
            out.append(name)
    return out


def plan(world: World, sc: object, route: str, tmp: Path, **engine: float) -> object:
    if route == "explicit":
        eng = StormPolicyEngine(isolate=False, **engine) if engine else StormEngine()
        return planning.plan(world, planning.Mission.from_scenario(sc), eng, workdir=tmp,
                             encoding="explicit")  # fmt: skip
    return planning.plan(world, planning.Mission.from_scenario(sc),
                         StormPolicyEngine(isolate=False, **engine), workdir=tmp,
                         encoding="progress")  # fmt: skip


def drone_policy_value(policy: dict, start: tuple, goal: tuple, blocked: np.ndarray,
                       route: list, pa: float, ph: float, pd: float,
                       sd: int) -> tuple[float, float]:  # fmt: skip
    """(P(goal), expected steps) of a (point, progress) policy on the test's own model."""
    shape = blocked.shape
    n = len(route)

    def free(q: tuple) -> bool:
        return inside(q, shape) and not blocked[q]

    def their(k: int) -> list[tuple[float, int, tuple]]:
        if k == n - 1:
            return [(1.0, k, route[k])]
        nbs = [q for q in (add(route[k], d) for d in MOVE_DELTAS) if free(q)]
        out = [(pa, k + 1, route[k + 1]), (ph, k, route[k])]
        out += [(pd / len(nbs), k, q) for q in nbs] if nbs else [(pd, k, route[k])]
        return [o for o in out if o[0] > 0]

    def step(s: tuple) -> list[tuple[float, object]]:
        (_p, k), q = s, policy[s]
        out: list[tuple[float, object]] = []
        for prob, k2, o in their(k):
            hit = max(abs(a - b) for a, b in zip(q, o, strict=True)) <= sd
            out.append((prob, CRASH if hit else GOAL if q == goal else (q, k2)))
        return out

    dist = {s: step(s) for s in policy}
    pv = {s: 0.0 for s in policy}
    ev = {s: 0.0 for s in policy}
    for _ in range(1_000_000):
        delta = 0.0
        for s in policy:
            new_p = sum(q * (1.0 if t == GOAL else pv.get(t, 0.0)) for q, t in dist[s])
            new_e = 1 + sum(q * ev.get(t, 0.0) for q, t in dist[s])
            delta = max(delta, abs(new_p - pv[s]), abs(new_e - ev[s]))
            pv[s], ev[s] = new_p, new_e
        if delta < 1e-13:
            break
    return pv.get((start, 0), 0.0), ev.get((start, 0), 0.0)


def oracle_of(name: str, p: object) -> tuple[float, float, float, float, tuple]:
    """(Pmax, fewest moves under the old relative 1e-6 tie, the policy's own P and moves,
    goal) for a bundled scenario, all on the test's own model."""
    sc = load_scenario(resolve(name))
    world = World.from_scenario(sc)
    blocked, goal = world.blocked, world.goal_index
    start = tuple(int(c) for c in world.start_index)
    if sc.wind is not None:
        w = sc.wind
        direction = tuple(w.direction) if w.direction is not None else None
        pmax, e_old = wind_oracle(blocked, start, goal, w.success, w.drift, direction)
        step = wind_transitions(blocked, goal, w.success, w.drift, direction)
        own_p, own_e = policy_value(dict(p.policy), start, step)  # type: ignore[attr-defined]
        return pmax, e_old, own_p, own_e, goal
    d = next(d for d in sc.other_drones if d.mode == "probabilistic")
    route = [tuple(int(c) for c in q) for q in d.grid_path]
    args = (d.p_advance, d.p_hover, d.p_drift, d.safety_distance)
    pmax, e_old = drone_oracle(blocked, start, goal, route, *args)
    own_p, own_e = drone_policy_value(dict(p.policy), start, goal, blocked, route, *args)  # type: ignore[attr-defined]
    return pmax, e_old, own_p, own_e, goal


@pytest.mark.parametrize("route", list(ROUTES))
@pytest.mark.parametrize("name", stochastic_scenarios())
def test_bundled_stochastic_scenarios_keep_the_promise(name: str, route: str,
                                                       tmp_path: Path) -> None:  # fmt: skip
    sc = load_scenario(resolve(name))
    p = plan(World.from_scenario(sc), sc, route, tmp_path)
    d = p.to_dict()  # type: ignore[attr-defined]
    pmax, e_old, own_p, own_e, goal = oracle_of(name, p)
    assert p.pmax == pytest.approx(pmax, abs=1e-8)  # type: ignore[attr-defined]
    # The policy, run on the test's model, has the probability and moves reported ...
    assert own_p == pytest.approx(d["probability"], abs=1e-8)
    assert own_e == pytest.approx(d["expected_moves"], rel=1e-6)
    # ... is within the promise of the oracle's Pmax, and says so ...
    assert 0 < d["pmax_precision"] <= 2e-6
    assert pmax - own_p <= d["pmax_precision"] + 1e-9
    assert d["pmax_shortfall"] <= d["pmax_precision"]
    # ... flies no more moves than the old relative-tie rule, and its likeliest run
    # reaches the goal (a circling policy's does not).
    assert own_e <= e_old * (1 + 1e-6)
    assert d["path"] and tuple(d["path"][-1]) == tuple(goal)


def occupation_lp(blocked: np.ndarray, start: tuple, goal: tuple, success: float,
                  budget: float) -> float:  # fmt: skip
    """The best P(goal) of any policy with at most `budget` expected moves (wind)."""
    pts, cols, (index,) = wind_choices(blocked, goal, success)
    a_eq = np.zeros((len(pts), len(cols)))
    gain = np.zeros(len(cols))
    for j, (i, dist) in enumerate(cols):
        a_eq[i, j] += 1.0
        for prob, t in dist:
            if t == GOAL:
                gain[j] += prob
            elif t != CRASH:
                a_eq[index[t], j] -= prob  # type: ignore[index]
    b_eq = np.zeros(len(pts))
    b_eq[index[start]] = 1.0
    res = linprog(-gain, A_ub=np.ones((1, len(cols))), b_ub=[budget], A_eq=a_eq, b_eq=b_eq,
                  bounds=(0, None), method="highs")  # fmt: skip
    assert res.status == 0, res.message
    return float(-res.fun)


def test_on_the_wind_world_no_policy_is_closer_to_pmax_within_the_moves_flown(
    tmp_path: Path,
) -> None:
    # Why the promise is not 1e-6: on the bundled wind world no policy at all flies as
    # few expected moves within 1e-6 of Pmax; the one flown is within 5e-8 of the best
    # probability any policy has at its expected moves.
    sc = load_scenario(resolve("wind"))
    world = World.from_scenario(sc)
    start = tuple(int(c) for c in world.start_index)
    p = plan(world, sc, "explicit", tmp_path)
    best = occupation_lp(world.blocked, start, world.goal_index, sc.wind.success,  # type: ignore[union-attr]
                         float(p.expected_moves))  # type: ignore[attr-defined]  # fmt: skip
    pmax, _ = wind_oracle(world.blocked, start, world.goal_index, sc.wind.success)  # type: ignore[union-attr]
    assert p.probability <= best + 1e-9  # type: ignore[attr-defined]
    assert best - p.probability <= 5e-8  # type: ignore[attr-defined]
    assert pmax - best > 1e-6


def wind_choices(blocked: np.ndarray, goal: tuple, success: float) -> tuple[list, list, list]:
    """(states, their rows: (state index, [(probability, target)]) per move) of the
    test's wind model, the goal and crash left out of the states."""
    step = wind_transitions(blocked, goal, success)
    shape = blocked.shape
    pts = [tuple(int(c) for c in q) for q in np.argwhere(~blocked) if tuple(q) != goal]
    index = {q: i for i, q in enumerate(pts)}
    rows = []
    for q in pts:
        for dl in MOVE_DELTAS:
            r = add(q, dl)
            if inside(r, shape) and not blocked[r]:
                rows.append((index[q], step(q, r)))
    return pts, rows, [index]


def wind_pmax(blocked: np.ndarray, start: tuple, goal: tuple, success: float) -> float:
    """Pmax by value iteration over sparse rows (scipy), to 1e-15."""
    pts, rows, (index,) = wind_choices(blocked, goal, success)
    data, ri, ci = [], [], []
    to_goal = np.zeros(len(rows))
    for j, (_i, dist) in enumerate(rows):
        for prob, t in dist:
            if t == GOAL:
                to_goal[j] += prob
            elif t != CRASH:
                data.append(prob)
                ri.append(j)
                ci.append(index[t])
    m = csr_matrix((data, (ri, ci)), shape=(len(rows), len(pts)))
    owner = np.array([i for i, _ in rows])
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    v = np.zeros(len(pts))
    for _ in range(2_000_000):
        new = np.maximum.reduceat(m @ v + to_goal, starts)
        if np.max(np.abs(new - v)) < 1e-15:
            return float(new[index[start]])
        v = new
    raise AssertionError("value iteration did not converge")


def chain_value(policy: dict, start: tuple, blocked: np.ndarray, goal: tuple,
                success: float) -> tuple[float, float]:  # fmt: skip
    """(P(goal), expected moves) of a point -> next point policy: one dense solve."""
    step = wind_transitions(blocked, goal, success)
    states = list(policy)
    index = {q: i for i, q in enumerate(states)}
    a = np.eye(len(states))
    b = np.zeros(len(states))
    for i, q in enumerate(states):
        for prob, t in step(q, policy[q]):
            if t == GOAL:
                b[i] += prob
            elif t in index:
                a[i, index[t]] -= prob
    p = np.linalg.solve(a, b)
    e = np.linalg.solve(a, np.ones(len(states)))
    return float(p[index[start]]), float(e[index[start]])


def two_walls(shape: tuple[int, int, int]) -> tuple[np.ndarray, tuple, tuple]:
    blocked = np.zeros(shape, bool)
    blocked[shape[0] // 3, :, : shape[2] - 2] = True
    blocked[2 * shape[0] // 3, :, : shape[2] - 2] = True
    return blocked, (1, shape[1] // 2, 0), (shape[0] - 2, shape[1] // 2, 0)


@pytest.mark.parametrize("promise", [2e-7, 1e-9])
def test_tie_shrinks_until_the_promise_holds(promise: float, tmp_path: Path) -> None:
    # Two walls at 10 % slip, where the relative 1e-6 tie falls 5.3e-7 short of Pmax.
    blocked, start, goal = two_walls((12, 6, 7))
    world, sc = world_of(blocked, start, goal), wind_scenario(success=0.9)
    pmax = wind_pmax(blocked, start, goal, 0.9)
    old = plan(world, sc, "explicit", tmp_path / "old", pmax_precision=1.0)
    old_p, _ = chain_value(dict(old.policy), start, blocked, goal, 0.9)  # type: ignore[attr-defined]
    assert pmax - old_p > 5e-7  # the relative tie alone keeps neither promise
    figures = []
    for route in ROUTES:
        p = plan(world, sc, route, tmp_path / route, pmax_precision=promise)
        d = p.to_dict()  # type: ignore[attr-defined]
        own_p, own_e = chain_value(dict(p.policy), start, blocked, goal, 0.9)  # type: ignore[attr-defined]
        assert own_p == pytest.approx(d["probability"], abs=1e-9)
        assert own_e == pytest.approx(d["expected_moves"], rel=1e-6)
        assert d["pmax_precision"] == promise and d["tie"] < 1e-6
        assert pmax - own_p <= promise + 1e-9
        assert d["pmax_shortfall"] <= promise
        figures.append((own_p, own_e))
    # Both routes choose alike: the same probability and expected moves.
    assert figures[0][0] == pytest.approx(figures[1][0], abs=1e-9)
    assert figures[0][1] == pytest.approx(figures[1][1], rel=1e-6)


def test_tie_schedule_and_attain() -> None:
    v = np.array([0.5, 1.0])
    passes = list(tie_schedule(v, 1e-6, 4e-10))
    assert passes[0][0] == "relative" and np.allclose(passes[0][2], [5e-7, 1e-6])
    assert [t for _, t, _ in passes[1:]] == pytest.approx([1e-7, 1e-8, 1e-9, 4e-10])
    assert all(k == "absolute" for k, _, _ in passes[1:])
    # The first pass that keeps the promise is taken; a pass whose Rmin is infinite
    # (values too coarse for its tie) ends the search at the best so far.
    shortfalls = iter([3e-5, 1.5e-6, 1e-8])
    got = attain(passes, lambda tol: {"probability": 1.0 - next(shortfalls), "rmin": 5.0},
                 1.0, 2e-6)  # fmt: skip
    assert got["tie"] == pytest.approx(1e-7) and got["tie_kind"] == "absolute"
    rmins = iter([5.0, float("inf")])
    got = attain(passes, lambda tol: {"probability": 0.9, "rmin": next(rmins)}, 1.0, 2e-6)
    assert got["tie_kind"] == "relative" and got["probability"] == 0.9
