"""The independent plan checks: wrong paths and wrong policy values are caught."""

from __future__ import annotations

from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from verifly import planning
from verifly.engines.resolve import make_engine
from verifly.planning import Mission
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.trust import verify_path, verify_policy, wind_transitions
from verifly.world import Box, World


def small_world() -> World:
    sc = load_scenario(resolve("demo"))
    return World.from_scenario(sc)


def test_a_good_path_passes_and_each_fault_is_named() -> None:
    w = small_world()
    s, g = w.start_index, w.goal_index
    path = [s]
    # A straight-ish unit-move path through free points, built here by BFS.
    from collections import deque

    prev = {s: None}
    q = deque([s])
    while q:
        p = q.popleft()
        if p == g:
            break
        for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            n = tuple(a + b for a, b in zip(p, d, strict=True))
            inside = all(0 <= c < m for c, m in zip(n, w.shape, strict=True))
            if inside and w.is_free(n) and n not in prev:
                prev[n] = p
                q.append(n)
    path, p = [], g
    while p is not None:
        path.append(p)
        p = prev[p]
    path.reverse()
    assert verify_path(w, path, s, g) == []
    assert any("not one unit move" in m for m in verify_path(w, path[:2] + path[3:], s, g))
    assert any("not at the goal" in m for m in verify_path(w, path[:-1], s, g))
    assert verify_path(w, [], s, g)
    mid = path[len(path) // 2]
    w2 = w.copy()
    w2.add_object(Box(w2.grid_to_unreal(mid), w2.grid_to_unreal(mid)), name="x")
    assert any("inside an obstacle" in m for m in verify_path(w2, path, s, g))


@settings(max_examples=40)
@given(
    st.lists(st.tuples(st.integers(-3, 80), st.integers(-3, 60), st.integers(-3, 30)), max_size=6)
)
def test_random_paths_never_pass_unless_valid(points) -> None:
    w = small_world()
    problems = verify_path(w, points, w.start_index, w.goal_index)
    assert problems  # random points never form a valid start-to-goal path


def test_wind_policy_value_is_bounded_independently(tmp_path: Path) -> None:
    sc = load_scenario(resolve("wind"))
    w = World.from_scenario(sc)
    plan = planning.plan(
        w,
        Mission.from_scenario(sc),
        engine=make_engine("storm"),
        workdir=tmp_path,
        encoding="progress",
    )
    rule = wind_transitions(w, sc.wind.success, sc.wind.drift, sc.wind.direction)
    assert verify_policy(w, plan.policy, plan.start, plan.goal, plan.probability, rule) == []
    wrong = verify_policy(w, plan.policy, plan.start, plan.goal, plan.probability - 0.05, rule)
    assert any("claims probability" in m for m in wrong)
    print(f"\n[figure] wind policy: claimed {plan.probability:.6f}, independent check agrees")
