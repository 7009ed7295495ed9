"""The three mission loops (seed section 8): world updater, path checker, flight control.

Each loop is an object with `ready()` (is there something to do? read under the state's
lock), `act()` (do one round of work: RPCs and model checking happen here, without the
lock) and `run()`, the thread body: wait on the condition until `ready()` or stop, act,
repeat. The same `ready()`/`act()` pairs are driven round-robin on one thread by
`run_sync`, the synchronous twin (STYLE.md #7), so the threaded controller and a
step-by-step run share every line of mission logic.

* `Watcher` polls the scene every `poll_interval` simulated seconds, diffs the reading
  against the last one (added, moved, removed) and applies the changes to the world; each
  change is an event. It also reads the vehicle's state and stops the mission on a
  collision.
* `Checker` wakes on every new world version. It first checks the remaining path (from
  the point the pilot is committed to) against the blocked mask, which costs
  microseconds and, when it fails, stops the pilot at once; then it asks the engine with
  the seed's check model (5.6). When the path is no longer possible it plans a new path
  from the committed point with the new-path model (5.7) and publishes it; when there is
  none, the drone holds and the checker tries again on the next change, until
  `hold_timeout` passes without a path (the goal is then unreachable).
* `Pilot` flies a plain path as straight segments (issue 16, `flight`): one
  `moveToPosition` to the end of the run of collinear free points ahead. Before each
  move it checks the next point is free in the current world (its own guard, so a box
  that appears between two checker rounds is never flown into). It adopts a new path at
  its first point, which is where the drone is or is about to be, so it never flies back
  along the old path.

Timed plans and policies (issue 5, see `timing`): with `ctx.mode` "timed" (a mission
plan with waits and time steps) the pilot starts each move at the start of its planned
time step and hovers through the waits; with "policy" (wind, a probabilistic drone) it
decides once per step from the grid point it actually reached (and the other drone's
observed progress) and, off the policy, asks the checker for a new plan. The checker then
re-checks with `planning.check` (every feature on) and re-plans with
`planning.plan` from the committed point, the battery left and the time step.

The committed point: while the pilot flies a segment, the drone is committed to every
point it can no longer stop before (`Checker.braking`: v·t + v²/2a ahead); a block
beyond those: the checker preempts the segment with a newer `moveToPosition` to the
first point it can stop at and replans from there; a block among them: it brakes at
once (`hover`) and says so. One move at a time (timed plans, policies, the synchronous
twin): while the pilot flies from path[i] to path[i+1], it is committed to path[i+1] if
that point is still free (a unit move between free points never crosses a box);
otherwise to path[i], and the checker preempts the move (`cancelLastTask`) so the drone
stops before the new box and returns to path[i].
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from verifly.controller.client import NS, AirSimClient, ClientFactory, Telemetry, to_ns
from verifly.controller.discovery import Change, diff
from verifly.controller.failsafe import safe_landing
from verifly.controller.flight import segment_end, stop_distance
from verifly.controller.state import MissionState
from verifly.controller.timing import StepClock
from verifly.errors import (
    CollisionError,
    ConnectionLost,
    EngineError,
    SimulatorError,
    UnreachableGoal,
    VeriflyError,
)
from verifly.planning import PolicyPlan, check, plan, progress_of
from verifly.planning import SchedulePlan as MissionPlan
from verifly.trust import verify_path
from verifly.world import Box, Index3, Vec3

if TYPE_CHECKING:
    from verifly.engines.base import Engine

log = logging.getLogger("verifly.controller")

ARRIVE_TOLERANCE = 0.25  # m: within this of a grid point, the drone is at it
MIN_POLL_WALL = 0.005  # s: never poll the scene faster than this, whatever the clock speed
READ_RETRIES = 2  # unanswered clock readings in a row a running move tolerates


def reason_for(exc: BaseException) -> str:
    """The stop reason an error means."""
    if isinstance(exc, CollisionError):
        return "collision"
    if isinstance(exc, UnreachableGoal):
        return "unreachable"
    if isinstance(exc, EngineError):
        return "engine"
    if isinstance(exc, SimulatorError):
        return "connection"
    return "error"


def _box_dict(box: Box | None) -> dict[str, list[float]] | None:
    if box is None:
        return None
    return {"min": [round(v, 3) for v in box.min], "max": [round(v, 3) for v in box.max]}


def _dist(a: Vec3, b: Vec3) -> float:
    return math.sqrt(sum((p - q) ** 2 for p, q in zip(a, b, strict=True)))


@dataclass
class MissionContext:
    """What every loop needs besides the shared state: settings, engine, folders."""

    state: MissionState
    engine: Engine
    factory: ClientFactory
    out_dir: Path
    velocity: float
    poll_interval: float  # simulated seconds
    hold_timeout: float  # simulated seconds
    rpc_timeout: float
    engine_timeout: float
    encoding: str = "lean"
    collision_stamp: int = 0  # the vehicle's collision time stamp before the mission
    source: Any = None  # SceneSource or VoxelSource: how the watcher reads the scene
    known: dict[str, Box] = field(default_factory=dict)  # last reading of the source
    ids: dict[str, int] = field(default_factory=dict)  # source name -> world object id
    takeoff: bool = True
    failsafe: Any = None  # controller.failsafe.Failsafe, or None: no failsafes
    # Issue 5: "path" (fly point to point, as fast as allowed), "timed" or "policy".
    mode: str = "path"
    features: Any = None  # planning.Mission when the scenario has any
    step_duration: float = 1.0  # simulated seconds per mission time step
    battery_capacity: int | None = None
    plan_wall: float = 0.0  # wall seconds the last engine call took (re-plan lead time)
    pilot_factory: ClientFactory | None = None  # the pilot's link, if not `factory`
    # Issue 16: the vehicle's braking limit and a re-check's latency (simulated s) on
    # top of the reading's age, for the braking horizon (see `Checker.braking`).
    max_acceleration: float = 6.3
    # Segments need a checker running while the pilot flies; the synchronous twin (one
    # thread) flies one grid move at a time instead.
    segments: bool = True
    reaction: float = 0.1
    _model_seq: int = 0
    _model_lock: threading.Lock = field(default_factory=threading.Lock)

    def model_dir(self, kind: str) -> Path:
        """A fresh folder for one engine call, so every model used is kept."""
        with self._model_lock:
            n = self._model_seq
            self._model_seq += 1
        folder = self.out_dir / "models" / f"{n:03d}-{kind}"
        folder.mkdir(parents=True, exist_ok=True)
        return folder

    def wall(self, sim_seconds: float) -> float:
        return self.state.clock.wall_for(sim_seconds)

    def flight_expiry(
        self, client: AirSimClient, sim_seconds: float, *, ours: bool = True
    ) -> Callable[[], bool]:
        """A move's time-out on the simulator's clock, for `AirSimClient.move_to`.

        While the move runs, `client` reads the simulator's time stamp itself (so the
        synchronous twin, with no watcher running meanwhile, is timed the same way); the
        move has expired once `sim_seconds` of simulated time passed since it began.
        A paused simulator therefore makes a move wait, never fail. A reading that gets
        no answer is tolerated `READ_RETRIES` times in a row (a dropped reply; the move
        itself is still under way), then raises `ConnectionLost` (a hung server). `ours`:
        the reading is of our drone (recorded as telemetry), else only its stamp is noted.
        """
        state = self.state
        budget = to_ns(sim_seconds)
        with state.cond:
            start = state.clock.sim_ns()
        failed = 0

        def expired() -> bool:
            nonlocal start, failed
            if state.stopped:
                return True
            try:
                tel = client.telemetry()
            except ConnectionLost:
                failed += 1
                if failed > READ_RETRIES:
                    raise
                return False
            failed = 0
            if ours:
                state.record_telemetry(tel)
            else:
                with state.cond:
                    state.clock.observe(tel.stamp_ns)
            if start is None:
                start = tel.stamp_ns
            return tel.stamp_ns - start >= budget

        return expired


class Loop:
    """A mission loop: `ready()` under the lock, `act()` without it, `run()` as a thread."""

    name = "loop"

    def __init__(self, ctx: MissionContext) -> None:
        self.ctx = ctx
        self.state = ctx.state
        self.client: AirSimClient | None = None

    def ready(self) -> bool:  # called with the lock held
        raise NotImplementedError

    def act(self) -> None:
        raise NotImplementedError

    def setup(self) -> None:
        """Once, on the loop's own thread, before the first round."""

    def wait_timeout(self) -> float:
        """How long to wait for `ready()` before `idle()` runs (wall seconds)."""
        return 1.0

    def idle(self) -> None:
        """Runs when a wait timed out without work (with the lock held)."""

    def guarded(self, fn: Callable[[], None]) -> bool:
        """Run fn; a failure stops the mission with its reason. False if it failed."""
        fs = self.ctx.failsafe if fn in (self.act, self.setup) else None
        try:
            if fs is not None and fn == self.act:
                fs.before_act(self)
            fn()
            if fs is not None and fn == self.act:
                fs.after_act(self)
            return True
        except VeriflyError as exc:
            if fs is not None and fs.handle(self, exc):
                # A failsafe took it (hold, reconnect, retry); a set-up runs again.
                return True if fn == self.act else self.guarded(fn)
            self.state.stop(reason_for(exc), f"{self.name}: {exc}")
        except Exception as exc:  # a bug must still end the mission cleanly
            log.exception("%s failed", self.name)
            self.state.stop("error", f"{self.name}: {type(exc).__name__}: {exc}")
        return False

    def run(self) -> None:
        """The thread body: its own client, then wait/act until the mission stops."""
        state = self.state
        try:
            if not self.guarded(self._connect) or not self.guarded(self.setup):
                return
            while True:
                with state.cond:
                    state.cond.wait_for(
                        lambda: state.stopped or self.ready(), timeout=self.wait_timeout()
                    )
                    if state.stopped:
                        return
                    if not self.ready():
                        self.idle()
                        continue
                if not self.guarded(self.act):
                    return
        finally:
            if self.client is not None:
                self.client.close()

    def _connect(self) -> None:
        self.client = self.ctx.factory()


class Watcher(Loop):
    """The world updater: poll the scene, apply what changed, watch for collisions."""

    name = "watcher"

    def __init__(self, ctx: MissionContext) -> None:
        super().__init__(ctx)
        self.next_poll = 0.0
        self.polls = 0

    def _poll_wall(self) -> float:
        floor = getattr(self.ctx.source, "min_poll_wall", MIN_POLL_WALL)
        return max(floor, self.ctx.wall(self.ctx.poll_interval))

    def ready(self) -> bool:
        return self.state.clock.wall() >= self.next_poll

    def wait_timeout(self) -> float:
        return max(0.0, self.next_poll - self.state.clock.wall())

    def act(self) -> None:
        assert self.client is not None
        self.next_poll = self.state.clock.wall() + self._poll_wall()
        tel = self.client.telemetry()
        self.state.record_telemetry(tel)
        if self.ctx.failsafe is not None:
            self.ctx.failsafe.check_box(tel)
        reading = self.ctx.source.read(self.client) if self.ctx.source is not None else {}
        self.polls += 1
        changes = diff(self.ctx.known, reading)
        self.ctx.known = reading
        with self.state.cond:
            for ch in changes:
                self._apply(ch, tel)
            self.state.world_version = self.state.world.version
            check_collision(self.state, tel, self.ctx.collision_stamp)
            self.state.cond.notify_all()

    def _apply(self, ch: Change, tel: Telemetry) -> None:
        world, ids = self.state.world, self.ctx.ids
        obj_id = ids.get(ch.name)
        if ch.action == "removed":
            if obj_id is None:
                self.state.emit(
                    "world",
                    action="ignored",
                    name=ch.name,
                    note="removed from the scene but not a known obstacle",
                )
                return
            world.remove_object(obj_id)
            del ids[ch.name]
        elif ch.action == "moved" and obj_id is not None:
            assert ch.box is not None
            world.move_object(obj_id, ch.box)
        else:  # added, or moved but not known (e.g. the object file stood in for it)
            assert ch.box is not None
            obj_id = world.add_object(ch.box, name=ch.name)
            ids[ch.name] = obj_id
        self.state.emit(
            "world",
            action=ch.action,
            name=ch.name,
            id=obj_id,
            box=_box_dict(ch.box),
            old=_box_dict(ch.old),
            version=world.version,
            sim_stamp=tel.sim_time,
            drone_at=list(world.ned_to_grid(tel.position)),
        )


@dataclass(frozen=True)
class Braking:
    """The braking horizon of a drone flying a segment (path indices on its path)."""

    stop: int  # the first point it can still stop at
    ahead: int  # the first point ahead of it
    speed: float  # m/s at the reading
    distance: float  # m it flies before it is at rest


def plan_figures(plan: Any) -> dict[str, Any]:
    """What a plan promises besides its path, for the events (JSON-ready)."""
    out: dict[str, Any] = {}
    for key in ("probability", "expected_moves", "battery_left", "time_steps", "start_step"):
        v = getattr(plan, key, None)
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[key] = v
    if isinstance(plan, MissionPlan):
        out["waits"], out["times"] = list(plan.waits), list(plan.times)
    return out


def check_collision(state: MissionState, tel: Telemetry, baseline: int) -> None:
    """Stop the mission if the vehicle reports a collision newer than the baseline."""
    if tel.collided and tel.collision_stamp != baseline:
        state.emit("collision", object=tel.collision_object, position=list(tel.position))
        state.stop(
            "collision",
            f"collided with {tel.collision_object or 'an object'} at "
            f"({tel.position[0]:.2f}, {tel.position[1]:.2f}, {tel.position[2]:.2f}) NED",
        )


class Checker(Loop):
    """The path checker: on every world change, is the rest of the path still possible?"""

    name = "checker"

    def __init__(self, ctx: MissionContext) -> None:
        super().__init__(ctx)
        self.hold_since: int | None = None  # simulator stamp (ns) the last search found no path
        self.checks = 0
        self.plans = 0

    def ready(self) -> bool:
        if self.ctx.failsafe is not None and self.ctx.failsafe.checker_due():
            return True
        s = self.state
        return s.world_version != s.checked_version or s.replan_requests != s.requests_served

    def _hold_end(self) -> int | None:
        """The simulator stamp at which holding without a path gives up (lock held)."""
        if self.hold_since is None:
            return None
        return self.hold_since + to_ns(self.ctx.hold_timeout)

    def wait_timeout(self) -> float:
        end = self._hold_end()
        return 1.0 if end is None else self.state.clock.wall_until(end)

    def idle(self) -> None:
        end = self._hold_end()
        if end is None:
            return
        if self.state.clock.reached(end):  # on the simulator's clock: a pause holds on
            where = self.state.commit
            self.state.stop(
                "unreachable",
                f"no path to the goal from grid point {where} for "
                f"{self.ctx.hold_timeout:g} s (simulated)",
            )

    def commit_point(self) -> tuple[int, Index3 | None]:
        """(index on the path the drone is committed to, point whose move to preempt)."""
        s = self.state
        if self.ctx.mode == "policy":
            here = s.pilot_point or (s.path[0] if s.path else None)
            k = s.path.index(here) if here in s.path else 0
            return k, None
        if s.pilot_path_id != s.path_id:
            return 0, None  # the pilot has yet to join this path at its first point
        i, target = s.pilot_index, s.pilot_target
        if (
            target is not None
            and s.pilot_arrived
            and i + 1 < len(s.path)
            and target == s.path[i + 1]
        ):
            if s.world.is_free(target):
                return i + 1, None
            return i, target
        return i, None

    def braking(self) -> Braking | None:
        """Where a drone flying a segment can still stop (lock held); None when it is not
        flying one (at rest, rejoining, timed plans and policies: one move at a time).

        At speed v with deceleration a it flies v·t + v²/2a more (t: the age of the
        newest reading plus `ctx.reaction`), so it is committed to every path point up
        to the first one at least that far ahead, `stop`, the point it can stop at.
        """
        s = self.state
        seg, tel = s.pilot_segment, s.telemetry
        if seg is None or tel is None or s.pilot_target is None or s.pilot_path_id != s.path_id:
            return None
        i, j = seg
        grid = s.world.grid_to_ned
        a = grid(s.path[i])
        end = grid(s.path[j])
        length = _dist(a, end)
        unit = tuple((q - p) / length for p, q in zip(a, end, strict=True))
        along = sum((p - q) * u for p, q, u in zip(tel.position, a, unit, strict=True))
        speed = math.sqrt(sum(v * v for v in tel.velocity))
        now = s.clock.estimate_ns()
        age = 0.0 if now is None else max(0.0, (now - tel.stamp_ns) / NS)
        reach = stop_distance(speed, self.ctx.max_acceleration, age + self.ctx.reaction,
                              self.ctx.velocity)  # fmt: skip
        at = [_dist(a, grid(s.path[m])) for m in range(i, j + 1)]
        stop = next((i + n for n, d in enumerate(at) if d >= along + reach), j)
        ahead = next((i + n for n, d in enumerate(at) if d > along), j)
        return Braking(stop=stop, ahead=ahead, speed=speed, distance=reach)

    def _block(self, k: int, version: int, first_blocked: Index3 | None, **more: Any) -> None:
        s = self.state
        if not s.blocked:
            s.blocked = True
            s.emit(
                "blocked",
                at=list(s.path[k]),
                first_blocked=None if first_blocked is None else list(first_blocked),
                version=version,
                **more,
            )
        s.commit = s.path[k]
        s.cond.notify_all()

    def _stop_segment(self, brk: Braking, first_bad: Index3 | None, version: int) -> None:
        """Stop a drone flying a segment (under the lock, then the RPC): at `brk.stop`, a newer
        moveToPosition when the block lies beyond the braking horizon; inside it, brake
        at once (hover) and re-plan from the last free point before the block."""
        assert self.client is not None
        s = self.state
        with s.cond:
            seg = s.pilot_segment or (brk.stop, brk.stop)
            committed = s.path[brk.ahead : brk.stop + 1]
            bad_in = next((p for p in committed if not s.world.is_free(p)), None)
            figures = {"speed": round(brk.speed, 3), "braking_distance": round(brk.distance, 3)}
            if bad_in is None:
                k = brk.stop
                self._block(k, version, first_bad, inside_braking_distance=False, **figures)
            else:
                b = s.path.index(bad_in, seg[0])
                k = next((m for m in range(b - 1, seg[0] - 1, -1) if s.world.is_free(s.path[m])),
                         seg[0])  # fmt: skip
                self._block(k, version, bad_in, inside_braking_distance=True, **figures)
            target = s.path[k]
        if bad_in is None:
            self.client.stop_at(s.world.grid_to_ned(target), self.ctx.velocity)
            s.emit("preempt", target=list(target), how="stop", **figures)
        else:
            self.client.brake()
            s.emit("brake", first_blocked=list(bad_in), rejoin=list(target), **figures,
                   note="the path was blocked inside the braking distance: braking at once")  # fmt: skip

    def act(self) -> None:
        assert self.client is not None
        s = self.state
        with s.cond:
            asked = s.replan_requests != s.requests_served
            s.requests_served = s.replan_requests
        if asked or self.ctx.mode == "policy":
            # Off the policy, or a world the policy was not computed for: a new policy.
            with s.cond:
                here = s.pilot_point or s.path[0]
                if not s.blocked:
                    s.blocked = True
                    s.emit("blocked", at=list(here), first_blocked=None, version=s.world_version)
                s.commit = here
                s.cond.notify_all()
            self._replan()
            return
        with s.cond:
            version = s.world_version
            snap = s.world.copy()
            brk = None if s.blocked else self.braking()
            if brk is not None:
                k, preempt = brk.stop, None
            elif s.blocked and self.ctx.mode == "path" and s.commit in s.path:
                k, preempt = s.path.index(s.commit), None  # stopping there already
            else:
                k, preempt = self.commit_point()
            remaining = s.path[k:]
            first_bad = next((p for p in s.path[brk.ahead :] if not snap.is_free(p)), None) \
                if brk is not None else next((p for p in remaining if not snap.is_free(p)), None)  # fmt: skip
            s.checked_version = version
            if first_bad is not None and brk is None:
                self._block(k, version, first_bad)
            holding = s.blocked or first_bad is not None
        if brk is not None and first_bad is not None:
            self._stop_segment(brk, first_bad, version)
        if preempt is not None and first_bad is not None:
            self.client.cancel()
            s.emit("preempt", target=list(preempt))
        ok = first_bad is None
        if len(remaining) > 1:
            res = self._check(snap, k, remaining)
            self.checks += 1
            s.emit(
                "check",
                ok=res.ok,
                start=list(remaining[0]),
                points=len(remaining),
                reached=res.reached,
                blocked_at=res.blocked_at,
                version=version,
                engine=res.engine,
                states=res.states,
                timings=dict(res.timings),
                model_file=res.model_file,
            )
            if res.ok != ok:
                s.emit(
                    "disagreement",
                    engine_ok=res.ok,
                    mask_ok=ok,
                    note="engine and blocked mask disagree; taking the safe answer",
                )
            ok = ok and res.ok
        if ok and holding and self.ctx.mode == "timed":
            ok = False  # the hold broke the schedule: re-plan from the step we are at
        if ok:
            with s.cond:
                if holding and s.world_version == version and s.blocked:
                    s.blocked, s.commit = False, None
                    self.hold_since = None
                    s.emit("resume", path_id=s.path_id, version=version)
                    s.cond.notify_all()
            return
        self._replan()

    def _check(self, snap: Any, k: int, remaining: tuple[Index3, ...]) -> Any:
        """The engine's check of the rest of the path: the path model, or for a timed
        plan the mission check with its waits, battery left and time step."""
        s = self.state
        plan = s.plan
        if self.ctx.mode != "timed" or not isinstance(plan, MissionPlan):
            return check(
                snap,
                None,
                self.ctx.engine,
                remaining,
                workdir=self.ctx.model_dir("check"),
                timeout=self.ctx.engine_timeout,
            )
        step = plan.times[k] if k < len(plan.times) else s.time_step
        cap = self.ctx.battery_capacity
        return check(
            snap,
            self.ctx.features,
            self.ctx.engine,
            remaining,
            waits=plan.waits[k:],
            battery_level=None if cap is None else max(0, cap - step),
            step=step,
            workdir=self.ctx.model_dir("check"),
            timeout=self.ctx.engine_timeout,
        )

    def _start_step(self) -> int:
        """The time step a re-plan starts at: the drone's next step, plus the steps the
        engine may take meanwhile (twice the last call), so the plan is not late."""
        s = self.state
        if s.step_clock is None:
            return s.time_step
        now = s.clock.sim_ns()
        if now is None:
            now = s.step_clock.t0
        lead = self.ctx.plan_wall * s.clock.clock_speed * 2.0 / self.ctx.step_duration
        return max(s.time_step, s.step_clock.next_step(now)) + 1 + math.ceil(lead)

    def _new_plan(self, snap: Any, start: Index3) -> tuple[Any, dict[str, Any]]:
        """A new plan from `start`: the path model, or the mission's own planner."""
        s = self.state
        if self.ctx.mode == "path":
            new = plan(
                snap,
                None,
                self.ctx.engine,
                start=start,
                encoding=self.ctx.encoding,
                workdir=self.ctx.model_dir("new_path"),
                timeout=self.ctx.engine_timeout,
            )
            return new, {}
        with s.cond:
            step = self._start_step() if self.ctx.mode == "timed" else s.time_step
        cap = self.ctx.battery_capacity
        level = None if cap is None or self.ctx.mode != "timed" else max(0, cap - step)
        t = s.clock.wall()
        new = plan(
            snap,
            self.ctx.features,
            self.ctx.engine,
            start=start,
            battery_level=level,
            step=step if self.ctx.mode == "timed" else 0,
            encoding=self.ctx.encoding,
            workdir=self.ctx.model_dir("new_path"),
            timeout=self.ctx.engine_timeout,
        )
        self.ctx.plan_wall = s.clock.wall() - t
        return new, {"start_step": step, "battery_level": level}

    def _replan(self) -> None:
        assert self.client is not None
        s = self.state
        with s.cond:
            brk = None if s.blocked else self.braking()
            if not s.blocked and brk is None:  # the engine said no where the mask said yes
                k, _ = self.commit_point()
                self._block(k, s.world_version, None)
        if brk is not None:  # ... while the drone flies a segment: stop it first
            self._stop_segment(brk, None, s.world_version)
        with s.cond:
            start = s.commit
            assert start is not None
            version = s.world_version
            snap = s.world.copy()
            s.checked_version = version
        plan, more = self._new_plan(snap, start)
        self.plans += 1
        common = dict(
            start=list(start),
            version=version,
            engine=plan.engine,
            states=plan.states,
            timings=dict(plan.timings),
            model_file=plan.model_file,
            **more,
        )
        with s.cond:
            if s.stopped:
                return
            if not plan.reachable:
                if self.hold_since is None:
                    now = s.clock.sim_ns()
                    self.hold_since = 0 if now is None else now
                s.emit("hold", message=plan.message or "no path to the goal", **common)
                return
            if not all(s.world.is_free(p) for p in plan.path):
                s.emit("stale_plan", length=plan.length, **common)
                return  # the world moved on meanwhile; its new version wakes us again
            if self.ctx.failsafe is not None and not self.ctx.failsafe.admit(plan, start):
                return  # refused by the independent check: hold, plan again later
            path = tuple(plan.path) or (start,)
            s.plan = plan
            s.path, s.path_id = path, s.path_id + 1
            s.blocked, s.commit = False, None
            s.replans += 1
            self.hold_since = None
            s.emit(
                "replan",
                path_id=s.path_id,
                length=plan.length,
                path=[list(p) for p in plan.path],
                **{**plan_figures(plan), **common},  # both name start_step: the replan's wins
            )
            s.cond.notify_all()


class Pilot(Loop):
    """Flight control: segments (or one grid move at a time); hover while blocked; adopt
    new paths."""

    name = "pilot"

    def __init__(self, ctx: MissionContext) -> None:
        super().__init__(ctx)
        self.position: Vec3 = (0.0, 0.0, 0.0)
        self.guard_version: int | None = None
        self.took_off = False
        self.progress = 0  # the probabilistic drone's progress, as last observed
        self.other: Index3 | None = None  # its grid point, as last observed
        self.move_step = 0  # the time step the running move started in
        self.late = 0.0  # simulated seconds the running move started after its time (display)

    def _connect(self) -> None:
        # The pilot's link may carry the injected gusts (see timing.GustClient).
        self.client = (self.ctx.pilot_factory or self.ctx.factory)()

    def setup(self) -> None:
        assert self.client is not None
        c, s = self.client, self.state
        c.enable_api(True)
        c.arm(True)
        tel = c.telemetry()
        s.record_telemetry(tel)
        self.position = tel.position
        if self.ctx.takeoff:
            # AirSim's take-off climbs 3 m; the path already starts at the drone, so the
            # first path move supersedes it. It is sent so the simulator (and AirSim's
            # own state machine) know the flight began.
            c.takeoff_async()
        s.clock.zero_ns = tel.stamp_ns
        self.took_off = True
        s.emit(
            "takeoff", position=list(tel.position), sim_stamp=tel.sim_time, stamp_ns=tel.stamp_ns
        )
        if self.ctx.mode != "path":
            # Timed flight starts on its clock at the start point: no 3 m climb meanwhile.
            start = s.world.grid_to_ned(s.path[0])
            c.move_to(start, self.ctx.velocity, math.inf, expired=self.ctx.flight_expiry(c, 10.0))
            tel = c.telemetry()
            s.record_telemetry(tel)
            self.position = tel.position
            with s.cond:
                step_ns = to_ns(self.ctx.step_duration)
                s.step_clock = StepClock(tel.stamp_ns + step_ns, step_ns)
                s.pilot_point = s.world.ned_to_grid(tel.position)
                s.emit(
                    "steps",
                    t0=s.step_clock.t0 / NS,
                    t0_ns=s.step_clock.t0,
                    step_ns=step_ns,
                    step_duration=self.ctx.step_duration,
                    mode=self.ctx.mode,
                )
                s.cond.notify_all()

    # -- the schedule (timed plans and policies) -----------------------------------------

    GUARD = 0.15  # policies: observe and command this fraction of a step early

    def due_stamp(self) -> int | None:
        """The simulator stamp (ns) at which the next move may start (lock held); None: now,
        -1: never (the steps have not been set up)."""
        s, clock = self.state, self.state.step_clock
        if self.ctx.mode == "path" or self._returning():
            return None
        if clock is None:
            return -1
        if self.ctx.mode == "policy":
            if isinstance(s.plan, PolicyPlan) and not s.plan.route:
                return None  # nothing else shares the clock (wind only): move at once
            return clock.stamp(s.time_step) - round(self.GUARD * clock.duration)
        plan = s.plan
        i = 0 if s.path_id != s.pilot_path_id else s.pilot_index
        if not isinstance(plan, MissionPlan) or i >= len(plan.times) - 1:
            return None
        if s.path_id == s.pilot_path_id and not s.pilot_arrived:
            return None  # rejoining: at once
        return clock.stamp(plan.times[i] + plan.waits[i])

    def _time_left(self) -> int:
        """Nanoseconds until the next move is due, by the estimate (> 0: not yet)."""
        due, now = self.due_stamp(), self.state.clock.estimate_ns()
        if due == -1:
            return 1  # no steps yet
        if due is None or now is None:
            return 0
        return due - now

    def wait_timeout(self) -> float:
        due = self.due_stamp() if self.ctx.mode != "path" else None
        if due is None or due == -1:
            return 1.0
        return self.state.clock.wall_until(due)

    def _returning(self) -> bool:
        """The battery failsafe sent the drone to its safe landing (lock held)."""
        fs = self.ctx.failsafe
        return fs is not None and fs.return_target is not None

    def ready(self) -> bool:
        s = self.state
        if self._returning():
            return not self.ctx.failsafe.down  # the descent ignores paths and blocks
        if s.blocked:
            return False
        if self.ctx.failsafe is not None and self.ctx.failsafe.holding():
            return False
        waiting = s.replan_requests != s.requests_served or self._time_left() > 0
        if self.ctx.mode != "path" and waiting:
            return False
        if s.path_id != s.pilot_path_id:
            return True
        return self.guard_version is None or self.guard_version != s.world_version

    def decide(self) -> tuple[Index3, str] | None:
        """The next point to fly to (with the lock held), or None (goal, blocked, guard)."""
        s = self.state
        if s.blocked or s.stopped:
            return None
        fs = self.ctx.failsafe
        if self._returning():
            return self._decide_return()
        if fs is not None:
            if fs.want_rejoin():
                s.pilot_arrived = False
            if not fs.may_fly(s.path_id):
                return None
        world = s.world
        if s.path_id != s.pilot_path_id:
            s.pilot_path_id, s.pilot_index = s.path_id, 0
            s.pilot_arrived = _dist(self.position, world.grid_to_ned(s.path[0])) <= ARRIVE_TOLERANCE
            if s.path_id > 0:
                s.emit("switch", path_id=s.path_id, start=list(s.path[0]), at_start=s.pilot_arrived)
        path, i = s.path, s.pilot_index
        if not s.pilot_arrived:
            target, kind = path[i], "rejoin"
        else:
            if i >= len(path) - 1:
                timed = (
                    {"time_steps": s.time_step, "battery_left": self._battery_left()}
                    if self.ctx.mode == "timed"
                    else {}
                )
                s.emit("arrival", point=list(path[-1]), steps=s.steps_flown, **timed)
                s.stop("goal", f"reached the goal {path[-1]} in {s.steps_flown} moves")
                return None
            target, kind = path[i + 1], "step"
            if not world.is_free(target):
                if self.guard_version != s.world_version:
                    s.emit(
                        "guard",
                        point=list(target),
                        version=s.world_version,
                        note="next point blocked; waiting for the checker",
                    )
                self.guard_version = s.world_version
                return None
        self.guard_version = None
        s.pilot_segment = None
        if kind == "step" and self.ctx.mode == "path" and self.ctx.segments:
            # Issue 16: the straight run of free points ahead, as one move.
            j = segment_end(path, i, world.is_free)
            s.pilot_segment = (i, j)
            target = path[j]
        s.pilot_target = target
        return target, kind

    def _decide_return(self) -> tuple[Index3, str] | None:
        """One step down to the safe landing, trust-checked; there, land (lock held)."""
        s, fs = self.state, self.ctx.failsafe
        here = s.world.ned_to_grid(self.position)
        fs.return_target = target = safe_landing(s.world, here)  # the world may have moved
        if target == here:
            fs.landed_safe(here, self._battery_left())
            return None
        below = (here[0], here[1], here[2] - 1)
        problems = verify_path(s.world, [here, below], here, None)
        if problems:  # never here: safe_landing only goes through free points
            fs.refuse(problems, start=list(here), engine="battery return")
            fs.landed_safe(here, self._battery_left())
            return None
        s.pilot_target = below
        return below, "return"

    def act(self) -> None:
        if self.ctx.mode != "path" and not self._on_time():
            return
        with self.state.cond:
            decision = self.decide_policy() if self.ctx.mode == "policy" else self.decide()
            if decision is not None and self.ctx.mode == "timed":
                self._start_move()
        if decision is not None:
            self.fly(*decision)

    def _on_time(self) -> bool:
        """The simulator's own clock (not the estimate) says the move is due. For a
        policy with another drone, its progress is observed here too."""
        assert self.client is not None
        s = self.state
        with s.cond:
            due = self.due_stamp()
        if due is None:
            return True
        if due == -1:
            return False
        tel = self.client.telemetry()
        s.record_telemetry(tel)  # corrects the estimate if it ran ahead
        if tel.stamp_ns < due:
            return False  # the simulator is not there yet (slow, or paused): wait on
        self.late = (tel.stamp_ns - due) / NS
        plan = s.plan
        if isinstance(plan, PolicyPlan) and plan.route:
            other = self._other_spec()
            if other is not None:
                with s.cond:
                    flown = s.others.get(other.name)
                    # The model steps both drones together: when we fly the other drone
                    # too, decide step k only once it has taken its steps up to k (after
                    # a stall both loops run late, and we would act on a stale point).
                    if flown is not None and flown["step"] < s.time_step:
                        return False
                theirs = self.client.telemetry(vehicle=other.name).position
                origin = s.world.grid_to_ned(tuple(plan.route[0]))  # type: ignore[arg-type]
                world_ned = tuple(a + b for a, b in zip(theirs, origin, strict=True))
                self.other = s.world.ned_to_grid(world_ned)  # type: ignore[arg-type]
                self.progress = progress_of(plan.route, self.other, self.progress)
        return True

    def _other_spec(self) -> Any:
        drones = getattr(self.ctx.features, "probabilistic_drones", ())
        return drones[0] if drones else None

    def _start_move(self) -> None:
        """Book the hover before this move (lock held): the steps since the last arrival."""
        s = self.state
        clock = s.step_clock
        assert clock is not None
        plan = s.plan
        i = s.pilot_index
        k = s.time_step
        planned = isinstance(plan, MissionPlan) and not self._returning()
        if planned and s.pilot_arrived and i < len(plan.times) - 1:
            k = max(k, plan.times[i] + plan.waits[i])
        if k > s.time_step:
            s.waits_flown += k - s.time_step
            s.emit("hovered", point=list(s.path[s.pilot_index]), steps=k - s.time_step,
                   from_step=s.time_step, battery_left=self._battery_left(k))  # fmt: skip
            s.time_step = k
            self._spend()
        s.time_step = k
        self.move_step = k

    def _spend(self) -> None:
        """The battery failsafe after time steps were spent (lock held)."""
        fs, cap = self.ctx.failsafe, self.ctx.battery_capacity
        if fs is None or cap is None or self.state.stopped:
            return
        fs.battery_spent(cap - self.state.time_step, self.state.world.ned_to_grid(self.position))

    def _battery_left(self, step: int | None = None) -> int | None:
        cap = self.ctx.battery_capacity
        s = self.state
        return None if cap is None else cap - (s.time_step if step is None else step)

    def _policy_arrived(self, target: Index3, tel: Telemetry) -> None:
        """After a policy move (lock held): where the drone actually is is its state."""
        s = self.state
        point = s.world.ned_to_grid(tel.position)
        s.steps_flown += 1
        s.time_step = self.move_step + 1
        s.pilot_point = point
        s.pilot_arrived = True
        s.emit(
            "step",
            how="step",
            index=s.steps_flown,
            of=len(s.path) - 1,
            point=list(point),
            intended=list(target),
            drifted=point != target,
            step=s.time_step,
            path_id=s.pilot_path_id,
        )

    def decide_policy(self) -> tuple[Index3, str] | None:
        """The policy's move from the grid point the drone is at (lock held)."""
        s = self.state
        plan = s.plan
        if s.blocked or s.stopped or not isinstance(plan, PolicyPlan):
            return None
        if s.path_id != s.pilot_path_id:
            s.pilot_path_id = s.path_id
            if s.path_id > 0:
                s.emit("switch", path_id=s.path_id, start=list(s.path[0]), at_start=True)
        here = s.pilot_point
        assert here is not None
        if here == plan.goal:
            s.emit("arrival", point=list(here), steps=s.steps_flown, time_steps=s.time_step)
            s.stop("goal", f"reached the goal {here} in {s.steps_flown} moves")
            return None
        progress = self.progress if plan.route else None
        other = self.other if plan.encoding == "product" and plan.route else None
        nxt = plan.next_move(here, progress, other)
        if nxt is None or not s.world.is_free(nxt):
            s.replan_requests += 1
            s.emit("off_policy", point=list(here), progress=progress, step=s.time_step,
                   note="no policy move from here: asking for a new plan")  # fmt: skip
            s.cond.notify_all()
            return None
        self.move_step = s.time_step
        if nxt == here:
            s.time_step += 1
            s.waits_flown += 1
            s.emit("wait", point=list(here), step=s.time_step, progress=progress)
            return None
        s.pilot_target = nxt
        return nxt, "step"

    def fly(self, target: Index3, kind: str) -> None:
        assert self.client is not None
        s = self.state
        ned = s.world.grid_to_ned(target)  # the grid never changes: no lock needed
        distance = _dist(self.position, ned)
        limit = 3.0 * distance / self.ctx.velocity + 10.0  # simulated seconds
        expired = self.ctx.flight_expiry(self.client, limit)
        try:
            ok = self.client.move_to(ned, self.ctx.velocity, math.inf, expired=expired)
        except ConnectionLost:
            # The move's time-out is on the simulator's clock; a reading on the way that
            # got no answer (rpc_timeout) raised ConnectionLost from here as well.
            if s.stopped:
                return
            if not self.client.ping():
                raise
            fs = self.ctx.failsafe
            what = f"within {limit:.1f} s (simulated)"
            if fs is None or not fs.move_unanswered(target, f"no answer {what}"):
                raise SimulatorError(  # the link is fine: the drone could not get there
                    f"the drone did not reach grid point {target} {what}"
                ) from None
            ok = False  # re-read where the drone is; rejoin after a re-check
        tel = self.client.telemetry()
        s.record_telemetry(tel)
        self.position = tel.position
        with s.cond:
            s.pilot_target = None
            check_collision(s, tel, self.ctx.collision_stamp)
            if s.stopped:
                return
            if self.ctx.mode == "policy":
                self._policy_arrived(target, tel)
            elif kind == "return" and (ok or _dist(tel.position, ned) <= ARRIVE_TOLERANCE):
                if self.ctx.mode == "timed":
                    s.time_step = self.move_step + 1
                s.steps_flown += 1
                s.pilot_point = target
                s.emit("step", how=kind, index=s.pilot_index, of=len(s.path) - 1,
                       point=list(target), step=s.time_step, path_id=s.pilot_path_id,
                       battery_left=self._battery_left())  # fmt: skip
                self._spend()
            elif ok or _dist(tel.position, ned) <= ARRIVE_TOLERANCE:
                if kind == "step":
                    moves = 1 if s.pilot_segment is None else s.pilot_segment[1] - s.pilot_index
                    s.pilot_index += moves
                    s.steps_flown += moves
                    if self.ctx.mode == "timed":
                        s.time_step = self.move_step + 1
                s.pilot_arrived = True
                s.pilot_point = target
                timed = (
                    {
                        "step": s.time_step,
                        "battery_left": self._battery_left(),
                        "late": round(self.late, 3),
                    }
                    if self.ctx.mode == "timed"
                    else {}
                )
                s.emit(
                    "step",
                    how=kind,
                    index=s.pilot_index,
                    of=len(s.path) - 1,
                    point=list(target),
                    path_id=s.pilot_path_id,
                    **timed,
                )
                if self.ctx.mode == "timed":
                    self._spend()
            else:
                s.pilot_arrived = False
                # Stopped part way along its path: rejoin at the nearest point (a new path,
                # published meanwhile, is joined at its own first point instead).
                if s.pilot_segment is not None and s.pilot_path_id == s.path_id:
                    i, j = s.pilot_segment
                    near = min(range(i, j + 1), key=lambda m: _dist(
                        tel.position, s.world.grid_to_ned(s.path[m])))  # fmt: skip
                    s.steps_flown += near - i
                    s.pilot_index = near
                same = s.pilot_path_id == s.path_id and s.pilot_index < len(s.path)
                s.emit(
                    "preempted", point=list(target), position=[round(v, 3) for v in tel.position],
                    rejoin=list(s.path[s.pilot_index] if same else s.path[0]),
                )  # fmt: skip
            s.pilot_segment = None
            s.cond.notify_all()


def run_sync(loops: list[Loop], state: MissionState, on_round: Callable[[], None]) -> None:
    """The synchronous twin: the loops' rounds in turn on this thread, one client each."""
    try:
        for loop in loops:
            if not loop.guarded(loop._connect) or not loop.guarded(loop.setup):
                return
        while not state.stopped:
            for loop in loops:
                with state.cond:
                    if state.stopped:
                        return
                    go = loop.ready()
                    if not go:
                        loop.idle()
                if go and not loop.guarded(loop.act):
                    return
            on_round()
            with state.cond:  # nothing to do this round: wait for the next poll
                if not any(lp.ready() for lp in loops) and not state.stopped:
                    state.cond.wait(timeout=min(lp.wait_timeout() for lp in loops))
    finally:
        for loop in loops:
            if loop.client is not None:
                loop.client.close()
