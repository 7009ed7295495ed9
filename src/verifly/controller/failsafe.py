"""Failsafes: what the controller does when the link, the engine or the plan fails.

Modelled on PX4 and ArduPilot: hold first, act after a configurable delay, and say so in
the event log (`failsafe` events with `failsafe`, the kind, and `action`; the field is
not called `kind` because every event's `kind` is already its type). Timings come from the
scenario's `[failsafe]` section (`scenario.FailsafeSettings`, simulated seconds).

* link (`failsafe="link"`): a call that raised `ConnectionLost` (a dropped connection, or an
  RPC past its deadline: every call has one) hands its loop to `link_lost`. The drone
  holds (`action="hold"`: the pilot commands nothing; the simulator's vehicle keeps its
  last goal or, with its own watchdog, hovers), and the loop reconnects with a bounded
  exponential back-off. When every loop is back (`action="reconnected"`), the pilot has
  re-read the vehicle's state and the checker re-checks the path from there before the
  pilot moves again (`action="resume"`). A link down past `link_land_after` ends the
  mission (`action="land"`, outcome `connection`): nothing can be commanded any more, so
  landing is the vehicle's own failsafe (the built-in simulator's `link_land_after`).
* move (`failsafe="move"`): a move whose answer never came although the link answers a
  ping; the pilot re-reads where the drone is and rejoins the path after a re-check, up
  to `max_move_failures` in a row (then the mission fails as before).
* engine (`failsafe="engine"`): the engine failed or timed out. During a path check the last
  plan is kept only if `trust.verify_path` finds its rest free in the current world
  (`action="continue"`), otherwise the drone holds; during a re-plan it holds
  (`action="hold"`) and plans again every `engine_hold` seconds until the engine
  recovers, or gives up as `engine` after the mission's hold time-out.
* trust (`failsafe="trust"`): a plan that `trust.verify_path` rejects is refused
  (`plan_refused`, an error event) and never published; the drone holds and plans again.
  The pilot flies only path ids that passed the check (`trusted`); `unchecked_moves`
  counts moves it was asked to make on any other (always 0 unless there is a bug).
* box (`failsafe="box"`): the drone is outside the box of operation (e.g. blown by wind):
  hold, then after `out_of_box_hold` re-plan back in (`hold`) or end the mission and land
  (`land`).
* battery (`failsafe="battery"`): in a timed mission the pilot calls `battery_spent` after
  every time step (battery = capacity - time steps flown, moves and waits alike), which
  calls `battery_level(level)`: at `battery_warn` it only warns; at `battery_return` the
  pilot leaves its plan and flies to the nearest safe landing, the free grid point
  straight below it at the lowest free layer above the ground (`safe_landing`; a
  vertical descent is the shortest way down and needs no planner time), and lands there
  (`action="landing"`); at `battery_land` it lands where it is. Both end the mission
  (outcome `error`, "battery ..."), and the controller then lands the vehicle instead of
  hovering (`wants_land`).

Clocks. The engine and box holds (`engine_hold`, the hold time-out, `out_of_box_hold`)
run on the simulator's clock, read from its time stamps (`MissionClock.sim_ns`): a
slow or paused simulator stretches them as it stretches the flight. The link timers
(`link_land_after`, the reconnect back-off) cannot: with the link down there is no
reading, so they count wall time at the nominal clock speed, as a network time-out must.

Collisions are not here: the watcher stops the mission with `collision` at once.

The loops meet the failsafe only through its hooks (`Loop.guarded` calls `before_act`,
`after_act`, `handle`), and it meets them only through theirs: a reconnected loop's
`reconnected()` (the pilot re-reads the vehicle there), the checker's `commit_point`,
`block` and `replan`; what a plan commands comes from the flight strategy
(`FlightStrategy.untrusted`). It imports none of the loops.

One module of ~520 lines, not one per failsafe: the kinds share one state under the
mission's lock and hand over to each other (a box or move hold asks for the re-check the
link uses, an engine failure consults the trust check and the checker's re-plan, the
battery return holds the pilot like a link hold), so split by kind each would reach into
the others' fields.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

from verifly.controller.strategies.base import FlightStrategy
from verifly.controller.strategies.path import PathStrategy
from verifly.errors import ConnectionLost, EngineError, VeriflyError
from verifly.simclient import NS, to_ns
from verifly.triples import index3
from verifly.trust import verify_path

if TYPE_CHECKING:
    from verifly.controller.checker import Checker
    from verifly.controller.loop import Loop
    from verifly.controller.state import MissionState
    from verifly.controller.strategies.base import FlightPlan
    from verifly.scenario import FailsafeSettings
    from verifly.simclient import ClientFactory, Telemetry
    from verifly.world import Index3, World

log = logging.getLogger("verifly.controller")


@dataclass
class LinkOutage:
    """One period with the link down, as measured (wall seconds since the mission start)."""

    lost_at: float
    detected_by: str
    back_at: float | None = None
    attempts: int = 0


@dataclass
class Failsafe:
    """The failsafe state of one mission; every method takes the state's lock itself."""

    state: MissionState
    settings: FailsafeSettings
    factory: ClientFactory
    hold_timeout: float = 60.0  # simulated seconds (the mission's)
    # What a plan commands, for the trust check: the mission's (`strategies.strategy_for`).
    strategy: FlightStrategy = field(default_factory=PathStrategy)
    down: set[str] = field(default_factory=set)  # loops reconnecting now
    recheck_pending: bool = False
    outages: list[LinkOutage] = field(default_factory=list)
    trusted: set[int] = field(default_factory=set)  # path ids that passed the trust check
    unchecked_moves: int = 0
    move_failures: int = 0
    engine_since: int | None = None  # sim stamp (ns) of the first engine failure in a row
    engine_failures: int = 0
    refused: int = 0
    box_since: int | None = None  # sim stamp (ns) the drone was first seen outside the box
    battery_stage: str | None = None
    engine_retry_at: int | None = None  # sim stamp (ns) the checker tries the engine again
    rejoin: bool = False  # the pilot should fly back to its path point (out of the box)
    return_target: Index3 | None = None  # battery: the safe landing point flown to
    wants_land: bool = False  # the mission ends with a landing where the drone is
    _pending_at_act: bool = False
    _replanning: bool = False

    # -- the loops' hooks (see loop.Loop.guarded) -----------------------------------------

    def before_act(self, loop: Loop) -> None:
        """Before a loop's round: note whether the checker's round is a re-check."""
        if loop.name == "checker":
            with self.state.cond:
                self._pending_at_act = self.needs_recheck()
                if self.engine_retry_at is not None and self._reached(self.engine_retry_at):
                    self.engine_retry_at = None

    def after_act(self, loop: Loop) -> None:
        """After a round that did not fail: a re-check done, an engine that answered."""
        if loop.name != "checker":
            return
        if self.engine_since is not None and self.engine_retry_at is None:
            self.engine_ok()
        if self._pending_at_act:
            with self.state.cond:
                ok = not self.state.blocked
            self.rechecked(ok, self.state.world_version)

    def checker_due(self) -> bool:
        """Extra reasons for the checker to run (lock held): a re-check, an engine retry."""
        if self.needs_recheck():
            return True
        return self.engine_retry_at is not None and self._reached(self.engine_retry_at)

    def handle(self, loop: Loop, exc: VeriflyError) -> bool:
        """A loop's round raised `exc`: True if a failsafe took it (the loop carries on)."""
        if isinstance(exc, ConnectionLost):
            return self.link_lost(loop, exc)
        if isinstance(exc, EngineError) and loop.name == "checker":
            return self._engine_in_checker(cast("Checker", loop), exc)
        return False

    def _engine_in_checker(self, checker: Checker, exc: EngineError) -> bool:
        s = self.state
        with s.cond:
            if s.stopped:
                return False
            k, _ = checker.commit_point()
            remaining = s.path[k:]
            problems = verify_path(s.world, remaining, None, s.world.goal_index)
            keep = not s.blocked and not problems
            if not keep and not s.blocked:
                checker.block(k, s.world_version, None)
        self.engine_failed("check" if keep else "plan", exc, keep)
        if not keep and not self._replanning:
            # The path cannot be kept: a re-plan may still work (e.g. only the check
            # model fails); if it fails too, hold and retry after `engine_hold`.
            self._replanning = True
            try:
                checker.replan()
                with s.cond:
                    replanned = not s.blocked
            except EngineError:
                replanned = False
            finally:
                self._replanning = False
            if replanned:
                with s.cond:
                    self.engine_retry_at = None
                    self.emit("engine", "replanned", note="new plan, trust-checked")
                # The engine answered: it has recovered now, not at the checker's
                # next round, which may never come before the goal.
                self.engine_ok()
                return True
        with s.cond:
            if self.engine_given_up():
                s.stop(
                    "engine",
                    f"engine failing for {self.hold_timeout:g} s (simulated): {exc}",
                )
                return False
            if keep:
                self.engine_retry_at = None
                if self.recheck_pending and not self.down:
                    self.recheck_pending = False
                    self.emit("link", "resume", version=s.world_version, checked_by="trust")
            else:
                self.engine_retry_at = self._sim_after(self.settings.engine_hold)
            s.cond.notify_all()
        return True

    def admit(self, plan: FlightPlan, start: Index3) -> bool:
        """Trust-check a plan before the checker publishes it (lock held); True: publish.

        A refused plan holds the drone and is planned again after `engine_hold`.
        """
        s = self.state
        problems = self.strategy.untrusted(s.world, plan, start)
        if problems:
            self.refuse(problems, start=list(start), engine=getattr(plan, "engine", ""))
            self.engine_retry_at = self._sim_after(self.settings.engine_hold)
            return False
        self.trusted.add(s.path_id + 1)
        return True

    def admit_first(self, plan: FlightPlan) -> None:
        """Trust-check the first plan before take-off; raises `EngineError` to refuse it."""
        with self.state.cond:
            start = getattr(plan, "start", None)
            problems = self.strategy.untrusted(self.state.world, plan, start)
            if problems:
                self.refuse(problems, start=list(start or ()), engine=getattr(plan, "engine", ""))
                raise EngineError(
                    "the engine's plan failed the independent check, not flown: "
                    + "; ".join(problems[:3])
                )
            self.trusted.add(self.state.path_id)

    def want_rejoin(self) -> bool:
        """The pilot asks once per round (lock held): fly back to the path point first?"""
        if self.rejoin:
            self.rejoin = False
            return True
        return False

    # -- helpers -------------------------------------------------------------------------

    def _wall(self, sim_seconds: float) -> float:
        """Link timers only: wall seconds at the nominal speed (no readings meanwhile)."""
        return self.state.clock.wall_for(sim_seconds)

    def _sim_now(self) -> int:
        now = self.state.clock.sim_ns()
        return 0 if now is None else now

    def _sim_after(self, sim_seconds: float) -> int:
        """The simulator stamp `sim_seconds` after the newest reading."""
        return self._sim_now() + to_ns(sim_seconds)

    def _reached(self, stamp: int) -> bool:
        return self.state.clock.reached(stamp)

    def emit(self, kind: str, action: str, **data: object) -> None:
        self.state.emit("failsafe", failsafe=kind, action=action, **data)

    def holding(self) -> bool:
        """True while the pilot must not start a move (called with the lock held)."""
        return bool(self.down) or self.recheck_pending or self.box_since is not None

    def may_fly(self, path_id: int) -> bool:
        """Whether the pilot may move along `path_id` now (called with the lock held)."""
        if self.holding():
            return False
        if path_id not in self.trusted:
            self.unchecked_moves += 1
            self.state.emit(
                "error", what="untrusted_plan", path_id=path_id, note="not flown: unchecked"
            )
            return False
        return True

    def trust(self, path_id: int) -> None:
        with self.state.cond:
            self.trusted.add(path_id)

    # -- link ----------------------------------------------------------------------------

    def link_lost(self, loop: Loop, exc: BaseException) -> bool:
        """Hold and reconnect `loop`'s client. True: carry on; False: the mission ended."""
        s, cfg = self.state, self.settings
        with s.cond:
            if s.stopped:
                return False
            now = s.clock.wall()
            first = not self.down and (not self.outages or self.outages[-1].back_at is not None)
            self.down.add(loop.name)
            if first:
                self.outages.append(LinkOutage(now, loop.name))
                self.emit("link", "hold", detected_by=loop.name, message=str(exc))
            self.recheck_pending = True
            outage = self.outages[-1]
            s.cond.notify_all()
        if loop.client is not None:
            loop.client.close()
            loop.client = None
        delay, max_delay = (float(v) for v in cfg.reconnect_backoff)
        while True:
            with s.cond:
                if s.stopped:
                    return False
                waited = s.clock.wall() - outage.lost_at
                if waited >= self._wall(cfg.link_land_after):
                    self.emit(
                        "link",
                        "land",
                        down_for=round(waited, 3),
                        note="link down past link_land_after: the vehicle's own failsafe lands",
                    )
                    s.stop(
                        "connection",
                        f"link to the simulator down for {waited:.1f} s (wall): mission ended, "
                        "landing is left to the vehicle's failsafe",
                    )
                    return False
            try:
                client = self.factory()
            except VeriflyError:
                client = None
            if client is not None:
                try:
                    client.ping()
                    loop.client = client
                    break
                except ConnectionLost:
                    client.close()
            with s.cond:
                outage.attempts += 1
                s.cond.wait_for(lambda: s.stopped, timeout=delay)
            delay = min(max_delay, delay * 2.0)
        try:
            loop.reconnected()  # the pilot re-reads where the drone is
        except ConnectionLost as again:
            return self.link_lost(loop, again)
        with s.cond:
            self.down.discard(loop.name)
            if not self.down and outage.back_at is None:
                outage.back_at = s.clock.wall()
                self.emit(
                    "link",
                    "reconnected",
                    down_for=round(outage.back_at - outage.lost_at, 4),
                    attempts=outage.attempts,
                    note="holding until the path is re-checked from the drone's position",
                )
            s.cond.notify_all()
        return True

    def move_unanswered(self, target: Any, message: str) -> bool:
        """A move got no answer but the link pings: True to re-read and rejoin."""
        with self.state.cond:
            self.move_failures += 1
            if self.move_failures > self.settings.max_move_failures:
                return False
            self.recheck_pending = True
            self.emit(
                "move", "hold", target=list(target), failures=self.move_failures, message=message
            )
            return True

    def needs_recheck(self) -> bool:
        """Whether the checker should re-check now (called with the lock held)."""
        return self.recheck_pending and not self.down

    def rechecked(self, ok: bool, version: int) -> None:
        """The checker re-checked the path after a hold (ok: it may be flown)."""
        with self.state.cond:
            if not self.recheck_pending:
                return
            self.recheck_pending = False
            self.move_failures = 0
            self.emit("link", "resume" if ok else "replan", version=version)
            self.state.cond.notify_all()

    # -- engine and trust ----------------------------------------------------------------

    def engine_failed(self, during: str, exc: BaseException, continue_ok: bool) -> None:
        """Record an engine failure; `continue_ok`: the current path was re-checked safe."""
        with self.state.cond:
            self.engine_failures += 1
            if self.engine_since is None:
                self.engine_since = self._sim_now()
            action = "continue" if continue_ok else "hold"
            self.emit(
                "engine",
                action,
                during=during,
                message=str(exc),
                retry_in=self.settings.engine_hold if not continue_ok else None,
            )

    def engine_ok(self) -> None:
        with self.state.cond:
            if self.engine_since is not None:
                self.emit(
                    "engine",
                    "recovered",
                    down_for=round((self._sim_now() - self.engine_since) / NS, 4),
                )
                self.engine_since = None

    def engine_given_up(self) -> bool:
        """Whether the engine has failed for longer than the hold time-out (lock held)."""
        return self.engine_since is not None and self._reached(
            self.engine_since + to_ns(self.hold_timeout)
        )

    def refuse(self, problems: list[str], **data: object) -> None:
        with self.state.cond:
            self.refused += 1
            self.state.emit("plan_refused", problems=problems, **data)
            self.emit("trust", "hold", problems=problems[:3])

    # -- box and battery -----------------------------------------------------------------

    def check_box(self, tel: Telemetry) -> None:
        """Hold when the drone is outside the grid's box; then re-plan in or land."""
        s = self.state
        with s.cond:
            world = s.world
            lo = world.grid_to_ned((0, 0, 0))
            hi = world.grid_to_ned(index3(n - 1 for n in world.shape))
            slack = 0.5 * float(world.grid.alpha) / 100.0 if hasattr(world.grid, "alpha") else 0.5
            inside = all(
                min(a, b) - slack <= p <= max(a, b) + slack
                for p, a, b in zip(tel.position, lo, hi, strict=True)
            )
            now = self._sim_now()
            if inside:
                if self.box_since is not None:
                    self.box_since = None
                    self.recheck_pending = True
                    self.emit("box", "back_inside", position=[round(v, 3) for v in tel.position])
                    s.cond.notify_all()
                return
            if self.box_since is None:
                self.box_since = now
                self.emit("box", "hold", position=[round(v, 3) for v in tel.position])
                s.cond.notify_all()
                return
            if now - self.box_since >= to_ns(self.settings.out_of_box_hold):
                if self.settings.out_of_box_action == "land":
                    self.emit("box", "land", position=[round(v, 3) for v in tel.position])
                    s.stop("error", "the drone left the box of operation: landing")
                else:
                    # Re-plan back in: the pilot rejoins its path point (inside the box).
                    self.box_since = None
                    self.recheck_pending = True
                    self.rejoin = True
                    self.emit("box", "replan", position=[round(v, 3) for v in tel.position])
                    s.cond.notify_all()

    def battery_level(self, level: float) -> str | None:
        """The battery action due at `level` (warn, return, land), each emitted once."""
        cfg = self.settings
        stage = None
        if cfg.battery_land is not None and level <= cfg.battery_land:
            stage = "land"
        elif cfg.battery_return is not None and level <= cfg.battery_return:
            stage = "return"
        elif cfg.battery_warn is not None and level <= cfg.battery_warn:
            stage = "warn"
        order = {None: 0, "warn": 1, "return": 2, "land": 3}
        with self.state.cond:
            if stage is not None and order[stage] > order[self.battery_stage]:
                self.battery_stage = stage
                self.emit("battery", stage, level=level)
                if stage == "land":
                    self.wants_land = True
                    self.state.stop("error", f"battery at {level:g}: landing (battery_land)")
        return self.battery_stage

    def battery_spent(self, level: float, here: Index3) -> None:
        """After a time step (lock held): the battery action due; on `return`, where to."""
        before = self.battery_stage
        stage = self.battery_level(level)
        if stage == "return" and before != "return" and not self.state.stopped:
            self.return_target = safe_landing(self.state.world, here)
            self.emit(
                "battery",
                "returning",
                level=level,
                at=list(here),
                to=list(self.return_target),
                note="leaving the plan for the nearest safe landing (straight down)",
            )
            self.state.cond.notify_all()

    def landed_safe(self, here: Index3, level: float | None) -> None:
        """The pilot reached the safe landing point (lock held): land, end the mission."""
        self.emit("battery", "landing", at=list(here), level=level)
        self.wants_land = True
        self.state.stop("error", f"battery low: returned to {here} and landing (battery_return)")

    # -- figures -------------------------------------------------------------------------

    def summary(self) -> dict[str, object]:
        with self.state.cond:
            outs = [
                {
                    "lost_at": round(o.lost_at, 4),
                    "back_at": None if o.back_at is None else round(o.back_at, 4),
                    "detected_by": o.detected_by,
                    "attempts": o.attempts,
                }
                for o in self.outages
            ]
            return {
                "outages": outs,
                "unchecked_moves": self.unchecked_moves,
                "engine_failures": self.engine_failures,
                "refused": self.refused,
                "trusted_paths": len(self.trusted),
            }


def safe_landing(world: World, here: Index3) -> Index3:
    """The nearest safe landing below `here`: straight down to the lowest free layer.

    The ground (and anything standing on it) is blocked in the controller's world, so
    the point above the first blocked point below, or layer 0, is where the drone can
    set down; every point on the way is free, so the descent needs no plan.
    """
    x, y, z = here
    while z > 0 and world.is_free((x, y, z - 1)):
        z -= 1
    return (x, y, z)
