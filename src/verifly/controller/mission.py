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
from dataclasses import dataclass, field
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
from verifly.simclient import ClientFactory, Telemetry, to_ns
from verifly.worldbuild import DiscoveredWorld, discover_world, world_summary

if TYPE_CHECKING:
    from verifly.controller.strategies.base import FlightPlan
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
    run = _Run.begin(scenario, client_factory, engine, Path(out_dir), options, on_event)
    state = run.state
    try:
        tel = run.connect()
        found = run.discover()
        ctx = run.context(found, tel.collision_stamp)
        plan = run.plan_first(ctx)
        if not plan.reachable:
            state.stop(
                "unreachable", plan.message or f"no path from {plan.start} to the goal {plan.goal}"
            )
        else:
            run.fly(ctx, plan)
    except KeyboardInterrupt:
        state.stop("interrupted", "interrupted by the user (Ctrl-C)")
    except VeriflyError as exc:
        if state.stop(reason_for(exc), str(exc)) and reason_for(exc) == "error":
            run.error_code = int(exc.exit_code)  # e.g. bad input found after connecting
    finally:
        if not state.stopped:
            state.stop("error", "the mission ended without a reason")
        threads_left = _shutdown(state, run.client, run.loops, run.threads, run.opts)
        run.show_new()
    return run.wrap_up(threads_left)


@dataclass
class _Run:
    """One mission's parts that its steps share: `run_mission` calls them in order."""

    scenario: Scenario
    opts: MissionOptions
    client_factory: ClientFactory
    engine: Engine
    out: Path
    state: MissionState
    on_event: Callable[[Event, MissionState], None] | None
    client: Any = None
    loops: list[Loop] = field(default_factory=list)
    threads: list[threading.Thread] = field(default_factory=list)
    seen: int = 0  # events already shown to `on_event`
    error_code: int | None = None
    scene_names: set[str] | None = None  # the audit's scene, when the controller lists it

    @classmethod
    def begin(
        cls,
        scenario: Scenario,
        client_factory: ClientFactory,
        engine: Engine,
        out: Path,
        options: MissionOptions | None,
        on_event: Callable[[Event, MissionState], None] | None,
    ) -> _Run:
        """The report folder, the clock and the state, before anything is connected."""
        opts = options or MissionOptions()
        out.mkdir(parents=True, exist_ok=True)
        clock = MissionClock(opts.clock_speed)
        state = MissionState(
            mission_world(scenario), (), clock=clock, log=EventLog(out / "events.jsonl")
        )
        return cls(scenario, opts, client_factory, engine, out, state, on_event)

    @property
    def source_name(self) -> str:
        return self.opts.discovery or self.scenario.fly.discovery

    @property
    def rpc_timeout(self) -> float:
        fly = self.scenario.fly
        return self.opts.rpc_timeout if self.opts.rpc_timeout is not None else fly.rpc_timeout

    @property
    def mission_timeout(self) -> float:
        fly = self.scenario.fly
        timeout = self.opts.mission_timeout
        return timeout if timeout is not None else fly.mission_timeout

    def show_new(self) -> None:
        """Show `on_event` the events it has not seen yet."""
        state = self.state
        with state.cond:
            new = state.events[self.seen :]
            self.seen = len(state.events)
        if self.on_event is not None:
            for e in new:
                self.on_event(e, state)

    def connect(self) -> Telemetry:
        """Connect, read the first telemetry and say so; returns that telemetry."""
        self.client = client = self.client_factory()
        client.connect()
        tel = client.telemetry()
        self.state.record_telemetry(tel)
        self.state.emit(
            "connect",
            host=client.host,
            port=client.port,
            sim_stamp=tel.sim_time,
            scenario=self.scenario.name,
            clock_speed=self.opts.clock_speed,
            margin_cm=mission_margin(self.scenario),
            discovery=self.source_name,
        )
        return tel

    def discover(self) -> DiscoveredWorld:
        """Find the obstacles, make them the state's world, list the audit's scene."""
        scenario, state, opts, client = self.scenario, self.state, self.opts, self.client
        found = discover_world(  # the one world construction `verifly plan` uses too
            scenario, self.source_name, client=client, out_dir=self.out,
            voxel_res=opts.voxel_res, ground=opts.ground,
        )  # fmt: skip
        with state.cond:
            state.world = found.world
            state.world_version = state.checked_version = state.world.version
        boxes = found.boxes
        if found.ground is not None:
            state.emit(
                "ground",
                below_z=state.world.grid.nearest_index(scenario.start)[2],
                note="grid layers below the start are the ground: not flown to",
            )
        state.emit(
            "discovered",
            source=self.source_name,
            count=len(boxes),
            objects=box_dicts(boxes),
            skipped=found.skipped,
            world=world_summary(state.world),
        )
        if not opts.trajectory_from_sim:
            # The audit's scene: the built-in simulator records its own; AirSim is asked.
            self.scene_names = set(client.list_objects(".*"))
            listed = scene_listing(client, scenario.start, sorted(self.scene_names))
            state.emit("scene", action="listed", objects=box_dicts(listed))
        if opts.write_objects is not None:
            written = write_object_file(opts.write_objects, boxes.values())
            state.emit("objects_written", file=str(written), count=len(boxes))
        self.show_new()
        return found

    def context(self, found: DiscoveredWorld, collision_stamp: int) -> MissionContext:
        """What every loop reads: the options resolved against the scenario's `[fly]`."""
        scenario, opts, state, fly = self.scenario, self.opts, self.state, self.scenario.fly
        ctx = MissionContext(
            state=state,
            engine=self.engine,
            factory=self.client_factory,
            out_dir=self.out,
            velocity=opts.velocity or fly.velocity,
            poll_interval=opts.poll_interval or fly.poll_interval,
            hold_timeout=opts.hold_timeout,
            rpc_timeout=self.rpc_timeout,
            engine_timeout=scenario.planning.timeout,
            encoding=scenario.planning.encoding,
            collision_stamp=collision_stamp,
            source=found.watcher,
            known=found.first_reading,
            ids=found.ids,
            takeoff=opts.takeoff,
            scene_names=self.scene_names,
        )
        if opts.failsafe:
            ctx.failsafe = Failsafe(
                state, scenario.failsafe, self.client_factory, hold_timeout=opts.hold_timeout
            )
        ctx.features = planning.Mission.from_scenario(scenario)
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
                self.client.host, self.client.port, gusts, rpc_timeout=self.client.rpc_timeout
            )
        return ctx

    def plan_first(self, ctx: MissionContext) -> FlightPlan:
        """Plan with the world as discovered and pick the strategy from that plan, once."""
        state, clock, features = self.state, self.state.clock, ctx.features
        assert features is not None  # the context sets them from the scenario
        t_plan = clock.wall()
        plan = planning.plan(
            state.world.copy(),
            features,
            self.engine,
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
        self.show_new()
        return plan

    def fly(self, ctx: MissionContext, plan: FlightPlan) -> None:
        """Start the loops on the first plan and wait for the first stop reason."""
        state, opts = self.state, self.opts
        with state.cond:
            state.path, state.blocked = tuple(plan.path) or (plan.start,), False
            state.plan = plan
        if ctx.failsafe is not None:
            ctx.failsafe.admit_first(plan)  # raises for an untrusted plan
        self.loops = [Watcher(ctx), Checker(ctx), Pilot(ctx)]
        if opts.fly_others and ctx.strategy.clocked:
            self.loops += [
                Traffic(ctx, d, seed=opts.traffic_seed + i)
                for i, d in enumerate(self.scenario.other_drones)
            ]
        # The mission's time-out is simulated time, read from the simulator's stamps:
        # a slow simulator gets longer in wall time, a paused one holds the mission.
        with state.cond:
            deadline = (state.clock.sim_ns() or 0) + to_ns(self.mission_timeout)
        if opts.threaded:
            self._wait_threaded(deadline)
        else:
            run_sync(self.loops, state, lambda: self._on_round(deadline))

    def _on_round(self, deadline: int) -> None:
        """Show the new events; stop the mission at its deadline."""
        self.show_new()
        state = self.state
        with state.cond:
            timed_out = state.clock.reached(deadline)
        if timed_out:
            state.stop(
                "timeout", f"mission did not end within {self.mission_timeout:g} s (simulated)"
            )

    def _wait_threaded(self, deadline: int) -> None:
        """Each loop on its own thread; this one shows events until the first stop."""
        state, clock = self.state, self.state.clock
        self.threads = [
            threading.Thread(target=lp.run, name=f"verifly-{lp.name}", daemon=True)
            for lp in self.loops
        ]
        for t in self.threads:
            t.start()
        while True:
            with state.cond:
                state.cond.wait_for(
                    lambda: state.stopped or len(state.events) > self.seen,
                    timeout=min(0.5, clock.wall_until(deadline)),
                )
                done = state.stopped
            if done:
                self.show_new()
                break
            self._on_round(deadline)

    def wrap_up(self, threads_left: list[str]) -> MissionResult:
        """Write the report folder and close the event log."""
        loops = self.loops
        result = write_result(
            self.scenario,
            self.state,
            next((lp for lp in loops if isinstance(lp, Checker)), None),
            next((lp for lp in loops if isinstance(lp, Pilot)), None),
            self.out,
            threads_left,
            self.error_code,
            trajectory_from_sim=self.opts.trajectory_from_sim,
            figure=self.opts.figure,
        )
        self.state.close()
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
