"""`verifly sweep SCENARIO`: many missions on Dask, the guarantee tested against them.

Bad input (`--seeds`, `--vary`, the scenario) fails with exit 2 before any cluster or
task starts. Then the tasks run on an embedded LocalCluster (or `--scheduler`), rows
go into `OUT/results/` as they finish, a progress bar shows the running success rate,
and `OUT/summary.json`, `summary.txt` and `figure.png` hold the verdict. Exit 0 when the
flights agree with the guarantee, 7 when a one-sided exact binomial test refutes it
(alpha 0.01), 5 when the scheduler cannot be reached, 130 on Ctrl-C (the table stays
valid; `--resume` finishes it), 1 when tasks were lost.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import TYPE_CHECKING, Any

from verifly import api
from verifly.cli import options
from verifly.errors import ExitCode
from verifly.jsondata import JsonObject

if TYPE_CHECKING:
    from verifly.sweep import SweepRun


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `sweep` subcommand."""
    p = subparsers.add_parser(
        "sweep",
        help="fly a mission over many seeds and parameters on Dask; test the guarantee",
        description="Run one mission (plan, fly in the built-in simulator, report) per seed "
        "and --vary combination on Dask, and test the flights' success rate against the "
        "certified probability. Exit 0 agree, 7 refuted, 2 bad input, 5 no scheduler, "
        "130 interrupted.",
    )
    options.add_scenario(p, "wind")
    p.add_argument("--seeds", default="0:20", metavar="A:B", help="seeds A..B-1 (default 0:20)")
    p.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="a scenario key and its values, e.g. wind.success=0.8,0.9 (repeatable: "
        "every combination)",
    )
    p.add_argument("--plan-only", action="store_true", help="plan each task, do not fly")
    p.add_argument(
        "--gusts",
        choices=("model", "physics"),
        default="model",
        help="model: inject the planning model's drifts (tests verifly); physics: the "
        "simulator's [sim.wind] (tests the grid abstraction). Default model",
    )
    p.add_argument("--workers", type=int, metavar="N", help="local workers (default: one per core)")
    p.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler instead"
    )
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="give up on --scheduler after S seconds (default 10)",
    )
    options.add_clock_speed(
        p,
        "simulated seconds per wall second between commands (hovers, waits) and for "
        "scenarios with [[events]], which fly paced (default: the scenario's sim.clock_speed)",
    )
    options.add_out(p, "sweep folder (default runs/sweep-TIME)")
    p.add_argument("--resume", action="store_true", help="run only the tasks missing in --out")
    p.add_argument(
        "--keep-flights",
        action="store_true",
        help="keep every flight's report folder (OUT/flights/KEY), figure off",
    )
    p.add_argument(
        "--fault-drift-success",
        type=float,
        metavar="P",
        help="fault injection: the flights' gusts succeed with P, not the plan's "
        "wind.success (a deliberately wrong model, to see the sweep refute it)",
    )
    options.add_json(p, "the summary")
    p.set_defaults(run=run)
    return p


class _Bar:
    """A rich progress bar with the running success rate (or plain lines off a tty).

    It starts with the first row, which brings the sweep's size (`SweepRun.total`).
    """

    def __init__(self, live: bool) -> None:
        self.live = live
        self.progress: Any = None
        self.last_line = 0.0

    def _start(self, total: int) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            TextColumn("sweep"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            transient=False,
        )
        self.progress.__enter__()
        self.task = self.progress.add_task("sweep", total=total, completed=0, rate="")

    def __enter__(self) -> _Bar:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.__exit__(*exc)

    def __call__(self, row: JsonObject, run: SweepRun) -> None:
        rate = (
            f"success {run.successes}/{run.rows_so_far} = {run.rate:.3f}"
            if run.rate is not None
            else ""
        )
        done = run.skipped + run.done
        if self.live and self.progress is None:
            self._start(run.total)
        if self.progress is not None:
            self.progress.update(self.task, completed=done, rate=rate)
        elif time.monotonic() - self.last_line > 2.0 or done == run.total:
            self.last_line = time.monotonic()
            print(f"verifly sweep: {done}/{run.total} {rate}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Validate, run on Dask, judge (`verifly.api.sweep`); the exit code is the verdict."""
    from verifly.sweep import render_text  # scipy and pyarrow: only when a sweep runs

    live = sys.stderr.isatty() and not args.json
    with _Bar(live) as bar:
        result = api.sweep(
            args.scenario,
            seeds=args.seeds,
            vary=args.vary,
            plan_only=args.plan_only,
            gusts=args.gusts,
            workers=args.workers,
            scheduler=args.scheduler,
            connect_timeout=args.connect_timeout,
            clock_speed=args.clock_speed,
            out=args.out,
            resume=args.resume,
            keep_flights=args.keep_flights,
            fault_drift_success=args.fault_drift_success,
            on_row=bar,
        )
    summary, out = result.summary, result.out
    if args.json:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        print(render_text(summary))
    if result.run.interrupted:
        print(
            f"verifly sweep: interrupted: {summary['rows']} of {summary['tasks']} tasks in the "
            f"table; `verifly sweep ... --out {out} --resume` runs the rest",
            file=sys.stderr,
        )
        return int(ExitCode.INTERRUPTED)
    if summary["refuted"]:
        failed = sorted({s for v in summary["variants"] if v["refuted"] for s in v["failed_seeds"]})
        print(
            "verifly sweep: error: guarantee refuted by simulation; failed seeds: "
            + ", ".join(map(str, failed)),
            file=sys.stderr,
        )
        return int(ExitCode.REFUTED)
    if summary["missing"]:
        print(
            f"verifly sweep: error: {summary['missing']} task(s) have no row "
            f"(lost: {', '.join(summary['lost'][:5])}); --resume runs them",
            file=sys.stderr,
        )
        return int(ExitCode.FAILURE)
    return int(ExitCode.OK)
