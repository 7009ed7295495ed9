"""`run_mission`: discover the world, plan, fly with three loops, report.

The order of a mission (as the seed's main had it): connect; discover the obstacles
(scene objects, voxel grid or the scenario's object file); plan the first path with the
basic model; pick the flight strategy from that plan (`strategies.strategy_for`, once);
start the watcher, checker and pilot (`watcher`, `checker`, `pilot`) over one
`MissionState`; wait, on the calling thread, for the first stop reason (goal, collision,
no path for `hold_timeout`, `mission_timeout`, a lost connection, an engine failure,
Ctrl-C), showing every event to `on_event` as it comes; then shut down: preempt any
move, join every thread, land at the goal (or where the battery failsafe ended the
mission) or hover elsewhere, release API control, and write the report folder:

    events.jsonl        every event, one JSON object per line (see `state.Event`)
    trajectory.jsonl    the flown trajectory (the simulator's own record when it runs
                        in-process, else the controller's telemetry; same format)
    telemetry.jsonl     the controller's telemetry (only when trajectory.jsonl is the
                        simulator's)
    models/NNN-KIND/    every PRISM model and properties file the engine was given
    figure.png          the mission in one picture
    summary.json        the `MissionResult`

Mission scenarios (battery, cost areas, other drones, wind) are planned with
`planning.plan` and flown on the mission's clock (`timing`): a `SchedulePlan` by the
"timed" strategy, step by step with its waits; a `PolicyPlan` by the "policy" one, from
wherever the drone actually is (`strategies/`). Other drones are flown by one `traffic.Traffic` loop each
(`fly_others`, built-in simulator only); `gust_seed` injects the wind model's drifts.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from verifly import planning
from verifly.controller.checker import Checker
from verifly.controller.context import MissionContext
from verifly.controller.failsafe import Failsafe
from verifly.controller.loop import Loop, reason_for
from verifly.controller.pilot import Pilot
from verifly.controller.result import MissionResult, write_result
from verifly.controller.state import Event, EventLog, MissionClock, MissionState
from verifly.controller.strategies import strategy_for
from verifly.controller.sync import run_sync
from verifly.controller.timing import default_step_duration
from verifly.controller.traffic import Traffic
from verifly.controller.watcher import Watcher
from verifly.discovery import (
    box_dicts,
    mission_margin,
    mission_world,
    scene_listing,
)
from verifly.errors import VeriflyError
from verifly.objectfile import write_object_file
from verifly.simclient import ClientFactory, to_ns
from verifly.worldbuild import discover_world, world_summary

if TYPE_CHECKING:
    from verifly.engines.base import Engine
    from verifly.scenario import Scenario

log = logging.getLogger("verifly.controller")

REACTION_WALL = 0.01  # wall s a re-check's calls take (braking horizon)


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
        client.connect()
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
        found = discover_world(  # the one world construction `verifly plan` uses too
            scenario, source_name, client=client, out_dir=out, voxel_res=opts.voxel_res,
            ground=opts.ground,
        )  # fmt: skip
        with state.cond:
            state.world = found.world
            state.world_version = state.checked_version = state.world.version
        source, boxes, ids = found.watcher, found.boxes, found.ids
        if found.ground is not None:
            state.emit(
                "ground",
                below_z=state.world.grid.nearest_index(scenario.start)[2],
                note="grid layers below the start are the ground: not flown to",
            )
        state.emit(
            "discovered",
            source=source_name,
            count=len(boxes),
            objects=box_dicts(boxes),
            skipped=found.skipped,
            world=world_summary(state.world),
        )
        names: set[str] | None = None
        if not opts.trajectory_from_sim:
            # The audit's scene: the built-in simulator records its own; AirSim is asked.
            names = set(client.list_objects(".*"))
            listed = scene_listing(client, scenario.start, sorted(names))
            state.emit("scene", action="listed", objects=box_dicts(listed))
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
            known=found.first_reading,
            ids=ids,
            takeoff=opts.takeoff,
            scene_names=names,
        )
        if opts.failsafe:
            ctx.failsafe = Failsafe(
                state, scenario.failsafe, client_factory, hold_timeout=opts.hold_timeout
            )
        features = planning.Mission.from_scenario(scenario)
        ctx.features = features
        ctx.battery_capacity = scenario.battery.capacity if scenario.battery else None
        ctx.step_duration = step_duration(scenario, opts, ctx.velocity)
        ctx.max_acceleration = scenario.sim.max_acceleration
        ctx.segments = opts.segments and opts.threaded
        # A re-check's latency: 0.1 s simulated, plus about 10 ms of wall time for its
        # calls, which a fast clock stretches into more flight.
        ctx.reaction = 0.1 + REACTION_WALL * opts.clock_speed
        if opts.gust_seed is not None and scenario.wind is not None:
            # A gust drill (verifly fly --gust-seed): only then is the test machinery loaded.
            from verifly.testing.gusts import Gusts, gusty_factory

            gusts = Gusts(state.world, scenario.wind, opts.gust_seed)
            ctx.pilot_factory = gusty_factory(
                client.host, client.port, gusts, rpc_timeout=client.rpc_timeout
            )
        t_plan = clock.wall()
        plan = planning.plan(
            state.world.copy(),
            features,
            engine,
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
            plan=plan.to_dict(policy=False),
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
    result = write_result(
        scenario,
        state,
        next((lp for lp in loops if isinstance(lp, Checker)), None),
        next((lp for lp in loops if isinstance(lp, Pilot)), None),
        out,
        threads_left,
        error_code,
        trajectory_from_sim=opts.trajectory_from_sim,
        figure=opts.figure,
    )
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
