"""`FlightStrategy`: what the checker and the pilot ask of the way a plan is flown.

The controller picks one strategy per mission, from the first plan
(`strategies.strategy_for`), and the loops never ask which one it is. What a strategy
answers:

* the pilot: when the next move is due (`due_stamp`), what it observes first
  (`observe`), the next target (`decide`), what a move's start books (`before_move`:
  the waits hovered), what its end records (`landed`: progress, time steps, battery),
  what the arrival event adds (`arrival_figures`), and whether it starts a step clock
  (`start`);
* the checker: the point the drone is committed to (`commit_point`, `check_from`),
  whether every world change asks for a new plan (`replans_on_change`), how the rest is
  re-checked (`check`), whether a hold breaks the plan (`resumes_after_hold`), and how a
  new plan is made (`new_plan`);
* the failsafe: the moves a plan commands, trust-checked before it flies (`untrusted`);
* the report: what a plan promises (`figures`) and what the summary says of the flight
  (`summary`: mode, step duration, time steps).

Strategies hold no state: each call gets the loop (and through it the shared
`MissionState`), so who owns which field stays as `state` says. The defaults here are
the ones every strategy on the mission's step clock shares (`clocked`); `path.py` flies
without one.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypedDict

from verifly.planning import check
from verifly.trust import verify_path

if TYPE_CHECKING:
    from verifly.controller.checker import Checker
    from verifly.controller.context import MissionContext
    from verifly.controller.pilot import Pilot
    from verifly.controller.state import MissionState
    from verifly.planning import CheckResult
    from verifly.simclient import Telemetry
    from verifly.world import Index3, World

Decision = tuple["Index3", str]


class FlightSummary(TypedDict, total=False):
    """The `MissionResult` fields a strategy fills: how the plan was flown."""

    mode: str
    step_duration: float | None  # simulated seconds per time step (None: no step clock)
    time_steps: int


class FlightPlan(Protocol):
    """What the controller reads of any plan (every `planning` plan has it); a strategy
    reads its own kind's fields, and only `strategy_for` asks which kind it is."""

    @property
    def reachable(self) -> bool: ...
    @property
    def path(self) -> tuple[Index3, ...]: ...
    @property
    def start(self) -> Index3: ...
    @property
    def goal(self) -> Index3: ...
    @property
    def engine(self) -> str: ...
    @property
    def states(self) -> int: ...
    @property
    def timings(self) -> Mapping[str, float]: ...
    @property
    def model_file(self) -> str: ...
    @property
    def message(self) -> str: ...
    @property
    def length(self) -> int | None: ...
    @property
    def waits(self) -> tuple[int, ...]: ...
    @property
    def times(self) -> tuple[int, ...]: ...
    def to_dict(
        self, *, policy: bool = True, run: bool = False
    ) -> dict[str, object]: ...  # (grid point to fly to, how: step | rejoin | return)


class FlightStrategy(ABC):
    """How one kind of plan is flown and re-checked (see the module doc)."""

    name: ClassVar[str]
    clocked: ClassVar[bool] = True  # flies on the mission's step clock (other drones too)
    replans_on_change: ClassVar[bool] = False
    resumes_after_hold: ClassVar[bool] = True

    # -- the pilot ------------------------------------------------------------------------

    def start(self, pilot: Pilot) -> None:
        """After take-off (pilot thread): a clocked flight starts its steps at the start."""
        pilot.start_steps()

    def due_stamp(self, pilot: Pilot) -> int | None:
        """The stamp (ns) the next move may start at (lock held); None: now, -1: never."""
        return None

    def observe(self, pilot: Pilot) -> bool:
        """At the move's due time, before deciding (pilot thread, no lock): False: wait."""
        return True

    @abstractmethod
    def decide(self, pilot: Pilot) -> Decision | None:
        """The next point to fly to (lock held), or None (goal, blocked, guard, wait)."""

    def point_to_decide_from(self, pilot: Pilot) -> Index3 | None:
        """The start of a per-step decision (lock held): note a switch to a new plan, stop
        at the goal; the point the drone is at, or None when there is nothing to decide."""
        s = pilot.state
        if s.blocked or s.stopped:
            return None
        if s.path_id != s.pilot_path_id:
            s.pilot_path_id = s.path_id
            if s.path_id > 0:
                s.emit("switch", path_id=s.path_id, start=list(s.path[0]), at_start=True)
        here = s.pilot_point
        assert here is not None
        if here == s.plan.goal:
            s.emit("arrival", point=list(here), steps=s.steps_flown,
                   **self.arrival_figures(pilot))  # fmt: skip
            s.stop("goal", f"reached the goal {here} in {s.steps_flown} moves")
            return None
        return here

    def before_move(self, pilot: Pilot) -> None:  # noqa: B027 (a hook, empty by default)
        """A move was decided (lock held): book what its start means (e.g. waits)."""

    @abstractmethod
    def landed(self, pilot: Pilot, target: Index3, kind: str, ok: bool, tel: Telemetry) -> None:
        """A move ended (lock held): record where the drone is and what it has flown."""

    def arrival_figures(self, pilot: Pilot) -> dict[str, object]:
        """What the arrival event says besides the point and the moves (lock held)."""
        return {"time_steps": pilot.state.time_step}

    # -- the checker ----------------------------------------------------------------------

    @abstractmethod
    def commit_point(self, state: MissionState) -> tuple[int, Index3 | None]:
        """(index on the path the drone is committed to, point whose move to preempt)."""

    def check_from(self, state: MissionState) -> tuple[int, Index3 | None]:
        """Where a re-check starts when the drone is not flying a segment (lock held)."""
        return self.commit_point(state)

    def check(
        self, checker: Checker, snap: World, k: int, remaining: Sequence[Index3]
    ) -> CheckResult:
        """The engine's check of the rest of the path from path index `k` (no lock): the
        path check model."""
        ctx = checker.ctx
        return check(
            snap,
            None,
            ctx.engine,
            remaining,
            workdir=ctx.model_dir("check"),
            timeout=ctx.engine_timeout,
        )

    @abstractmethod
    def new_plan(
        self, checker: Checker, snap: World, start: Index3
    ) -> tuple[FlightPlan, dict[str, object]]:
        """A new plan from `start`, and what the replan event adds (no lock)."""

    # -- the failsafe and the report ------------------------------------------------------

    def untrusted(self, world: World, plan: FlightPlan, start: Index3 | None) -> list[str]:
        """`trust.verify_path`'s problems with the moves `plan` commands ([]: fly it)."""
        return verify_path(world, plan.path, start, world.goal_index)

    def figures(self, plan: FlightPlan) -> dict[str, object]:
        """What a plan promises besides its path, for the events (JSON-ready)."""
        out: dict[str, object] = {}
        for key in ("probability", "expected_moves", "battery_left", "time_steps", "start_step"):
            v = getattr(plan, key, None)
            if isinstance(v, float) and not math.isfinite(v):
                v = None
            out[key] = v
        return out

    def summary(self, state: MissionState, ctx: MissionContext) -> FlightSummary:
        """The summary's `MissionResult` fields about how the plan was flown."""
        return {
            "mode": self.name,
            "step_duration": ctx.step_duration,
            "time_steps": state.time_step,
        }


class MeasuredFlight(FlightStrategy):
    """A strategy that flies a policy: the drone may drift, so its state is where it is
    measured after each move, and it is committed to no point ahead."""

    def land_measured(self, pilot: Pilot, tel: Telemetry) -> Index3:
        """A move ended (lock held): the drone is where it is measured, and one time
        step is flown; returns that point."""
        s = pilot.state
        point = s.world.ned_to_grid(tel.position)
        s.steps_flown += 1
        s.time_step = pilot.move_step + 1
        s.pilot_point = point
        s.pilot_arrived = True
        return point

    def emit_step(self, pilot: Pilot, point: Index3, target: Index3, **figures: Any) -> None:
        """The `step` event of a move: where it meant to go and where it is."""
        s = pilot.state
        s.emit(
            "step",
            how="step",
            index=s.steps_flown,
            of=len(s.path) - 1,
            point=list(point),
            intended=list(target),
            drifted=point != target,
            step=s.time_step,
            **figures,
            path_id=s.pilot_path_id,
        )

    def commit_point(self, state: MissionState) -> tuple[int, Index3 | None]:
        """The point the drone was last measured at, on the path (its start when it is
        not on it); there is no move to preempt."""
        here = state.pilot_point or (state.path[0] if state.path else None)
        k = state.path.index(here) if here in state.path else 0
        return k, None
