"""The other drone as a Markov chain: both encodings against an independent optimum.

`stochastic_oracles.drone_optimum` enumerates the full product (our point, their
progress, their point) and runs value iteration over it in the test: the reactive
optimum. The progress encoding (no position of theirs in the state) and the plain
product encoding must both give it, probability to 1e-6 and expected moves to 1e-5.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from stochastic_oracles import drone_optimum
from test_stochastic_wind import world_of
from verifly import planning
from verifly.engines.storm.engine import StormPolicyEngine
from verifly.planning import Mission, next_move, progress_of
from verifly.scenario import OtherDroneSpec, load_scenario
from verifly.scenarios import resolve
from verifly.world import World

ENGINE = StormPolicyEngine(isolate=False)


def scenario(route: list, pa: float, ph: float, pd: float, sd: int = 0) -> SimpleNamespace:
    spec = OtherDroneSpec(
        name="other", grid_path=[list(p) for p in route], mode="probabilistic",
        p_advance=pa, p_hover=ph, p_drift=pd, safety_distance=sd,
    )  # fmt: skip
    return SimpleNamespace(
        source="test", wind=None, other_drones=(spec,), battery=None, cost_areas=()
    )


def test_wait_for_it_by_hand(tmp_path: Path) -> None:
    # They sit on our way at (1, 0, 0) and leave for (1, 1, 0) with 0.5 a step: wait (2
    # steps expected), then 2 moves; probability 1.
    world = world_of(np.zeros((3, 2, 1), bool), (0, 0, 0), (2, 0, 0))
    sc = scenario([(1, 0, 0), (1, 1, 0)], 0.5, 0.5, 0.0)
    for enc in ("progress", "product"):
        p = planning.plan(world, Mission.from_scenario(sc), engine=ENGINE, workdir=tmp_path / enc, timeout=60,
                            encoding=enc)  # fmt: skip
        assert p.probability == pytest.approx(1.0, abs=1e-9)
        assert p.expected_moves == pytest.approx(4.0, abs=1e-6)
    assert next_move(p.policy, (0, 0, 0), 0, (1, 0, 0)) == (0, 0, 0)  # wait
    assert next_move(p.policy, (0, 0, 0), 1, (1, 1, 0)) == (1, 0, 0)


def test_parked_on_the_only_way_is_unreachable(tmp_path: Path) -> None:
    world = world_of(np.zeros((3, 1, 1), bool), (0, 0, 0), (2, 0, 0))
    p = planning.plan(world, Mission.from_scenario(scenario([(1, 0, 0)], 1.0, 0.0, 0.0)), engine=ENGINE,
                        workdir=tmp_path, timeout=60, encoding="progress")  # fmt: skip
    assert not p.reachable and p.probability == 0.0 and p.expected_moves is None


CASES = [
    # shape, blocked points, start, goal, route, p_advance, p_hover, p_drift, safety
    ((4, 3, 1), [], (0, 1, 0), (3, 1, 0), [(2, 0, 0), (2, 1, 0), (2, 2, 0)], 0.6, 0.3, 0.1, 0),
    ((4, 3, 1), [(1, 0, 0), (1, 2, 0)], (0, 1, 0), (3, 1, 0),
     [(3, 1, 0), (2, 1, 0), (1, 1, 0), (0, 1, 0)], 0.5, 0.3, 0.2, 0),
    ((5, 3, 1), [(2, 0, 0)], (0, 0, 0), (4, 2, 0),
     [(4, 1, 0), (3, 1, 0), (2, 1, 0), (1, 1, 0), (1, 2, 0)], 0.7, 0.1, 0.2, 0),
    ((4, 4, 1), [], (0, 0, 0), (3, 3, 0), [(3, 0, 0), (2, 1, 0)][:1] + [(2, 0, 0), (1, 0, 0)],
     0.4, 0.4, 0.2, 1),
    ((3, 3, 2), [(1, 1, 0)], (0, 0, 0), (2, 2, 1),
     [(2, 2, 1), (2, 1, 1), (1, 1, 1), (0, 1, 1), (0, 0, 1)], 0.6, 0.2, 0.2, 0),
]  # fmt: skip


@pytest.mark.parametrize("case", range(len(CASES)))
def test_both_encodings_match_the_reactive_optimum(case: int, tmp_path: Path) -> None:
    shape, blocked_pts, start, goal, route, pa, ph, pd, sd = CASES[case]
    blocked = np.zeros(shape, bool)
    for b in blocked_pts:
        blocked[b] = True
    world = world_of(blocked, start, goal)
    want_p, want_e = drone_optimum(blocked, start, goal, route, pa, ph, pd, sd)
    got = {}
    for enc in ("progress", "product"):
        p = planning.plan(world, Mission.from_scenario(scenario(route, pa, ph, pd, sd)), engine=ENGINE,
                            workdir=tmp_path / enc, timeout=60, encoding=enc)  # fmt: skip
        assert p.probability == pytest.approx(want_p, abs=1e-6), enc
        if want_p > 0:
            assert p.expected_moves == pytest.approx(want_e, rel=1e-5, abs=1e-5), enc
        got[enc] = p
    assert 0 < want_p < 1 or case in (0, 3, 4)
    assert got["progress"].states < got["product"].states


def test_bundled_prob_drone_scenario(tmp_path: Path) -> None:
    sc = load_scenario(resolve("prob_drone"))
    world = World.from_scenario(sc)
    d = sc.other_drones[0]
    route = [tuple(p) for p in d.grid_path]
    p = planning.plan(
        world,
        Mission.from_scenario(sc),
        engine=ENGINE,
        workdir=tmp_path,
        timeout=60,
        encoding="progress",
    )
    want_p, want_e = drone_optimum(world.blocked, world.start_index, world.goal_index, route,
                                   d.p_advance, d.p_hover, d.p_drift, d.safety_distance)  # fmt: skip
    assert p.probability == pytest.approx(want_p, abs=1e-6)
    assert p.expected_moves == pytest.approx(want_e, rel=1e-5)
    out = p.to_dict()
    assert out["encoding"] == "progress" and out["route"][0] == list(route[0])
    assert all("progress" in row for row in out["policy"])


def test_progress_of() -> None:
    route = [(0, 0, 0), (1, 0, 0), (2, 0, 0)]
    assert progress_of(route, (1, 0, 0), 0) == 1
    assert progress_of(route, (0, 1, 0), 0) == 0  # blown aside: no progress
    assert progress_of(route, (2, 0, 0), 2) == 2
    assert progress_of(route, (2, 0, 0), 0) == 2  # an observation missed: catch up


@pytest.mark.prism
def test_prism_agrees(needs_prism: str, tmp_path: Path) -> None:
    from verifly.engines.prism.engine import PrismEngine
    from verifly.model.stochastic import build_prob_drone_model

    shape, blocked_pts, start, goal, route, pa, ph, pd, sd = CASES[1]
    blocked = np.zeros(shape, bool)
    for b in blocked_pts:
        blocked[b] = True
    world = world_of(blocked, start, goal)
    want = drone_optimum(blocked, start, goal, route, pa, ph, pd, sd)[0]
    for enc in ("progress", "product"):
        model = build_prob_drone_model(world, route=route, p_advance=pa, p_hover=ph,
                                       p_drift=pd, safety_distance=sd, encoding=enc)  # fmt: skip
        res = PrismEngine(needs_prism).solve(model, workdir=tmp_path / enc, timeout=120)
        assert res.value == pytest.approx(want, abs=1e-6)
