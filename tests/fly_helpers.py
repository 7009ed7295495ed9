"""`verifly fly` on a scenario given as TOML text, for the issue-13 fly tests."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest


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
