"""`verifly plan SCENARIO`: the fastest path to the goal, proved by a model checker.

Every section of the scenario applies (battery, cost areas, other drones, wind), through
`planning.plan`; without them it is the plain fewest-moves plan. The plan is the result
object: `--json` prints its `to_dict()` (the keys of `verifly/data/plan.schema.json`,
the same for every kind of plan) plus the scenario, the run folder and why that engine;
the human output is written from the same dict, so the two cannot drift apart. Each run gets its own folder (default `runs/plan-<timestamp>`) with
the model, its properties and `plan.json`; an existing non-empty folder is never
written into, a fresh subfolder is made instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from verifly.cli import options
from verifly.cli.options import writable_folder
from verifly.controller.client import client_factory
from verifly.controller.discovery import SOURCES
from verifly.controller.world_build import world_for, world_summary
from verifly.engines.resolve import mission_needs, resolve_engine
from verifly.errors import ExitCode, InputError
from verifly.model import ENCODINGS
from verifly.planning import Mission, plan
from verifly.scenario import load_scenario
from verifly.scenarios import resolve


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `plan` subcommand."""
    p = subparsers.add_parser(
        "plan",
        help="plan a path to the goal by model checking",
        description="Plan the fastest path from start to goal in SCENARIO's world, with "
        "the scenario's battery, cost areas and other drones. Exit 0 when a path exists, "
        "3 when the goal is unreachable (or out of reach on the battery), 2 on bad input.",
    )
    options.add_scenario(p, "demo")
    options.add_engine(p)
    p.add_argument(
        "--encoding",
        choices=("auto", *ENCODINGS, "explicit"),
        help="model encoding (default: the scenario's planning.encoding, auto: explicit "
        "for Storm on plain worlds, lean otherwise)",
    )
    options.add_out(p, "run folder (default runs/plan-TIME)")
    p.add_argument(
        "--airsim",
        type=options.address,
        metavar="HOST:PORT",
        help="read the obstacles from a running AirSim or `verifly sim`, as `verifly fly "
        "--airsim` does (default: the built-in simulator's scene of the scenario)",
    )
    p.add_argument(
        "--discovery",
        choices=SOURCES,
        help="where obstacles come from (default: the scenario's fly.discovery)",
    )
    options.add_json(p, "the plan")
    p.set_defaults(run=run)
    return p


def _fresh(base: Path, name: str) -> Path:
    writable_folder(base, "--out")
    for n in range(1000):
        candidate = base / (name if n == 0 else f"{name}-{n}")
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise InputError(f"{base}: could not make a fresh run folder named {name}")


def run_folder(out: Path | None) -> Path:
    """A folder to write into that holds no user file."""
    name = "plan-" + time.strftime("%Y%m%d-%H%M%S")
    if out is None:
        return _fresh(Path.cwd() / "runs", name)
    if not any(writable_folder(out, "--out").iterdir()):
        return out  # new or empty: nothing of the user's to overwrite
    return _fresh(out, name)


def _point(p: Iterable[object]) -> str:  # a point as the JSON holds it
    return "(" + ", ".join(f"{c:g}" if isinstance(c, float) else str(c) for c in p) + ")"


def render_text(d: dict[str, Any]) -> str:
    """Human output, from the same dict `--json` prints."""
    t = d["timings"]
    if d["reachable"] and d["moves"] is None:
        head = f"{d['scenario']}: policy found (its likeliest run does not reach the goal)"
    elif d["reachable"]:
        head = f"{d['scenario']}: path found, {d['moves']} moves"
        waits = sum(d["waits"] or [])
        if waits:
            head += f" and {waits} wait steps ({d['time_steps']} steps)"
        if d.get("battery_left") is not None:
            head += f", battery left {d['battery_left']}"
    elif d.get("battery_limited"):
        head = f"{d['scenario']}: goal out of reach on the battery"
    else:
        head = f"{d['scenario']}: goal unreachable"
    lines = [
        head,
        f"  from {_point(d['start'])} to {_point(d['goal'])} (grid points)",
        f"  engine {d['engine_reason']}, {d['encoding']} encoding; {d['precision'] or 'no check run'}",
        f"  objective: {d['objective']}",
        f"  model {d['model_file']}: {d['states']:,} states, {d['transitions']:,} transitions",
        f"  time: build {t['build']:.2f} s, check {t['check']:.2f} s, total {t['total']:.2f} s",
    ]
    if d["message"]:
        lines.append(f"  note: {d['message']}")
    prob, moves = d.get("probability"), d.get("expected_moves")
    if d["reachable"] and prob is not None and prob < 1.0:
        more = f", expected time steps {moves:.4g}" if moves is not None else ""
        lines.insert(2, f"  probability of reaching the goal safely {prob:.6g}{more}")
    if d.get("features"):
        lines.insert(2, "  with " + ", ".join(d["features"]))
    if d["reachable"]:
        waits = d.get("waits") or [0] * len(d["path"])
        lines.append(
            "  path: "
            + " ".join(
                _point(p) + (f"+{w}" if w else "") for p, w in zip(d["path"], waits, strict=False)
            )
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Plan, write the run folder, print; exit 0 (path), 3 (unreachable, reason on stderr)."""
    scenario = load_scenario(resolve(args.scenario))
    settings = scenario.planning
    encoding = args.encoding or settings.encoding
    engine, reason = resolve_engine(
        args.engine,
        settings.engine,
        prism_path=args.prism or settings.prism_path,
        needs=mission_needs(Mission.from_scenario(scenario), encoding),
    )
    folder = run_folder(args.out)
    # The world `verifly fly` plans its first path in (controller.world_build).
    if args.airsim is None:
        world = world_for(scenario, args.discovery, out_dir=folder)
    else:
        with client_factory(*args.airsim, rpc_timeout=scenario.fly.rpc_timeout)() as client:
            client.ping()
            world = world_for(scenario, args.discovery, client=client, out_dir=folder)
    result = plan(
        world,
        Mission.from_scenario(scenario),
        engine,
        encoding=encoding,
        workdir=folder,
        timeout=settings.timeout,
    )
    d = result.to_dict()
    d.update(scenario=scenario.name, out=str(folder), engine_reason=reason)
    d.update(world=world_summary(world))
    (folder / "plan.json").write_text(json.dumps(d, indent=2) + "\n", encoding="utf-8")
    if args.json:
        sys.stdout.write(json.dumps(d) + "\n")
    else:
        print(render_text(d))
    if not result.reachable:
        reason_text = d.get("message") or "no path to the goal"
        print(f"verifly plan: goal unreachable: {reason_text}", file=sys.stderr)
        return int(ExitCode.UNREACHABLE)
    return int(ExitCode.OK)
