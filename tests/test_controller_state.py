"""The shared mission state and the checker's committed point, without a simulator."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest

from verifly.controller.checker import Checker
from verifly.controller.context import MissionContext
from verifly.controller.state import STALL_WALL, EventLog, MissionClock, MissionState
from verifly.controller.timing import StepClock
from verifly.errors import SimulatorError
from verifly.simclient import parse_address
from verifly.world import Box, Grid, World

pytestmark = pytest.mark.timeout(30)


def world() -> World:
    return World(
        Grid.from_bounds(100, (0, 0, 0), (1000, 500, 500)), (100, 200, 200), (800, 200, 200)
    )


PATH = tuple((x, 2, 2) for x in range(1, 9))


def state(tmp_path: Path | None = None) -> MissionState:
    log = EventLog(tmp_path / "events.jsonl") if tmp_path else None
    return MissionState(world(), PATH, clock=MissionClock(10.0), log=log)


def test_first_stop_reason_wins_and_wakes_waiters() -> None:
    s = state()
    waiting = threading.Event()
    woke: list[bool] = []
    timed_out: list[bool] = []

    def waiter() -> None:
        with s.cond:
            waiting.set()  # set with the lock held: stop() can only run once we wait
            while not s.stopped:
                # `wait` (not `wait_for`) says whether it was woken or ran out of time:
                # without stop()'s notify_all this runs out, and the test fails.
                if not s.cond.wait(timeout=10):
                    timed_out.append(True)
                    break
            woke.append(s.stopped)

    t = threading.Thread(target=waiter)
    t.start()
    assert waiting.wait(10)
    assert s.stop("goal", "there") is True
    assert s.stop("collision", "late") is False
    t.join(15)
    assert not t.is_alive()
    assert timed_out == [] and woke == [True]
    assert (s.stop_reason, s.stop_message) == ("goal", "there")
    with pytest.raises(ValueError):
        s.stop("bored")


def test_events_are_numbered_and_logged_as_json_lines(tmp_path: Path) -> None:
    s = state(tmp_path)
    s.emit("a", x=1)
    with s.cond:  # re-entrant: loops emit while holding the lock
        s.emit("kind", kind_of="b")
    s.close()
    lines = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert [(e["seq"], e["kind"]) for e in lines] == [(0, "a"), (1, "kind")]
    assert lines[0]["sim_t"] is None  # before take-off


NS = 1_000_000_000


def test_clock_time_is_the_simulators_newest_stamp_never_a_guess() -> None:
    c = MissionClock(25.0)
    assert c.wall_for(50.0) == 2.0  # network bounds only
    assert c.sim_ns() is None and c.estimate_ns() is None and not c.reached(0)
    c.observe(100 * NS)
    c.zero_ns = 90 * NS
    assert c.sim_ns() == 100 * NS and c.since_takeoff_ns() == 10 * NS
    c.observe(99 * NS)  # an older reading (another thread's) never moves time back
    assert c.sim_ns() == 100 * NS
    assert c.reached(100 * NS) and not c.reached(100 * NS + 1)
    c.observe(100 * NS + 1)
    assert c.reached(100 * NS + 1)  # integers: one nanosecond decides
    guess = c.estimate_ns()
    assert guess is not None and guess >= c.sim_ns()  # the guess is only optimistic
    with pytest.raises(ValueError):
        MissionClock(0)


def test_clock_stands_still_while_the_stamps_do() -> None:
    c = MissionClock(10.0)
    c.observe(5 * NS)
    assert not c.stalled()
    time.sleep(STALL_WALL * 1.5)
    c.observe(5 * NS)  # same stamp, later: the simulator is paused
    assert c.stalled()
    assert c.estimate_ns() == 5 * NS  # no extrapolation while paused
    assert c.wall_until(6 * NS, cap=0.7) == 0.7  # look again at the cap, or when woken
    c.observe(5 * NS + 1)
    assert not c.stalled()


def checker_for(s: MissionState) -> Checker:
    ctx = MissionContext(state=s, engine=None, factory=None, out_dir=Path("."),  # type: ignore[arg-type]
                         velocity=5, poll_interval=0.2, hold_timeout=10, rpc_timeout=5,
                         engine_timeout=10)  # fmt: skip
    return Checker(ctx)


def test_committed_point_is_the_next_point_while_its_segment_is_free() -> None:
    s = state()
    c = checker_for(s)
    assert c.commit_point() == (0, None)  # the pilot has not joined the path yet
    s.pilot_path_id, s.pilot_index, s.pilot_arrived, s.pilot_target = 0, 3, True, PATH[4]
    assert c.commit_point() == (4, None)
    s.pilot_target = None  # holding at path[3]
    assert c.commit_point() == (3, None)


def test_committed_point_falls_back_and_preempts_when_the_next_point_is_blocked() -> None:
    s = state()
    c = checker_for(s)
    s.pilot_path_id, s.pilot_index, s.pilot_arrived, s.pilot_target = 0, 3, True, PATH[4]
    s.world.add_object(Box((540, 150, 150), (560, 250, 250)))  # blocks grid x 5 (and 6)
    assert not s.world.is_free(PATH[4])
    assert c.commit_point() == (3, PATH[4])


def test_parse_address() -> None:
    assert parse_address("10.0.0.2:41452") == ("10.0.0.2", 41452)
    assert parse_address("localhost") == ("localhost", 41451)
    assert parse_address(":5000") == ("127.0.0.1", 5000)
    with pytest.raises(SimulatorError):
        parse_address("host:port")


def test_steps_on_airsim_sized_stamps_are_exact() -> None:
    # Real AirSim stamps nanoseconds since the Unix epoch (about 1.8e18): as float seconds
    # a nanosecond (even a microsecond's fraction) is lost; as integers nothing is.
    epoch = 1_765_800_000_123_456_789
    assert float(epoch + 1) / 1e9 == float(epoch) / 1e9  # what a float clock would see
    clock = StepClock(epoch, 1_500_000_001)
    assert clock.stamp(3) == epoch + 4_500_000_003
    assert clock.next_step(clock.stamp(3)) == 3  # a boundary belongs to its own step
    assert clock.next_step(clock.stamp(3) + 1) == 4  # one nanosecond later: the next
    assert clock.next_step(epoch - 10) == 0
    c = MissionClock(1.0)
    c.observe(clock.stamp(3) - 1)
    assert not c.reached(clock.stamp(3))
    c.observe(clock.stamp(3))
    assert c.reached(clock.stamp(3))
    with pytest.raises(ValueError):
        StepClock(epoch, 0)
