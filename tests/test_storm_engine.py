"""The Storm engine and the engine resolver.

Tiny hand-written models whose answers are worked out here by hand: a 4 x 2 grid with
one blocked point (5 moves around it), and a model whose goal cannot be reached.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from verifly.engines.resolve import resolve_engine
from verifly.engines.storm.engine import StormEngine
from verifly.errors import EngineError, EngineTimeout, EngineUnavailable, InputError
from verifly.model import build_model
from verifly.model.prism_model import PrismModel
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.world import World

# x 0..3, y 0..1; (2, 0) is blocked; start (0, 0), goal (3, 0): around via y = 1, 5 moves.
DETOUR = """mdp
module drone
  x : [0..3] init 0;
  y : [0..1] init 0;
  [east] x < 3 & !(x+1=2 & y=0) -> (x'=x+1);
  [west] x > 0 & !(x-1=2 & y=0) -> (x'=x-1);
  [north] y < 1 & !(x=2 & y+1=0) -> (y'=y+1);
  [south] y > 0 & !(x=2 & y-1=0) -> (y'=y-1);
endmodule
label "goal" = x=3 & y=0;
rewards "moves"
  [east] true : 1;
  [west] true : 1;
  [north] true : 1;
  [south] true : 1;
endrewards
"""

STUCK = """mdp
module drone
  x : [0..3] init 0;
  [east] x < 1 -> (x'=x+1);
endmodule
label "goal" = x=3;
rewards "moves"
  [east] true : 1;
endrewards
"""

OBJECTIVE = 'R{"moves"}min=? [ F "goal" ]'


def pm(name: str, text: str) -> PrismModel:
    return PrismModel(name=name, text=text, objective=OBJECTIVE)


@pytest.fixture(params=[True, False], ids=["isolated", "in-process"])
def engine(request) -> StormEngine:
    return StormEngine(isolate=request.param)


def test_detour(engine: StormEngine, tmp_path: Path) -> None:
    result = engine.solve(pm("detour", DETOUR), workdir=tmp_path, timeout=30)
    assert result.engine == "storm"
    assert result.value == pytest.approx(5.0)
    assert result.states == 7  # 8 points, one blocked and never entered
    run = [(v["x"], v["y"]) for v in result.run]
    assert run[0] == (0, 0) and run[-1] == (3, 0) and len(run) == 6
    assert (2, 0) not in run
    assert {"build", "check", "total"} <= set(result.timings)
    assert "sound" in result.precision and "1e-06" in result.precision
    assert (tmp_path / "detour.pm").read_text() == DETOUR


def test_unreachable_is_infinite(engine: StormEngine, tmp_path: Path) -> None:
    result = engine.solve(pm("stuck", STUCK), workdir=tmp_path, timeout=30)
    assert math.isinf(result.value) and not result.finite
    assert result.run == [{"x": 0}]
    assert result.states == 2


def test_storm_parse_error_is_an_engine_error(engine: StormEngine, tmp_path: Path) -> None:
    broken = DETOUR.replace("(x'=x+1)", "(x=x+1)")
    with pytest.raises(EngineError, match="Parsing error"):
        engine.solve(pm("broken", broken), workdir=tmp_path, timeout=30)


def test_model_without_goal_label(engine: StormEngine, tmp_path: Path) -> None:
    text = DETOUR.replace('label "goal"', 'label "target"')
    with pytest.raises(EngineError):
        engine.solve(
            PrismModel("nogoal", text, 'Pmax=? [ F "target" ]'), workdir=tmp_path, timeout=30
        )


def test_timeout_kills_the_solve(tmp_path: Path) -> None:
    world = World.from_scenario(load_scenario(resolve("demo")))
    with pytest.raises(EngineTimeout, match="time-out"):
        StormEngine().solve(build_model(world), workdir=tmp_path, timeout=0.05)
    # The engine still works afterwards.
    result = StormEngine().solve(pm("detour", DETOUR), workdir=tmp_path, timeout=30)
    assert result.value == pytest.approx(5.0)


# -- resolver ----------------------------------------------------------------------------


def test_resolver_order() -> None:
    env = {"VERIFLY_ENGINE": "prism"}
    engine, reason = resolve_engine("storm", "prism", env)
    assert engine.name == "storm" and "--engine" in reason
    engine, reason = resolve_engine(None, "storm", env)
    assert engine.name == "storm" and "scenario" in reason
    engine, reason = resolve_engine(None, None, {"VERIFLY_ENGINE": "storm"})
    assert engine.name == "storm" and "VERIFLY_ENGINE" in reason
    engine, reason = resolve_engine(None, None, {})
    assert engine.name == "storm" and "default" in reason


def test_resolver_unknown_name_suggests() -> None:
    with pytest.raises(InputError, match="did you mean 'storm'"):
        resolve_engine("strom", None, {})
    with pytest.raises(InputError, match="VERIFLY_ENGINE"):
        resolve_engine(None, None, {"VERIFLY_ENGINE": "nusmv"})


def test_resolver_prism_missing(tmp_path: Path) -> None:
    with pytest.raises(EngineUnavailable):
        resolve_engine("prism", None, {}, prism_path=str(tmp_path / "no-prism"))


def test_resolver_without_prism_module(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "verifly.engines.prism.engine", None)
    with pytest.raises(EngineUnavailable, match="PRISM engine"):
        resolve_engine("prism", None, {})
    assert resolve_engine(None, None, {})[0].name == "storm"


def test_isolated_solve_from_a_script_without_main_guard(tmp_path: Path) -> None:
    # The child must not re-run the caller's script (multiprocessing would, by default).
    import subprocess

    script = tmp_path / "plain_script.py"
    script.write_text(
        "from pathlib import Path\n"
        "from verifly.engines.base import PrismModel\n"
        "from verifly.engines.storm.engine import StormEngine\n"
        f"text = {DETOUR!r}\n"
        f"m = PrismModel('detour', text, {OBJECTIVE!r})\n"
        f"r = StormEngine().solve(m, workdir=Path({str(tmp_path)!r}), timeout=60)\n"
        "print('VALUE', r.value)\n"
    )
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("VALUE") == 1 and "VALUE 5.0" in done.stdout
