"""The PRISM command-line engine.

Parser tests feed texts written from the formats the PRISM manual documents (each cites
its page) and check what the parsers read: they are the oracles for the parsers. The
engine itself is only tested end to end against a real PRISM (marked `prism`, skipped
when none is installed): a fake PRISM would only test our idea of PRISM. The subprocess
machinery (missing executable, time-out, killing the child) is tested with real
executables that are not PRISM, which is honest for that machinery and nothing more.
"""

from __future__ import annotations

import math
import os
import stat
import time
from pathlib import Path

import pytest

from verifly.engines.base import PrismModel
from verifly.engines.prism import (
    PrismEngine,
    follow_induced,
    follow_strategy,
    parse_errors,
    parse_labels_file,
    parse_result,
    parse_results,
    parse_states_file,
    parse_stats,
    parse_strategy,
    parse_tra,
    parse_warnings,
    parse_witness,
    resolve_executable,
)
from verifly.errors import EngineError, EngineTimeout, EngineUnavailable

# -- Result lines ------------------------------------------------------------------------
# Result line forms as PRISM prints them after model checking, see the example sessions on
# https://www.prismmodelchecker.org/manual/RunningPRISM/ModelChecking


def test_result_plain_number() -> None:
    assert parse_result("Value in the initial state: 0.5\n\nResult: 0.5\n") == 0.5


def test_result_with_accuracy_notes() -> None:
    text = (
        "Result: 6.007026913358374 (+/- 5.972359070145227E-5 estimated; "
        "rel err 9.942287851023186E-6)\n"
    )
    [r] = parse_results(text)
    assert r.value == pytest.approx(6.007026913358374)
    assert r.note.startswith("+/- 5.97")
    [r] = parse_results("Result: 1.0 (exact floating point)\n")
    assert (r.value, r.note) == (1.0, "exact floating point")


def test_result_java_exponent_infinity_nan_and_booleans() -> None:
    assert parse_result("Result: 6.0E-4\n") == pytest.approx(6.0e-4)
    assert parse_result("Result: Infinity\n") == math.inf
    assert math.isnan(parse_result("Result: NaN\n"))
    assert parse_result("Result: true\n") == 1.0
    assert parse_result("Result: false\n") == 0.0
    assert parse_result("Result: 5/2 (exact)\n") == 2.5


def test_first_result_is_the_objective() -> None:
    text = 'Model checking: Rmin=? [ F "goal" ]\nResult: 12.0\n\nModel checking: X\nResult: 3.0\n'
    assert [r.value for r in parse_results(text)] == [12.0, 3.0]
    assert parse_result(text) == 12.0


def test_missing_result_is_an_engine_error_with_the_tail() -> None:
    with pytest.raises(EngineError, match="no 'Result:' line") as info:
        parse_result("PRISM\n=====\nsomething went wrong here\n")
    assert "something went wrong here" in str(info.value)


# -- log statistics ----------------------------------------------------------------------
# The model summary and timing lines PRISM prints after building an MDP (same manual page).

MDP_LOG = """\
PRISM
=====

Version: 4.8.1

Command line: prism corridor.pm corridor.props -prop 1 -exportstrat stdout:type=actions

Parsing model file "corridor.pm"...

Type:        MDP
Modules:     corridor
Variables:   x

Building model (engine:explicit)...

Computing reachable states... 6 states
Reachable states exploration and model construction done in 0.01 secs.
Sorting reachable states list...

Time for model construction: 0.027 seconds.

Warning: Deadlocks detected and fixed in 2 states

Type:        MDP
States:      6 (1 initial)
Transitions: 10
Choices:     10

Model checking: Rmin=? [ F "goal" ]

Value in the initial state: 5.0

Time for model checking: 0.004 seconds.

Result: 5.0 (exact floating point)

Exporting strategy as actions below:
(0)=east
(1)=east
(2)=east
(3)=east
(4)=east

---------------------------------------------------------------------

Note: There was 1 warning during computation.
"""


def test_stats_from_an_mdp_log() -> None:
    s = parse_stats(MDP_LOG)
    assert (s.model_type, s.states, s.initial_states) == ("MDP", 6, 1)
    assert (s.transitions, s.choices) == (10, 10)
    assert s.build_time == pytest.approx(0.027)
    assert s.check_time == pytest.approx(0.004)
    assert s.warnings == ["Deadlocks detected and fixed in 2 states"]


def test_stats_of_a_dtmc_have_no_choices() -> None:
    s = parse_stats("Type:        DTMC\nStates:      24311 (1 initial)\nTransitions: 76623\n")
    assert (s.states, s.transitions, s.choices) == (24311, 76623, None)


# -- errors and warnings -----------------------------------------------------------------


def test_out_of_range_error_keeps_prisms_words() -> None:
    text = (
        'Parsing model file "m.pm"...\n\n'
        "Error: Value 5 out of range for variable x (line 3, column 3).\n"
    )
    [err] = parse_errors(text)
    assert err == "Value 5 out of range for variable x (line 3, column 3)."


def test_syntax_error_with_continuation_line() -> None:
    text = 'Error: Syntax error (line 4, column 10 in "m.pm").\n  [east] x<5 -> x=x+1;\n\n'
    [err] = parse_errors(text)
    assert err.startswith("Syntax error (line 4")
    assert "[east] x<5" in err


def test_several_warnings_each_once() -> None:
    text = (
        'Warning: Guard for command 3 of module "m" overlaps with previous commands.\n'
        "Warning: Deadlocks detected and fixed in 3 states\n"
        "Warning: Deadlocks detected and fixed in 3 states\n"
    )
    assert parse_warnings(text) == [
        'Guard for command 3 of module "m" overlaps with previous commands.',
        "Deadlocks detected and fixed in 3 states",
    ]


# -- strategies ---------------------------------------------------------------------------
# Action lists: https://www.prismmodelchecker.org/manual/RunningPRISM/Strategies shows
# "(0,0):east"; PRISM 4.10 on stdout prints "(v1,...)=action" after the header line
# (/work/shared/NOTES.md). Both are read.


def test_strategy_from_stdout_block_stops_at_the_separator() -> None:
    strat = parse_strategy(MDP_LOG, ["x"])
    assert strat == {(0,): "east", (1,): "east", (2,): "east", (3,): "east", (4,): "east"}


def test_strategy_manual_colon_form_from_a_file() -> None:
    text = "(0,0):east\n(0,1):north\n(0,2):north\n(1,0):south\n"
    strat = parse_strategy(text, ["x", "y"])
    assert strat[(0, 1)] == "north" and strat[(1, 0)] == "south"


def test_strategy_skips_undefined_choices_and_reads_booleans() -> None:
    text = "Exporting strategy as actions below:\n(1,true)=go\n(2,false)=?\n(3,false)=*\n"
    assert parse_strategy(text, ["x", "b"]) == {(1, 1): "go"}


def test_strategy_arity_is_checked() -> None:
    with pytest.raises(EngineError, match="2 values but the model has 3 variables"):
        parse_strategy("(1,2)=east\n", ["x", "y", "z"])


def test_strategy_with_state_indices_needs_states() -> None:
    assert parse_strategy("0:east\n1:west\n") == {(0,): "east", (1,): "west"}
    with pytest.raises(EngineError, match="states=true"):
        parse_strategy("0:east\n", ["x"])


# -- counterexamples / witnesses ----------------------------------------------------------
# https://www.prismmodelchecker.org/manual/PropertySpecification/Non-probabilisticProperties:
# a false A [ G "inv" ] yields a counterexample path, printed at the command line after a
# "Counterexample/witness" line, one state tuple per line (seed section 5.2).

WITNESS_LOG = """\
Model checking: A [ G !"goal" ]

Result: false

Counterexample/witness (length 4, 4 unique states):
(1,40,51,2)
(2,41,51,2)
(1,41,51,2)
(2,42,51,2)

---------------------------------------------------------------------
"""


def test_witness_path() -> None:
    assert parse_witness(WITNESS_LOG) == [
        (1, 40, 51, 2),
        (2, 41, 51, 2),
        (1, 41, 51, 2),
        (2, 42, 51, 2),
    ]
    assert parse_result(WITNESS_LOG) == 0.0


def test_witness_with_bare_header_and_booleans() -> None:
    assert parse_witness("Counterexample/witness:\n(0,false)\n(1,true)\n") == [(0, 0), (1, 1)]


def test_no_witness_when_the_property_holds() -> None:
    assert parse_witness("Result: true\n") == []


# -- explicit model files -----------------------------------------------------------------
# https://www.prismmodelchecker.org/manual/Appendices/ExplicitModelFiles


POLL2_STA = """\
(s,a,s1,s2)
0:(1,0,0,0)
1:(1,0,0,1)
2:(1,0,1,0)
3:(1,0,1,1)
4:(1,1,1,0)
5:(1,1,1,1)
6:(2,0,0,0)
7:(2,0,0,1)
8:(2,0,1,0)
9:(2,0,1,1)
10:(2,1,0,1)
11:(2,1,1,1)
"""

# lec12mdpa.nm, the manual's action-labelled MDP example
LEC12MDPA_TRA = """\
4 5 7
0 0 1 1 a
1 0 2 0.5 c
1 0 3 0.5 c
1 1 0 0.7 b
1 1 1 0.3 b
2 0 2 1 a
3 0 3 1 a
"""

# lec3.pm, the manual's DTMC example
LEC3_TRA = "6 9\n0 1 0.5\n0 3 0.5\n1 0 0.5\n1 2 0.25\n1 4 0.25\n2 5 1\n3 3 1\n4 4 1\n5 2 1\n"

LAB = '0="init" 1="deadlock" 2="heads" 3="tails" 4="end"\n0: 0\n2: 2 4\n3: 3 4\n'


def test_states_file() -> None:
    names, states = parse_states_file(POLL2_STA)
    assert names == ("s", "a", "s1", "s2")
    assert len(states) == 12
    assert states[10] == (2, 1, 0, 1)


def test_states_file_rejects_garbage() -> None:
    with pytest.raises(EngineError, match="header"):
        parse_states_file("0:(1,2)\n")
    with pytest.raises(EngineError, match="line 3"):
        parse_states_file("(x)\n0:(1)\n1:oops\n")


def test_mdp_transitions_file() -> None:
    tra = parse_tra(LEC12MDPA_TRA)
    assert (tra.states, tra.choices, tra.transitions) == (4, 5, 7)
    c0, c1 = tra.choices_of(1)
    assert (c0.index, c0.action, c0.successors) == (0, "c", ((2, 0.5), (3, 0.5)))
    assert (c1.index, c1.action, c1.likeliest()) == (1, "b", 0)


def test_mdp_transitions_without_actions() -> None:
    tra = parse_tra(
        "4 5 7\n0 0 1 1\n1 0 0 0.7\n1 0 1 0.3\n1 1 2 0.5\n1 1 3 0.5\n2 0 2 1\n3 0 3 1\n"
    )
    assert [c.action for c in tra.choices_of(1)] == [None, None]


def test_dtmc_transitions_file_reads_as_one_choice_per_state() -> None:
    tra = parse_tra(LEC3_TRA)
    assert (tra.states, tra.transitions, tra.choices) == (6, 9, 6)
    [c] = tra.choices_of(1)
    assert c.successors == ((0, 0.5), (2, 0.25), (4, 0.25))


def test_bad_transitions_file() -> None:
    with pytest.raises(EngineError, match="bad header"):
        parse_tra("hello\n")
    with pytest.raises(EngineError, match="line 2"):
        parse_tra("2 1 1\n0 0 x 1\n")


def test_labels_file() -> None:
    labels = parse_labels_file(LAB)
    assert labels["init"] == {0}
    assert labels["end"] == {2, 3}
    assert labels["deadlock"] == set()


# -- following a strategy through the exported files -------------------------------------

CORRIDOR_STA = "(x)\n0:(0)\n1:(1)\n2:(2)\n3:(3)\n"
CORRIDOR_TRA = """\
4 6 6
0 0 1 1 east
1 0 2 1 east
1 1 0 1 west
2 0 3 1 east
2 1 1 1 west
3 0 3 1 west
"""


def test_follow_strategy_to_the_goal() -> None:
    _, states = parse_states_file(CORRIDOR_STA)
    tra = parse_tra(CORRIDOR_TRA)
    strat = parse_strategy("(0)=east\n(1)=east\n(2)=east\n", ["x"])
    assert follow_strategy(strat, states, tra, 0, {3}) == [0, 1, 2, 3]


def test_follow_strategy_rejects_an_action_the_state_lacks() -> None:
    _, states = parse_states_file(CORRIDOR_STA)
    tra = parse_tra(CORRIDOR_TRA)
    with pytest.raises(EngineError, match="no such choice"):
        follow_strategy({(0,): "north"}, states, tra, 0, {3})


def test_follow_strategy_detects_ambiguous_action_labels() -> None:
    _, states = parse_states_file(CORRIDOR_STA)
    tra = parse_tra("4 3 3\n0 0 1 1 move\n0 1 2 1 move\n1 0 3 1 move\n")
    with pytest.raises(EngineError, match="labels 2 choices"):
        follow_strategy({(0,): "move"}, states, tra, 0, {3})


def test_follow_induced_dtmc() -> None:
    # a reduce-mode induced strategy is a DTMC .tra (Strategies manual page)
    induced = parse_tra("4 4\n0 1 1 east\n1 2 1 east\n2 3 1 east\n3 3 1\n")
    assert follow_induced(induced, 0, {3}) == [0, 1, 2, 3]


# -- the executable ----------------------------------------------------------------------


def _script(path: Path, body: str) -> Path:
    path.write_text("#!/bin/sh\n" + body, encoding="utf-8")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


CORRIDOR = PrismModel(
    name="corridor",
    text="""mdp

module corridor
  x : [0..5] init 0;
  [east] x<5 -> (x'=x+1);
  [west] x>0 -> (x'=x-1);
endmodule

label "goal" = x=5;

rewards "moves"
  [east] true : 1;
  [west] true : 1;
endrewards
""",
    objective='Rmin=? [ F "goal" ]',
    variables=("x",),
)


def test_missing_executable_is_unavailable_with_a_clear_message(tmp_path: Path) -> None:
    engine = PrismEngine(str(tmp_path / "no-such-prism"))
    ok, why = engine.available()
    assert not ok and "no-such-prism" in why and "not found" in why
    with pytest.raises(EngineUnavailable, match="not found"):
        engine.solve(CORRIDOR, workdir=tmp_path / "run", timeout=5)


def test_not_on_path_message_names_the_ways_out(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VERIFLY_PRISM", raising=False)
    monkeypatch.setenv("PATH", "/nonexistent")
    engine = PrismEngine()
    ok, why = engine.available()
    assert not ok and "PRISM not on PATH" in why and "VERIFLY_PRISM" in why


def test_found_but_not_prism_is_unavailable(tmp_path: Path) -> None:
    fake = _script(tmp_path / "prism", "echo 'java: command not found' >&2\nexit 127\n")
    ok, why = PrismEngine(str(fake)).available()
    assert not ok and "java: command not found" in why


def test_timeout_kills_the_child_process_group(tmp_path: Path) -> None:
    """A real long-running executable stands in for a slow PRISM run.

    This tests the subprocess machinery honestly (time-out, process-group kill, the
    error raised), not PRISM: the script starts a grandchild `sleep` as PRISM's launcher
    starts a JVM, and both must be gone afterwards.
    """
    pidfile = tmp_path / "child.pid"
    slow = _script(tmp_path / "slow-prism", f"sleep 60 &\necho $! > {pidfile}\nwait\n")
    engine = PrismEngine(str(slow), java_max_mem=None)
    start = time.monotonic()
    with pytest.raises(EngineTimeout, match="within 1 s"):
        engine.solve(CORRIDOR, workdir=tmp_path / "run", timeout=1.0)
    assert time.monotonic() - start < 10
    child = int(pidfile.read_text())
    for _ in range(50):
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"child {child} still alive after the time-out")


def test_resolve_executable_prefers_the_argument(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    exe = _script(tmp_path / "my-prism", "exit 0\n")
    monkeypatch.setenv("VERIFLY_PRISM", "/nonexistent/prism")
    assert resolve_executable(str(exe)) == str(exe)
    assert resolve_executable() is None


# -- end to end against a real PRISM ------------------------------------------------------


def _grid_model() -> PrismModel:
    # 3 x 3 grid, (1,1) blocked, from (0,0) to (2,2): 4 moves, around the block
    return PrismModel(
        name="grid",
        text="""mdp

formula blocked = (x=1 & y=1);

module drone
  x : [0..2] init 0;
  y : [0..2] init 0;
  [east]  x<2 & !(x+1=1 & y=1) -> (x'=x+1);
  [west]  x>0 & !(x-1=1 & y=1) -> (x'=x-1);
  [north] y<2 & !(x=1 & y+1=1) -> (y'=y+1);
  [south] y>0 & !(x=1 & y-1=1) -> (y'=y-1);
endmodule

label "goal" = x=2 & y=2;

rewards "moves"
  [east] true : 1;
  [west] true : 1;
  [north] true : 1;
  [south] true : 1;
endrewards
""",
        objective='Rmin=? [ F "goal" ]',
        variables=("x", "y"),
    )


@pytest.mark.prism
def test_prism_runs(needs_prism: str) -> None:
    ok, why = PrismEngine(needs_prism).available()
    assert ok, why


@pytest.mark.prism
def test_prism_corridor(needs_prism: str, tmp_path: Path) -> None:
    result = PrismEngine(needs_prism).solve(CORRIDOR, workdir=tmp_path, timeout=120)
    assert result.value == pytest.approx(5.0)
    assert [v["x"] for v in result.run] == [0, 1, 2, 3, 4, 5]
    assert result.states == 6


@pytest.mark.prism
def test_prism_grid_goes_around_the_block(needs_prism: str, tmp_path: Path) -> None:
    result = PrismEngine(needs_prism).solve(_grid_model(), workdir=tmp_path, timeout=120)
    assert result.value == pytest.approx(4.0)
    cells = [(v["x"], v["y"]) for v in result.run]
    assert cells[0] == (0, 0) and cells[-1] == (2, 2) and len(cells) == 5
    assert (1, 1) not in cells
    assert all(
        abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in zip(cells, cells[1:], strict=False)
    )
    assert result.states == 8


@pytest.mark.prism
def test_prism_witness_mode(needs_prism: str, tmp_path: Path) -> None:
    result = PrismEngine(needs_prism, mode="witness").solve(CORRIDOR, workdir=tmp_path, timeout=120)
    assert [v["x"] for v in result.run][0] == 0 and result.run[-1]["x"] == 5
    assert math.isfinite(result.value)


@pytest.mark.prism
def test_prism_reports_out_of_range_initial_value(needs_prism: str, tmp_path: Path) -> None:
    bad = PrismModel(
        name="bad",
        text="mdp\nmodule m\n  x : [0..3] init 5;\n  [a] true -> (x'=x);\nendmodule\n"
        'label "goal" = x=3;\n',
        objective='Pmax=? [ F "goal" ]',
        variables=("x",),
    )
    with pytest.raises(EngineError, match="out of range"):
        PrismEngine(needs_prism).solve(bad, workdir=tmp_path, timeout=120)


def test_command_line_per_strategy_form() -> None:
    # A model whose moves all share one action gets the induced-model export (Strategies
    # manual page: type=induced,mode=reduce keeps PRISM's state indices with reach=false).
    import dataclasses

    engine = PrismEngine("/bin/true")
    cmd = engine.command(CORRIDOR, Path("/tmp/w"))
    assert cmd[:4] == ["/bin/true", "-javamaxmem", "4g", "corridor.pm"]
    assert cmd[cmd.index("-exportstrat") + 1] == "stdout:type=actions"
    assert "-exporttrans" in cmd and "-exportstates" in cmd and "-exportlabels" in cmd
    seed_like = dataclasses.replace(CORRIDOR, move_actions=("change_pos",))
    cmd = engine.command(seed_like, Path("/tmp/w"))
    assert cmd[cmd.index("-exportstrat") + 1] == "corridor.strat.tra:type=induced,mode=reduce"
    assert "-exporttrans" not in cmd
