"""Engines declare what they solve; planners and the resolver read the declaration.

The point: a wrapper (the fault drill's `FaultyEngine`) passes its
engine's declaration through, so it takes the very route the engine takes alone (for
Storm: the numpy-built explicit models), and the faults hit that route. The oracles
here are a BFS over the grid (`oracles.bfs`) and the unwrapped engine's own plan.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from oracles import bfs
from verifly import planning
from verifly.cli.main import main
from verifly.engines.base import Capabilities, Engine, Needs
from verifly.engines.prism.engine import PrismEngine
from verifly.engines.resolve import mission_needs, resolve_engine
from verifly.engines.storm.engine import StormEngine, StormPolicyEngine
from verifly.engines.storm.explicit import ExplicitStormEngine
from verifly.errors import EngineError, InputError
from verifly.planning import Mission
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.testing.faulty import FaultyEngine
from verifly.world import World

pytestmark = pytest.mark.timeout(120)
SRC = Path(__file__).resolve().parents[1] / "src" / "verifly"


def _scenario(name: str) -> tuple[World, Mission]:
    scenario = load_scenario(resolve(name))
    return World.from_scenario(scenario), Mission.from_scenario(scenario)


def test_every_engine_declares_what_it_solves() -> None:
    storm, prism = StormEngine().capabilities, PrismEngine.capabilities
    assert storm.policies and storm.prism_text and storm.process == "child"
    assert storm.explicit_routes == {"grid", "costs", "known_drones", "wind", "prob_drone"}
    assert StormEngine(isolate=False).capabilities.process == "in_process"
    assert ExplicitStormEngine().capabilities.process == "in_process"
    assert StormPolicyEngine().capabilities == storm
    assert prism.policies and prism.explicit_routes == frozenset() and prism.process == "child"
    assert {"stochastic", "deterministic"} <= prism.models
    # A wrapper is its engine's declaration, whatever the engine.
    for inner in (StormEngine(), StormEngine(isolate=False), ExplicitStormEngine()):
        assert FaultyEngine(inner).capabilities == inner.capabilities


def test_a_mission_names_what_it_needs() -> None:
    plain, battery = _scenario("demo")[1], _scenario("battery_costs")[1]
    known, wind = _scenario("known_drone")[1], _scenario("wind")[1]
    drone = _scenario("prob_drone")[1]
    assert mission_needs(plain) == Needs("min_moves", "deterministic", False, "grid")
    assert mission_needs(battery).objective == "min_time_steps"
    assert mission_needs(battery).explicit_route == "costs"
    assert mission_needs(known).explicit_route == "known_drones"
    assert mission_needs(wind) == Needs("max_prob_then_min_expected", "stochastic", True, "wind")
    assert mission_needs(drone).explicit_route == "prob_drone"


def test_the_route_follows_the_declaration_and_the_encoding() -> None:
    storm, prism = StormEngine().capabilities, PrismEngine.capabilities
    grid = Needs("min_moves", explicit_route="grid")
    assert storm.route(grid) == "explicit" and prism.route(grid) == "text"
    assert storm.route(Needs("min_moves", explicit_route="grid", encoding="lean")) == "text"
    # Known drones with cost areas: no explicit twin, Storm takes the text.
    assert storm.route(Needs("min_time_steps", explicit_route=None)) == "text"
    insist = Needs("min_moves", explicit_route="grid", encoding="explicit")
    assert prism.route(insist) is None
    assert prism.why_not(insist, "prism") == (
        "prism takes no numpy-built models (the explicit encoding)"
    )
    bare = Capabilities()  # an engine that declares nothing beyond the defaults
    policy = Needs("max_prob_then_min_expected", "stochastic", True)
    assert bare.why_not(policy, "x") == "x does not solve max prob then min expected"
    assert bare.why_not(Needs("min_moves", "stochastic"), "x") == "x solves no stochastic models"


def test_the_resolver_matches_the_mission_and_says_why_not(tmp_path: Path) -> None:
    explicit = Needs("min_moves", explicit_route="grid", encoding="explicit")
    engine, reason = resolve_engine(None, None, {}, needs=explicit)
    assert engine.name == "storm" and "default" in reason
    engine, reason = resolve_engine("storm", None, {}, needs=explicit)
    assert reason == "storm (from --engine)"
    # Known drones with cost areas have no numpy-built model: bad input, whatever engine.
    none = Needs("min_time_steps", explicit_route=None, encoding="explicit")
    with pytest.raises(InputError, match="use the lean encoding"):
        resolve_engine("storm", None, {}, needs=none)
    prism = PrismEngine(str(tmp_path / "no-prism"))
    why = prism.capabilities.why_not(explicit, prism.name)
    assert why is not None and "\n" not in why


@pytest.mark.prism
def test_a_chosen_engine_that_does_not_fit_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if not PrismEngine().available()[0]:
        pytest.skip("PRISM cannot run here")
    explicit = Needs("min_moves", explicit_route="grid", encoding="explicit")
    with pytest.raises(InputError) as exc:
        resolve_engine("prism", None, {}, needs=explicit)
    message = str(exc.value)
    assert message.startswith("--engine: prism takes no numpy-built models") and "\n" not in message
    argv = ["plan", "demo", "--engine", "prism", "--encoding", "explicit", "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--engine: prism takes no numpy-built models" in err[0], err
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_a_wrapped_storm_plans_on_the_explicit_route(tmp_path: Path) -> None:
    world, _ = _scenario("demo")
    wrapped = FaultyEngine(StormEngine())
    plan = planning.plan(world, None, wrapped, encoding="auto", workdir=tmp_path / "w")
    assert plan.encoding == "explicit" and "lower bound" in plan.precision
    assert plan.length == bfs(world.blocked, world.start_index, world.goal_index)
    assert wrapped.report()["routes"] == [
        {"model": "model", "route": "explicit:grid", "calls": 1, "faults": 0}
    ]
    # And the faults hit that route: a failing call, a dropped scheduler.
    failing = FaultyEngine(StormEngine(), fail_after=0)
    with pytest.raises(EngineError, match="fault injected"):
        planning.plan(world, None, failing, encoding="auto", workdir=tmp_path / "f")
    dropped = FaultyEngine(StormEngine(), no_scheduler_rate=1.0)
    with pytest.raises(EngineError, match="scheduler dropped"):
        planning.plan(world, None, dropped, encoding="auto", workdir=tmp_path / "d")
    assert dropped.stripped == 1


@pytest.mark.parametrize("name", ["battery_costs", "known_drone", "wind"])
def test_a_wrapped_storm_plans_missions_as_storm_does(name: str, tmp_path: Path) -> None:
    world, features = _scenario(name)
    bare = planning.plan(world, features, StormEngine(), encoding="auto",
                        workdir=tmp_path / "bare")  # fmt: skip
    wrapped_engine = FaultyEngine(StormEngine())
    wrapped = planning.plan(world, features, wrapped_engine, encoding="auto",
                           workdir=tmp_path / "wrapped")  # fmt: skip
    assert bare.encoding == wrapped.encoding == "explicit"
    assert wrapped.reachable and wrapped.path == bare.path
    assert wrapped.precision == bare.precision
    routes = {r["route"] for r in wrapped_engine.report()["routes"]}
    assert routes == {f"explicit:{mission_needs(features).explicit_route}"}


def test_no_capability_probes_left_in_the_source() -> None:
    """Planners read `engine.capabilities`; none asks an engine's class or methods."""
    probe = re.compile(
        r"hasattr\(engine|getattr\(engine|isinstance\([^)]*Engine\b|isinstance\(engine"
    )
    found = [
        f"{path.relative_to(SRC)}:{n}: {line.strip()}"
        for path in sorted(SRC.rglob("*.py"))
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if probe.search(line)
    ]
    assert found == []


def test_an_engine_without_declarations_keeps_to_the_text(tmp_path: Path) -> None:
    """A bare `Engine` subclass (no declaration) plans on the PRISM text, as before."""

    class Plain(Engine):
        name = "plain"

        def __init__(self) -> None:
            self.inner = StormEngine()
            self.models: list[str] = []

        def solve(self, model, *, workdir, timeout):  # type: ignore[no-untyped-def]
            self.models.append(model.name)
            return self.inner.solve(model, workdir=workdir, timeout=timeout)

    world, _ = _scenario("demo")
    engine = Plain()
    plan = planning.plan(world, None, engine, encoding="auto", workdir=tmp_path)
    assert plan.encoding == "lean" and engine.models == ["model"]
    assert plan.length == bfs(world.blocked, world.start_index, world.goal_index)
