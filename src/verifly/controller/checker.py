"""The path checker: on every world change, is the rest of the plan still possible?

`Checker` wakes on every new world version. It first checks the remaining path (from
the point the pilot is committed to) against the blocked mask, which costs microseconds
and, when it fails, stops the pilot at once; then it asks the engine with the flight
strategy's check (`FlightStrategy.check`: the seed's path-check model, or the mission
check). When the plan is no longer possible it plans a new one from the committed point
(`FlightStrategy.new_plan`, e.g. the new-path model) and publishes it; when there is
none, the drone holds and the checker tries again on the next change, until
`hold_timeout` passes without a path (the goal is then unreachable). It is the only
writer of the path, the plan and the commitment.

The committed point: while the pilot flies a segment, the drone is committed to every
point it can no longer stop before (`Checker.braking`: v·t + v²/2a ahead); a block
beyond those: the checker preempts the segment with a newer `moveToPosition` to the
first point it can stop at and replans from there; a block among them: it brakes at
once (`hover`) and says so. One move at a time, the strategy says where
(`FlightStrategy.commit_point`). A preempt is sent only once the simulator has taken
any move the pilot decided before the block (`_after_pilot_move`), so it is the
simulator's last command, whatever the two threads' timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from verifly.controller.context import MissionContext
from verifly.controller.flight import dist, stop_distance
from verifly.controller.loop import Loop
from verifly.simclient import NS, to_ns
from verifly.world import Index3, World


@dataclass(frozen=True)
class Braking:
    """The braking horizon of a drone flying a segment (path indices on its path)."""

    stop: int  # the first point it can still stop at
    ahead: int  # the first point ahead of it
    speed: float  # m/s at the reading
    distance: float  # m it flies before it is at rest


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
        return self.ctx.strategy.commit_point(self.state)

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
        length = dist(a, end)
        unit = tuple((q - p) / length for p, q in zip(a, end, strict=True))
        along = sum((p - q) * u for p, q, u in zip(tel.position, a, unit, strict=True))
        speed = math.sqrt(sum(v * v for v in tel.velocity))
        now = s.clock.estimate_ns()
        age = 0.0 if now is None else max(0.0, (now - tel.stamp_ns) / NS)
        reach = stop_distance(speed, self.ctx.max_acceleration, age + self.ctx.reaction,
                              self.ctx.velocity)  # fmt: skip
        at = [dist(a, grid(s.path[m])) for m in range(i, j + 1)]
        stop = next((i + n for n, d in enumerate(at) if d >= along + reach), j)
        ahead = next((i + n for n, d in enumerate(at) if d > along), j)
        return Braking(stop=stop, ahead=ahead, speed=speed, distance=reach)

    def block(self, k: int, version: int, first_blocked: Index3 | None, **more: object) -> None:
        """Hold the drone at path point `k` (lock held): the pilot starts no move."""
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

    def _after_pilot_move(self) -> None:
        """Before a preempt (lock held): wait until the simulator has taken a move the pilot
        decided before the block (`pilot_sending`), so the preempt reaches it after that
        move, never before. Bounded by the send's own reply time-outs (a send and a ping,
        and a reading on a gusty link): past that the link is down, and the preempt goes."""
        s = self.state
        if not s.pilot_sending:
            return
        s.emit("preempt_waits", note="the pilot's move, decided before the block, is on "
               "its way to the simulator: the preempt follows it")  # fmt: skip
        s.cond.wait_for(
            lambda: not s.pilot_sending or s.stopped, timeout=3.0 * self.ctx.rpc_timeout
        )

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
                self.block(k, version, first_bad, inside_braking_distance=False, **figures)
            else:
                b = s.path.index(bad_in, seg[0])
                k = next((m for m in range(b - 1, seg[0] - 1, -1) if s.world.is_free(s.path[m])),
                         seg[0])  # fmt: skip
                self.block(k, version, bad_in, inside_braking_distance=True, **figures)
            target = s.path[k]
            self._after_pilot_move()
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
        strategy = self.ctx.strategy
        with s.cond:
            asked = s.replan_requests != s.requests_served
            s.requests_served = s.replan_requests
        if asked or strategy.replans_on_change:
            # Off the policy, or a world the policy was not computed for: a new policy.
            with s.cond:
                here = s.pilot_point or s.path[0]
                if not s.blocked:
                    s.blocked = True
                    s.emit("blocked", at=list(here), first_blocked=None, version=s.world_version)
                s.commit = here
                s.cond.notify_all()
            self.replan()
            return
        with s.cond:
            version = s.world_version
            snap = s.world.copy()
            brk = None if s.blocked else self.braking()
            if brk is not None:
                k, preempt = brk.stop, None
            else:
                k, preempt = strategy.check_from(s)
            remaining = s.path[k:]
            first_bad = next((p for p in s.path[brk.ahead :] if not snap.is_free(p)), None) \
                if brk is not None else next((p for p in remaining if not snap.is_free(p)), None)  # fmt: skip
            s.checked_version = version
            if first_bad is not None and brk is None:
                self.block(k, version, first_bad)
            holding = s.blocked or first_bad is not None
        if brk is not None and first_bad is not None:
            self._stop_segment(brk, first_bad, version)
        if preempt is not None and first_bad is not None:
            with s.cond:
                self._after_pilot_move()
            self.client.cancel()
            s.emit("preempt", target=list(preempt))
        ok = first_bad is None
        if len(remaining) > 1:
            res = strategy.check(self, snap, k, remaining)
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
        if ok and holding and not strategy.resumes_after_hold:
            ok = False  # the hold broke the schedule: re-plan from the step we are at
        if ok:
            with s.cond:
                if holding and s.world_version == version and s.blocked:
                    s.blocked, s.commit = False, None
                    self.hold_since = None
                    s.emit("resume", path_id=s.path_id, version=version)
                    s.cond.notify_all()
            return
        self.replan()

    def replan(self) -> None:
        """Hold where the drone is committed, plan from there, publish a trusted plan."""
        assert self.client is not None
        s = self.state
        with s.cond:
            brk = None if s.blocked else self.braking()
            if not s.blocked and brk is None:  # the engine said no where the mask said yes
                k, _ = self.commit_point()
                self.block(k, s.world_version, None)
        if brk is not None:  # ... while the drone flies a segment: stop it first
            self._stop_segment(brk, None, s.world_version)
        with s.cond:
            start = s.commit
            assert start is not None
            version = s.world_version
            snap: World = s.world.copy()
            s.checked_version = version
        plan, more = self.ctx.strategy.new_plan(self, snap, start)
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
                # both name start_step: the replan's wins
                **{**self.ctx.strategy.figures(plan), **common},
            )
            s.cond.notify_all()
