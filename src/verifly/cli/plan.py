"""`verifly plan SCENARIO`: the fastest path to the goal, proved by a model checker.

Every section of the scenario applies (battery, cost areas, other drones, wind), through
`verifly.api.plan`; without them it is the plain fewest-moves plan. The plan is the result
object: `--json` prints its `to_json()`, its `to_dict()` (the keys of
`verifly/data/plan.schema.json`, the same for every kind of plan) plus the scenario, the
run folder, why that engine and the world (`Plan.run`); the human output is written from
the same dict, so the two cannot drift apart. Each run gets its own folder (default
`runs/plan-<timestamp>`) with the model, its properties and `plan.json`; an existing
non-empty folder is never written into, a fresh subfolder is made instead.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable

from verifly import api
from verifly.cli import options
from verifly.errors import ExitCode
from verifly.jsondata import JsonObject
from verifly.model import ENCODINGS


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
    options.add_airsim(
        p,
        "read the obstacles from a running AirSim or `verifly sim`, as `verifly fly "
        "--airsim` does (default: the built-in simulator's scene of the scenario)",
    )
    options.add_discovery(p)
    options.add_json(p, "the plan")
    p.set_defaults(run=run)
    return p


def _point(p: Iterable[object]) -> str:  # a point as the JSON holds it
    return "(" + ", ".join(f"{c:g}" if isinstance(c, float) else str(c) for c in p) + ")"


def render_text(d: JsonObject) -> str:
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
    """Plan (`verifly.api.plan`), print; exit 0 (path), 3 (unreachable, reason on stderr)."""
    result = api.plan(
        args.scenario,
        engine=args.engine,
        prism=args.prism,
        encoding=args.encoding,
        airsim=args.airsim,
        discovery=args.discovery,
        out=args.out,
    )
    d = result.to_dict(run=True)
    if args.json:
        sys.stdout.write(result.to_json() + "\n")
    else:
        print(render_text(d))
    if not result.reachable:
        reason_text = d.get("message") or "no path to the goal"
        print(f"verifly plan: goal unreachable: {reason_text}", file=sys.stderr)
        return int(ExitCode.UNREACHABLE)
    return int(ExitCode.OK)
