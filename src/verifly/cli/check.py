"""`verifly check SCENARIO`: validate a scenario before anything connects or arms.

Reads and validates the scenario (every problem listed with its line), estimates the
model's size against `planning.max_states`, and reports the grid, start, goal and
obstacles (`verifly.api.check`). Exit 0 when the scenario is usable, 2 otherwise.

`--cross-check` also solves the scenario's model with Storm's sound value iteration,
Storm's exact (rational) mode and PRISM where it runs (`verifly.crosscheck`), and
reports each value and the largest difference; exit 4 (engine) when they disagree
beyond the sound method's stated precision.
"""

from __future__ import annotations

import argparse
import json

from verifly import api
from verifly.cli import options
from verifly.errors import ExitCode
from verifly.options import max_states


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="validate a scenario file")
    options.add_scenario(p, "demo")
    p.add_argument(
        "--max-states", type=max_states, default=None, help="override planning.max_states"
    )
    options.add_json(p, "the check")
    p.add_argument(
        "--cross-check",
        action="store_true",
        help="solve the model with Storm sound, Storm exact and PRISM (if present); "
        "report each value and the largest difference",
    )
    p.set_defaults(run=run)


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.12g}"


def run(args: argparse.Namespace) -> int:
    report = api.check(
        args.scenario, max_states=args.max_states, cross_check=getattr(args, "cross_check", False)
    )
    summary = report.to_dict()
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
