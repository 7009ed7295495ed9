"""`verifly fly SCENARIO`: fly the mission, re-planning when the world changes.

Without `--airsim` the built-in simulator runs in this process with the scenario's
scene (on a free loopback port, at the scenario's `sim.clock_speed`); with
`--airsim HOST:PORT` the controller connects to a running AirSim or `verifly sim` and
discovers the scene from it. Progress is shown live (rich on a terminal, one plain line
per event otherwise); the report folder (events, trajectory, models, figure) is printed
at the end. Exit 0 at the goal; otherwise the `ExitCode` of what ended the mission, with
a one-line reason on stderr. `--fault-engine SPEC` wraps the resolved engine in
`verifly.testing.faulty.from_spec`, to watch the engine failsafes by hand. The mission
itself is `verifly.api.fly`: this module is its flags, its progress lines and its output.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import TextIO

from verifly import api
from verifly.cli import options
from verifly.cli.signals import StopSignals
from verifly.controller import MissionResult
from verifly.controller.state import Event, MissionState
from verifly.errors import ExitCode
from verifly.options import duration


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `fly` subcommand."""
    p = subparsers.add_parser(
        "fly",
        help="fly a mission on model-checked paths, re-planning as the world changes",
        description="Discover the obstacles, plan a path by model checking, fly it and "
        "re-check it whenever the scene changes. Exit 0 at the goal, 6 on a collision, "
        "3 when no path exists, 5 when the simulator is lost, 4 on an engine failure.",
    )
    options.add_scenario(p, "demo_fly")
    options.add_airsim(
        p,
        "fly in a running AirSim or `verifly sim` (default: the built-in simulator, in-process)",
    )
    options.add_engine(p)
    options.add_out(p, "report folder (default runs/fly-TIME)")
    p.add_argument(
        "--write-objects",
        type=Path,
        metavar="FILE",
        help="write the discovered obstacles in the seed's object-file format",
    )
    options.add_discovery(p)
    options.add_clock_speed(
        p,
        "simulated seconds per wall second (default: the scenario's sim.clock_speed "
        "in-process, 1 with --airsim)",
    )
    p.add_argument(
        "--hold-timeout",
        type=duration,
        default=60.0,
        metavar="S",
        help="give up when no path exists for S simulated seconds (default 60)",
    )
    p.add_argument(
        "--sync",
        action="store_true",
        help="run the three loops in turn on one thread (the deterministic twin)",
    )
    p.add_argument(
        "--gust-seed",
        type=int,
        metavar="N",
        help="inject the [wind] model's drifts into the moves, seeded (see verifly.testing.gusts)",
    )
    p.add_argument(
        "--fault-engine",
        metavar="SPEC",
        help="wrap the engine in a fault injector, e.g. 'fail_after=3,recover_after=6,slow=0.5' "
        "(keys: fail_after, recover_after, fail_rate, slow, no_scheduler_rate, seed, kinds; "
        "see verifly.testing.faulty); the report's fault_engine.json says what it did",
    )
    p.add_argument(
        "--fault-sim-speed",
        type=float,
        metavar="FRACTION",
        help="built-in simulator only: run it at this fraction (0..1] of its clock speed",
    )
    options.add_json(p)
    p.set_defaults(run=run)
    return p


# -- progress ---------------------------------------------------------------------------


def _goal_distance(state: MissionState) -> float | None:
    tel = state.telemetry
    if tel is None:
        return None
    goal = state.world.unreal_to_ned(state.world.goal)
    return math.dist(tel.position, goal)


def describe(e: Event) -> str | None:
    """One human line for an event, or None for events too frequent to list."""
    d = e.data
    k = e.kind
    if k == "connect":
        return (
            f"connected to {d['host']}:{d['port']} ({d['discovery']} discovery, "
            f"safety margin {d['margin_cm']:g} cm)"
        )
    if k == "discovered":
        return f"discovered {d['count']} obstacle(s): " + ", ".join(o["name"] for o in d["objects"])
    if k == "plan":
        t = d["timings"]["total"]
        if not d["reachable"]:
            return f"no path from {tuple(d['start'])} to {tuple(d['goal'])} ({t:.2f} s)"
        return (
            f"first plan: {d['length']} moves, {d['states']:,} states, {t:.2f} s in {d['engine']}"
        )
    if k == "takeoff":
        return "take-off"
    if k == "world":
        return f"world: {d['name']} {d['action']}"
    if k == "blocked":
        return f"path blocked at {tuple(d['first_blocked'] or ())}: stopping at {tuple(d['at'])}"
    if k == "check":
        verdict = "still possible" if d["ok"] else f"blocked at point {d['blocked_at']}"
        return (
            f"check ({d['points']} points from {tuple(d['start'])}): {verdict}, "
            f"{d['timings']['total']:.2f} s"
        )
    if k == "replan":
        return (
            f"replan {d['path_id']}: {d['length']} moves from {tuple(d['start'])}, "
            f"{d['timings']['total']:.2f} s"
        )
    if k == "hold":
        return f"holding at {tuple(d['start'])}: {d['message']}"
    if k in (
        "resume",
        "preempt",
        "guard",
        "collision",
        "arrival",
        "landed",
        "stale_plan",
        "disagreement",
        "threads_left",
        "shutdown_failed",
    ):
        rest = {a: b for a, b in d.items() if a not in ("timings",)}
        return f"{k} {json.dumps(rest)}" if rest else k
    if k == "stop":
        return f"stop: {d['reason']}" + (f" ({d['message']})" if d["message"] else "")
    return None


Progress = Callable[[Event, MissionState], None]  # what `fly` calls with every event


class PlainProgress:
    """One line per event (and every fifth step) for logs and pipes."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream

    def __call__(self, e: Event, state: MissionState) -> None:
        text = describe(e)
        if e.kind == "step" and (e.data["index"] % 5 == 0 or e.data["index"] == e.data["of"]):
            dist = _goal_distance(state)
            text = f"step {e.data['index']}/{e.data['of']} at {tuple(e.data['point'])}" + (
                f", {dist:.1f} m to goal" if dist is not None else ""
            )
        if text:
            sim = f"{e.sim_t:7.1f}" if e.sim_t is not None else "      -"
            print(f"[sim {sim} s] {text}", file=self.stream, flush=True)


class LiveProgress:
    """A rich live panel: step, replans, distance to goal, and the latest events."""

    def __init__(self, scenario_name: str) -> None:
        from rich.console import Console
        from rich.live import Live

        self.console = Console(stderr=True)
        self.live = Live(console=self.console, refresh_per_second=10, transient=False)
        self.lines: list[str] = []
        self.scenario_name = scenario_name
        self.status = "starting"
        self.step = "-"

    def __enter__(self) -> LiveProgress:
        self.live.__enter__()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.live.__exit__(exc_type, exc, tb)

    def __call__(self, e: Event, state: MissionState) -> None:
        from rich.panel import Panel
        from rich.table import Table

        if e.kind == "step":
            self.step = f"{e.data['index']}/{e.data['of']} (path {e.data['path_id']})"
            self.status = "flying"
        elif e.kind in ("blocked", "hold"):
            self.status = "[yellow]holding: path blocked, re-planning"
        elif e.kind in ("replan", "resume"):
            self.status = "flying"
        elif e.kind == "stop":
            self.status = (
                "[green]goal reached" if e.data["reason"] == "goal" else f"[red]{e.data['reason']}"
            )
        text = describe(e)
        if text:
            sim = f"{e.sim_t:6.1f}" if e.sim_t is not None else "     -"
            self.lines = (self.lines + [f"[dim]{sim} s[/dim] {text}"])[-10:]
        dist = _goal_distance(state)
        table = Table.grid(padding=(0, 2))
        table.add_row("status", self.status)
        table.add_row("step", self.step)
        table.add_row("replans", str(state.replans))
        table.add_row("to goal", f"{dist:.1f} m" if dist is not None else "-")
        sim_now = state.clock.sim_now()
        table.add_row("sim time", f"{sim_now:.1f} s" if sim_now is not None else "-")
        table.add_row("", "")
        for line in self.lines:
            table.add_row("", line)
        self.live.update(Panel(table, title=f"verifly fly {self.scenario_name}"))


# -- the command ------------------------------------------------------------------------


def fly(args: argparse.Namespace, progress: Progress | None = None) -> MissionResult:
    """Run the mission `args` describe (`verifly.api.fly`); the report is written."""
    return api.fly(
        args.scenario,
        airsim=args.airsim,
        engine=args.engine,
        prism=args.prism,
        out=args.out,
        write_objects=args.write_objects,
        discovery=args.discovery,
        clock_speed=args.clock_speed,
        hold_timeout=args.hold_timeout,
        sync=args.sync,
        gust_seed=getattr(args, "gust_seed", None),
        fault_engine=getattr(args, "fault_engine", None),
        fault_sim_speed=getattr(args, "fault_sim_speed", None),
        on_event=progress,
    )


def audit_line(result: MissionResult) -> str:
    """The audit in one line: what the flight measured against the whole scene."""
    a = result.audit or {}
    parts = ["audit: " + ("UNSAFE" if a.get("unsafe") else "safe")]
    if result.min_clearance_m is not None:
        parts.append(
            f"clearance {result.min_clearance_m:.2f} m to {result.min_clearance_object} "
            f"(radius {a.get('radius_m', 0.0):.2f} m)"
        )
    if result.min_separation_m is not None:
        parts.append(
            f"separation {result.min_separation_m:.2f} m to {result.min_separation_vehicle}"
        )
    if result.max_tracking_error_m is not None and result.tracking_tolerance_m is not None:
        over = " EXCEEDED" if a.get("tracking_exceeded") else ""
        parts.append(
            f"tracking {result.max_tracking_error_m * 100:.1f} cm (tolerance "
            f"{result.tracking_tolerance_m * 100:.0f} cm){over}"
        )
    return ", ".join(parts)


def run(args: argparse.Namespace) -> int:
    """Fly, show progress, print where the report is; exit with the mission's code.

    Once the mission has stopped (goal, collision, Ctrl-C, ...) a stop signal no longer
    interrupts: the vehicle is hovered and released and the report written, then the
    command exits 130 (see `cli.signals`).
    """
    stops: StopSignals | None = getattr(args, "stop_signals", None)
    interactive = sys.stderr.isatty() and not args.json
    with contextlib.ExitStack() as stack:
        if interactive:
            scenario_name = Path(args.scenario).stem
            shown: Progress | None = stack.enter_context(LiveProgress(scenario_name))
        else:
            shown = None if args.json else PlainProgress(sys.stderr)

        def progress(e: Event, state: MissionState) -> None:
            if stops is not None:
                stops.defer_while(lambda: state.stopped)
            if shown is not None:
                shown(e, state)

        result = fly(args, progress)
    late = stops is not None and stops.received and result.outcome != "interrupted"
    if args.json:
        sys.stdout.write(json.dumps(result.to_dict()) + "\n")
    else:
        sim = f"{result.sim_time:.1f} s simulated, " if result.sim_time is not None else ""
        clear = (
            f", closest approach {result.min_clearance_m:.2f} m"
            if result.min_clearance_m is not None
            else ""
        )
        print(
            f"verifly fly: {result.outcome}: {result.steps} moves, {result.replans} "
            f"replan(s), {sim}{result.wall_time:.1f} s wall{clear}"
        )
        if result.audit is not None:
            print(f"verifly fly: {audit_line(result)}")
        if result.time_ratio is not None:
            print(
                f"verifly fly: mission {result.mission_time_s:.1f} s simulated, average "
                f"{result.average_speed:.2f} m/s, minimum-time bound "
                f"{result.min_time_bound_s:.1f} s ({result.time_ratio:.2f}x)"
            )
        print(f"verifly fly: report in {result.out_dir} (figure {result.files.get('figure', '-')})")
    if stops is not None and stops.received and (late or result.outcome == "interrupted"):
        when = " while finishing" if late else ""
        print(
            f"verifly fly: interrupted by {stops.name}{when}; the report is complete",
            file=sys.stderr,
        )
        return int(ExitCode.INTERRUPTED)
    if result.exit_code != 0:
        print(f"verifly fly: error: {result.message or result.outcome}", file=sys.stderr)
    return result.exit_code
