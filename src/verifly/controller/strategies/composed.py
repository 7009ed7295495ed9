"""Flying a composed policy: any mix of features, one decision per time step.

A composed plan (`planning.composed.plan_policy`, kind "composed") is a policy over the
whole state of the mission's one PRISM program (`model.composed`): our grid point, the
crash flag `c`, the cost-area wait counter `w`, the battery `b`, the known drones' clock
`t`, and for each probabilistic drone `j` its progress `k<j>` with either its point
`q<j>x..z` (with wind) or its hit flag `h<j>` (without). Its rows
(`plan.extra["state_policy"]`) say the action in every state the policy reaches.

Each time step, on the simulator's clock (`timing.StepClock`), the pilot builds that
state from what it observes: the grid point actually reached (a gust may have moved it),
battery left = capacity minus every time step spent (moves, drifts, waits and noops, and
the steps hovered while a new plan was made), the clock `t` = the time step, each
probabilistic drone's progress from its point read from the simulator just before the
step, and the wait counter from the cost areas of the point last entered. It looks the
action up and flies it: a move is one grid move, `wait` and `noop` hover one step. With
a probabilistic drone it observes and commands a fraction of a step early (`GUARD`), as
`policy.py` does. Where no row matches (a state the policy never reaches, or its move is
now blocked) it asks the checker for a new plan from where it is, on the battery left and
at the time step the new plan will start (`planning.plan(start=, step=, battery_level=)`).

Battery: the plan guarantees the goal with charge >= 0; a decision with the charge spent
away from the goal stops the flight (`battery`), and every step goes through the battery
failsafe (`Pilot.spend`), unchanged.

Unlike the other strategies this one keeps what it observed (`Observed`: each drone's
progress and point, the waits owed), because the composed state holds it and the shared
`MissionState` has no field for several drones; only the pilot thread writes it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

from verifly.controller.strategies.base import Decision, MeasuredFlight
from verifly.controller.strategies.timed import TimedStrategy, replan_mission
from verifly.model.costs import NOOP, wait_steps_at
from verifly.model.missions import cost_areas_of
from verifly.moves import MOVES, WAIT
from verifly.planning import progress_of
from verifly.triples import index3
from verifly.trust import verify_path

if TYPE_CHECKING:
    from verifly.controller.checker import Checker
    from verifly.controller.context import MissionContext
    from verifly.controller.pilot import Pilot
    from verifly.controller.state import MissionState
    from verifly.controller.strategies.base import FlightPlan
    from verifly.model.costs import CostArea
    from verifly.model.features import Mission
    from verifly.simclient import Telemetry
    from verifly.world import Index3, World

SHIFTS: dict[str, tuple[int, int, int]] = {m.action: m.vector for m in MOVES}
HOVERS = (WAIT, NOOP)
_SCHEDULE = TimedStrategy()  # holds no state: its re-plan timing is ours


def rows_of(plan: Any) -> list[tuple[dict[str, int], str]]:
    """The policy's rows (state valuation, action) from the plan's `state_policy`."""
    rows = plan.extra.get("state_policy", ()) if plan is not None else ()
    return [({k: int(v) for k, v in r["state"].items()}, str(r["action"])) for r in rows]


def action_at(
    rows: Sequence[tuple[Mapping[str, int], str]], state: Mapping[str, int]
) -> str | None:
    """The action of the first row whose every variable has its value in `state` (Storm
    leaves out variables no command changes, as `ComposedPlan.action_at`)."""
    for row, action in rows:
        if all(k in state and state[k] == v for k, v in row.items()):
            return action
    return None


@dataclass
class Observed:
    """What the composed state holds beyond our point and the clock (pilot thread)."""

    progress: dict[str, int] = field(default_factory=dict)  # probabilistic drone -> k
    points: dict[str, Index3] = field(default_factory=dict)  # ... -> its grid point
    owed: int = 0  # cost-area waits still owed at the point last entered


class ComposedStrategy(MeasuredFlight):
    """A composed policy: the action of the state observed, once per time step."""

    name: ClassVar[str] = "composed"
    replans_on_change: ClassVar[bool] = True  # a world the policy was not computed for
    GUARD: ClassVar[float] = 0.15  # with a probabilistic drone: observe this early

    def __init__(self) -> None:
        self.seen = Observed()
        self._rows: tuple[int, list[tuple[dict[str, int], str]]] = (-1, [])

    # -- the mission's features -----------------------------------------------------------

    @staticmethod
    def _prob(ctx: MissionContext) -> tuple[Any, ...]:
        return tuple(getattr(ctx.features, "probabilistic_drones", ()))

    def rows(self, state: MissionState) -> list[tuple[dict[str, int], str]]:
        """The current plan's rows, parsed once per plan."""
        if self._rows[0] != state.path_id:
            self._rows = (state.path_id, rows_of(state.plan))
        return self._rows[1]

    def composed_state(self, pilot: Pilot, here: Index3) -> dict[str, int]:
        """The model's state as observed now (lock held); see `state_of`."""
        ctx = pilot.ctx
        return state_of(ctx.features, here, pilot.state.time_step, ctx.battery_capacity, self.seen)

    # -- the pilot ------------------------------------------------------------------------

    def due_stamp(self, pilot: Pilot) -> int | None:
        s, clock = pilot.state, pilot.state.step_clock
        if clock is None:
            return -1
        step = max(s.time_step, _plan_step(s.plan))
        guard = self.GUARD if self._prob(pilot.ctx) else 0.0
        return int(clock.stamp(step) - round(guard * clock.duration))

    def observe(self, pilot: Pilot) -> bool:
        """Each probabilistic drone's point and progress, read just before the step."""
        assert pilot.client is not None
        s = pilot.state
        for d in self._prob(pilot.ctx):
            with s.cond:
                flown = s.others.get(d.name)
                # The model steps every drone with us: decide step k only once it has
                # taken its steps up to k (after a stall we would act on a stale point).
                if flown is not None and flown["step"] < s.time_step:
                    return False
            theirs = pilot.client.telemetry(vehicle=d.name).position
            origin = s.world.grid_to_ned(tuple(d.grid_path[0]))
            world_ned = (theirs[0] + origin[0], theirs[1] + origin[1], theirs[2] + origin[2])
            point = s.world.ned_to_grid(world_ned)
            route = [tuple(p) for p in d.grid_path]
            self.seen.points[d.name] = point
            self.seen.progress[d.name] = progress_of(
                route, point, self.seen.progress.get(d.name, 0)
            )
        return True

    def _catch_up(self, pilot: Pilot) -> None:
        """Steps that began while the drone held (a re-plan, a stall, a move that landed
        late) were hovered: book them, so the battery counts every time step spent, and
        pay the cost-area waits owed with them, since while `w>0` the model's only hover
        is `[noop]` (lock held). Unpaid, a late landing on a park point left `w=1` in a
        state the policy never reaches, and the re-plan it asked for cost the battery."""
        s, clock = pilot.state, pilot.state.step_clock
        now = s.clock.sim_ns()
        if clock is None or now is None:
            return
        guard = self.GUARD if self._prob(pilot.ctx) else 0.0
        current = (now + round(guard * clock.duration) - clock.t0) // clock.duration
        if current > s.time_step:
            here = s.pilot_point
            s.emit("hovered", point=list(here) if here else None, steps=current - s.time_step,
                   from_step=s.time_step, battery_left=pilot.battery_left(current))  # fmt: skip
            s.waits_flown += current - s.time_step
            self.seen.owed = max(0, self.seen.owed - (current - s.time_step))
            s.time_step = current
            pilot.spend()

    def decide(self, pilot: Pilot) -> Decision | None:
        """The policy's action in the state observed (lock held)."""
        s = pilot.state
        here = self.point_to_decide_from(pilot)
        if here is None:
            return None
        self._catch_up(pilot)
        if s.stopped:
            return None
        left = pilot.battery_left()
        if left is not None and left <= 0:
            s.emit("battery", stage="empty", level=left, at=list(here),
                   note="the charge is spent away from the goal: against the plan")  # fmt: skip
            s.stop("error", f"battery empty at {here} after {s.time_step} time steps")
            return None
        state = self.composed_state(pilot, here)
        action = action_at(self.rows(s), state)
        shift = SHIFTS.get(action or "")
        nxt = (
            None if shift is None else (here[0] + shift[0], here[1] + shift[1], here[2] + shift[2])
        )
        if action not in HOVERS and (nxt is None or not s.world.is_free(nxt)):
            s.replan_requests += 1
            s.emit("off_policy", point=list(here), state=state, action=action, step=s.time_step,
                   note="no policy move from here: asking for a new plan")  # fmt: skip
            s.cond.notify_all()
            return None
        pilot.move_step = s.time_step
        if nxt is None:  # wait / noop: hover one step
            s.time_step += 1
            s.waits_flown += 1
            if action == NOOP:
                self.seen.owed = max(0, self.seen.owed - 1)
            s.emit("wait", point=list(here), step=s.time_step, action=action,
                   battery_left=pilot.battery_left())  # fmt: skip
            pilot.spend()
            return None
        s.pilot_target = nxt
        return nxt, "step"

    def landed(self, pilot: Pilot, target: Index3, kind: str, ok: bool, tel: Telemetry) -> None:
        """Where the drone actually is is its state (it may have drifted); the step is
        spent, and the point reached owes its cost-area waits."""
        point = self.land_measured(pilot, tel)
        self.seen.owed = wait_steps_at(_areas(pilot.ctx, pilot.state.world), point)
        self.emit_step(pilot, point, target, battery_left=pilot.battery_left())
        pilot.spend()

    def arrival_figures(self, pilot: Pilot) -> dict[str, object]:
        return {"time_steps": pilot.state.time_step, "battery_left": pilot.battery_left()}

    # -- the checker ----------------------------------------------------------------------

    def new_plan(self, checker: Checker, snap: World, start: Index3) -> tuple[Any, dict[str, Any]]:
        """As a schedule's: from the step the new plan will start at (the next one, plus
        the engine's lead), on the battery left then (`TimedStrategy.start_step`), with
        each probabilistic drone where it was last seen on its route."""
        s = checker.state
        with s.cond:
            step = _SCHEDULE.start_step(checker)
            progress = [self.seen.progress.get(d.name, 0) for d in self._prob(checker.ctx)]
        cap = checker.ctx.battery_capacity
        level = None if cap is None else max(0, cap - step)
        return replan_mission(checker.ctx, snap, start, step=step, battery_level=level,
                              start_step=step, progress=progress or None)  # fmt: skip

    # -- the failsafe and the report ------------------------------------------------------

    def untrusted(self, world: World, plan: FlightPlan, start: Index3 | None) -> list[str]:
        """Every move the policy commands, from the point of its row."""
        rows = rows_of(plan)
        if not rows:
            return super().untrusted(world, plan, start)
        origin = plan.start
        problems: list[str] = []
        for row, action in rows:
            shift = SHIFTS.get(action)
            if shift is None:
                continue
            here = index3(row.get(v, origin[i]) for i, v in enumerate("xyz"))
            to = index3(c + d for c, d in zip(here, shift, strict=True))
            problems += verify_path(world, [here, to], None, None)
        return problems


def state_of(
    features: Mission | None, here: Index3, step: int, capacity: int | None, seen: Observed
) -> dict[str, int]:
    """The composed model's state (`model.composed`'s variable names) at time step `step`
    with our drone at `here`: not crashed, the waits owed, battery `capacity - step`, the
    known drones' clock `step` (it stops at their routes' end), and each probabilistic
    drone's progress with its point (wind) and a clear hit flag (no wind)."""
    out = {"x": here[0], "y": here[1], "z": here[2], "c": 0, "w": seen.owed}
    if capacity is not None:
        out["b"] = capacity - step
    known = tuple(getattr(features, "known_drones", ()))
    if known:
        out["t"] = min(max(step, 0), max(len(d.grid_path) for d in known) - 1)
    for j, d in enumerate(getattr(features, "probabilistic_drones", ()), 1):
        out[f"k{j}"] = seen.progress.get(d.name, 0)
        at = seen.points.get(d.name, tuple(d.grid_path[0]))
        out.update({f"q{j}{v}": int(c) for v, c in zip("xyz", at, strict=True)})
        out[f"h{j}"] = 0
    return out


def _plan_step(plan: FlightPlan) -> int:
    """The time step a plan starts at (a re-plan's `start_step`; 0 for the first)."""
    extra = getattr(plan, "extra", None) or {}
    return int(extra.get("start_step", 0) or 0)


def _areas(ctx: MissionContext, world: World) -> tuple[CostArea, ...]:
    areas = tuple(getattr(ctx.features, "cost_areas", ()))
    return cost_areas_of(world, areas) if areas else ()
