"""All 2^5 on/off mixes of battery, cost areas, a known drone, a probabilistic
drone and wind plan on one small world, and each value equals an oracle written here.

The world (5 x 4 x 1 points, 1 m apart), drawn with x down and y across:

    y: 0 1 2 3
    x=0 . S . .        S start (0, 1), G goal (4, 1), # blocked
    x=1 P . . .        P the park (cost area, 2 waits per entered point): (1, 0), (2, 0)
    x=2 P # # .
    x=3 . # # .
    x=4 . G . .

The oracles know nothing of verifly's models: they encode the features' semantics from the
plain data below. Deterministic: a breadth-first search over (point, waits owed, time
step), one layer per time step (so the first layer at the goal is the fewest time steps,
and the battery bounds the number of layers): Dijkstra with unit costs. Stochastic:
value iteration in numpy over (point, waits owed, time step, the other drone's progress,
charge), the other drones' points drawn inside each step (not kept in the state, unlike
verifly's model with wind, so the two encodings are checked against each other too);
then the fewest expected time steps over the choices within the tie of Pmax.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import subprocess
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from verifly.engines.storm.engine import StormEngine
from verifly.planning.composed import ComposedPlan, plan_composed
from verifly.scenario import scenario_from_dict
from verifly.world import World

# One worker runs the module: its module fixture is expensive to build twice.
pytestmark = pytest.mark.xdist_group("compose_combinations")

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
Known = tuple[tuple[Point, ...], int]  # (route, safety distance)
Prob = tuple[tuple[Point, ...], float, float, float, int]  # route, advance, hover, drift, safety


@dataclass(frozen=True)
class Spec:
    """One mission on the world above, as plain data."""

    battery: int | None = None
    costs: bool = False
    known: tuple[Known, ...] = ()
    prob: tuple[Prob, ...] = ()
    wind: float | None = None

    @classmethod
    def of(cls, on: tuple[bool, ...]) -> Spec:
        battery, costs, known, prob, wind = on
        return cls(
            CAPACITY if battery else None,
            costs,
            ((tuple(KNOWN), KNOWN_SAFETY),) if known else (),
            ((tuple(PROB), P_ADVANCE, P_HOVER, P_DRIFT, PROB_SAFETY),) if prob else (),
            SUCCESS if wind else None,
        )

    @property
    def stochastic(self) -> bool:
        return self.wind is not None or bool(self.prob)

    @property
    def horizon(self) -> int:
        return max((len(r) - 1 for r, _ in self.known), default=0)


def combo_id(on: tuple[bool, ...]) -> str:
    return "+".join(f for f, b in zip(FEATURES, on, strict=True) if b) or "none"


def scenario_dict(spec: Spec) -> dict[str, Any]:
    d: dict[str, Any] = dict(
        discretization_factor=100, x_0=0, y_0=0, z_0=0, x_max=500, y_max=400, z_max=100,
        start_x=0, start_y=100, start_z=0, goal_x=400, goal_y=100, goal_z=0,
        objects=[dict(name="TemplateCube_Rounded_block", min=[200, 100, -50],
                      max=[300, 200, 50])],
    )  # fmt: skip
    if spec.battery is not None:
        d["battery"] = {"capacity": spec.battery}
    if spec.costs:
        d["cost_areas"] = [dict(name="park", min=[100, -50, -50], max=[200, 50, 50],
                                wait_steps=2)]  # fmt: skip
    drones: list[dict[str, Any]] = []
    for i, (route, safety) in enumerate(spec.known):
        drones.append(dict(name=f"courier{i}", mode="known", safety_distance=safety,
                           grid_path=[list(p) for p in route]))  # fmt: skip
    for i, (route, pa, ph, pd, safety) in enumerate(spec.prob):
        drones.append(dict(name=f"patrol{i}", mode="probabilistic", safety_distance=safety,
                           p_advance=pa, p_hover=ph, p_drift=pd,
                           grid_path=[list(p) for p in route]))  # fmt: skip
    if drones:
        d["other_drones"] = drones
    if spec.wind is not None:
        d["wind"] = {"success": spec.wind, "drift": "perpendicular"}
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


def at(route: tuple[Point, ...], step: int) -> Point:
    return route[min(step, len(route) - 1)]


def conflict(spec: Spec, p: Point, q: Point, step: int) -> bool:
    """A step p -> q from `step` to `step + 1` ends too close to a known drone or swaps."""
    for route, safety in spec.known:
        nxt, now = at(route, step + 1), at(route, step)
        if cheb(q, nxt) <= safety or (safety == 0 and q == now and p == nxt):
            return True
    return False


def start_fails(
    spec: Spec, start: Point = START, step: int = 0, ks: tuple[int, ...] | None = None
) -> bool:
    ks = ks or (0,) * len(spec.prob)
    return any(cheb(start, at(r, step)) <= sd for r, sd in spec.known) or any(
        cheb(start, d[0][k]) <= d[4] for d, k in zip(spec.prob, ks, strict=True)
    )


def other_step(drone: Prob, k: int) -> list[tuple[float, int, Point]]:
    """A probabilistic drone's step from progress k: (probability, progress, point)."""
    route, pa, ph, pd, _ = drone
    here = route[k]
    if k == len(route) - 1:
        return [(1.0, k, here)]
    nbrs = [add(here, d) for d in MOVES if free(add(here, d))]
    out = [(pa, k + 1, route[k + 1]), (ph, k, here)]
    out += [(pd / len(nbrs), k, q) for q in nbrs]
    return [o for o in out if o[0] > 0]


def our_outcomes(p: Point, d: Point, wind: float | None) -> list[tuple[float, Point, bool]]:
    """A commanded move d from p: (probability, point reached, off the grid or blocked)."""
    if wind is None:
        return [(1.0, add(p, d), False)]
    axis = next(i for i in range(3) if d[i])
    sideways = [m for m in MOVES if not m[axis] and SHAPE[next(i for i in range(3) if m[i])] > 1]
    out = [(wind, add(p, d), False)]
    out += [((1 - wind) / len(sideways), add(p, m), not free(add(p, m))) for m in sideways]
    return out


def owed(spec: Spec, q: Point) -> int:
    return PARK.get(q, 0) if spec.costs else 0


# -- deterministic oracle: layered BFS over (point, waits owed, time step) ------------------


def oracle_steps(spec: Spec) -> float:
    if start_fails(spec):
        return math.inf
    layer = {(START, 0, 0)}
    for steps in range(0, 200):
        if any(p == GOAL for p, _, _ in layer):
            return float(steps)
        if spec.battery is not None and steps >= spec.battery:
            return math.inf
        nxt = set()
        for p, w, t in layer:
            tt = min(t + 1, spec.horizon)
            if w > 0:
                options = [(p, w - 1)]
            else:
                options = [(add(p, d), owed(spec, add(p, d))) for d in MOVES if free(add(p, d))]
                if spec.known:
                    options.append((p, 0))
            for q, ww in options:
                if not conflict(spec, p, q, t):
                    nxt.add((q, ww, tt))
        if not nxt:
            return math.inf
        layer = nxt
    return math.inf


# -- stochastic oracle: numpy value iteration over the product state -------------------------

SUCCESS_STATE, FAIL_STATE = "goal", "fail"


def stochastic_oracle(
    spec: Spec,
    start: Point = START,
    step: int = 0,
    ks: tuple[int, ...] | None = None,
    level: int | None = None,
) -> tuple[float, float]:
    """(Pmax, fewest expected time steps over the choices within TIE of Pmax), from
    `start` at clock `step` with the other drones' progress `ks` and charge `level`."""
    hover = bool(spec.known or spec.prob)
    ks = ks or (0,) * len(spec.prob)
    charge = (spec.battery if level is None else level) if spec.battery is not None else 0
    init = (start, 0, min(step, spec.horizon), ks, charge)
    if start_fails(spec, start, step, ks):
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
        p, w, t, ks, b = s
        if spec.battery is not None and b == 0:
            continue  # nothing enabled: the run has failed
        tt = min(t + 1, spec.horizon)
        actions: list[tuple[list[tuple[float, Point, bool]], int]] = []
        if w > 0:
            actions.append(([(1.0, p, False)], w - 1))
        else:
            for d in MOVES:
                if free(add(p, d)):
                    actions.append((our_outcomes(p, d, spec.wind), -1))
            if hover:
                actions.append(([(1.0, p, False)], 0))
        # The other drones step independently: every joint outcome, its probability.
        joint = [(1.0, (), ())]
        for drone, k in zip(spec.prob, ks, strict=True):
            joint = [(pj * po, kk + (ko,), pts + (ao,)) for pj, kk, pts in joint
                     for po, ko, ao in other_step(drone, k)]  # fmt: skip
        for ours, w_next in actions:
            dist: dict[int, float] = {}
            for po, q, off in ours:
                bad = off or conflict(spec, p, q, t)
                ww = owed(spec, q) if w_next < 0 else w_next
                for pj, kk, pts in joint:
                    hit = any(cheb(q, a) <= d[4] for a, d in zip(pts, spec.prob, strict=True))
                    if bad or hit:
                        nxt: Any = FAIL_STATE
                    elif q == GOAL:
                        nxt = SUCCESS_STATE
                    else:
                        nxt = (q, ww, tt, kk, b - 1 if spec.battery is not None else 0)
                    j = target(nxt)
                    dist[j] = dist.get(j, 0.0) + po * pj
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

_PLANS: dict[str, ComposedPlan] = {}

# Several drones of each mode: a second known drone with safety distance 1 along the far
# side, a second probabilistic one patrolling it.
COURIER2: Known = (((0, 3, 0), (1, 3, 0), (2, 3, 0), (3, 3, 0), (4, 3, 0), (4, 3, 0)), 1)
PATROL2: Prob = (((4, 2, 0), (4, 3, 0), (3, 3, 0), (2, 3, 0)), 0.5, 0.4, 0.1, 0)
CROWDS = {
    "two_known+battery+costs": Spec(14, True, ((tuple(KNOWN), 0), COURIER2)),
    "two_known+two_prob": Spec(None, False, ((tuple(KNOWN), 0), COURIER2),
                               Spec.of((False,) * 3 + (True, False)).prob + (PATROL2,)),
    "everything_twice": Spec(14, True, ((tuple(KNOWN), 0), COURIER2),
                             Spec.of((False,) * 3 + (True, False)).prob + (PATROL2,), SUCCESS),
}  # fmt: skip


def plan_of(key: str, spec: Spec, tmp_root: Path) -> ComposedPlan:
    if key not in _PLANS:
        scenario = scenario_from_dict(scenario_dict(spec), source=f"{key}.toml")
        world = World.from_scenario(scenario)
        assert {tuple(int(c) for c in p) for p in np.argwhere(world.blocked)} == BLOCKED
        _PLANS[key] = plan_composed(
            world, scenario, engine=StormEngine(isolate=False), workdir=tmp_root / key
        )
    return _PLANS[key]


@pytest.fixture(scope="module")
def tmp_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("compose")


def check_against_oracle(plan: ComposedPlan, spec: Spec) -> None:
    features = (spec.battery is not None) + spec.costs + len(spec.known) + len(spec.prob)
    assert len(plan.description) == features + (spec.wind is not None) + 1  # + objective
    assert plan.stochastic == spec.stochastic
    assert Path(plan.model_file).is_file()
    if not spec.stochastic:
        want = oracle_steps(spec)
        assert plan.objective == "min_time_steps"
        assert plan.value == want, plan.message
        assert plan.reachable == math.isfinite(want)
        if plan.reachable:
            assert plan.path[0] == START and plan.path[-1] == GOAL
            assert plan.time_steps == len(plan.path) - 1 + sum(plan.waits)
        return
    pmax, steps = stochastic_oracle(spec)
    assert plan.objective == "max_probability_then_min_expected_time_steps"
    assert plan.value == pytest.approx(pmax, abs=1e-8)
    assert plan.reachable == (pmax > 0)
    if pmax > 0:
        assert plan.probability is not None and plan.expected_time_steps is not None
        assert plan.probability <= plan.value + 1e-9
        assert plan.value - plan.probability <= TIE * steps + 1e-8
        assert plan.expected_time_steps == pytest.approx(steps, rel=1e-6)
        assert plan.policy


@pytest.mark.parametrize("on", COMBOS, ids=[combo_id(c) for c in COMBOS])
def test_combination_plans_and_matches_the_oracle(on: tuple[bool, ...], tmp_root: Path) -> None:
    check_against_oracle(plan_of(combo_id(on), Spec.of(on), tmp_root), Spec.of(on))


@pytest.mark.parametrize("on", [(True, True, True, True, True), (True, True, True, True, False)])
def test_replan_from_where_the_mission_stands(on: tuple[bool, ...], tmp_path: Path) -> None:
    """From (1, 1, 0) at step 2, the patrol at progress 1, 10 units left."""
    spec = Spec.of(on)
    scenario = scenario_from_dict(scenario_dict(spec), source="replan.toml")
    plan = plan_composed(
        World.from_scenario(scenario), scenario, engine=StormEngine(isolate=False),
        workdir=tmp_path, start=(1, 1, 0), battery_level=10, start_step=2, progress=(1,),
    )  # fmt: skip
    pmax, steps = stochastic_oracle(spec, (1, 1, 0), 2, (1,), 10)
    assert pmax > 0 and plan.value == pytest.approx(pmax, abs=1e-8)
    assert plan.expected_time_steps == pytest.approx(steps, rel=1e-6)
    assert plan.value != pytest.approx(stochastic_oracle(spec)[0], abs=1e-3)  # it matters


@pytest.mark.parametrize("key", list(CROWDS))
def test_several_drones_of_each_mode_match_the_oracle(key: str, tmp_root: Path) -> None:
    check_against_oracle(plan_of(key, CROWDS[key], tmp_root), CROWDS[key])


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
def prism_values(tmp_root: Path, prism_exe: str) -> dict[Any, float]:
    """PRISM on all 35 exported models, three JVMs at a time (JVM start-up dominates)."""
    plans: dict[Any, ComposedPlan] = {
        on: plan_of(combo_id(on), Spec.of(on), tmp_root) for on in COMBOS
    }
    plans.update({key: plan_of(key, spec, tmp_root) for key, spec in CROWDS.items()})
    with ThreadPoolExecutor(max_workers=3) as pool:
        futures = {
            on: pool.submit(_prism_value, prism_exe, p.model_file, _objective_of(p))
            for on, p in plans.items()
        }
        return {on: f.result() for on, f in futures.items()}


@pytest.mark.prism
@pytest.mark.parametrize("on", [*COMBOS, *CROWDS], ids=[*(combo_id(c) for c in COMBOS), *CROWDS])
def test_combination_model_opens_in_prism_with_storms_value(
    on: Any, tmp_root: Path, prism_values: dict[Any, float]
) -> None:
    key, spec = (on, CROWDS[on]) if isinstance(on, str) else (combo_id(on), Spec.of(on))
    plan, got = plan_of(key, spec, tmp_root), prism_values[on]
    if math.isinf(plan.value):
        assert math.isinf(got)
    else:
        assert got == pytest.approx(plan.value, abs=1e-6)
