"""A hypothesis state machine over world changes, moves and faults, driven step by step.

The real watcher, checker and pilot (`verifly.controller.watcher`, `checker`, `pilot`) run on this thread, one
round at a time in the order hypothesis picks (the synchronous twin's rounds, but with
the interleaving chosen adversarially), against an in-memory vehicle that arrives at once
and a Storm engine that can be switched to fail. World changes go through the watcher's
own `_apply`. Faults: the engine failing (and recovering), calls to the vehicle lost
(before or after a move took effect).

Time is the fake vehicle's: its stamp (integer nanoseconds) advances 10 ms per call, so
the failsafes' holds (on the simulator's clock) end after a fixed number of calls, the
same on every machine, whatever the load.

Invariants, after every step:

* the drone is never inside a box: its grid point is free in the controller's world
  (world changes are only made where they would not cover the drone itself: a box
  dropped on the drone is a collision, not a planning error);
* the pilot never flies a plan that was not checked: every move is on a path id that
  passed this test's own check (`oracle_problems`: unit moves, inside the grid, ending
  at the goal, no point in a box the test placed, by the box rule written out here, not
  `trust.verify_path`, which the failsafe itself admits plans with) against the world
  at the moment it was published;
* the failsafe counted no unchecked moves; at teardown every loop's client is closed
  and no thread is left.
"""

from __future__ import annotations

import math
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    invariant,
    precondition,
    rule,
    run_state_machine_as_test,
)

from verifly import planning
from verifly.controller.checker import Checker
from verifly.controller.context import MissionContext
from verifly.controller.failsafe import Failsafe
from verifly.controller.pilot import Pilot
from verifly.controller.state import MissionClock, MissionState
from verifly.controller.watcher import Watcher
from verifly.discovery import Change, mission_margin, mission_world
from verifly.engines.storm.engine import StormEngine
from verifly.errors import ConnectionLost
from verifly.scenario import FailsafeSettings, scenario_from_dict
from verifly.simclient import Telemetry
from verifly.testing.faulty import FaultyEngine
from verifly.world import Box, Index3

pytestmark = pytest.mark.timeout(120)

CLOCK = 100.0  # nominal simulated seconds per wall second (only guesses waits)
CALL_NS = 10_000_000  # the fake simulator's clock advances 10 ms per call
STORM = StormEngine(isolate=False)  # in-process: milliseconds per call on this grid
FIGURES = {"sequences": 0, "steps": 0, "moves": 0, "violations": 0, "replans": 0, "faults": 0}
KINDS: dict[str, int] = {}
SCENARIO = scenario_from_dict({
    "name": "stateful",
    "discretization_factor": 100,
    "x_0": 0, "y_0": 0, "z_0": 0, "x_max": 1000, "y_max": 900, "z_max": 200,
    "start_x": 0, "start_y": 400, "start_z": 0,
    "goal_x": 900, "goal_y": 400, "goal_z": 0,
})  # fmt: skip
ALPHA = 100.0  # cm between grid points, the grid's origin at (0, 0, 0)
SHAPE = (10, 9, 2)
GOAL = (9, 4, 0)


def oracle_problems(path: Sequence[Sequence[int]], boxes: Sequence[Box]) -> list[str]:
    """Why a published path must not be flown, computed here from the boxes the test
    placed: each inflated by the mission's margin and blocking the grid points from
    floor((min - origin) / alpha) to ceil((max - origin) / alpha) on every axis."""
    margin = mission_margin(SCENARIO)
    bad = []
    pts = [tuple(int(c) for c in p) for p in path]
    if not pts or pts[-1] != GOAL:
        bad.append(f"does not end at the goal {GOAL}")
    for a, b in zip(pts, pts[1:], strict=False):
        if sum(abs(i - j) for i, j in zip(a, b, strict=True)) != 1:
            bad.append(f"{a} to {b} is not a unit move")
    for p in pts:
        if not all(0 <= c < n for c, n in zip(p, SHAPE, strict=True)):
            bad.append(f"{p} outside the grid")
        for box in boxes:
            lo = [math.floor((v - margin) / ALPHA) for v in box.min]
            hi = [math.ceil((v + margin) / ALPHA) for v in box.max]
            if all(lo[k] <= p[k] <= hi[k] for k in range(3)):
                bad.append(f"{p} inside {box}")
    return bad


class FakeVehicle:
    """The simulator side: where the drone is, and calls to lose on cue."""

    def __init__(self) -> None:
        self.position = (0.0, 0.0, 0.0)
        self.stamp_ns = 0
        self.drop = 0  # the next `drop` calls raise ConnectionLost
        self.drop_after_move = False  # the next move happens but its answer is lost
        self.moves: list[tuple[Index3, int]] = []  # (target, the pilot's path id)
        self.clients: list[FakeClient] = []
        self.state: MissionState | None = None


class FakeClient:
    """The `AirSimClient` calls the loops make, answered from a `FakeVehicle`."""

    host, port, rpc_timeout = "fake", 0, 1.0

    def __init__(self, v: FakeVehicle) -> None:
        self.v = v
        self.closed = False
        v.clients.append(self)

    def _call(self) -> None:
        if self.closed:
            raise ConnectionLost("fake: client closed")
        self.v.stamp_ns += CALL_NS
        if self.v.drop > 0:
            self.v.drop -= 1
            raise ConnectionLost("fake: call lost (fault injected)")

    def ping(self, timeout: float | None = None) -> bool:
        self._call()
        return True

    def enable_api(self, enabled: bool = True) -> None:
        self._call()

    def arm(self, armed: bool = True) -> None:
        self._call()

    def take_off_holding(self, ned: Any, velocity: float) -> None:
        self._call()

    def cancel(self) -> None:
        self._call()

    def hover(self, timeout: float | None = None) -> bool:
        self._call()
        return True

    def move_to(
        self, ned: Any, velocity: float, timeout: float, expired: Any = None, taken: Any = None
    ) -> bool:
        self._call()
        if taken is not None:
            taken()
        s = self.v.state
        assert s is not None
        target = s.world.ned_to_grid(ned)
        self.v.moves.append((target, s.pilot_path_id))
        self.v.position = tuple(float(c) for c in ned)  # type: ignore[assignment]
        if self.v.drop_after_move:
            self.v.drop_after_move = False
            raise ConnectionLost("fake: move answer lost (fault injected)")
        return True

    def telemetry(self, vehicle: str | None = None) -> Telemetry:
        self._call()
        return Telemetry(self.v.stamp_ns, self.v.position, (0.0, 0.0, 0.0), False, 0, "")

    def close(self) -> None:
        self.closed = True


class ControllerMachine(RuleBasedStateMachine):
    """One mission per example; hypothesis picks world changes, rounds and faults."""

    def __init__(self) -> None:
        super().__init__()
        self.tmp = tempfile.TemporaryDirectory()
        self.threads_before = {t.ident for t in threading.enumerate()}
        world = mission_world(SCENARIO)
        self.v = FakeVehicle()
        self.engine = FaultyEngine(STORM)
        clock = MissionClock(CLOCK)
        plan = planning.plan(
            world.copy(), None, engine=STORM, workdir=Path(self.tmp.name) / "plan", encoding="lean"
        )
        assert plan.reachable
        state = MissionState(world, tuple(plan.path), clock=clock)
        state.plan = plan
        self.v.state = state
        self.state = state
        ctx = MissionContext(
            state=state,
            engine=self.engine,
            factory=lambda: FakeClient(self.v),  # type: ignore[arg-type, return-value]
            out_dir=Path(self.tmp.name),
            velocity=5.0,
            poll_interval=0.1,
            hold_timeout=1e6,
            rpc_timeout=1.0,
            engine_timeout=30.0,
        )
        cfg = FailsafeSettings(
            reconnect_backoff=(0.001, 0.002), link_land_after=3600.0, engine_hold=0.05
        )
        ctx.failsafe = Failsafe(state, cfg, ctx.factory, hold_timeout=1e6)
        self.fs = ctx.failsafe
        self.fs.admit_first(plan)
        self.checked: set[int] = set()
        assert tuple(plan.path[0]) == world.start_index == (0, 4, 0)
        assert world.goal_index == GOAL and world.shape == SHAPE
        if not oracle_problems(plan.path, []):
            self.checked.add(0)
        self.seen_path_id = 0
        self.watcher, self.checker, self.pilot = Watcher(ctx), Checker(ctx), Pilot(ctx)
        self.loops = [self.watcher, self.checker, self.pilot]
        for lp in self.loops:
            assert lp.guarded(lp._connect) and lp.guarded(lp.setup)
        self.names: dict[str, Box] = {}
        FIGURES["sequences"] += 1

    # -- helpers ---------------------------------------------------------------------

    def _drone(self) -> Index3:
        return self.state.world.ned_to_grid(self.v.position)

    def _world_change(self, ch: Change) -> bool:
        """Apply through the watcher's path unless it would cover the drone."""
        s = self.state
        trial = s.world.copy()
        obj = self.watcher.ctx.ids.get(ch.name)
        if ch.action == "removed":
            assert obj is not None
        elif obj is not None:
            trial.move_object(obj, ch.box)  # type: ignore[arg-type]
        else:
            trial.add_object(ch.box)  # type: ignore[arg-type]
        if ch.action != "removed" and not trial.is_free(self._drone()):
            return False
        with s.cond:
            tel = s.telemetry
            assert tel is not None
            self.watcher._apply(ch, tel)
            s.world_version = s.world.version
            s.cond.notify_all()
        return True

    # -- rules -----------------------------------------------------------------------

    boxes = st.tuples(st.integers(0, 9), st.integers(0, 8), st.integers(0, 1), st.integers(0, 1))

    @rule(name=st.sampled_from(["A", "B", "C"]), b=boxes)
    def place(self, name: str, b: tuple[int, int, int, int]) -> None:
        x, y, z, w = b
        box = Box((100.0 * x - 10, 100.0 * y - 10, 100.0 * z - 10),
                  (100.0 * (x + w) + 10, 100.0 * y + 10, 100.0 * z + 10))  # fmt: skip
        old = self.names.get(name)
        ch = Change("moved" if old else "added", name, box, old)
        if self._world_change(ch):
            self.names[name] = box

    @precondition(lambda self: bool(self.names))
    @rule(data=st.data())
    def remove(self, data: st.DataObject) -> None:
        name = data.draw(st.sampled_from(sorted(self.names)))
        self._world_change(Change("removed", name, None, self.names.pop(name)))

    @rule(order=st.lists(st.sampled_from([0, 1, 2, 2]), min_size=1, max_size=8))
    def rounds(self, order: list[int]) -> None:
        """A few loop rounds in the order drawn (watcher 0, checker 1, pilot 2)."""
        s = self.state
        for which in order:
            loop = self.loops[which]
            if isinstance(loop, Watcher):
                loop.next_poll = 0.0
            with s.cond:
                if s.stopped:
                    return
                go = loop.ready()
                if not go:
                    loop.idle()
            if go:
                loop.guarded(loop.act)
            self.published_plans_are_checked()  # before the next round can fly it
            FIGURES["steps"] += 1

    @rule(
        kind=st.sampled_from(["engine_on", "engine_off", "calls", "move_answer"]),
        n=st.integers(1, 3),
    )
    def fault(self, kind: str, n: int) -> None:
        """The engine starts or stops failing; the next n calls, or a move's answer, lost."""
        if kind == "engine_on":
            self.engine.toggle(True)
        elif kind == "engine_off":
            self.engine.toggle(None)
        elif kind == "calls":
            self.v.drop = n
        else:
            self.v.drop_after_move = True
        FIGURES["faults"] += 1

    # -- invariants ------------------------------------------------------------------

    @invariant()
    def published_plans_are_checked(self) -> None:
        """A new path id is checked against the world as it is now (publish time)."""
        s = self.state
        if s.path_id != self.seen_path_id:
            # Published since the last step; the world has not changed since.
            assert s.path_id == self.seen_path_id + 1
            problems = oracle_problems(s.path, list(self.names.values()))
            if not problems:
                self.checked.add(s.path_id)
            self.seen_path_id = s.path_id

    @invariant()
    def drone_never_in_a_box(self) -> None:
        ok = self.state.world.is_free(self._drone())
        FIGURES["violations"] += not ok
        assert ok, f"drone at {self._drone()} inside a box"

    @invariant()
    def only_checked_plans_flown(self) -> None:
        bad = [(t, pid) for t, pid in self.v.moves if pid not in self.checked]
        FIGURES["violations"] += bool(bad)
        assert not bad, f"moves on unchecked plans: {bad}"
        assert self.fs.unchecked_moves == 0

    def teardown(self) -> None:
        FIGURES["moves"] += len(self.v.moves)
        FIGURES["replans"] += self.state.replans
        FIGURES["goals"] = FIGURES.get("goals", 0) + (self.state.stop_reason == "goal")
        for e in self.state.events:
            KINDS[e.kind] = KINDS.get(e.kind, 0) + 1
        for lp in self.loops:
            if lp.client is not None:
                lp.client.close()
        self.engine.toggle(False)
        self.tmp.cleanup()
        left = [t.name for t in threading.enumerate() if t.ident not in self.threads_before]
        FIGURES["violations"] += bool(left)
        assert left == []
        assert all(c.closed for c in self.v.clients)


def test_random_sequences_keep_the_invariants() -> None:
    run_state_machine_as_test(
        ControllerMachine,
        settings=settings(
            max_examples=120,
            stateful_step_count=40,
            deadline=None,
            derandomize=True,  # the same sequences every run
            database=None,
        ),
    )
    print(
        f"FIGURE stateful: {FIGURES['sequences']} sequences explored, {FIGURES['steps']} loop "
        f"rounds, {FIGURES['moves']} moves, {FIGURES['replans']} replans, "
        f"{FIGURES.get('goals', 0)} goals reached, "
        f"{FIGURES['faults']} faults injected, violations {FIGURES['violations']}"
    )
    print(f"FIGURE stateful events: {dict(sorted(KINDS.items()))}")
    assert FIGURES["violations"] == 0
    assert FIGURES["goals"] > 0 and FIGURES["replans"] > 0  # the sequences went somewhere


def test_the_oracle_rejects_what_it_must() -> None:
    straight = [(x, 4, 0) for x in range(10)]
    assert oracle_problems(straight, []) == []
    wall = Box((490.0, 0.0, -10.0), (510.0, 900.0, 110.0))  # across the box at x = 5
    assert any("inside" in p for p in oracle_problems(straight, [wall]))
    assert any("unit move" in p for p in oracle_problems(straight[:3] + straight[4:], []))
    assert any("goal" in p for p in oracle_problems(straight[:-1], []))
    assert any("outside" in p for p in oracle_problems([(-1, 4, 0), *straight], []))
