"""Flying the built-in simulator with the real cosysairsim client over loopback."""

from __future__ import annotations

import threading
import time

import cosysairsim as airsim
import pytest

from sim_helpers import (
    MAX_ACCEL,
    MAX_SPEED,
    RADIUS,
    client,
    dist,
    last_done,
    position,
    ready,
    running,
    scene,
    sim_ns,
    stamp_ns,
    take_off,
    time_to_cover,
    travel_time,
    wait_until,
)
from verifly.sim import SceneBox, VehicleStart, read_trajectory

pytestmark = pytest.mark.timeout(30)


def test_confirm_connection_and_versions(capsys: pytest.CaptureFixture[str]) -> None:
    with running() as sim:
        c = client(sim)
        c.confirmConnection()
        out = capsys.readouterr().out
        assert "Connected!" in out
        assert "not supported" not in out
        assert c.ping() is True
        assert c.getServerVersion() >= c.getMinRequiredServerVersion()
        assert c.getClientVersion() >= c.getMinRequiredClientVersion()
        assert c.listVehicles() == ["SimpleFlight"]


def test_takeoff_climbs_three_metres_at_half_a_metre_per_second() -> None:
    # AirSim's takeoff: moveToPosition(z - 3 m) at 0.5 m/s (MultirotorApiBase::takeoff).
    with running() as sim:
        c = client(sim)
        ready(c)
        assert c.getMultirotorState().landed_state == airsim.LandedState.Landed
        c.takeoffAsync().join()
        took = last_done(sim, "takeoff")["took"]
        x, y, z = position(c)
        assert abs(z + 3.0) < 0.1 and abs(x) < 1e-6 and abs(y) < 1e-6
        expected = travel_time(3.0, 0.5, MAX_ACCEL)
        assert expected - 0.3 < took < expected + 0.3
        assert c.getMultirotorState().landed_state == airsim.LandedState.Flying


def test_move_arrives_in_expected_simulated_time() -> None:
    with running() as sim:
        c = client(sim)
        take_off(c)
        start = position(c)
        target = (25.0, -10.0, -6.0)
        speed = 6.0
        c.moveToPositionAsync(*target, speed).join()
        took = last_done(sim, "moveToPosition")["took"]
        assert dist(position(c), target) < 0.1
        expected = travel_time(dist(start, target), speed, MAX_ACCEL)
        # Arrival is declared within a few cm of the goal, so a little before a full stop.
        assert expected - 0.4 < took < expected + 0.2, (took, expected)
        # The speed limit is respected along the way.
        peak = max(sum(v * v for v in s.vel) ** 0.5 for s in sim.trajectory())
        assert speed * 0.95 < peak <= speed + 1e-6


def test_speed_is_capped_at_max_speed() -> None:
    with running() as sim:
        c = client(sim)
        take_off(c)
        c.moveToPositionAsync(60.0, 0.0, -3.0, 50.0).join()
        peak = max(sum(v * v for v in s.vel) ** 0.5 for s in sim.trajectory())
        assert MAX_SPEED * 0.95 < peak <= MAX_SPEED + 1e-6


def test_move_on_path_visits_every_waypoint() -> None:
    with running() as sim:
        c = client(sim)
        take_off(c)
        path = [(10.0, 0.0, -3.0), (10.0, 10.0, -3.0), (0.0, 10.0, -5.0)]
        c.moveOnPathAsync([airsim.Vector3r(*p) for p in path], 5.0).join()
        assert dist(position(c), path[-1]) < 0.1
        samples = [s.pos for s in sim.trajectory()]
        for p in path[:-1]:
            assert min(dist(q, p) for q in samples) < 0.5, p


def test_newer_command_preempts_running_move() -> None:
    with running(scene(clock_speed=20)) as sim:
        c1, c2 = client(sim), client(sim)
        take_off(c1)
        far = (100.0, 0.0, -3.0)
        returned: dict[str, int] = {}

        def fly_far() -> None:
            mine = client(sim)
            mine.moveToPositionAsync(*far, 5.0).join()
            returned["ns"] = sim_ns(sim)

        t = threading.Thread(target=fly_far)
        t.start()
        assert wait_until(lambda: position(c2)[0] > 5.0)
        sent_ns = sim_ns(sim)
        back = (0.0, 0.0, -3.0)
        f = c2.moveToPositionAsync(*back, 5.0)
        c2.ping()  # runs the client's loop, which sends the move first
        t.join(10)
        assert not t.is_alive()
        # The older move ended exactly when the newer command started, in simulated time
        # (integer nanoseconds: rounded seconds must not be compared for order) ...
        starts = [e for e in sim.events("command") if e["command"] == "moveToPosition"]
        first_done = [e for e in sim.events("done") if e["command"] == "moveToPosition"][0]
        assert first_done["ok"] is False
        assert first_done["ns"] == starts[1]["ns"]
        assert starts[1]["ns"] >= sent_ns
        # ... long before it could have reached x=100 (about 20 s of flight from x=5).
        assert first_done["ns"] <= returned["ns"]
        assert position(c2)[0] < 50.0
        f.join()
        assert dist(position(c2), back) < 0.1
        assert max(s.pos[0] for s in sim.trajectory()) < 30.0


def test_timeout_ends_move_early() -> None:
    with running() as sim:
        c = client(sim)
        take_off(c)
        c.moveToPositionAsync(200.0, 0.0, -3.0, 5.0, timeout_sec=2.0).join()
        done = last_done(sim, "moveToPosition")
        assert done["ok"] is False
        assert done["took_ns"] == 2_000_000_000  # a whole number of physics steps
        assert position(c)[0] < 20


def test_flight_into_box_reports_collision_and_returns_early() -> None:
    box = SceneBox("Wall", (20.0, 0.0, -3.0), (2.0, 10.0, 10.0))  # x from 19 to 21
    with running(scene(boxes=(box,))) as sim:
        c = client(sim)
        take_off(c)
        assert not c.simGetCollisionInfo().has_collided
        speed = 5.0
        c.moveToPositionAsync(40.0, 0.0, -3.0, speed).join()
        done = last_done(sim, "moveToPosition")
        took = done["took"]
        assert done["ok"] is False
        info = c.simGetCollisionInfo()
        assert info.has_collided
        assert info.object_name == "Wall"
        contact_x = 19.0 - RADIUS
        assert abs(info.position.x_val - contact_x) < 0.1
        assert abs(info.impact_point.x_val - 19.0) < 1e-6
        assert info.normal.x_val == pytest.approx(-1.0)
        # Returned at the contact, not after the full 40 m flight.
        expected_contact = time_to_cover(contact_x, speed, MAX_ACCEL)
        assert abs(took - expected_contact) < 0.2, (took, expected_contact)
        # The collision's time stamp is the instant the move ended, exactly (integer ns).
        assert isinstance(info.time_stamp, int) and info.time_stamp == done["ns"]
        assert took < travel_time(40.0, speed, MAX_ACCEL) - 2.0
        # A collided vehicle stops.
        p = position(c)
        sim.wait_for_time(sim.time + 1.0)
        assert dist(position(c), p) < 0.05
        assert c.getMultirotorState().collision.object_name == "Wall"


def test_two_vehicles_move_independently() -> None:
    vehicles = (VehicleStart("Drone1", (0.0, 0.0, 0.0)), VehicleStart("Drone2", (0.0, 5.0, 0.0)))
    with running(scene(vehicles=vehicles)) as sim:
        c = client(sim)
        assert c.listVehicles() == ["Drone1", "Drone2"]
        for v in ("Drone1", "Drone2"):
            ready(c, v)
        a = c.moveToPositionAsync(10.0, 0.0, -3.0, 5.0, vehicle_name="Drone1")
        b = c.moveToPositionAsync(0.0, -8.0, -6.0, 3.0, vehicle_name="Drone2")
        a.join()
        b.join()
        # Each vehicle's API frame is relative to its own start.
        assert dist(position(c, "Drone1"), (10.0, 0.0, -3.0)) < 0.1
        assert dist(position(c, "Drone2"), (0.0, -8.0, -6.0)) < 0.1
        assert dist(position(c), (10.0, 0.0, -3.0)) < 0.1  # '' is the first vehicle
        # Drone1's later command does not disturb Drone2.
        c.moveToPositionAsync(0.0, 0.0, -3.0, 5.0, vehicle_name="Drone1").join()
        assert dist(position(c, "Drone2"), (0.0, -8.0, -6.0)) < 0.1
        with pytest.raises(Exception, match="Nobody"):
            c.getMultirotorState("Nobody")


def test_commands_need_api_control() -> None:
    with running() as sim:
        c = client(sim)
        assert c.isApiControlEnabled() is False
        with pytest.raises(Exception, match="enableApiControl"):
            c.takeoffAsync().join()
            c.client.call("takeoff", 20, "")
        c.enableApiControl(True)
        assert c.isApiControlEnabled() is True


def test_sixty_simulated_seconds_at_clock_speed_100() -> None:
    # How fast this runs in wall time is the benchmark's business; here: the outcome.
    with running(scene(clock_speed=100)) as sim:
        c = client(sim)
        ready(c)
        before = stamp_ns(c)
        c.moveByVelocityAsync(0.5, 0.0, -0.05, 60.0).join()
        done = last_done(sim, "moveByVelocity")
        step_ns = sim.world.clock.step_ns  # type: ignore[union-attr]
        # 60 s is a whole number of steps: the command lasts exactly that, not about.
        assert done["took_ns"] == 60 * 1_000_000_000 == step_ns * (60 * 1_000_000_000 // step_ns)
        assert stamp_ns(c) - before >= done["took_ns"]
        assert position(c)[0] > 25.0


def test_pause_and_continue_for_time() -> None:
    with running() as sim:
        c = client(sim)
        c.simPause(True)
        assert c.simIsPause() is True
        t0 = stamp_ns(c)
        time.sleep(0.2)
        assert stamp_ns(c) == t0
        c.simContinueForTime(2.0)
        assert wait_until(lambda: c.simIsPause())
        assert stamp_ns(c) - t0 == 2_000_000_000
        c.simPause(False)
        assert wait_until(lambda: stamp_ns(c) > t0 + 2_500_000_000)


def test_command_timeout_makes_vehicle_hover_after_velocity_command() -> None:
    s = scene(vehicle=__import__("sim_helpers").params(command_timeout=0.5))
    with running(s) as sim:
        c = client(sim)
        take_off(c)
        c.moveByVelocityAsync(4.0, 0.0, 0.0, 1.0).join()
        sim.wait_for_time(sim.time + 3.0)
        x1 = position(c)[0]
        sim.wait_for_time(sim.time + 2.0)
        assert abs(position(c)[0] - x1) < 0.05  # hovering, not drifting on
        # Without the timeout, the last velocity setpoint is kept.
    with running() as sim:
        c = client(sim)
        take_off(c)
        c.moveByVelocityAsync(4.0, 0.0, 0.0, 1.0).join()
        x1 = position(c)[0]
        sim.wait_for_time(sim.time + 1.0)
        assert position(c)[0] - x1 > 3.0


def test_land_returns_to_ground() -> None:
    with running() as sim:
        c = client(sim)
        take_off(c)
        c.landAsync().join()
        assert abs(position(c)[2]) < 0.05
        assert c.getMultirotorState().landed_state == airsim.LandedState.Landed


def test_trajectory_file_records_the_flight(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with running(out_dir=tmp_path) as sim:
        c = client(sim)
        take_off(c)
        c.moveToPositionAsync(10.0, 0.0, -3.0, 5.0).join()
    samples = read_trajectory(tmp_path / "trajectory.jsonl")["SimpleFlight"]
    ts = [s.ns for s in samples]
    assert all(isinstance(t, int) for t in ts) and ts == sorted(ts)  # type: ignore[type-var]
    assert samples[0].pos == (0.0, 0.0, 0.0)
    assert dist(samples[-1].pos, (10.0, 0.0, -3.0)) < 0.1
    assert max(abs(s.vel[0]) for s in samples) > 4.0
