"""Every bundled scenario through the real PRISM: its models open, PRISM's values agree
with Storm's, `--engine prism` plans it, and PRISM's faults end in one line, exit 4.

Oracles: Storm (sound and exact, `verifly.crosscheck`) on the same written model, and
Storm's own plan of the scenario; for the witness path a BFS on the world.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from tests.stochastic_oracles import bfs_length

from verifly import planning
from verifly.cli.main import main
from verifly.crosscheck import cross_check, scenario_model
from verifly.engines.prism.engine import PrismEngine, is_probability
from verifly.engines.storm.engine import StormEngine
from verifly.errors import EngineError, EngineTimeout, EngineUnavailable
from verifly.model import build_check_model, build_model
from verifly.model.missions import build_mission_check_model
from verifly.scenario import load_scenario
from verifly.scenarios import bundled_names, resolve
from verifly.world import Grid, World

pytestmark = [pytest.mark.prism, pytest.mark.timeout(600)]
SCENARIOS = bundled_names()
REL = 1e-6


def same_model_as_demo(name: str) -> bool:
    """`demo_fly` and `demo_fly_behind` plan on the demo's world: the same model text,
    byte for byte, which the `demo` case runs through PRISM (asserted, not assumed)."""
    if name not in ("demo_fly", "demo_fly_behind"):
        return False
    text = scenario_model(load_scenario(resolve(name))).text
    assert text == scenario_model(load_scenario(resolve("demo"))).text
    return True


def close(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= REL * max(1.0, abs(b))


# One scenario of each kind of model (a schedule, a policy, a composed policy; a path is
# the demo's), every bundled scenario's own model through PRISM in test_plan_with_the_prism_engine.
CROSS_CHECKED = ("known_drone", "wind", "everything")  # demo: tests/test_cross_check.py


@pytest.mark.parametrize("name", CROSS_CHECKED)
def test_cross_check_includes_prism(name: str, tmp_path: Path, needs_prism: str) -> None:
    if same_model_as_demo(name):
        return
    xc = cross_check(load_scenario(resolve(name)), workdir=tmp_path)
    values = {m.method: m.value for m in xc.methods}
    assert values["prism"] is not None, [m.note for m in xc.methods]
    assert close(values["prism"], values["storm-exact"])  # type: ignore[arg-type]
    assert xc.agree and xc.largest_difference is not None
    assert xc.largest_difference <= REL * max(1.0, abs(values["storm-exact"]))  # type: ignore[arg-type]
    note = next(m.note for m in xc.methods if m.method == "prism")
    print(f"FIGURE prism vs storm {name}: prism {values['prism']!r} storm-exact "
          f"{values['storm-exact']!r} storm-sound {values['storm-sound']!r} "
          f"largest difference {xc.largest_difference:.3g} ({note})")  # fmt: skip


def _demo_models() -> list:
    world = World.from_scenario(load_scenario(resolve("demo")))
    plan = StormEngine().solve(build_model(world), workdir=Path("/tmp"), timeout=120)
    path = [(v["x"], v["y"], v["z"]) for v in plan.run]
    return [
        build_model(world, encoding="seed"),
        build_model(world, start=(10, 10, 0), name="new_path_model"),
        build_check_model(world, path),
    ]


def _flat_worlds() -> list:
    """One-layer and one-row grids (PRISM refuses a `[0..0]` range)."""
    out = []
    for shape in ((6, 1, 1), (1, 5, 3), (4, 3, 1)):
        grid = Grid(100.0, (0.0, 0.0, 0.0), shape)  # type: ignore[arg-type]
        goal = tuple(100.0 * (s - 1) for s in shape)
        out.append(World(grid, (0.0, 0.0, 0.0), goal))  # type: ignore[arg-type]
    return out


def _mission_check_models(tmp_path: Path) -> list:
    """The mission check model (battery, cost areas; known drones) of Storm's plan."""
    out = []
    for name in ("battery_costs", "known_drone"):
        sc = load_scenario(resolve(name))
        world, features = World.from_scenario(sc), planning.Mission.from_scenario(sc)
        plan = planning.plan(
            world, features, engine=StormEngine(), workdir=tmp_path / name, encoding="lean"
        )
        out.append(build_mission_check_model(world, features, plan.path, plan.waits,
                                             name=f"{name}_check"))  # fmt: skip
    return out


@pytest.mark.parametrize("kind", ["seed", "new_path", "check", "flat", "mission_check"])
def test_other_model_kinds_open_in_prism(kind: str, tmp_path: Path, needs_prism: str) -> None:
    if kind == "flat":
        models = [build_model(w, name=f"flat{i}") for i, w in enumerate(_flat_worlds())]
    elif kind == "mission_check":
        models = _mission_check_models(tmp_path)
    else:
        models = [_demo_models()[["seed", "new_path", "check"].index(kind)]]
    prism = PrismEngine(needs_prism)
    for model in models:
        want = StormEngine().solve(model, workdir=tmp_path / "storm", timeout=300).value
        method = "intervaliter" if is_probability(model.objective) else "default"
        got, note, _ = prism.value(model, workdir=tmp_path / "prism", timeout=300, method=method)
        assert close(got, want), (model.name, got, want, note)


def _plan(name: str, engine: str, out: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    code = main(["plan", name, "--engine", engine, "--json", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    return json.loads(text)


@pytest.mark.parametrize("name", SCENARIOS)
def test_plan_with_the_prism_engine(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if same_model_as_demo(name):
        return
    storm = _plan(name, "storm", tmp_path / "storm", capsys)
    prism = _plan(name, "prism", tmp_path / "prism", capsys)
    assert prism["engine"] == "prism"
    assert prism["path"][0] == storm["path"][0] and prism["path"][-1] == storm["path"][-1]
    if "pmax" in storm and storm.get("policy"):
        # policies: the optimum, the policy's own probability and expected moves agree;
        # each plan's likeliest run is as long
        assert close(prism["pmax"], storm["pmax"])
        assert close(prism["value"], storm["value"])
        assert close(prism["expected_moves"], storm["expected_moves"])
        assert prism["length"] == storm["length"]
        assert prism["policy"]
    else:
        assert close(prism["value"], storm["value"])
        steps = [len(d["path"]) - 1 + sum(d.get("waits") or [0]) for d in (prism, storm)]
        assert steps[0] == steps[1]  # time steps (moves and waits) along the path
    print(f"FIGURE plan {name}: storm value {storm['value']!r} length {storm['length']}; "
          f"prism value {prism['value']!r} length {prism['length']}")  # fmt: skip


def test_seed_witness_on_the_demo(tmp_path: Path, needs_prism: str) -> None:
    world = World.from_scenario(load_scenario(resolve("demo")))
    model = build_model(world)
    res = PrismEngine(needs_prism, mode="witness").solve(model, workdir=tmp_path, timeout=300)
    path = [(v["x"], v["y"], v["z"]) for v in res.run]
    assert path[0] == world.start_index and path[-1] == world.goal_index
    assert all(world.is_free(p) for p in path)
    assert all(sum(abs(a - b) for a, b in zip(p, q, strict=True)) == 1
               for p, q in zip(path, path[1:], strict=False))  # fmt: skip
    shortest = bfs_length(world.blocked, world.start_index, world.goal_index)
    assert res.value == len(path) - 1 >= shortest  # a witness, not necessarily the shortest


def _big(tmp_path: Path):  # type: ignore[no-untyped-def]
    grid = Grid(100.0, (0.0, 0.0, 0.0), (90, 90, 40))
    return build_model(World(grid, (0.0, 0.0, 0.0), (8900.0, 8900.0, 3900.0)), name="big")


def test_prisms_own_timeout(tmp_path: Path, needs_prism: str) -> None:
    # 2 M states: PRISM needs minutes; its own timer (8 s) must end it before verifly's
    # kill (60 s). The wide gap is for a loaded machine, where PRISM's JVM start, its
    # timer thread and its exit have each been seen to take several seconds.
    grid = Grid(100.0, (0.0, 0.0, 0.0), (200, 200, 50))
    huge = build_model(World(grid, (0.0, 0.0, 0.0), (19900.0, 19900.0, 4900.0)), name="big")
    with pytest.raises(EngineTimeout, match="PRISM timed out: Timeout") as info:
        PrismEngine(needs_prism, own_timeout=8).solve(huge, workdir=tmp_path, timeout=60.0)
    assert "\n" not in str(info.value) and "big.pm" in str(info.value)
    assert (tmp_path / "big.pm").exists() and "-timeout 8" in (tmp_path / "prism.log").read_text()


def test_out_of_memory(tmp_path: Path, needs_prism: str) -> None:
    with pytest.raises(EngineError, match="out of Java memory") as info:
        PrismEngine(needs_prism, java_max_mem="24m").solve(
            _big(tmp_path), workdir=tmp_path, timeout=120
        )
    assert "\n" not in str(info.value) and (tmp_path / "big.pm").exists()
    # The JVM exits on the error itself, not on PRISM's timer later (seen under load).
    log = (tmp_path / "prism.log").read_text()
    assert "Terminating due to java.lang.OutOfMemoryError" in log and "Error: Timeout" not in log


def test_java_missing(tmp_path: Path, needs_prism: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PRISM_JAVA", str(tmp_path / "no-java"))
    model = scenario_model(load_scenario(resolve("demo")))
    with pytest.raises(EngineUnavailable, match="cannot start Java") as info:
        PrismEngine(needs_prism).solve(model, workdir=tmp_path, timeout=60)
    assert "\n" not in str(info.value) and (tmp_path / "model.pm").exists()
    ok, why = PrismEngine(needs_prism).available()
    assert not ok and "no-java" in why


def test_prism_error_is_one_line_and_exit_4(
    tmp_path: Path, needs_prism: str, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    # The CLI with PRISM unable to start: exit 4, one line on stderr, no traceback.
    monkeypatch.setenv("PRISM_JAVA", str(tmp_path / "no-java"))
    code = main(["plan", "demo", "--engine", "prism", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 4 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "prism" in err.lower()
