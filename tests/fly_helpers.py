"""`verifly fly` on a small scenario given as TOML text, for the explicit-route fly tests."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

Cm = tuple[float, float, float]


def small_scenario(
    name: str,
    *,
    size: Cm,
    start: Cm,
    goal: Cm,
    objects: Sequence[tuple[str, Cm, Cm]],
    extra: str = "",
) -> str:
    """A scenario's TOML: a grid of 100 cm from the origin to `size`, the objects (name,
    min, max), `extra` tables (battery, drones, wind), flown at 10x with scene discovery."""
    lines = [f'name = "{name}"', "discretization_factor = 100", "x_0 = 0", "y_0 = 0", "z_0 = 0"]
    lines += [f"{a}_max = {v:g}" for a, v in zip("xyz", size, strict=True)]
    lines += [f"start_{a} = {v:g}" for a, v in zip("xyz", start, strict=True)]
    lines += [f"goal_{a} = {v:g}" for a, v in zip("xyz", goal, strict=True)]
    for obj, lo, hi in objects:
        lines += ["", "[[objects]]", f'name = "{obj}"', f"min = {_list(lo)}", f"max = {_list(hi)}"]
    lines += [
        "",
        extra.strip(),
        "",
        "[sim]",
        "clock_speed = 10.0",
        "",
        "[fly]",
        'discovery = "scene"',
    ]
    return "\n".join(lines) + "\n"


def _list(v: Cm) -> str:
    return "[" + ", ".join(f"{c:g}" for c in v) + "]"


def fly_toml(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, *args: str
) -> tuple[int, dict[str, Any], dict[str, Any], str]:
    """(exit code, the plan event, summary.json, stderr) of flying `text` in-process."""
    from verifly.cli.main import main

    path = tmp_path / "scenario.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "run"
    code = main(["fly", str(path), "--out", str(out), "--json", *args])
    err = capsys.readouterr().err
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    plan = next(e for e in events if e["kind"] == "plan")
    summary = json.loads((out / "summary.json").read_text())
    return code, plan, summary, err


def fly_to_goal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, model: str, *args: str
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(plan event, summary) of a flight that must reach the goal (exit 0), its model text
    (`model`, e.g. `wind_model.pm`) written beside the model the plan was made with."""
    code, plan, summary, err = fly_toml(tmp_path, capsys, text, *args)
    assert code == 0 and summary["outcome"] == "goal", err
    assert (Path(plan["model_file"]).parent / model).exists()
    return plan, summary
