"""Every script in examples/ runs, headless, and does what it says.

Each example is a module with `run(**kwargs)` (and a `main()` for the command line),
loaded here by its file. The tier rule (tests/conftest.py) reads examples/ as it reads
tests/, so the examples that fly (`verifly.fly`, `verifly.sweep`) land in the slow tier
by what they call.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import types
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(
        f"verifly_example_{name}", EXAMPLES / f"{name}.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


plan_demo = _load("plan_demo")
scenario_in_code = _load("scenario_in_code")
fly_with_hook = _load("fly_with_hook")
sweep_to_pandas = _load("sweep_to_pandas")
TESTED = {"plan_demo", "scenario_in_code", "fly_with_hook", "sweep_to_pandas"}


def test_every_example_is_tested_and_has_a_main() -> None:
    assert {f.stem for f in EXAMPLES.glob("*.py")} == TESTED
    for name in TESTED:
        module = sys.modules[f"verifly_example_{name}"]
        assert callable(module.main) and callable(module.run) and module.__doc__, name


def test_plan_demo(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = plan_demo.run(out=tmp_path)
    assert plan.moves == 39 and plan.objective == "min moves"
    assert (tmp_path / "plan.json").read_text() == plan.to_json(indent=2) + "\n"
    assert capsys.readouterr().out.startswith("demo: 39 moves (min moves = 39)")


def test_scenario_in_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = scenario_in_code.run(out=tmp_path)
    # Over the wall (grid x 5..7 blocked up to z 3, radius margin included): 10 moves
    # along x, 3 up and 3 down.
    assert plan.moves == 16 and plan.path[0] == (1, 4, 1) and plan.path[-1] == (11, 4, 1)
    assert all(z == 4 for x, _, z in plan.path if 5 <= x <= 7)
    out = capsys.readouterr().out
    assert "2 problems: safety_margin" in out and "sim.clock_speed" in out


def test_fly_with_hook(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    result = fly_with_hook.run(out=tmp_path / "fly")
    assert result.outcome == "goal" and result.exit_code == 0
    assert result.report_dir == tmp_path / "fly"
    on_disk = json.loads((tmp_path / "fly" / "summary.json").read_text())
    assert result.summary == on_disk and on_disk["outcome"] == "goal"
    out = capsys.readouterr().out
    assert "plan: 39 moves" in out and "stop: goal" in out  # the hook saw them


def test_sweep_to_pandas(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    result = sweep_to_pandas.run(out=tmp_path / "sweep", seeds=range(3))
    assert result.exit_code == 0 and result.verdict == "flights agree with the guarantee"
    assert sorted(result.rows.column("seed").to_pylist()) == [0, 1, 2]
    assert (tmp_path / "sweep" / "summary.json").is_file()
    assert "flights agree with the guarantee (exit 0)" in capsys.readouterr().out
