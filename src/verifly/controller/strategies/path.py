"""Flying a plain path: straight segments, as fast as allowed.

The pilot flies a plain path as straight segments (`flight.segment_end`): one
`moveToPosition` to the end of the run of collinear free points ahead. Before each move
it checks the next point is free in the current world (its own guard, so a box that
appears between two checker rounds is never flown into). It adopts a new path at its
first point, which is where the drone is or is about to be, so it never flies back along
the old path. The checker re-checks the rest with the path check model and
re-plans with the new-path model from the committed point.

The committed point, one move at a time (the synchronous twin, and timed plans, which
follow paths with this same code): while the pilot flies from path[i] to path[i+1], it
is committed to path[i+1] if that point is still free (a unit move between free points
never crosses a box); otherwise to path[i], and the checker preempts the move
(`cancelLastTask`) so the drone stops before the new box and returns to path[i]. While
it flies a segment, the checker's braking horizon (`Checker.braking`) says where.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from verifly.controller.flight import ARRIVE_TOLERANCE, dist, segment_end
from verifly.controller.strategies.base import Decision, FlightStrategy
from verifly.planning import plan

if TYPE_CHECKING:
    from verifly.controller.checker import Checker
    from verifly.controller.context import MissionContext
    from verifly.controller.pilot import Pilot
    from verifly.controller.state import MissionState
    from verifly.controller.strategies.base import FlightPlan, FlightSummary
    from verifly.simclient import Telemetry
    from verifly.world import Index3, World


class PathStrategy(FlightStrategy):
    """A plain plan: follow its path point to point, in segments when a checker runs."""

    name: ClassVar[str] = "path"
    clocked: ClassVar[bool] = False

    def start(self, pilot: Pilot) -> None:
        """No step clock: the first path move follows the take-off's hold at the start."""

    # -- following a path (timed plans inherit it) ----------------------------------------

    def segments(self, pilot: Pilot) -> bool:
        """Whether steps ahead merge into straight segments (a checker runs meanwhile)."""
        return pilot.ctx.segments

    def count_step(self, pilot: Pilot) -> None:
        """A move along the path ended at its point (lock held): the clock's share."""

    def step_figures(self, pilot: Pilot) -> dict[str, object]:
        """What a step event adds (lock held)."""
        return {}

    def after_step(self, pilot: Pilot) -> None:
        """After a step event (lock held): e.g. the battery spent."""

    def arrival_figures(self, pilot: Pilot) -> dict[str, object]:
        return {}

    def decide(self, pilot: Pilot) -> Decision | None:
        s = pilot.state
        if s.blocked or s.stopped:
            return None
        fs = pilot.ctx.failsafe
        if fs is not None:
            if fs.want_rejoin():
                s.pilot_arrived = False
            if not fs.may_fly(s.path_id):
                return None
        world = s.world
        if s.path_id != s.pilot_path_id:
            s.pilot_path_id, s.pilot_index = s.path_id, 0
            s.pilot_arrived = dist(pilot.position, world.grid_to_ned(s.path[0])) <= ARRIVE_TOLERANCE
            if s.path_id > 0:
                s.emit("switch", path_id=s.path_id, start=list(s.path[0]), at_start=s.pilot_arrived)
        path, i = s.path, s.pilot_index
        if not s.pilot_arrived:
            target, kind = path[i], "rejoin"
        else:
            if i >= len(path) - 1:
                more = self.arrival_figures(pilot)
                s.emit("arrival", point=list(path[-1]), steps=s.steps_flown, **more)
                s.stop("goal", f"reached the goal {path[-1]} in {s.steps_flown} moves")
                return None
            target, kind = path[i + 1], "step"
            if not world.is_free(target):
                if pilot.guard_version != s.world_version:
                    s.emit(
                        "guard",
                        point=list(target),
                        version=s.world_version,
                        note="next point blocked; waiting for the checker",
                    )
                pilot.guard_version = s.world_version
                return None
        pilot.guard_version = None
        s.pilot_segment = None
        if kind == "step" and self.segments(pilot):
            # The straight run of free points ahead, as one move.
            j = segment_end(path, i, world.is_free)
            s.pilot_segment = (i, j)
            target = path[j]
        s.pilot_target = target
        return target, kind

    def landed(self, pilot: Pilot, target: Index3, kind: str, ok: bool, tel: Telemetry) -> None:
        s = pilot.state
        arrived = ok or dist(tel.position, s.world.grid_to_ned(target)) <= ARRIVE_TOLERANCE
        if kind == "return" and arrived:
            self.count_step(pilot)
            s.steps_flown += 1
            s.pilot_point = target
            s.emit("step", how=kind, index=s.pilot_index, of=len(s.path) - 1,
                   point=list(target), step=s.time_step, path_id=s.pilot_path_id,
                   battery_left=pilot.battery_left())  # fmt: skip
            pilot.spend()
        elif arrived:
            if kind == "step":
                moves = 1 if s.pilot_segment is None else s.pilot_segment[1] - s.pilot_index
                s.pilot_index += moves
                s.steps_flown += moves
                self.count_step(pilot)
            s.pilot_arrived = True
            s.pilot_point = target
            s.emit(
                "step",
                how=kind,
                index=s.pilot_index,
                of=len(s.path) - 1,
                point=list(target),
                path_id=s.pilot_path_id,
                **self.step_figures(pilot),
            )
            self.after_step(pilot)
        else:
            s.pilot_arrived = False
            # Stopped part way along its path: rejoin at the nearest point (a new path,
            # published meanwhile, is joined at its own first point instead).
            s.rejoin_segment(tel.position)
            same = s.pilot_path_id == s.path_id and s.pilot_index < len(s.path)
            s.emit(
                "preempted", point=list(target), position=[round(v, 3) for v in tel.position],
                rejoin=list(s.path[s.pilot_index] if same else s.path[0]),
            )  # fmt: skip

    # -- the checker ----------------------------------------------------------------------

    def commit_point(self, state: MissionState) -> tuple[int, Index3 | None]:
        s = state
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

    def check_from(self, state: MissionState) -> tuple[int, Index3 | None]:
        if state.blocked and state.commit in state.path:
            return state.path.index(state.commit), None  # stopping there already
        return self.commit_point(state)

    def new_plan(
        self, checker: Checker, snap: World, start: Index3
    ) -> tuple[FlightPlan, dict[str, object]]:
        ctx = checker.ctx
        new = plan(
            snap,
            None,
            ctx.engine,
            start=start,
            encoding=ctx.encoding,
            workdir=ctx.model_dir("new_path"),
            timeout=ctx.engine_timeout,
        )
        return new, {}

    def summary(self, state: MissionState, ctx: MissionContext) -> FlightSummary:
        return {"mode": self.name, "step_duration": None, "time_steps": state.steps_flown}
