"""`run_mission`: discover the world, plan, fly with three loops, report.

The order of a mission (seed 8.4): connect; discover the obstacles (scene objects, voxel
grid or the scenario's object file); plan the first path with the basic model; pick the
flight strategy from that plan (`strategies.strategy_for`, once); start the watcher,
checker and pilot (`watcher`, `checker`, `pilot`) over one `MissionState`; wait, on the
calling thread, for the first stop reason (goal, collision, no path for `hold_timeout`,
`mission_timeout`, a lost connection, an engine failure, Ctrl-C), showing every event to
`on_event` as it comes; then shut down: preempt any move, join every thread, land at the
goal (or where the battery failsafe ended the mission) or hover elsewhere, release API
control, and write the report folder:

    events.jsonl        every event, one JSON object per line (see `state.Event`)
    trajectory.jsonl    the flown trajectory (the simulator's own record when it runs
                        in-process, else the controller's telemetry; same format)
    telemetry.jsonl     the controller's telemetry (only when trajectory.jsonl is the
                        simulator's)
    models/NNN-KIND/    every PRISM model and properties file the engine was given
    figure.png          the mission in one picture
    summary.json        the `MissionResult`

Issue-5 scenarios (battery, cost areas, other drones, wind) are planned with
`mission.plan_mission` and flown on the mission's clock (`timing`): a `MissionPlan` by
the "timed" strategy, step by step with its waits; a `PolicyPlan` by the "policy" one,
from wherever the drone actually is (`strategies/`). Other drones are flown by one `traffic.Traffic` loop each
(`fly_others`, built-in simulator only); `gust_seed` injects the wind model's drifts.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from verifly.controller.checker import Checker
from verifly.controller.client import NS, ClientFactory, to_ns
from verifly.controller.context import MissionContext
from verifly.controller.discovery import (
    GROUND_NAME,
    SceneSource,
    VoxelSource,
    file_boxes,
    ground_box,
    mission_margin,
    mission_world,
    populate,
)
from verifly.controller.failsafe import Failsafe
from verifly.controller.flight import flight_figures
from verifly.controller.loop import Loop, reason_for
from verifly.controller.pilot import Pilot
from verifly.controller.report import (
    draw_figure,
    min_clearance,
    picture_from_events,
    story_from_events,
    write_trajectory,
)
from verifly.controller.state import Event, EventLog, MissionClock, MissionState
from verifly.controller.strategies import strategy_for
from verifly.controller.sync import run_sync
from verifly.controller.timing import default_step_duration
from verifly.controller.traffic import Traffic
from verifly.controller.watcher import Watcher
from verifly.errors import ExitCode, VeriflyError
from verifly.mission import MissionFeatures, plan_mission
from verifly.objectfile import write_object_file
from verifly.planner import plan_path
from verifly.testing.gusts import Gusts, gusty_factory

if TYPE_CHECKING:
    from verifly.engines.base import Engine
    from verifly.scenario import Scenario

log = logging.getLogger("verifly.controller")

REACTION_WALL = 0.01  # wall s a re-check's calls take (braking horizon, issue 16)

EXIT_CODES = {
    "goal": ExitCode.OK,
    "collision": ExitCode.COLLISION,
    "unreachable": ExitCode.UNREACHABLE,
    "timeout": ExitCode.FAILURE,
    "connection": ExitCode.SIMULATOR,
    "engine": ExitCode.ENGINE,
    "interrupted": ExitCode.INTERRUPTED,
    "error": ExitCode.FAILURE,
}


@dataclass(frozen=True)
class MissionOptions:
    """How to run a mission; `None` means the scenario's `[fly]` setting."""

    clock_speed: float = 1.0  # simulated seconds per wall second (the simulator's)
    discovery: str | None = None  # scene | voxel | file
    velocity: float | None = None
    poll_interval: float | None = None  # simulated seconds
    mission_timeout: float | None = None  # simulated seconds
    rpc_timeout: float | None = None  # wall seconds
    hold_timeout: float = 60.0  # simulated seconds without a path before giving up
    write_objects: Path | None = None
    threaded: bool = True  # False: the synchronous twin, all loops on this thread
    takeoff: bool = True
    land: bool = True
    trajectory_from_sim: bool = False  # the simulator writes trajectory.jsonl itself
    voxel_res: float | None = None
    figure: bool = True
    join_timeout: float = 10.0  # wall seconds per thread at shutdown
    failsafe: bool = True  # the [failsafe] section's failsafes (controller.failsafe)
    ground: bool = True  # grid layers below the start are ground (see discovery.ground_box)
    step_duration: float | None = None  # simulated s per time step (default: [fly] or computed)
    fly_others: bool = True  # fly the scenario's other drones (built-in simulator only)
    traffic_seed: int = 0  # the probabilistic drones' random moves
    gust_seed: int | None = None  # inject the [wind] model's drifts into the pilot's moves
    segments: bool = True  # plain paths as straight segments (False: one grid move at a time)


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
    min_clearance_m: float | None = None
    world_version: int = 0  # how many changes the world saw (discovery included)
    objects: list[str] = field(default_factory=list)  # obstacle names at the end
    threads_left: list[str] = field(default_factory=list)
    files: dict[str, str] = field(default_factory=dict)
    # Issue 5: how the plan was flown and what it promised.
    mode: str = "path"  # path | timed | policy
    step_duration: float | None = None  # simulated seconds per time step
    time_steps: int = 0  # steps flown, moves and waits alike
    waits: int = 0  # steps hovered (the plan's waits, holds)
    battery_capacity: int | None = None
    battery_left: int | None = None  # on arrival (or at the end): capacity - time steps
    probability: float | None = None  # the first plan's guaranteed probability
    expected_moves: float | None = None
    drifts: int = 0  # injected gusts that moved the drone to a neighbour
    off_policy: int = 0  # times the drone was where the policy had no move
    # Issue 16: how fast it flew, against the fastest its flown path allows.
    mission_time_s: float | None = None  # simulated s from take-off to arrival
    average_speed: float | None = None  # m/s along the flown trajectory
    min_time_bound_s: float | None = None  # rest-to-rest straight segments at the limits
    time_ratio: float | None = None  # mission time / bound

    @property
    def ok(self) -> bool:
        return self.outcome == "goal"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _discover(
    scenario: Scenario, source_name: str, client: Any, out_dir: Path, voxel_res: float | None
) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """(watcher source, initial boxes for the world, the source's first reading)."""
    if source_name == "scene":
        src: Any = SceneSource(scenario)
        boxes = src.read(client)
        return src, boxes, boxes
    if source_name == "voxel":
        src = VoxelSource(scenario, out_dir / "voxels.binvox", voxel_res)
        boxes = src.read(client)
        return src, boxes, boxes
    if source_name == "file":
        # The file describes the static world; the scene is still watched for changes,
        # counted from its first reading (those objects are what the file stands for).
        src = SceneSource(scenario)
        return src, file_boxes(scenario), src.read(client)
    raise VeriflyError(f"unknown discovery source {source_name!r} (scene, voxel or file)")


def step_duration(scenario: Scenario, opts: MissionOptions, velocity: float) -> float:
    """The option, else the scenario's `[fly] step_duration`, else one grid move's time."""
    if opts.step_duration is not None:
        return float(opts.step_duration)
    if scenario.fly.step_duration is not None:
        return float(scenario.fly.step_duration)
    s = scenario.sim
    spacing = scenario.discretization_factor / 100.0
    return default_step_duration(
        spacing, velocity, s.max_speed, s.max_acceleration, opts.clock_speed
    )


def run_mission(
    scenario: Scenario,
    *,
    client_factory: ClientFactory,
    engine: Engine,
    out_dir: Path,
    options: MissionOptions | None = None,
    on_event: Callable[[Event, MissionState], None] | None = None,
) -> MissionResult:
    """Fly `scenario`'s mission against the simulator `client_factory` connects to.

    Never raises for a mission that fails (collision, no path, lost link, engine error,
    Ctrl-C): the `MissionResult` says how it ended and which exit code that means. The
    report folder is written in every case.
    """
    opts = options or MissionOptions()
    fly = scenario.fly
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    clock = MissionClock(opts.clock_speed)
    state = MissionState(
        mission_world(scenario), (), clock=clock, log=EventLog(out / "events.jsonl")
    )
    rpc_timeout = opts.rpc_timeout if opts.rpc_timeout is not None else fly.rpc_timeout
    mission_timeout = (
        opts.mission_timeout if opts.mission_timeout is not None else fly.mission_timeout
    )
    source_name = opts.discovery or fly.discovery
    loops: list[Loop] = []
    threads: list[threading.Thread] = []
    seen = 0
    client = None
    error_code: int | None = None

    def show_new() -> None:
        nonlocal seen
        with state.cond:
            new = state.events[seen:]
            seen = len(state.events)
        if on_event is not None:
            for e in new:
                on_event(e, state)

    try:
        client = client_factory()
        client.ping()
        tel = client.telemetry()
        state.record_telemetry(tel)
        state.emit(
            "connect",
            host=client.host,
            port=client.port,
            sim_stamp=tel.sim_time,
            scenario=scenario.name,
            clock_speed=opts.clock_speed,
            margin_cm=mission_margin(scenario),
            discovery=source_name,
        )
        source, boxes, first_reading = _discover(scenario, source_name, client, out, opts.voxel_res)
        with state.cond:
            ids = populate(state.world, boxes)
            ground = ground_box(scenario) if opts.ground else None
            if ground is not None:
                state.world.add_object(ground, name=GROUND_NAME)
            state.world_version = state.checked_version = state.world.version
        if ground is not None:
            state.emit(
                "ground",
                below_z=state.world.grid.nearest_index(scenario.start)[2],
                note="grid layers below the start are the ground: not flown to",
            )
        state.emit(
            "discovered",
            source=source_name,
            count=len(boxes),
            objects=[{"name": n, "min": list(b.min), "max": list(b.max)} for n, b in boxes.items()],
            skipped=list(getattr(source, "skipped", [])),
        )
        if opts.write_objects is not None:
            written = write_object_file(opts.write_objects, boxes.values())
            state.emit("objects_written", file=str(written), count=len(boxes))
        show_new()

        ctx = MissionContext(
            state=state,
            engine=engine,
            factory=client_factory,
            out_dir=out,
            velocity=opts.velocity or fly.velocity,
            poll_interval=opts.poll_interval or fly.poll_interval,
            hold_timeout=opts.hold_timeout,
            rpc_timeout=rpc_timeout,
            engine_timeout=scenario.planning.timeout,
            encoding=scenario.planning.encoding,
            collision_stamp=tel.collision_stamp,
            source=source,
            known=dict(first_reading),
            ids=ids,
            takeoff=opts.takeoff,
        )
        if opts.failsafe:
            ctx.failsafe = Failsafe(
                state, scenario.failsafe, client_factory, hold_timeout=opts.hold_timeout
            )
        features = MissionFeatures.from_scenario(scenario)
        ctx.features = features
        ctx.battery_capacity = scenario.battery.capacity if scenario.battery else None
        ctx.step_duration = step_duration(scenario, opts, ctx.velocity)
        ctx.max_acceleration = scenario.sim.max_acceleration
        ctx.segments = opts.segments and opts.threaded
        # A re-check's latency: 0.1 s simulated, plus about 10 ms of wall time for its
        # calls, which a fast clock stretches into more flight.
        ctx.reaction = 0.1 + REACTION_WALL * opts.clock_speed
        if opts.gust_seed is not None and scenario.wind is not None:
            gusts = Gusts(state.world, scenario.wind, opts.gust_seed)
            ctx.pilot_factory = gusty_factory(
                client.host, client.port, gusts, rpc_timeout=client.rpc_timeout
            )
        t_plan = clock.wall()
        if features.empty:
            plan: Any = plan_path(
                state.world.copy(),
                engine=engine,
                encoding=ctx.encoding,
                workdir=ctx.model_dir("plan"),
                timeout=ctx.engine_timeout,
            )
        else:
            plan = plan_mission(
                state.world.copy(),
                features,
                engine=engine,
                encoding=ctx.encoding,
                workdir=ctx.model_dir("plan"),
                timeout=ctx.engine_timeout,
            )
        ctx.plan_wall = clock.wall() - t_plan
        # The one choice of how to fly: every loop asks the strategy, never the plan's kind.
        ctx.strategy = strategy_for(plan)
        if ctx.failsafe is not None:
            ctx.failsafe.strategy = ctx.strategy
        state.emit(
            "plan",
            reachable=plan.reachable,
            length=plan.length,
            path=[list(p) for p in plan.path],
            start=list(plan.start),
            goal=list(plan.goal),
            engine=plan.engine,
            states=plan.states,
            timings=dict(plan.timings),
            model_file=plan.model_file,
            message=plan.message,
            mode=ctx.mode,
            features=list(features.names),
            step_duration=ctx.step_duration,
            **ctx.strategy.figures(plan),
        )
        show_new()
        if not plan.reachable:
            state.stop(
                "unreachable", plan.message or f"no path from {plan.start} to the goal {plan.goal}"
            )
        else:
            with state.cond:
                state.path, state.blocked = tuple(plan.path) or (plan.start,), False
                state.plan = plan
            if ctx.failsafe is not None:
                ctx.failsafe.admit_first(plan)  # raises for an untrusted plan
            watcher, checker, pilot = Watcher(ctx), Checker(ctx), Pilot(ctx)
            loops = [watcher, checker, pilot]
            if opts.fly_others and ctx.strategy.clocked:
                loops += [
                    Traffic(ctx, d, seed=opts.traffic_seed + i)
                    for i, d in enumerate(scenario.other_drones)
                ]
            # The mission's time-out is simulated time, read from the simulator's stamps:
            # a slow simulator gets longer in wall time, a paused one holds the mission.
            with state.cond:
                deadline = (clock.sim_ns() or 0) + to_ns(mission_timeout)

            def timed_out() -> bool:
                with state.cond:
                    return clock.reached(deadline)

            if opts.threaded:
                threads = [
                    threading.Thread(target=lp.run, name=f"verifly-{lp.name}", daemon=True)
                    for lp in loops
                ]
                for t in threads:
                    t.start()
                while True:
                    with state.cond:
                        state.cond.wait_for(
                            lambda: state.stopped or len(state.events) > seen,
                            timeout=min(0.5, clock.wall_until(deadline)),
                        )
                        done = state.stopped
                    show_new()
                    if done:
                        break
                    if timed_out():
                        state.stop(
                            "timeout",
                            f"mission did not end within {mission_timeout:g} s (simulated)",
                        )
            else:

                def on_round() -> None:
                    show_new()
                    if timed_out():
                        state.stop(
                            "timeout",
                            f"mission did not end within {mission_timeout:g} s (simulated)",
                        )

                run_sync(loops, state, on_round)
    except KeyboardInterrupt:
        state.stop("interrupted", "interrupted by the user (Ctrl-C)")
    except VeriflyError as exc:
        if state.stop(reason_for(exc), str(exc)) and reason_for(exc) == "error":
            error_code = int(exc.exit_code)  # e.g. bad input found after connecting
    finally:
        if not state.stopped:
            state.stop("error", "the mission ended without a reason")
        threads_left = _shutdown(state, client, loops, threads, opts)
        show_new()
    result = _report(scenario, state, loops, out, opts, threads_left, error_code)
    state.close()
    return result


def _shutdown(
    state: MissionState,
    client: Any,
    loops: list[Loop],
    threads: list[threading.Thread],
    opts: MissionOptions,
) -> list[str]:
    """Preempt, join, land or hover, release control. Returns threads that did not end."""
    pilot = next((lp for lp in loops if isinstance(lp, Pilot)), None)
    flying = pilot is not None and pilot.took_off
    if client is not None and flying and any(t.is_alive() for t in threads):
        with contextlib.suppress(VeriflyError):
            client.cancel()  # a pilot waiting on a move gets its answer now
    left = []
    for t in threads:
        t.join(opts.join_timeout)
        if t.is_alive():
            left.append(t.name)
    if left:
        state.emit("threads_left", names=left)
    if client is not None and flying:
        try:
            fs = pilot.ctx.failsafe if pilot is not None else None
            battery = fs is not None and fs.wants_land  # the battery failsafe lands here
            if (state.stop_reason == "goal" or battery) and opts.land:
                client.land(timeout=state.clock.wall_for(60.0) + client.rpc_timeout)
                state.emit("landed", **({"failsafe": "battery"} if battery else {}))
            else:
                client.hover(timeout=state.clock.wall_for(10.0) + client.rpc_timeout)
                state.emit("hovering")
            client.enable_api(False)
            state.emit("released")
        except VeriflyError as exc:
            state.emit("shutdown_failed", message=str(exc))
    if client is not None:
        client.close()
    return left


def _report(
    scenario: Scenario,
    state: MissionState,
    loops: list[Loop],
    out: Path,
    opts: MissionOptions,
    threads_left: list[str],
    error_code: int | None,
) -> MissionResult:
    reason = state.stop_reason or "error"
    code = error_code if error_code is not None else int(EXIT_CODES[reason])
    events = [e.to_dict() for e in state.events]
    files: dict[str, str] = {"events": str(out / "events.jsonl")}
    tel_name = "telemetry.jsonl" if opts.trajectory_from_sim else "trajectory.jsonl"
    with state.cond:
        samples = list(state.samples)
        objects = sorted(state.world.names.values())
        world_version = state.world.version
    files["telemetry" if opts.trajectory_from_sim else "trajectory"] = str(
        write_trajectory(out / tel_name, samples)
    )
    if opts.trajectory_from_sim:
        files["trajectory"] = str(out / "trajectory.jsonl")
    files["models"] = str(out / "models")
    pic = picture_from_events(events)
    clearance = min_clearance(samples, pic.obstacles, scenario.start)
    checker = next((lp for lp in loops if isinstance(lp, Checker)), None)
    pilot = next((lp for lp in loops if isinstance(lp, Pilot)), None)
    ctx = pilot.ctx if pilot is not None else None
    first = next((e for e in events if e["kind"] == "plan"), {})
    cap = ctx.battery_capacity if ctx is not None else None
    gusts = getattr(ctx.pilot_factory, "gusts", None) if ctx is not None else None
    zero_ns = state.clock.zero_ns
    sim_time = samples[-1][0] - zero_ns / NS if samples and zero_ns is not None else None
    result = MissionResult(
        outcome=reason,
        message=state.stop_message,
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
        min_clearance_m=clearance,
        world_version=world_version,
        objects=objects,
        threads_left=threads_left,
        files=files,
        **(ctx.strategy.summary(state, ctx) if ctx is not None else {}),
        waits=state.waits_flown,
        battery_capacity=cap,
        battery_left=None if cap is None else cap - state.time_step,
        probability=first.get("probability"),
        expected_moves=first.get("expected_moves"),
        drifts=len(gusts.drifts) if gusts is not None else 0,
        off_policy=sum(1 for e in events if e["kind"] == "off_policy"),
    )
    if ctx is not None:
        speed = flight_figures(
            events, samples, None if zero_ns is None else zero_ns / NS,
            state.world.grid_to_ned, min(ctx.velocity, scenario.sim.max_speed),
            ctx.max_acceleration,
        )  # fmt: skip
        result = replace(
            result,
            mission_time_s=speed["mission_time_s"],
            average_speed=speed["average_speed"],
            min_time_bound_s=speed["min_time_bound_s"],
            time_ratio=speed["time_ratio"],
        )
    if opts.figure:
        try:
            outcome = {"goal": "goal reached", "collision": "COLLISION"}.get(reason, reason)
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
            files["figure"] = str(
                draw_figure(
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
                    story=story_from_events(events),
                    zero_s=None if zero_ns is None else zero_ns / NS,
                    velocity=ctx.velocity if ctx is not None else None,
                )
            )
        except Exception as exc:  # a failed figure must not hide the mission's outcome
            log.exception("figure failed")
            files["figure_error"] = f"{type(exc).__name__}: {exc}"
    (out / "summary.json").write_text(
        json.dumps(result.to_dict(), indent=2) + "\n", encoding="utf-8"
    )
    files["summary"] = str(out / "summary.json")
    return result
