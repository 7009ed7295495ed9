"""Issue 15: all 2^5 on/off mixes of battery, cost areas, a known drone, a probabilistic
drone and wind plan on one small world, and each value equals an oracle written here.

The world (5 x 4 x 1 points, 1 m apart), drawn with x down and y across:

    y: 0 1 2 3
    x=0 . S . .        S start (0, 1), G goal (4, 1), # blocked
    x=1 P . . .        P the park (cost area, 2 waits per entered point): (1, 0), (2, 0)
    x=2 P # # .
    x=3 . # # .
    x=4 . G . .

The oracles know nothing of verifly's models: they encode the issue's semantics from the
plain data below. Deterministic: a breadth-first search over (point, waits owed, time
step), one layer per time step (so the first layer at the goal is the fewest time steps,
and the battery bounds the number of layers): Dijkstra with unit costs. Stochastic:
value iteration in numpy over (point, waits owed, time step, the other drone's progress,
charge), the other drone's point drawn inside each step (not kept in the state, unlike
verifly's model, so the two encodings are checked against each other too); then the
fewest expected time steps over the choices within the tie of Pmax.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import subprocess
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from verifly.compose_plan import ComposedPlan, plan_composed
from verifly.engines.storm import StormEngine
from verifly.scenario import scenario_from_dict
from verifly.world import World

Point = tuple[int, int, int]
SHAPE: Point = (5, 4, 1)
START: Point = (0, 1, 0)
GOAL: Point = (4, 1, 0)
BLOCKED = {(2, 1, 0), (2, 2, 0), (3, 1, 0), (3, 2, 0)}
PARK = {(1, 0, 0): 2, (2, 0, 0): 2}
CAPACITY = 12
KNOWN: list[Point] = [(4, 3, 0), (4, 2, 0), (4, 1, 0), (4, 0, 0), (4, 0, 0), (4, 0, 0),
                      (4, 1, 0), (4, 2, 0), (4, 3, 0)]  # fmt: skip
KNOWN_SAFETY = 0
PROB: list[Point] = [(2, 0, 0), (1, 0, 0), (0, 0, 0)]
P_ADVANCE, P_HOVER, P_DRIFT = 0.6, 0.3, 0.1
PROB_SAFETY = 0
SUCCESS = 0.9
TIE = 1e-6
FEATURES = ("battery", "costs", "known", "prob", "wind")
COMBOS = list(itertools.product((False, True), repeat=5))


def combo_id(on: tuple[bool, ...]) -> str:
    return "+".join(f for f, b in zip(FEATURES, on, strict=True) if b) or "none"


def scenario_dict(on: tuple[bool, ...]) -> dict[str, Any]:
    battery, costs, known, prob, wind = on
    d: dict[str, Any] = dict(
        discretization_factor=100, x_0=0, y_0=0, z_0=0, x_max=500, y_max=400, z_max=100,
        start_x=0, start_y=100, start_z=0, goal_x=400, goal_y=100, goal_z=0,
        objects=[dict(name="TemplateCube_Rounded_block", min=[200, 100, -50],
                      max=[300, 200, 50])],
    )  # fmt: skip
    if battery:
        d["battery"] = {"capacity": CAPACITY}
    if costs:
        d["cost_areas"] = [dict(name="park", min=[100, -50, -50], max=[200, 50, 50],
                                wait_steps=2)]  # fmt: skip
    drones = []
    if known:
        drones.append(dict(name="courier", mode="known", safety_distance=KNOWN_SAFETY,
                           grid_path=[list(p) for p in KNOWN]))  # fmt: skip
    if prob:
        drones.append(dict(name="patrol", mode="probabilistic", safety_distance=PROB_SAFETY,
                           p_advance=P_ADVANCE, p_hover=P_HOVER, p_drift=P_DRIFT,
                           grid_path=[list(p) for p in PROB]))  # fmt: skip
    if drones:
        d["other_drones"] = drones
    if wind:
        d["wind"] = {"success": SUCCESS, "drift": "perpendicular"}
    return d


# -- the oracle's world ---------------------------------------------------------------------

MOVES: list[Point] = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]


def add(p: Point, d: Point) -> Point:
    return (p[0] + d[0], p[1] + d[1], p[2] + d[2])


def inside(p: Point) -> bool:
    return all(0 <= c < n for c, n in zip(p, SHAPE, strict=True))


def free(p: Point) -> bool:
    return inside(p) and p not in BLOCKED


def cheb(a: Point, b: Point) -> int:
    return max(abs(x - y) for x, y in zip(a, b, strict=True))


def known_at(step: int) -> Point:
    return KNOWN[min(step, len(KNOWN) - 1)]


def conflict(p: Point, q: Point, step: int) -> bool:
    """A step p -> q from `step` to `step + 1` ends too close to the known drone or swaps."""
    nxt, now = known_at(step + 1), known_at(step)
    return cheb(q, nxt) <= KNOWN_SAFETY or (KNOWN_SAFETY == 0 and q == now and p == nxt)


def other_step(k: int) -> list[tuple[float, int, Point]]:
    """The probabilistic drone's step from progress k: (probability, progress, point)."""
    here = PROB[k]
    if k == len(PROB) - 1:
        return [(1.0, k, here)]
    nbrs = [add(here, d) for d in MOVES if free(add(here, d))]
    out = [(P_ADVANCE, k + 1, PROB[k + 1]), (P_HOVER, k, here)]
    out += [(P_DRIFT / len(nbrs), k, q) for q in nbrs]
    return out


def our_outcomes(p: Point, d: Point, wind: bool) -> list[tuple[float, Point, bool]]:
    """A commanded move d from p: (probability, point reached, off the grid or blocked)."""
    if not wind:
        return [(1.0, add(p, d), False)]
    axis = next(i for i in range(3) if d[i])
    sideways = [m for m in MOVES if not m[axis] and SHAPE[next(i for i in range(3) if m[i])] > 1]
    out = [(SUCCESS, add(p, d), False)]
    out += [((1 - SUCCESS) / len(sideways), add(p, m), not free(add(p, m))) for m in sideways]
    return out


# -- deterministic oracle: layered BFS over (point, waits owed, time step) ------------------


def oracle_steps(on: tuple[bool, ...]) -> float:
    battery, costs, known, _prob, _wind = on
    horizon = len(KNOWN) - 1
    if known and cheb(START, known_at(0)) <= KNOWN_SAFETY:
        return math.inf
    layer = {(START, 0, 0)}
    for steps in range(0, 200):
        if any(p == GOAL for p, _, _ in layer):
            return float(steps)
        if battery and steps >= CAPACITY:
            return math.inf
        nxt = set()
        for p, w, t in layer:
            tt = min(t + 1, horizon) if known else 0
            if w > 0:
                options = [(p, w - 1)]
            else:
                options = [(add(p, d), PARK.get(add(p, d), 0) if costs else 0)
                           for d in MOVES if free(add(p, d))]  # fmt: skip
                if known:
                    options.append((p, 0))
            for q, ww in options:
                if known and conflict(p, q, t):
                    continue
                nxt.add((q, ww, tt))
        if not nxt:
            return math.inf
        layer = nxt
    return math.inf


# -- stochastic oracle: numpy value iteration over the product state -------------------------

SUCCESS_STATE, FAIL_STATE = "goal", "fail"


def stochastic_oracle(on: tuple[bool, ...]) -> tuple[float, float]:
    """(Pmax, fewest expected time steps over the choices within TIE of Pmax)."""
    battery, costs, known, prob, wind = on
    horizon = len(KNOWN) - 1 if known else 0
    hover = known or prob
    init = (START, 0, 0, 0, CAPACITY if battery else 0)
    if (known and cheb(START, known_at(0)) <= KNOWN_SAFETY) or (
        prob and cheb(START, PROB[0]) <= PROB_SAFETY
    ):
        return 0.0, 0.0
    index: dict[Any, int] = {SUCCESS_STATE: 0, FAIL_STATE: 1, init: 2}
    rows: list[tuple[int, list[tuple[float, int]]]] = []  # (state, [(p, target)])
    todo = deque([init])

    def target(s: Any) -> int:
        if s not in index:
            index[s] = len(index)
            todo.append(s)
        return index[s]

    while todo:
        s = todo.popleft()
        p, w, t, k, b = s
        if battery and b == 0:
            continue  # nothing enabled: the run has failed
        tt = min(t + 1, horizon)
        actions: list[tuple[list[tuple[float, Point, bool]], int]] = []
        if w > 0:
            actions.append(([(1.0, p, False)], w - 1))
        else:
            for d in MOVES:
                if free(add(p, d)):
                    actions.append((our_outcomes(p, d, wind), -1))
            if hover:
                actions.append(([(1.0, p, False)], 0))
        others = other_step(k) if prob else [(1.0, 0, (-9, -9, -9))]
        for ours, w_next in actions:
            dist: dict[int, float] = {}
            for po, q, off in ours:
                bad = off or (known and conflict(p, q, t))
                ww = (PARK.get(q, 0) if costs else 0) if w_next < 0 else w_next
                for pk, kk, at in others:
                    crash = bad or (prob and cheb(q, at) <= PROB_SAFETY)
                    if crash:
                        nxt: Any = FAIL_STATE
                    elif q == GOAL:
                        nxt = SUCCESS_STATE
                    else:
                        nxt = (q, ww, tt, kk, b - 1 if battery else 0)
                    j = target(nxt)
                    dist[j] = dist.get(j, 0.0) + po * pk
            rows.append((index[s], list((pp, j) for j, pp in dist.items())))
    n = len(index)
    row_state = np.array([r[0] for r in rows], dtype=np.int64)
    entries = [(i, j, pp) for i, (_, d) in enumerate(rows) for pp, j in d]
    e_row = np.array([e[0] for e in entries], dtype=np.int64)
    e_col = np.array([e[1] for e in entries], dtype=np.int64)
    e_p = np.array([e[2] for e in entries])

    def one_step(v: np.ndarray) -> np.ndarray:
        return np.bincount(e_row, weights=e_p * v[e_col], minlength=len(rows))

    def best(qrow: np.ndarray, fill: float, pick: Any) -> np.ndarray:
        out = np.full(n, fill)
        pick.at(out, row_state, qrow)
        return out

    v = np.zeros(n)
    v[0] = 1.0
    for _ in range(100_000):
        nv = best(one_step(v), 0.0, np.maximum)
        nv[0], nv[1] = 1.0, 0.0
        if np.max(np.abs(nv - v)) < 1e-15:
            v = nv
            break
        v = nv
    pmax = float(v[2])
    # Choices within the tie of the best one-step value, then fewest expected steps.
    q = one_step(v)
    keep = q >= v[row_state] - max(TIE, 4e-10) * v[row_state]
    stop = v == 0.0
    stop[0] = stop[1] = True
    e = np.zeros(n)
    for _ in range(100_000):
        qe = np.where(keep, 1.0 + one_step(e), np.inf)
        ne = best(qe, np.inf, np.minimum)
        ne[stop] = 0.0
        if np.max(np.abs(np.nan_to_num(ne - e, nan=0.0, posinf=1.0))) < 1e-12:
            e = ne
            break
        e = ne
    return pmax, float(e[2])


# -- planning each combination once ------------------------------------------------------------

_PLANS: dict[tuple[bool, ...], ComposedPlan] = {}


def plan_of(on: tuple[bool, ...], tmp_root: Path) -> ComposedPlan:
    if on not in _PLANS:
        scenario = scenario_from_dict(scenario_dict(on), source=f"{combo_id(on)}.toml")
        world = World.from_scenario(scenario)
        assert {tuple(int(c) for c in p) for p in np.argwhere(world.blocked)} == BLOCKED
        _PLANS[on] = plan_composed(
            world, scenario, engine=StormEngine(isolate=False), workdir=tmp_root / combo_id(on)
        )
    return _PLANS[on]


@pytest.fixture(scope="module")
def tmp_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("compose")


@pytest.mark.parametrize("on", COMBOS, ids=[combo_id(c) for c in COMBOS])
def test_combination_plans_and_matches_the_oracle(on: tuple[bool, ...], tmp_root: Path) -> None:
    plan = plan_of(on, tmp_root)
    stochastic = on[3] or on[4]
    assert plan.stochastic == stochastic
    assert len(plan.description) == sum(on) + 1  # one line per feature, then the objective
    assert Path(plan.model_file).is_file()
    if not stochastic:
        want = oracle_steps(on)
        assert plan.objective == "min_time_steps"
        assert plan.value == want, plan.message
        assert plan.reachable == math.isfinite(want)
        if plan.reachable:
            assert plan.path[0] == START and plan.path[-1] == GOAL
            assert plan.time_steps == len(plan.path) - 1 + sum(plan.waits)
        return
    pmax, steps = stochastic_oracle(on)
    assert plan.objective == "max_probability_then_min_expected_time_steps"
    assert plan.value == pytest.approx(pmax, abs=1e-8)
    assert plan.reachable == (pmax > 0)
    if pmax > 0:
        assert plan.probability is not None and plan.expected_time_steps is not None
        assert plan.probability <= plan.value + 1e-9
        assert plan.value - plan.probability <= TIE * steps + 1e-8
        assert plan.expected_time_steps == pytest.approx(steps, rel=1e-6)
        assert plan.policy


def _prism_value(prism: str, model_file: str, prop: str) -> float:
    """PRISM's own result for `prop` on the written file (C1 JIT only: a short run)."""
    out = subprocess.run(
        [prism, model_file, "-pf", prop, "-epsilon", "1e-10"],
        capture_output=True,
        text=True,
        timeout=180,
        env={**os.environ, "_JAVA_OPTIONS": "-XX:TieredStopAtLevel=1"},
    )
    found = re.findall(r"^Result: (\S+)", out.stdout, re.M)
    assert out.returncode == 0 and found, out.stdout[-2000:] + out.stderr[-2000:]
    return math.inf if found[-1] == "Infinity" else float(found[-1])


def _objective_of(plan: ComposedPlan) -> str:
    """The property the plan's value answers: Pmax, or the `.props` file's objective."""
    if plan.stochastic:
        return 'Pmax=? [ F "goal" ]'
    props = Path(plan.model_file).with_suffix(".props").read_text(encoding="utf-8")
    return props.splitlines()[0]


@pytest.fixture(scope="module")
def prism_values(tmp_root: Path, prism_exe: str) -> dict[tuple[bool, ...], float]:
    """PRISM on all 32 exported models, three JVMs at a time (JVM start-up dominates)."""
    plans = {on: plan_of(on, tmp_root) for on in COMBOS}
    with ThreadPoolExecutor(max_workers=3) as pool:
        futures = {
            on: pool.submit(_prism_value, prism_exe, p.model_file, _objective_of(p))
            for on, p in plans.items()
        }
        return {on: f.result() for on, f in futures.items()}


@pytest.mark.prism
@pytest.mark.parametrize("on", COMBOS, ids=[combo_id(c) for c in COMBOS])
def test_combination_model_opens_in_prism_with_storms_value(
    on: tuple[bool, ...], tmp_root: Path, prism_values: dict[tuple[bool, ...], float]
) -> None:
    plan, got = plan_of(on, tmp_root), prism_values[on]
    if math.isinf(plan.value):
        assert math.isinf(got)
    else:
        assert got == pytest.approx(plan.value, abs=1e-6)
