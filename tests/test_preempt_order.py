"""A stop the checker decides reaches the simulator after every move the pilot decided
before it, whatever the two threads' timing.

The pilot and the checker talk to the simulator on two connections, and it serves them
in no order between them. Under load, a stop could reach the simulator before a move
the pilot had decided earlier (a 30 m segment along x, the wall 10 m ahead), and the
move would then fly on into the wall.

Here the real pilot and checker run against the built-in simulator over loopback, and
the pilot's link holds its move back (a starved pilot thread) until the checker has
either sent its stop or said that it waits for the move. The simulator's own record of
the requests it served, in the order it served them, must show the move, then the stop,
and nothing after.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from verifly import planning
from verifly.controller.checker import Checker
from verifly.controller.context import MissionContext
from verifly.controller.pilot import Pilot
from verifly.controller.state import MissionClock, MissionState
from verifly.discovery import mission_world
from verifly.engines.storm.engine import StormEngine
from verifly.scenario import load_scenario
from verifly.scenarios import resolve
from verifly.sim.scene import Scene
from verifly.sim.server import Simulator
from verifly.simclient import AirSimClient
from verifly.world import Box

pytestmark = pytest.mark.timeout(120)

CLOCK = 10.0
WAIT = 30.0  # wall s: bounds every wait here; none is a result
# demo_fly's own wall (Unreal cm), 10 m ahead of the start, across the first segment.
WALL = Box((5000.0, -100.0, -100.0), (5400.0, 5400.0, 1100.0))
SERVED = re.compile(r"rpc moveToPosition\(([-0-9.e+]+), ([-0-9.e+]+), ([-0-9.e+]+),")


class HeldClient(AirSimClient):
    """The pilot's link: a move waits at `gate` before it goes out (the thread starved)."""

    at_gate: threading.Event
    gate: threading.Event

    def move_to(self, ned: Any, velocity: float, timeout: float, *args: Any, **kw: Any) -> bool:
        self.at_gate.set()
        assert self.gate.wait(WAIT), "the test never let the move go"
        return super().move_to(ned, velocity, timeout, *args, **kw)


def wait_until(pred: Any, what: str) -> None:
    end = time.monotonic() + WAIT
    while not pred():
        assert time.monotonic() < end, f"no {what} within {WAIT:g} s"
        time.sleep(0.005)


def test_a_stop_reaches_the_simulator_after_the_move_it_stops(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="verifly.sim")
    scenario = load_scenario(resolve("demo_fly"))
    world = mission_world(scenario)
    engine = StormEngine(isolate=False)
    plan = planning.plan(world.copy(), None, engine, workdir=tmp_path / "plan")
    assert plan.reachable
    at_gate, gate = threading.Event(), threading.Event()
    with Simulator(Scene.from_scenario(scenario), port=0, clock_speed=CLOCK) as sim:

        def held() -> AirSimClient:
            c = HeldClient("127.0.0.1", sim.port, rpc_timeout=5.0)
            c.at_gate, c.gate = at_gate, gate
            return c

        state = MissionState(world, tuple(plan.path), clock=MissionClock(CLOCK))
        state.plan = plan
        ctx = MissionContext(
            state=state,
            engine=engine,
            factory=lambda: AirSimClient("127.0.0.1", sim.port, rpc_timeout=5.0),
            out_dir=tmp_path,
            velocity=5.0,
            poll_interval=0.1,
            hold_timeout=60.0,
            rpc_timeout=5.0,
            engine_timeout=30.0,
            pilot_factory=held,
        )
        ctx.segments = True
        pilot, checker = Pilot(ctx), Checker(ctx)
        ready, check = threading.Event(), threading.Event()

        def round_of(lp: Pilot | Checker, before_act: Any) -> None:
            # A loop's client lives on the loop's own thread (its own event loop).
            try:
                if lp.guarded(lp._connect) and lp.guarded(lp.setup) and before_act():
                    lp.guarded(lp.act)
            finally:
                if lp.client is not None:
                    lp.client.close()

        threads = [
            threading.Thread(
                target=round_of, args=(checker, lambda: ready.set() or check.wait(WAIT))
            ),
            threading.Thread(target=round_of, args=(pilot, lambda: True)),
        ]
        try:
            threads[0].start()
            assert ready.wait(WAIT), "the checker did not connect"
            threads[1].start()
            assert at_gate.wait(WAIT), f"the pilot sent no move: {state.stop_message}"
            with state.cond:
                segment, target = state.pilot_segment, state.pilot_target
                assert segment is not None and target is not None
                state.world.add_object(WALL)  # as the watcher applies a new box
                state.world_version = state.world.version
                state.cond.notify_all()
            across = state.path[segment[0] : segment[1] + 1]
            assert not all(state.world.is_free(p) for p in across), "the wall is not across"
            check.set()

            def checker_moved() -> bool:
                with state.cond:
                    return any(e.kind in ("preempt", "preempt_waits") for e in state.events)

            wait_until(checker_moved, "stop or wait from the checker")
            gate.set()
            for th in threads:
                th.join(WAIT)
                assert not th.is_alive(), "a loop did not finish its round"
        finally:
            gate.set()
            check.set()
            state.stop("interrupted", "test over")
            for th in threads:
                th.join(WAIT)
    kinds = [e.kind for e in state.events]
    assert "preempt" in kinds and state.stop_reason == "interrupted", kinds
    (stop,) = [e.data["target"] for e in state.events if e.kind == "preempt"]
    grid = world.grid_to_ned
    served = [
        tuple(float(v) for v in m.groups())
        for r in caplog.records
        if (m := SERVED.match(r.getMessage()))
    ]
    # The pilot's set-up holds the drone at its start (the take-off's hold), then the order
    # that matters: the segment's move, then the checker's stop.
    assert served and served[0] == (0.0, 0.0, 0.0), served
    served = served[1:]
    want = [grid(target), grid(tuple(stop))]
    assert len(served) == 2 and all(
        max(abs(a - b) for a, b in zip(got, exp, strict=True)) < 1e-6
        for got, exp in zip(served, want, strict=True)
    ), f"the simulator served moves to {served}; the move to {want[0]}, then the stop at {want[1]}"
