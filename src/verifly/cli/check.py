"""`verifly check SCENARIO`: validate a scenario before anything connects or arms.

Reads and validates the scenario (every problem listed with its line), estimates the
model's size against `planning.max_states`, and reports the grid, start, goal and
obstacles. Exit 0 when the scenario is usable, 2 otherwise.

`--cross-check` also solves the scenario's model with Storm's sound value iteration,
Storm's exact (rational) mode and PRISM where it runs (`verifly.crosscheck`), and
reports each value and the largest difference; exit 4 (engine) when they disagree
beyond the sound method's stated precision.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from verifly import scenarios
from verifly.cli import options
from verifly.controller.world_build import discover_world, world_summary
from verifly.errors import ExitCode
from verifly.scenario import Scenario, load_scenario
from verifly.world import World


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="validate a scenario file")
    options.add_scenario(p, "demo")
    p.add_argument(
        "--max-states", type=options.max_states, default=None, help="override planning.max_states"
    )
    options.add_json(p, "the check")
    p.add_argument(
        "--cross-check",
        action="store_true",
        help="solve the model with Storm sound, Storm exact and PRISM (if present); "
        "report each value and the largest difference",
    )
    p.set_defaults(run=run)


def check_scenario(
    path: str, max_states: int | None = None, *, cross_check: bool = False
) -> dict[str, Any]:
    """Validate a scenario and summarise what verifly would plan on."""
    scenario = load_scenario(scenarios.resolve(path), max_states=max_states)
    found = discover_world(scenario)  # the world `verifly plan` and `verifly fly` plan in
    world = found.world
    free = int(world.grid.size - world.blocked.sum())
    summary: dict[str, Any] = {
        "scenario": scenario.source,
        "grid": list(world.shape),
        "grid_points": world.grid.size,
        "free_points": free,
        "start": list(world.start_index),
        "goal": list(world.goal_index),
        "objects": len(found.boxes),
        "events": len(scenario.events),
        "vehicles": [v.name for v in scenario.vehicles],
        "world": world_summary(world),
        "model": _model_lines(scenario, world),
    }
    if cross_check:
        from verifly.crosscheck import cross_check as run_cross_check

        summary["cross_check"] = run_cross_check(scenario).to_dict()
    return summary


def _model_lines(scenario: Scenario, world: World) -> list[str]:
    """What the model contains, one line per feature, then the objective."""
    from verifly.model.composition import Composition
    from verifly.planning import Mission

    if Mission.from_scenario(scenario).empty:
        return ["objective: the fewest moves (no battery, cost areas, other drones or wind)"]
    return list(Composition.from_scenario(scenario).describe(world))


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.12g}"


def run(args: argparse.Namespace) -> int:
    summary = check_scenario(
        args.scenario, args.max_states, cross_check=getattr(args, "cross_check", False)
    )
    xc = summary.get("cross_check")
    code = int(ExitCode.OK) if xc is None or xc["agree"] else int(ExitCode.ENGINE)
    if args.json:
        print(json.dumps(summary))
        return code
    g = summary["grid"]
    print(
        f"{summary['scenario']}: ok; grid {g[0]} x {g[1]} x {g[2]} "
        f"({summary['free_points']:,} of {summary['grid_points']:,} points free), "
        f"start {tuple(summary['start'])}, goal {tuple(summary['goal'])}, "
        f"{summary['objects']} objects, {summary['events']} events"
    )
    for line in summary["model"]:
        print(f"  {line}")
    if xc is not None:
        print(f"cross-check of {xc['objective']} ({xc['states']:,} states):")
        for m in xc["methods"]:
            took = f" in {m['seconds']:.2f} s" if m["value"] is not None else ""
            exact = f" = {m['exact']}" if m["exact"] else ""
            print(f"  {m['method']:12} {_fmt(m['value'])}{exact}{took} ({m['note']})")
        verdict = "agree" if xc["agree"] else "DISAGREE"
        print(
            f"  largest difference {_fmt(xc['largest_difference'])} "
            f"(tolerance {xc['tolerance']:g}): {verdict}"
        )
    return code
