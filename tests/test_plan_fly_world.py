"""`verifly plan S` shows exactly the first plan `verifly fly S` flies.

For every bundled scenario, and for a test scenario where the two could disagree (two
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
import socket
from pathlib import Path
from typing import Any

import pytest

from verifly.cli.fly import fly
from verifly.cli.main import build_parser, main
from verifly.controller.state import Event, MissionState
from verifly.errors import VeriflyError
from verifly.scenario import load_scenario
from verifly.scenarios import bundled_names
from verifly.sim import Scene, Simulator
from verifly.simclient import client_factory
from verifly.worldbuild import discover_world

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


def first_flight_plan(name: str, out: Path, *flags: str) -> list[dict[str, Any]]:
    """The events of `verifly fly NAME` up to and including its first plan."""
    args = build_parser().parse_args(["fly", name, "--out", str(out), "--json", *flags])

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


def plan_json(capsys: pytest.CaptureFixture[str], name: str, out: Path, *flags: str) -> Any:
    code = main(["plan", name, "--json", "--out", str(out), *flags])
    planned = json.loads(capsys.readouterr().out)
    assert code == (0 if planned["reachable"] else 3)
    return planned


def assert_same_first_plan(planned: dict[str, Any], events: list[dict[str, Any]]) -> None:
    flown = events[-1]
    discovered = next(e for e in events if e["kind"] == "discovered")

    # A key one side leaves null is not a disagreement about the plan (a plain plan's
    # event leaves probability null where `plan --json` says 1.0).
    compared = [k for k in SAME if planned.get(k) is not None and flown.get(k) is not None]
    assert {"reachable", "path", "start", "goal"} <= set(compared)
    assert {k: planned[k] for k in compared} == {k: flown[k] for k in compared}
    assert model_text(planned["model_file"]) == model_text(flown["model_file"])
    assert planned["world"] == discovered["world"]


@pytest.mark.parametrize("name", SCENARIOS, ids=lambda s: Path(s).stem)
def test_plan_shows_the_first_plan_fly_flies(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    planned = plan_json(capsys, name, tmp_path / "plan")
    assert_same_first_plan(planned, first_flight_plan(name, tmp_path / "fly"))
    assert main(["check", name, "--json"]) == 0
    checked = json.loads(capsys.readouterr().out)
    assert checked["world"] == planned["world"]
    assert checked["free_points"] == checked["grid_points"] - planned["world"]["blocked"]


@pytest.mark.parametrize("source", ["voxel", "file"])
def test_other_sources_plan_as_fly_does(
    source: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Voxels and the object file know no name filter: the lamp is an obstacle."""
    planned = plan_json(capsys, str(LAMP), tmp_path / "plan", "--discovery", source)
    assert (tmp_path / "plan" / "voxels.binvox").is_file() == (source == "voxel")
    events = first_flight_plan(str(LAMP), tmp_path / "fly", "--discovery", source)
    assert_same_first_plan(planned, events)
    scene = plan_json(capsys, str(LAMP), tmp_path / "scene")
    assert planned["world"]["blocked"] > scene["world"]["blocked"]  # the lamp


def test_plan_airsim_reads_the_running_simulator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`plan --airsim` plans in the scene it connects to, as `fly --airsim` does.

    The running simulator's scene is not the scenario's: its lamp is named like a cube,
    so there it is an obstacle; `plan` without `--airsim` does not see it.
    """
    text = LAMP.read_text(encoding="utf-8").replace('"Lamp_1"', '"Cube_lamp"')
    other = tmp_path / "other.toml"
    other.write_text(text, encoding="utf-8")
    with Simulator(Scene.from_scenario(load_scenario(other)), port=0) as sim:
        address = f"127.0.0.1:{sim.port}"
        planned = plan_json(capsys, str(LAMP), tmp_path / "plan", "--airsim", address)
        events = first_flight_plan(str(LAMP), tmp_path / "fly", "--airsim", address)
    assert_same_first_plan(planned, events)
    assert any("Cube_lamp" in n for n in planned["world"]["objects"])  # merged with a, b
    built_in = plan_json(capsys, str(LAMP), tmp_path / "built-in")
    assert built_in["world"]["fingerprint"] != planned["world"]["fingerprint"]
    assert built_in["world"]["blocked"] < planned["world"]["blocked"]


@pytest.mark.parametrize("source", ["scene", "voxel"])
def test_built_in_scene_reads_what_the_simulator_serves(source: str, tmp_path: Path) -> None:
    """The in-process scene `plan` reads gives the boxes fly reads over loopback, to the bit."""
    sc = load_scenario(LAMP)
    sim = Simulator(Scene.from_scenario(sc), port=0, out_dir=tmp_path / "sim")
    with sim, client_factory("127.0.0.1", sim.port)() as client:
        served = discover_world(sc, source, client=client, out_dir=tmp_path / "sim")
    local = discover_world(sc, source, out_dir=tmp_path / "local")
    assert local.boxes == served.boxes and local.first_reading == served.first_reading
    assert local.boxes  # something was read
    assert local.world.fingerprint() == served.world.fingerprint()


def test_plan_airsim_nobody_listening_is_exit_5(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["plan", "demo", "--airsim", f"127.0.0.1:{port}", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 5
    assert len(err) == 1 and err[0].startswith("verifly plan: error:"), err


def test_the_lamp_case_plans_over_the_merged_wall(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The lamp scenario, against a BFS written here on the world fly discovers.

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
