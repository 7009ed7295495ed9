"""The simulation stepped synchronously (no server): physics, wind, geometry."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from sim_helpers import MAX_ACCEL, dist, params, scene, travel_time
from verifly.sim import SceneBox, SimWorld, WindConfig
from verifly.sim.scene import ObjectStore


def _fly(world: SimWorld, target: tuple[float, float, float], speed: float) -> tuple[bool, float]:
    done: list[bool] = []
    t0 = world.clock.now
    world.move_path("", [target], speed, 1e38, done.append)
    assert world.run_until(lambda: bool(done), 120.0)
    return done[0], world.clock.now - t0


def _airborne(**kw: object) -> SimWorld:
    w = SimWorld(scene(**kw))
    w.set_api_control("", True)
    done: list[bool] = []
    w.takeoff("", 20.0, done.append)
    assert w.run_until(lambda: bool(done), 30.0) and done[0]
    return w


def test_same_inputs_same_trajectory() -> None:
    runs = []
    for _ in range(2):
        w = _airborne(wind=WindConfig((1.0, -0.5, 0.0), gust=2.0, gust_period=3.0, seed=11))
        _fly(w, (20.0, 5.0, -4.0), 6.0)
        runs.append(w.recorder.samples["SimpleFlight"])
    assert runs[0] == runs[1]


def test_short_hop_never_reaches_cruise_speed() -> None:
    w = _airborne()
    ok, took = _fly(w, (2.0, 0.0, -3.0), 8.0)
    assert ok
    expected = travel_time(2.0, 8.0, MAX_ACCEL)  # triangular profile: 2*sqrt(d/a)
    assert abs(took - expected) < 0.2
    peak = max(math.hypot(*s.vel) for s in w.recorder.samples["SimpleFlight"])
    assert peak <= math.sqrt(MAX_ACCEL * 2.0) + 0.1


def test_gusts_push_the_vehicle_off_its_hover_point() -> None:
    calm = _airborne()
    windy = _airborne(wind=WindConfig(gust=3.0, gust_period=2.0, seed=3))
    for w in (calm, windy):
        w.run_for(10.0)
    home = (0.0, 0.0, -3.0)
    assert dist(calm.vehicle("").local(calm.vehicle("").pos), home) < 0.05
    off = max(dist(s.pos, home) for s in windy.recorder.samples["SimpleFlight"][-150:])
    assert off > 0.05


def test_different_seeds_give_different_wind() -> None:
    a = _airborne(wind=WindConfig(gust=3.0, seed=1))
    b = _airborne(wind=WindConfig(gust=3.0, seed=2))
    assert a.wind.at(5.0) != b.wind.at(5.0)  # type: ignore[union-attr]
    # The gust never exceeds its stated size.
    assert all(math.hypot(*a.wind.at(t / 10)) <= 3.0 + 1e-9 for t in range(300))  # type: ignore[union-attr]


def test_takeoff_relative_event_waits_for_takeoff() -> None:
    from verifly.sim import SceneEvent

    box = SceneBox("Late", (50.0, 50.0, -5.0), (1.0, 1.0, 1.0))
    w = SimWorld(scene(events=(SceneEvent(1.0, "spawn", "Late", box, "takeoff"),)))
    w.run_for(5.0)
    assert "Late" not in w.objects
    w.set_api_control("", True)
    w.takeoff("", 20.0)
    w.run_for(0.9)
    assert "Late" not in w.objects
    w.run_for(0.2)
    assert "Late" in w.objects


def test_ground_is_not_crossed() -> None:
    w = _airborne(vehicle=params())
    w.move_velocity("", (0.0, 0.0, 5.0), 5.0)
    w.run_for(5.0)
    assert w.vehicle("").pos[2] == 0.0
    assert w.vehicle("").collision is None


@settings(max_examples=200, deadline=None)
@given(
    p=st.tuples(*[st.floats(-5, 5)] * 3),
    r=st.floats(0.01, 2.0),
    lo=st.tuples(*[st.floats(-3, 0)] * 3),
    size=st.tuples(*[st.floats(0.1, 3)] * 3),
)
def test_sphere_box_touching_matches_a_brute_force_oracle(p, lo, size, r) -> None:  # type: ignore[no-untyped-def]
    hi = tuple(a + s for a, s in zip(lo, size, strict=True))
    store = ObjectStore([SceneBox.from_corners("B", lo, hi)])
    # Oracle: the distance to the box is the distance to the clamped point.
    closest = [min(max(c, a), b) for c, a, b in zip(p, lo, hi, strict=True)]
    d = math.dist(p, closest)
    if abs(d - r) > 1e-9:
        assert (store.touching(p, r) == ["B"]) == (d <= r)
