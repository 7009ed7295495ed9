"""`verifly plan S` shows exactly the first plan `verifly fly S` flies (issue 12, point 5).

For every bundled scenario, and for a test scenario where the two used to disagree (two
close boxes that fly merges, a lamp its name filter leaves out, the ground), the plan
command's JSON is compared with the first `plan` event of a real `verifly fly` run: the
built-in simulator in-process, spoken to over loopback through the cosysairsim client.
The flight is stopped right after its first plan (nothing after it is compared), so each
run is bounded by discovery plus one solve.

The comparison is of what a user reads and what the drone flies: the path, its length
and value, the probability, expected moves and battery, and the world both planned in
(fingerprint of the blocked grid, count of blocked points, obstacle names), plus the
model text the engine was given.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from verifly.cli.fly import fly
from verifly.cli.main import build_parser, main
from verifly.controller.state import Event, MissionState
from verifly.errors import VeriflyError
from verifly.scenarios import bundled_names

LAMP = Path(__file__).parent / "data" / "close_boxes_lamp.toml"
SCENARIOS = [*bundled_names(), str(LAMP)]

# Keys of the first plan that fly's event and plan's JSON both carry and must agree on.
SAME = (
    "reachable",
    "path",
    "start",
    "goal",
    "length",
    "value",
    "objective",
    "probability",
    "expected_moves",
    "battery_left",
    "time_steps",
    "waits",
    "moves",
)


class FirstPlanSeen(VeriflyError):
    """Ends the flight once its first plan is recorded."""


def first_flight_plan(name: str, out: Path) -> list[dict[str, Any]]:
    """The events of `verifly fly NAME` up to and including its first plan."""
    args = build_parser().parse_args(["fly", name, "--out", str(out), "--json"])

    def stop_after_plan(e: Event, state: MissionState) -> None:
        if e.kind == "plan":
            raise FirstPlanSeen("stopped after the first plan")

    fly(args, stop_after_plan)
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    assert "plan" in kinds, kinds
    return events[: kinds.index("plan") + 1]


def model_text(path: str | None) -> str | None:
    return Path(path).read_text(encoding="utf-8") if path else None


@pytest.mark.parametrize("name", SCENARIOS, ids=lambda s: Path(s).stem)
def test_plan_shows_the_first_plan_fly_flies(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["plan", name, "--json", "--out", str(tmp_path / "plan")])
    planned = json.loads(capsys.readouterr().out)
    assert code == (0 if planned["reachable"] else 3)

    events = first_flight_plan(name, tmp_path / "fly")
    flown = events[-1]
    discovered = next(e for e in events if e["kind"] == "discovered")

    # A key one side leaves null is not a disagreement about the plan (today a plain
    # plan's event leaves probability null where `plan --json` says 1.0: issue 12 point 4).
    compared = [k for k in SAME if planned.get(k) is not None and flown.get(k) is not None]
    assert {"reachable", "path", "start", "goal"} <= set(compared)
    assert {k: planned[k] for k in compared} == {k: flown[k] for k in compared}
    assert model_text(planned["model_file"]) == model_text(flown["model_file"])
    assert planned["world"] == discovered["world"]


def test_the_lamp_case_plans_over_the_merged_wall(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The case the issue names, against a BFS written here on the world fly discovers.

    Fly's world: boxes a and b merged into one wall over grid x 5..7, y 1..9, z 0..4;
    the lamp (not a TemplateCube) left out; the ground at z 0. The gap at y 5 is closed,
    so the fewest moves go over the wall at z 5: 19, where the two boxes and the lamp as
    given would allow 15 through the gap.
    """
    code = main(["plan", str(LAMP), "--json", "--out", str(tmp_path)])
    planned = json.loads(capsys.readouterr().out)
    assert code == 0
    assert planned["world"]["objects"] == [
        "TemplateCube_Rounded_a+TemplateCube_Rounded_b",
        "ground",
    ]

    def blocked(p: tuple[int, int, int]) -> bool:
        x, y, z = p
        return z == 0 or (5 <= x <= 7 and 1 <= y <= 9 and z <= 4)

    assert planned["world"]["blocked"] == sum(
        blocked((x, y, z)) for x in range(14) for y in range(10) for z in range(6)
    )
    assert planned["length"] == bfs((1, 5, 1), (12, 5, 1), (14, 10, 6), blocked) == 19
    path = [tuple(p) for p in planned["path"]]
    assert not any(blocked(p) for p in path)
    steps = zip(path, path[1:], strict=False)
    assert all(sum(abs(a - b) for a, b in zip(p, q, strict=True)) == 1 for p, q in steps)


def bfs(start: tuple[int, int, int], goal: tuple[int, int, int], shape: tuple[int, int, int],
        blocked: Any) -> int | None:  # fmt: skip
    """Fewest unit moves between free grid points (the oracle)."""
    seen, frontier, n = {start}, [start], 0
    while frontier:
        if goal in frontier:
            return n
        nxt = []
        for p in frontier:
            for axis in range(3):
                for d in (-1, 1):
                    q = tuple(c + d if i == axis else c for i, c in enumerate(p))
                    inside = all(0 <= c < s for c, s in zip(q, shape, strict=True))
                    if inside and q not in seen and not blocked(q):
                        seen.add(q)
                        nxt.append(q)
        frontier, n = nxt, n + 1
    return None
