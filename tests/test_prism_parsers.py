"""The PRISM parsers on text the real PRISM 4.10.2 wrote (`tests/fixtures/prism/`).

The fixtures come from `tests/fixtures/prism/regenerate.py` (verifly's own small models
run through PRISM). The oracles are independent of PRISM and of the parsers: a BFS on
the fixture's world, a numpy value iteration of the wind model (`stochastic_oracles`),
and PRISM's own exact rational for the same model.
"""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from tests.stochastic_oracles import bfs_length, wind_optimum

from verifly.engines.prism.engine import PrismEngine
from verifly.engines.prism.parsers import (
    parse_errors,
    parse_labels_file,
    parse_result,
    parse_results,
    parse_states_file,
    parse_stats,
    parse_strategy,
    parse_strategy_dot,
    parse_strategy_indices,
    parse_tra,
    parse_witness,
)
from verifly.engines.prism.process import PrismRun
from verifly.engines.prism.strategy import (
    chain_policy,
    chain_values,
    follow_chain,
    follow_indices,
    likeliest_run,
)
from verifly.errors import EngineError, EngineTimeout, EngineUnavailable

FIX = Path(__file__).parent / "fixtures" / "prism"
# The fixtures' world: 5 x 4 x 1 points, (2, 0..2, 0) blocked, start (0,0,0), goal (4,3,0).
BLOCKED = np.zeros((5, 4, 1), dtype=bool)
BLOCKED[2, 0:3, 0] = True
START, GOAL = (0, 0, 0), (4, 3, 0)


def text(name: str) -> str:
    return (FIX / name).read_text(encoding="utf-8")


def unit_moves(path: list[tuple[int, ...]]) -> bool:
    return all(sum(abs(a - b) for a, b in zip(p, q, strict=True)) == 1
               for p, q in zip(path, path[1:], strict=False))  # fmt: skip


def test_plan_log_result_and_stats() -> None:
    log = text("plan.log")
    assert parse_result(log) == bfs_length(BLOCKED, START, GOAL) == 7
    [r] = parse_results(log)
    assert r.note == "exact floating point"
    s = parse_stats(log)
    free = int((~BLOCKED).sum())
    assert (s.model_type, s.states, s.initial_states) == ("MDP", free, 1)
    assert s.variables == ("x", "y", "z")
    assert s.build_time is not None and s.check_time is not None


def test_states_labels_and_transitions_files() -> None:
    names, states = parse_states_file(text("grid.sta"))
    assert names == ("x", "y", "z")
    assert sorted(states) == sorted(tuple(map(int, p)) for p in np.argwhere(~BLOCKED))
    labels = parse_labels_file(text("grid.lab"))
    [init] = labels["init"]
    [goal] = labels["goal"]
    assert states[init] == START and states[goal] == GOAL
    tra = parse_tra(text("grid.tra"))
    assert tra.states == len(states)
    n = 0
    for s in range(tra.states):
        for c in tra.choices_of(s):
            [(t, p)] = c.successors
            assert p == 1.0 and unit_moves([states[s], states[t]]) and c.action
            n += 1
    # every unit move between free points, one choice each
    want = sum(1 for a in states for b in states if unit_moves([a, b]))
    assert n == tra.choices == tra.transitions == want


def test_strategy_dot_run_is_a_shortest_path() -> None:
    chain = parse_strategy_dot(text("grid.strat.dot"))
    run = follow_chain(chain, START, {GOAL})
    assert run[0] == START and run[-1] == GOAL and unit_moves(run)
    assert len(run) - 1 == bfs_length(BLOCKED, START, GOAL)
    assert not any(BLOCKED[p] for p in run)
    assert likeliest_run(chain, START, {GOAL}) == run
    policy = chain_policy(chain, {GOAL})
    # the action list PRISM printed for the same strategy names the same actions
    actions = parse_strategy(text("actions.log"), ("x", "y", "z"))
    assert all(actions[v] == a for v, a in policy.items())


def test_seed_encoding_strategy_by_choice_index() -> None:
    # Every move is [change_pos]: the strategy is read as choice indices into the .tra.
    assert parse_result(text("seed.log")) == bfs_length(BLOCKED, START, GOAL)
    names, states = parse_states_file(text("seed.sta"))
    assert names == ("step", "x_pos", "y_pos", "z_pos")
    labels = parse_labels_file(text("seed.lab"))
    [init] = labels["init"]
    choice = parse_strategy_indices(text("seed.strat.idx"))
    run = follow_indices(choice, parse_tra(text("seed.tra")), init, labels["goal"])
    points = [states[i][1:] for i in run]
    assert points[0] == START and points[-1] == GOAL
    moved = [p for p, q in zip(points, points[1:], strict=False) if p != q] + [GOAL]
    assert len(moved) - 1 == bfs_length(BLOCKED, START, GOAL) and unit_moves(moved)
    assert not any(BLOCKED[p] for p in points)


def test_witness_path() -> None:
    log = text("witness.log")
    assert parse_result(log) == 0.0  # "Result: false": the goal can be reached
    path = parse_witness(log)
    assert path[0] == START and path[-1] == GOAL and unit_moves(path)
    assert not any(BLOCKED[p] for p in path)


def test_wind_results_sound_exact_and_the_strategy_chain() -> None:
    want, _ = wind_optimum(BLOCKED, START, GOAL, 0.8, tie=0.0)
    exact = parse_results(text("wind-exact.log"))[0]
    assert exact.note == "exact" and "/" in exact.text
    assert Fraction(exact.text) == Fraction(416562048, 945705625)
    assert exact.value == pytest.approx(want, rel=1e-9)
    interval = parse_result(text("wind-intervaliter.log"))
    assert interval == pytest.approx(want, rel=1e-6)
    vi = parse_results(text("wind-strategy.log"))[0]
    assert vi.note.startswith("+/-")
    names, states = parse_states_file(text("wind.sta"))
    assert names == ("x", "y", "z", "c")
    labels = parse_labels_file(text("wind.lab"))
    goal = {states[i] for i in labels["goal"]}
    crash = {states[i] for i in labels["crash"]}
    chain = parse_strategy_dot(text("wind.strat.dot"))
    prob, moves = chain_values(chain, (*START, 0), goal, crash)
    assert prob == pytest.approx(exact.value, rel=1e-9)  # PRISM's strategy is optimal
    assert math.isfinite(moves) and moves >= bfs_length(BLOCKED, START, GOAL)
    run = likeliest_run(chain, (*START, 0), goal, avoid=crash)
    assert run[-1] in goal and len(run) - 1 == bfs_length(BLOCKED, START, GOAL)


def test_infinity() -> None:
    assert parse_result(text("infinity.log")) == math.inf


@pytest.mark.parametrize(
    ("fixture", "words"),
    [
        ("error-keyword.log", 'Syntax error ("clock", line 14, column 8).'),
        ("error-range.log", 'Invalid range (0-0) for variable "z"'),
        ("error-init.log", "Value 7 out of range for variable x"),
    ],
)
def test_model_errors_keep_prisms_words(tmp_path: Path, fixture: str, words: str) -> None:
    log = text(fixture)
    assert any(words in e for e in parse_errors(log))
    with pytest.raises(EngineError) as info:
        PrismEngine("/bin/true")._check(PrismRun(log, 1, 0.1), tmp_path / "m.pm")
    msg = str(info.value)
    assert "\n" not in msg and words in msg and str(tmp_path / "m.pm") in msg


@pytest.mark.parametrize(
    ("fixture", "code", "kind", "words"),
    [
        ("timeout.log", 1, EngineTimeout, "PRISM timed out: Timeout (after 1 seconds)"),
        ("oom.log", 1, EngineError, "PRISM ran out of Java memory"),
        # A loaded run's log: the heap ran out, the JVM hung on until
        # PRISM's own timer ended it; the memory is the cause to name.
        ("oom-then-timeout.log", 1, EngineError, "PRISM ran out of Java memory"),
        ("java-missing.log", 127, EngineUnavailable, "PRISM cannot start Java"),
    ],
)
def test_faults_are_one_line_naming_the_model(
    tmp_path: Path, fixture: str, code: int, kind: type, words: str
) -> None:
    with pytest.raises(kind) as info:
        PrismEngine("/bin/true")._check(PrismRun(text(fixture), code, 0.1), tmp_path / "m.pm")
    msg = str(info.value)
    assert "\n" not in msg and words in msg and str(tmp_path / "m.pm") in msg
