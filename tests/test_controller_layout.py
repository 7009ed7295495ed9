"""The controller picks its flight strategy once: no other mode branches.

Read from the source with `ast`: outside `controller/strategies/__init__.py` (the one
`strategy_for`), no controller module names a plan type (`Plan`, `SchedulePlan`,
`PolicyPlan`, the old `MissionPlan`) or compares anything with a flight mode's name ("path", "timed",
"policy"); the loops ask the strategy instead.
"""

from __future__ import annotations

import ast
from pathlib import Path

import verifly.controller

PLAN_TYPES = {"Plan", "MissionPlan", "PolicyPlan", "SchedulePlan"}
MODES = {"path", "timed", "policy"}
CONTROLLER = Path(verifly.controller.__file__).parent
PICKER = CONTROLLER / "strategies" / "__init__.py"


def mode_branches(source: str) -> list[str]:
    """Each place in `source` that names a plan type or compares with a mode's name."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source)):
        name = None
        if isinstance(node, ast.Name):
            name = node.id
        elif isinstance(node, ast.Attribute):
            name = node.attr
        elif isinstance(node, ast.alias):
            name = node.name.rpartition(".")[2]
        if name in PLAN_TYPES:
            found.append(f"line {getattr(node, 'lineno', '?')}: {name}")
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            if any(isinstance(c, ast.Constant) and c.value in MODES for c in sides):
                found.append(f"line {node.lineno}: compares with a mode name")
    return found


def test_the_check_sees_a_mode_branch_and_a_plan_type() -> None:
    src = (
        "from verifly.mission import MissionPlan\n"
        "def f(ctx, plan):\n"
        "    if ctx.mode == 'timed' or isinstance(plan, MissionPlan):\n"
        "        return 1\n"
        "    return 'path'\n"
    )
    assert mode_branches(src) == [
        "line 1: MissionPlan",
        "line 3: compares with a mode name",
        "line 3: MissionPlan",
    ]


def test_only_strategy_for_knows_the_plan_types() -> None:
    assert mode_branches(PICKER.read_text(encoding="utf-8"))  # it does know them
    files = sorted(CONTROLLER.rglob("*.py"))
    assert len(files) > 15 and PICKER in files
    offenders = {
        str(f.relative_to(CONTROLLER)): hits
        for f in files
        if f != PICKER and (hits := mode_branches(f.read_text(encoding="utf-8")))
    }
    assert offenders == {}
