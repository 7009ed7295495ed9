"""Flight control: take off, fly the strategy's moves on time, record where the drone is.

`Pilot` owns the vehicle's moves. Each round it waits until the flight strategy says the
next move is due (`FlightStrategy.due_stamp`, read on the simulator's own clock), asks
it for the next target (`decide`), sends one `moveToPosition` with a time-out on the
simulator's clock, and hands the outcome back (`landed`). It hovers while the checker
holds the drone (`blocked`) or a failsafe does, and adopts a new path at its first point.
The battery failsafe's return is the pilot's own: straight down to the safe landing,
each step trust-checked. After a lost link the failsafe asks it to re-read the vehicle
(`reconnected`) before anything moves again. It is the only writer of the position on the
path, the steps, waits and time steps flown.
"""

from __future__ import annotations

import math

from verifly.controller.context import MissionContext
from verifly.controller.failsafe import safe_landing
from verifly.controller.flight import ARRIVE_TOLERANCE, dist
from verifly.controller.loop import Loop, check_collision
from verifly.controller.strategies.base import Decision
from verifly.controller.timing import StepClock
from verifly.errors import ConnectionLost, SimulatorError
from verifly.simclient import NS, Telemetry, to_ns
from verifly.trust import verify_path
from verifly.world import Index3, Vec3

SETTLE_SPEED = 0.05  # m/s: at rest enough to turn (see Pilot.settle)
SETTLE_HOLD_S = 0.06  # simulated s the drone stays that slow
SETTLE_POLL_S = 0.02  # simulated s between readings while settling
SETTLE_LIMIT_S = 2.0  # simulated s at most


class Pilot(Loop):
    """Flight control: the strategy's moves on time; hover while blocked; adopt new paths."""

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
        # The pilot's link may carry the injected gusts (see verifly.testing.gusts).
        self.client = (self.ctx.pilot_factory or self.ctx.factory)()

    def setup(self) -> None:
        assert self.client is not None
        c, s = self.client, self.state
        c.enable_api(True)
        c.arm(True)
        tel = c.telemetry()
        s.record_telemetry(tel)
        self.position = tel.position
        s.clock.zero_ns = tel.stamp_ns
        held = tel
        self.took_off = True
        if self.ctx.takeoff:
            # The take-off is a hold at the start, where the drone comes to rest before its
            # first move: AirSim's takeoff climbs 3 m blind (into a box over the start),
            # and a climb left to run into the first segment flies it off that line.
            c.take_off_holding(tel.position, self.ctx.velocity)
            held = self.settle(c.telemetry())
            self.position = held.position
        s.emit(
            "takeoff", position=list(tel.position), sim_stamp=tel.sim_time, stamp_ns=tel.stamp_ns,
            held_ns=held.stamp_ns,
        )  # fmt: skip
        self.ctx.strategy.start(self)

    def start_steps(self) -> None:
        """Fly to the start point and start the mission's step clock there (pilot thread).

        Timed flight starts on its clock at the start point: no 3 m climb meanwhile.
        """
        assert self.client is not None
        c, s = self.client, self.state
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

    # -- the schedule ---------------------------------------------------------------------

    def due_stamp(self) -> int | None:
        """The simulator stamp (ns) at which the next move may start (lock held); None: now,
        -1: never (the steps have not been set up)."""
        if self.returning():
            return None
        return self.ctx.strategy.due_stamp(self)

    def _time_left(self) -> int:
        """Nanoseconds until the next move is due, by the estimate (> 0: not yet)."""
        due, now = self.due_stamp(), self.state.clock.estimate_ns()
        if due == -1:
            return 1  # no steps yet
        if due is None or now is None:
            return 0
        return due - now

    def wait_timeout(self) -> float:
        due = self.due_stamp()
        if due is None or due == -1:
            return 1.0
        return self.state.clock.wall_until(due)

    def returning(self) -> bool:
        """The battery failsafe sent the drone to its safe landing (lock held)."""
        fs = self.ctx.failsafe
        return fs is not None and fs.return_target is not None

    def ready(self) -> bool:
        s, fs = self.state, self.ctx.failsafe
        if fs is not None and fs.return_target is not None:
            return not fs.down  # the descent ignores paths and blocks
        if s.blocked:
            return False
        if fs is not None and fs.holding():
            return False
        if s.replan_requests != s.requests_served or self._time_left() > 0:
            return False  # a new plan asked for, or the next move not due yet
        if s.path_id != s.pilot_path_id:
            return True
        return self.guard_version is None or self.guard_version != s.world_version

    def decide(self) -> Decision | None:
        """The next point to fly to (with the lock held), or None (goal, blocked, guard)."""
        s = self.state
        if s.blocked or s.stopped:
            return None
        if self.returning():
            return self._decide_return()
        return self.ctx.strategy.decide(self)

    def _decide_return(self) -> Decision | None:
        """One step down to the safe landing, trust-checked; there, land (lock held)."""
        s, fs = self.state, self.ctx.failsafe
        assert fs is not None
        here = s.world.ned_to_grid(self.position)
        fs.return_target = target = safe_landing(s.world, here)  # the world may have moved
        if target == here:
            fs.landed_safe(here, self.battery_left())
            return None
        below = (here[0], here[1], here[2] - 1)
        problems = verify_path(s.world, [here, below], here, None)
        if problems:  # never here: safe_landing only goes through free points
            fs.refuse(problems, start=list(here), engine="battery return")
            fs.landed_safe(here, self.battery_left())
            return None
        s.pilot_target = below
        return below, "return"

    def act(self) -> None:
        # Off the step clock a move is always due: no reading, no extra turn of the lock.
        if self.ctx.strategy.clocked and not self._on_time():
            return
        with self.state.cond:
            decision = self.decide()
            if decision is not None:
                self.ctx.strategy.before_move(self)
                self.state.pilot_sending = True  # until the simulator has taken the move
        if decision is not None:
            self.fly(*decision)

    def _on_time(self) -> bool:
        """The simulator's own clock (not the estimate) says the move is due; then the
        strategy observes what it needs (e.g. the other drone's progress)."""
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
        return self.ctx.strategy.observe(self)

    # -- the battery ----------------------------------------------------------------------

    def spend(self) -> None:
        """The battery failsafe after time steps were spent (lock held)."""
        fs, cap = self.ctx.failsafe, self.ctx.battery_capacity
        if fs is None or cap is None or self.state.stopped:
            return
        fs.battery_spent(cap - self.state.time_step, self.state.world.ned_to_grid(self.position))

    def battery_left(self, step: int | None = None) -> int | None:
        """The battery at time step `step` (default: now): capacity - steps, or None."""
        cap = self.ctx.battery_capacity
        s = self.state
        return None if cap is None else cap - (s.time_step if step is None else step)

    # -- one move -------------------------------------------------------------------------

    def fly(self, target: Index3, kind: str) -> None:
        """One move, decided with `pilot_sending` set: it stays set until the simulator has
        taken the move, and the checker sends no preempt meanwhile. The two talk to the
        simulator on two connections, which it serves in no order between them; so a stop
        decided after this move could otherwise reach it first, and the move would fly
        on through it, into the wall the drone had been stopped for."""
        assert self.client is not None
        s = self.state
        ned = s.world.grid_to_ned(target)  # the grid never changes: no lock needed
        distance = dist(self.position, ned)
        limit = 3.0 * distance / self.ctx.velocity + 10.0  # simulated seconds
        expired = self.ctx.flight_expiry(self.client, limit)
        try:
            try:
                ok = self.client.move_to(
                    ned, self.ctx.velocity, math.inf, expired=expired, taken=self._taken
                )
            finally:
                self._taken()  # also when the move was never sent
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
        tel = self.settle(self.client.telemetry())
        self.position = tel.position
        with s.cond:
            s.pilot_target = None
            check_collision(s, tel, self.ctx.collision_stamp)
            if s.stopped:
                return
            self.ctx.strategy.landed(self, target, kind, ok, tel)
            s.pilot_segment = None
            s.cond.notify_all()

    def settle(self, tel: Telemetry) -> Telemetry:
        """Wait, on the simulator's clock, until the drone is at rest after a move.

        A move ends within a few centimetres of its point still at about 1 m/s; the next
        one, at a turn, would carry that speed across its new line (31 cm off it at
        5 m/s). At rest first, the drone turns within the tracking tolerance the grid's
        clearance counts on (`discovery.TRACKING_TOLERANCE_CM`). A turn costs the
        braking, about 0.15 simulated s. Bounded by `SETTLE_LIMIT_S`, as a gust may keep
        the drone from ever resting.
        """
        assert self.client is not None
        s = self.state
        s.record_telemetry(tel)
        until = tel.stamp_ns + to_ns(SETTLE_LIMIT_S)
        # At rest over SETTLE_HOLD_S of simulated time, not on one reading: one slow
        # reading can be the turning point of an overshoot (the next move then started
        # 10 cm off its line), and on a loaded host two readings can carry one stamp.
        slow_since: int | None = None
        while tel.stamp_ns < until and not s.stopped:
            if math.hypot(*tel.velocity) > SETTLE_SPEED:
                slow_since = None
            elif slow_since is None:
                slow_since = tel.stamp_ns
            elif tel.stamp_ns - slow_since >= to_ns(SETTLE_HOLD_S):
                break
            with s.cond:
                s.cond.wait(self.ctx.wall(SETTLE_POLL_S))
            tel = self.client.telemetry()
            s.record_telemetry(tel)
        return tel

    def _taken(self) -> None:
        """The simulator has taken the running move (or it was never sent): a preempt may
        follow it now."""
        s = self.state
        with s.cond:
            if s.pilot_sending:
                s.pilot_sending = False
                s.cond.notify_all()

    def reconnected(self) -> None:
        """After a lost link (pilot thread): re-read the vehicle and settle on the path
        point it is at, so the re-check starts from where the drone really is."""
        assert self.client is not None
        s = self.state
        tel = self.client.telemetry()
        s.record_telemetry(tel)
        self.position = tel.position
        with s.cond:
            if s.pilot_path_id != s.path_id or not s.path:
                return
            s.rejoin_segment(tel.position)  # cut off mid-segment: go on from there
            i = s.pilot_index
            here = s.path[i]
            nxt = s.path[i + 1] if i + 1 < len(s.path) else None
            if (
                nxt is not None
                and s.pilot_target == nxt
                and dist(tel.position, s.world.grid_to_ned(nxt)) <= ARRIVE_TOLERANCE
            ):
                s.pilot_index += 1
                s.steps_flown += 1
                s.pilot_arrived = True
            else:
                s.pilot_arrived = dist(tel.position, s.world.grid_to_ned(here)) <= ARRIVE_TOLERANCE
            s.pilot_target = None
            s.emit(
                "failsafe",
                failsafe="link",
                action="state_reread",
                position=[round(v, 3) for v in tel.position],
                index=s.pilot_index,
                at_point=s.pilot_arrived,
            )
