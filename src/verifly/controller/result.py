"""`MissionResult`: how a mission ended, what it flew, and where its report is.

Made once, after the loops have stopped, from what they recorded (`run_reader.py` reads it
back); the flight strategy says how the plan was flown (`FlightStrategy.summary`). Also
written as `summary.json` beside the trajectory and the figure.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from verifly.controller.audit import (
    Audit,
    audit_flight,
    certified_paths,
    listed_objects,
    read_simulator_record,
    telemetry_record,
)
from verifly.controller.figure import draw_figure
from verifly.controller.flight import flight_figures
from verifly.controller.run_reader import (
    MissionPicture,
    Sample,
    picture_from_events,
    story_from_events,
    write_trajectory,
)
from verifly.discovery import tracking_tolerance_cm
from verifly.errors import ExitCode
from verifly.jsondata import JsonObject
from verifly.simclient import NS

if TYPE_CHECKING:
    from verifly.controller.checker import Checker
    from verifly.controller.context import MissionContext
    from verifly.controller.pilot import Pilot
    from verifly.controller.state import MissionState
    from verifly.scenario import Scenario

log = logging.getLogger("verifly.controller")

EXIT_CODES = {
    "goal": ExitCode.OK,
    "collision": ExitCode.COLLISION,
    "unreachable": ExitCode.UNREACHABLE,
    "timeout": ExitCode.FAILURE,
    "connection": ExitCode.SIMULATOR,
    "engine": ExitCode.ENGINE,
    "interrupted": ExitCode.INTERRUPTED,
    "error": ExitCode.FAILURE,
    "unsafe": ExitCode.UNSAFE,
}

MAIN_VEHICLE = "SimpleFlight"


@dataclass
class MissionResult:
    """How a mission ended and where its report is."""

    outcome: str
    message: str
    exit_code: int
    out_dir: str
    replans: int = 0
    steps: int = 0
    checks: int = 0
    plans: int = 0
    holds: int = 0
    events: int = 0
    world_changes: int = 0
    sim_time: float | None = None  # simulated seconds from take-off to the end
    wall_time: float = 0.0
    # The audit (controller/audit.py): measured from the trajectory against the whole scene.
    min_clearance_m: float | None = None
    min_clearance_object: str | None = None
    min_clearance_t: float | None = None  # simulated s since take-off
    min_separation_m: float | None = None
    min_separation_vehicle: str | None = None
    min_separation_t: float | None = None
    max_tracking_error_m: float | None = None
    max_tracking_error_t: float | None = None
    tracking_tolerance_m: float | None = None
    audit: JsonObject | None = None
    world_version: int = 0  # how many changes the world saw (discovery included)
    objects: list[str] = field(default_factory=list)  # obstacle names at the end
    threads_left: list[str] = field(default_factory=list)
    files: dict[str, str] = field(default_factory=dict)
    # How the plan was flown and what it promised.
    mode: str = "path"  # path | timed | policy
    step_duration: float | None = None  # simulated seconds per time step
    time_steps: int = 0  # steps flown, moves and waits alike
    waits: int = 0  # steps hovered (the plan's waits, holds)
    battery_capacity: int | None = None
    battery_left: int | None = None  # on arrival (or at the end): capacity - time steps
    probability: float | None = None  # the first plan's guaranteed probability
    expected_moves: float | None = None
    # The first plan, as `verifly plan --json` prints it (its policy rows left out).
    plan: JsonObject | None = None
    drifts: int = 0  # injected gusts that moved the drone to a neighbour
    off_policy: int = 0  # times the drone was where the policy had no move
    # How fast it flew, against the fastest its flown path allows.
    mission_time_s: float | None = None  # simulated s from take-off to arrival
    average_speed: float | None = None  # m/s along the flown trajectory
    min_time_bound_s: float | None = None  # rest-to-rest straight segments at the limits
    time_ratio: float | None = None  # mission time / bound

    @property
    def ok(self) -> bool:
        return self.outcome == "goal"

    @property
    def report_dir(self) -> Path:
        """The report folder (`out_dir` as a path): events, trajectory, models, figure."""
        return Path(self.out_dir)

    @property
    def summary(self) -> JsonObject:
        """The report's summary.json, read back: the keys of `to_dict()`."""
        text = (self.report_dir / "summary.json").read_text(encoding="utf-8")
        doc: JsonObject = json.loads(text)
        return doc

    def to_dict(self) -> JsonObject:
        return asdict(self)


def write_result(
    scenario: Scenario,
    state: MissionState,
    checker: Checker | None,
    pilot: Pilot | None,
    out: Path,
    threads_left: list[str],
    error_code: int | None,
    *,
    trajectory_from_sim: bool = False,
    figure: bool = True,
) -> MissionResult:
    """The `MissionResult` of a finished mission; writes the trajectory, figure, summary."""
    reason = state.stop_reason or "error"
    code = error_code if error_code is not None else int(EXIT_CODES[reason])
    events = [e.to_dict() for e in state.events]
    with state.cond:
        flown = _Flown(
            samples=list(state.samples),
            objects=sorted(state.world.names.values()),
            world_version=state.world.version,
        )
    files = _write_trajectory_files(out, flown.samples, trajectory_from_sim)
    pic = picture_from_events(events)
    ctx = pilot.ctx if pilot is not None else None
    audit = audit_mission(
        scenario, state, events, flown.samples, out if trajectory_from_sim else None,
        ctx.strategy.name if ctx is not None else "path",
    )  # fmt: skip
    reason, code = _judge_audit(state, audit, reason, code)
    events = [e.to_dict() for e in state.events]  # now with the audit's
    result = _mission_result(
        state, events, flown, audit, reason, code, checker, ctx, out, threads_left, files
    )
    if ctx is not None:
        result = _with_speed(result, scenario, state, events, flown.samples, ctx)
    if figure:
        try:
            story = story_from_events(events)
            files["figure"] = str(
                _draw(scenario, state, result, pic, story, flown.samples, ctx, out)
            )
        except Exception as exc:  # a failed figure must not hide the mission's outcome
            log.exception("figure failed")
            files["figure_error"] = f"{type(exc).__name__}: {exc}"
    (out / "summary.json").write_text(
        json.dumps(result.to_dict(), indent=2) + "\n", encoding="utf-8"
    )
    files["summary"] = str(out / "summary.json")
    return result


@dataclass(frozen=True)
class _Flown:
    """What the mission's state held when it ended, read once under its lock."""

    samples: list[Sample]
    objects: list[str]
    world_version: int


def _write_trajectory_files(
    out: Path, samples: list[Sample], trajectory_from_sim: bool
) -> dict[str, str]:
    """The controller's telemetry on disk; the report's files so far, by role.

    It is trajectory.jsonl, unless the simulator writes that itself: then telemetry.jsonl.
    """
    files: dict[str, str] = {"events": str(out / "events.jsonl")}
    tel_name = "telemetry.jsonl" if trajectory_from_sim else "trajectory.jsonl"
    files["telemetry" if trajectory_from_sim else "trajectory"] = str(
        write_trajectory(out / tel_name, samples)
    )
    if trajectory_from_sim:
        files["trajectory"] = str(out / "trajectory.jsonl")
    files["models"] = str(out / "models")
    return files


def _judge_audit(state: MissionState, audit: Audit, reason: str, code: int) -> tuple[str, int]:
    """Record the audit; an unsafe flight that claimed success ends as "unsafe"."""
    if audit.unsafe and reason not in ("collision",):
        state.emit("unsafe", reasons=audit.reasons)
        if reason in ("goal", "error") or code == 0:
            reason, code = "unsafe", int(ExitCode.UNSAFE)
    if audit.tracking_exceeded:
        state.emit(
            "tracking", error_m=audit.max_tracking_error_m, at_t=audit.max_tracking_error_t,
            tolerance_m=audit.tracking_tolerance_m,
            note="the drone strayed from its certified segments by more than the tolerance",
        )  # fmt: skip
    state.emit("audit", **audit.to_dict())
    return reason, code


def _mission_result(
    state: MissionState,
    events: list[JsonObject],
    flown: _Flown,
    audit: Audit,
    reason: str,
    code: int,
    checker: Checker | None,
    ctx: MissionContext | None,
    out: Path,
    threads_left: list[str],
    files: dict[str, str],
) -> MissionResult:
    """The result's figures, from the final event log, the audit and the loops' counts."""
    first = next((e for e in events if e["kind"] == "plan"), {})
    cap = ctx.battery_capacity if ctx is not None else None
    gusts = getattr(ctx.pilot_factory, "gusts", None) if ctx is not None else None
    zero_ns = state.clock.zero_ns
    samples = flown.samples
    sim_time = samples[-1][0] - zero_ns / NS if samples and zero_ns is not None else None
    message = state.stop_message
    if reason == "unsafe":
        message = f"unsafe: {'; '.join(audit.reasons)} (the simulator flagged no collision)"
    return MissionResult(
        outcome=reason,
        message=message,
        exit_code=code,
        out_dir=str(out),
        replans=state.replans,
        steps=state.steps_flown,
        checks=checker.checks if checker else 0,
        plans=1 + (checker.plans if checker else 0),
        holds=sum(1 for e in events if e["kind"] == "hold"),
        events=len(events),
        world_changes=sum(1 for e in events if e["kind"] == "world"),
        sim_time=sim_time,
        wall_time=state.clock.wall(),
        min_clearance_m=audit.min_clearance_m,
        min_clearance_object=audit.min_clearance_object,
        min_clearance_t=audit.min_clearance_t,
        min_separation_m=audit.min_separation_m,
        min_separation_vehicle=audit.min_separation_vehicle,
        min_separation_t=audit.min_separation_t,
        max_tracking_error_m=audit.max_tracking_error_m,
        max_tracking_error_t=audit.max_tracking_error_t,
        tracking_tolerance_m=audit.tracking_tolerance_m,
        audit=audit.to_dict(),
        world_version=flown.world_version,
        objects=flown.objects,
        threads_left=threads_left,
        files=files,
        **(ctx.strategy.summary(state, ctx) if ctx is not None else {}),
        waits=state.waits_flown,
        battery_capacity=cap,
        battery_left=None if cap is None else cap - state.time_step,
        probability=first.get("probability"),
        expected_moves=first.get("expected_moves"),
        plan=first.get("plan"),
        drifts=len(gusts.drifts) if gusts is not None else 0,
        off_policy=sum(1 for e in events if e["kind"] == "off_policy"),
    )


def _with_speed(
    result: MissionResult,
    scenario: Scenario,
    state: MissionState,
    events: list[JsonObject],
    samples: list[Sample],
    ctx: MissionContext,
) -> MissionResult:
    """`result` with the flight's time and speed against the minimum-time bound."""
    zero_ns = state.clock.zero_ns
    speed = flight_figures(
        events, samples,
        None if zero_ns is None else zero_ns / NS, state.world.grid_to_ned,
        min(ctx.velocity, scenario.sim.max_speed), ctx.max_acceleration,
    )  # fmt: skip
    return replace(
        result,
        mission_time_s=speed["mission_time_s"],
        average_speed=speed["average_speed"],
        min_time_bound_s=speed["min_time_bound_s"],
        time_ratio=speed["time_ratio"],
    )


def _draw(
    scenario: Scenario,
    state: MissionState,
    result: MissionResult,
    pic: MissionPicture,
    story: list[str],
    samples: list[Sample],
    ctx: MissionContext | None,
    out: Path,
) -> Path:
    """figure.png, titled with the outcome, the flight's figures and what happened."""
    zero_ns = state.clock.zero_ns
    title, sub = _figure_titles(scenario, state, result)
    return draw_figure(
        out / "figure.png",
        title=title,
        subtitle=sub,
        origin_cm=scenario.origin,
        upper_cm=scenario.upper,
        start_cm=scenario.start,
        goal_cm=scenario.goal,
        alpha_cm=scenario.discretization_factor,
        picture=pic,
        samples=samples,
        story=story,
        zero_s=None if zero_ns is None else zero_ns / NS,
        velocity=ctx.velocity if ctx is not None else None,
    )


def _figure_titles(
    scenario: Scenario, state: MissionState, result: MissionResult
) -> tuple[str, str]:
    """The figure's title (outcome, replans, moves) and subtitle (times, clearance)."""
    reason, sim_time, clearance = result.outcome, result.sim_time, result.min_clearance_m
    outcome = {"goal": "goal reached", "collision": "COLLISION", "unsafe": "UNSAFE"}.get(
        reason, reason
    )
    title = (
        f"verifly fly {scenario.name}: {outcome}, {state.replans} "
        f"replan{'s' if state.replans != 1 else ''}, {state.steps_flown} moves"
    )
    sub = (
        f"{scenario.description or ''}  |  flight {sim_time:.1f} s simulated"
        if sim_time is not None
        else scenario.description or ""
    )
    if clearance is not None:
        sub += f", closest approach to an obstacle {clearance:.2f} m"
    if result.time_ratio is not None:
        sub += (
            f"\nmission {result.mission_time_s:.1f} s, average {result.average_speed:.2f}"
            f" m/s, minimum-time bound {result.min_time_bound_s:.1f} s"
            f" ({result.time_ratio:.2f}x)"
        )
    return title, sub


def audit_mission(
    scenario: Scenario,
    state: MissionState,
    events: list[JsonObject],
    samples: list[Sample],
    sim_folder: Path | None,
    mode: str,
) -> Audit:
    """The flight's audit (`controller.audit`) from what this mission recorded.

    With the built-in simulator (`sim_folder`) it reads the simulator's own trajectory
    and scene record; otherwise the controller's readings and the scene it listed.
    """
    zero_ns = state.clock.zero_ns
    world = state.world
    if sim_folder is not None and (sim_folder / "trajectory.jsonl").exists():
        record = read_simulator_record(sim_folder / "trajectory.jsonl")
    else:
        record = telemetry_record(
            MAIN_VEHICLE, samples, listed_objects(events, world.unreal_to_ned, zero_ns)
        )
    takeoff = next((e for e in events if e["kind"] == "takeoff"), {})
    held_ns = takeoff.get("held_ns", zero_ns)  # tracking counts from the first move
    stop = next((e for e in reversed(events) if e["kind"] == "stop"), None)
    end_ns = None
    if stop is not None and stop.get("sim_ns") is not None:
        end_ns = (zero_ns or 0) + int(stop["sim_ns"])
    lattice = None
    if mode in ("policy", "composed"):
        alpha_m = world.grid.alpha / 100.0
        origin = np.asarray(world.unreal_to_ned(world.grid.origin))
        sign = np.array([1.0, 1.0, -1.0])  # NED z is down, the grid's z is up

        def to_grid(p: np.ndarray) -> np.ndarray:
            grid: np.ndarray = (p - origin) * sign / alpha_m  # numpy's operators return Any
            return grid

        lattice = (to_grid, alpha_m)
    return audit_flight(
        record,
        main=MAIN_VEHICLE,
        radius=scenario.sim.drone_radius / 100.0,
        tolerance=tracking_tolerance_cm(scenario) / 100.0,
        zero_ns=zero_ns,
        start_ns=held_ns,
        end_ns=end_ns,
        certified=certified_paths(events, world.grid_to_ned, zero_ns),
        lattice=lattice,
    )
