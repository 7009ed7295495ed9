"""Segments at the mission's speed, the minimum-time bound, braking-aware stops.

On simulator time, against the built-in simulator over loopback: the demo's mission time
against the bound computed here independently (trapezoidal profiles over the straight
runs of the flown grid path), and boxes dropped ahead of a drone at full speed, judged
from the simulator's trajectory (`drop_box`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cosysairsim as airsim
import pytest

from drop_box import CLOCK, fly_drop
from sim_helpers import (
    MAX_ACCEL,
    MAX_SPEED,
    client,
    dist,
    position,
    running,
    take_off,
    travel_time,
    wait_until,
)
from test_fly_e2e import WALL_CLOCK, clearance, events, fly
from verifly.controller.flight import (
    corner_speed,
    min_segment_time,
    path_min_time,
    segment_end,
)
from verifly.controller.mission import REACTION_WALL
from verifly.scenario import load_scenario
from verifly.scenarios import resolve

pytestmark = pytest.mark.timeout(120)

DROP_SEEDS = range(8)  # the benchmark flies 50 (bench/bench_flight.py)
REACTION = 0.1 + REACTION_WALL * CLOCK  # the controller's, as mission.py sets it


def profile_time(runs: list[float], v: float, a: float, v_turn: float, n: int = 4000) -> float:
    """The oracle: time-optimal speed along the runs by a forward and a backward pass on a
    fine grid (speed at most v, at most v_turn at each turn, 0 at both ends), integrated."""
    limit, dx = [0.0], []
    for k, d in enumerate(runs):
        step = d / n
        dx += [step] * n
        limit += [v] * (n - 1) + [0.0 if k == len(runs) - 1 else v_turn]
    speed = list(limit)
    for i in range(1, len(speed)):
        speed[i] = min(speed[i], math.sqrt(speed[i - 1] ** 2 + 2 * a * dx[i - 1]))
    for i in range(len(speed) - 2, -1, -1):
        speed[i] = min(speed[i], math.sqrt(speed[i + 1] ** 2 + 2 * a * dx[i]))
    return sum(2 * h / (speed[i] + speed[i + 1]) for i, h in enumerate(dx))


def test_trapezoid_and_triangle_by_hand() -> None:
    # 30 m at 5 m/s, 6.3 m/s^2: 30/5 + 5/6.3 (accelerate and brake cost v/a extra).
    assert min_segment_time(30.0, 5.0, 6.3) == pytest.approx(6.0 + 5.0 / 6.3)
    # 1 m never reaches 5 m/s (needs 25/6.3 m): a triangle, 2 sqrt(d/a).
    assert min_segment_time(1.0, 5.0, 6.3) == pytest.approx(2.0 * math.sqrt(1.0 / 6.3))
    # The two agree at the boundary d = v^2/a.
    d = 25.0 / 6.3
    assert min_segment_time(d, 5.0, 6.3) == pytest.approx(2.0 * math.sqrt(d / 6.3))
    # Entering at 2 m/s, leaving at rest, over 10 m: (5-2)/a + 5/a + (10 - (50-4)/2a)/5.
    assert min_segment_time(10.0, 5.0, 6.3, 2.0, 0.0) == pytest.approx(
        3 / 6.3 + 5 / 6.3 + (10 - 46 / 12.6) / 5
    )
    # An L-shaped path is two segments; a grid point in a straight run is no stop.
    pts = [(float(x), 0.0, 0.0) for x in range(31)] + [(30.0, float(y), 0.0) for y in range(1, 10)]
    assert path_min_time(pts, 5.0, 6.3, v_turn=0.0) == pytest.approx(
        min_segment_time(30.0, 5.0, 6.3) + min_segment_time(9.0, 5.0, 6.3)
    )
    # Through the turn at the corner speed, against the numeric oracle.
    vc = corner_speed(6.3)
    assert vc == pytest.approx(math.sqrt(2 * 6.3 * 0.25))
    assert path_min_time(pts, 5.0, 6.3) == pytest.approx(profile_time([30, 9], 5, 6.3, vc), 1e-3)
    stairs = [1.0, 1.0, 1.0, 2.0, 1.0, 5.0]
    pts = [(0.0, 0.0, 0.0)]
    for k, n in enumerate(stairs):
        x, y, z = pts[-1]
        pts.append((x + n, y, z) if k % 2 == 0 else (x, y, z + n))
    assert path_min_time(pts, 5.0, 6.3) == pytest.approx(profile_time(stairs, 5, 6.3, vc), 1e-3)


def test_segments_merge_collinear_moves_and_end_at_turns_and_blocks() -> None:
    path = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (2, 1, 0), (2, 2, 0), (3, 3, 0)]
    assert segment_end(path, 0, lambda p: True) == 2
    assert segment_end(path, 2, lambda p: True) == 4
    assert segment_end(path, 0, lambda p: p != (2, 0, 0)) == 1  # never through a block


def test_demo_flies_within_1_3_of_its_minimum_time(tmp_path: Path) -> None:
    sc = load_scenario(resolve("demo"))
    # At 10x a stall of the loaded machine between the two segments costs 10x its wall
    # time in mission time (the turn waits for the pilot's next command), not 25x.
    result = fly("demo", tmp_path, clock=WALL_CLOCK)
    assert result.outcome == "goal", result.message
    evs = events(tmp_path)
    path = next(e for e in evs if e["kind"] == "plan")["path"]
    # The oracle: straight runs of the grid path, in metres (1 m grid), counted here.
    runs, n = [], 1
    for a, b, c in zip(path, path[1:], path[2:], strict=False):
        if [q - p for p, q in zip(a, b, strict=True)] == [q - p for p, q in zip(b, c, strict=True)]:
            n += 1
        else:
            runs.append(n)
            n = 1
    runs.append(n)
    v, a = min(sc.fly.velocity, sc.sim.max_speed), sc.sim.max_acceleration
    bound = profile_time(runs, v, a, math.sqrt(2 * a * 0.25))
    arrival = next(e for e in evs if e["kind"] == "arrival")
    assert result.min_time_bound_s == pytest.approx(bound, rel=1e-3)
    assert result.mission_time_s == pytest.approx(arrival["sim_t"], abs=1e-3)
    ratio = arrival["sim_t"] / bound
    assert ratio <= 1.3, (arrival["sim_t"], bound)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["time_ratio"] == pytest.approx(ratio, abs=2e-3)
    assert summary["average_speed"] > 3.5  # rest to rest per grid move it was 1.77 m/s
    print(f"\n[figure] demo: {arrival['sim_t']:.2f} s vs bound {bound:.2f} s ({ratio:.3f}x)")


def test_demo_fly_stops_before_the_wall_replans_once(tmp_path: Path) -> None:
    sc = load_scenario(resolve("demo_fly"))
    result = fly("demo_fly", tmp_path, clock=WALL_CLOCK)
    assert result.outcome == "goal", result.message
    assert result.replans == 1
    evs = events(tmp_path)
    blocked = next(e for e in evs if e["kind"] == "blocked")
    replan = next(e for e in evs if e["kind"] == "replan")
    brakes = [e for e in evs if e["kind"] == "brake"]
    if blocked["inside_braking_distance"]:
        # A loaded host: the reading's age is judged on the estimate of the simulator's
        # clock, which runs on at the nominal speed while a starved simulator stands
        # still (4.5 simulated s of age make a 25.7 m horizon), so the
        # horizon took in the wall and it braked at once; then it must say so, and
        # re-plan from the last free point before the wall (x 49).
        assert len(brakes) == 1 and brakes[0]["rejoin"] == blocked["at"] == replan["start"]
        assert blocked["at"][0] == 49
        # Its own figures agree: the horizon reached the first blocked point (1 m grid;
        # the drone's grid point is rounded, and the stop point is the first beyond it).
        seen = next(e for e in evs if e["kind"] == "world" and e["action"] == "added")
        ahead = blocked["first_blocked"][0] - seen["drone_at"][0]
        assert blocked["braking_distance"] >= ahead - 1.5, (blocked, seen)
    else:
        # Where it stopped: at the blocked event's point, short of the wall's blocked x (49).
        assert not brakes
        assert blocked["at"][0] < 49 and blocked["at"] == replan["start"]
    closest = clearance(sc, tmp_path)  # from the simulator's trajectory, boxes as they came
    assert closest >= 0.5
    print(f"\n[figure] demo_fly: stopped at {blocked['at']}, closest approach "
          f"{closest:.2f} m, {result.mission_time_s} s vs bound "
          f"{result.min_time_bound_s} s")  # fmt: skip


@pytest.mark.parametrize("seed", DROP_SEEDS)
def test_box_dropped_ahead_at_full_speed(tmp_path: Path, seed: int) -> None:
    d = fly_drop(seed, tmp_path, reaction=REACTION)
    print(f"\n[figure] drop seed {seed}: {d}")
    assert d.speed > 4.9
    # The order, from the events: the box seen, the path blocked, the stop command, and
    # no move finished in between; the simulator's first command after the drop is it.
    assert d.at_once, d
    if d.beyond:
        assert not d.collided and d.stopped_before and d.outcome == "goal", d
        assert d.clearance > 0.3, d
        # A reading older than usual (a loaded machine) may widen the controller's own
        # horizon past the test's: then it brakes at once instead, and says so.
        stop = "hover" if d.inside_said else "moveToPosition"
        assert d.first_command == stop, d
    elif d.inside:
        assert d.inside_said is True and d.first_command == "hover", d  # brake at once
        assert d.slowed, d
    else:  # the grid's rounding: either answer, but the events say which
        assert d.inside_said is not None, d
        if not d.inside_said:
            assert not d.collided and d.stopped_before, d


def test_a_newer_command_from_another_client_stops_the_segment() -> None:
    # The segment's stop, as AirSim makes it: a newer moveToPosition preempts the running
    # one (its answer is False) and the vehicle brakes to rest at the new target.
    with running() as sim:
        a, b = client(sim), client(sim)
        take_off(a)
        x0 = position(a)[0]
        # Stepped, not raced: at 50x the cruise lasts 0.15 s of wall time, which a loaded
        # host can miss. The clock is paused and stepped 0.1 s at a time until
        # the drone cruises; the newer command is taken while it is still paused.
        a.simPause(True)
        a_move = a.moveToPositionAsync(x0 + 40.0, 0.0, -3.0, 5.0)
        a.ping()  # the move is in force before the clock moves

        def speed() -> float:
            v = a.getMultirotorState().kinematics_estimated.linear_velocity
            return dist(v.to_numpy_array(), (0, 0, 0))

        for _ in range(20):
            if speed() > 4.9:
                break
            a.simContinueForTime(0.1)
            assert wait_until(lambda: a.simIsPause())
        assert speed() > 4.9
        here = position(b)[0]
        stop = here + 5.0  # beyond braking (25 / 12.6 = 2 m), as the test always had it
        b_move = b.moveToPositionAsync(stop, 0.0, -3.0, 5.0,
                                       drivetrain=airsim.DrivetrainType.ForwardOnly,
                                       lookahead=-1, adaptive_lookahead=1)  # fmt: skip
        b.ping()  # taken (a connection's requests are served in order)
        a.simPause(False)
        b_move.join()
        a_move.join()
        moves = [e for e in sim.events("done") if e["command"] == "moveToPosition"]
        assert [e["ok"] for e in moves[-2:]] == [False, True]
        after = [s.pos[0] for s in sim.trajectory() if s.pos[0] > here]
        assert max(after) <= stop + 0.06  # braked to it, never past
        assert abs(position(b)[0] - stop) < 0.06


def test_path_following_arguments_are_checked_as_airsim_types() -> None:
    with running() as sim:
        c = client(sim)
        take_off(c)
        with pytest.raises(Exception, match="drivetrain must be 0 or 1"):
            c.client.call(
                "moveToPosition", 1.0, 0.0, -3.0, 5.0, 10.0, 7, airsim.YawMode(), -1, 1, ""
            )
        with pytest.raises(Exception, match="lookahead must be -1 or positive"):
            c.client.call("moveOnPath", [airsim.Vector3r(1, 0, -3)], 5.0, 10.0, 0, airsim.YawMode(),
                   -5, 1, "")  # fmt: skip
        path = [airsim.Vector3r(4, 0, -3), airsim.Vector3r(4, 4, -3)]
        assert c.moveOnPathAsync(path, 5.0, drivetrain=airsim.DrivetrainType.ForwardOnly,
                                 lookahead=2.0, adaptive_lookahead=1).join() is not False  # fmt: skip
        assert dist(position(c), (4.0, 4.0, -3.0)) < 0.1


def test_min_segment_time_matches_the_simulator_helpers_oracle() -> None:
    for d in (0.5, 1.0, 3.0, 4.0, 9.0, 30.0):
        assert min_segment_time(d, MAX_SPEED, MAX_ACCEL) == pytest.approx(
            travel_time(d, MAX_SPEED, MAX_ACCEL)
        )
