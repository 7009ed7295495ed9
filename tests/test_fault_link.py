"""Injected link faults in the built-in simulator: the controller holds, reconnects,
re-checks and continues, or ends the mission safely past the limit.

Each test runs the real controller against `Simulator` at an accelerated clock over a
fixed set of seeds and prints its figure (visible with `pytest -s`). The assertions are
on outcome, order and simulated time; wall-time figures (how long a call blocked, how
long a reconnect took) are printed, never asserted: speed is the benchmark's business.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from verifly.controller import MissionOptions, MissionResult, run_mission
from verifly.engines.base import Engine
from verifly.engines.resolve import make_engine
from verifly.errors import ConnectionLost, SimulatorError
from verifly.scenario import FailsafeSettings, Scenario, load_scenario
from verifly.scenarios import resolve
from verifly.sim import Scene, Simulator
from verifly.simclient import AirSimClient
from verifly.world import unreal_to_ned

pytestmark = pytest.mark.timeout(120)

CLOCK = 25.0
# Link faults are timed in simulated seconds (land after link_land_after); a reconnect on
# a loaded 2-core machine can take half a second of wall time, which at 25x is already
# past the limit. The link-drop test flies on a slower clock.
LINK_CLOCK = 10.0
SEEDS = (1, 2, 3)
_ENGINE: list[Engine] = []
LONG_LINK = FailsafeSettings(link_land_after=120.0)


def storm() -> Engine:
    if not _ENGINE:
        _ENGINE.append(make_engine("storm"))
    return _ENGINE[0]


class TimedClient(AirSimClient):
    """An AirSimClient that records how long each call blocked (wall seconds)."""

    longest: list[float] = [0.0]
    unanswered: list[int] = [0]  # calls that ran out of their wall deadline
    lock = threading.Lock()

    def call(self, method: str, *args: Any, timeout: float | None = None, **kw: Any) -> Any:
        t = time.monotonic()
        try:
            return super().call(method, *args, timeout=timeout, **kw)
        except ConnectionLost as exc:
            if "within" in str(exc):
                with TimedClient.lock:
                    TimedClient.unanswered[0] += 1
            raise
        finally:
            took = time.monotonic() - t
            with TimedClient.lock:
                if method != "moveToPosition":  # moves wait for the flight itself
                    TimedClient.longest[0] = max(TimedClient.longest[0], took)


def factory(port: int, rpc_timeout: float) -> Callable[[], AirSimClient]:
    return lambda: TimedClient("127.0.0.1", port, rpc_timeout=rpc_timeout)


def events(result: MissionResult) -> list[dict[str, Any]]:
    import json

    return [json.loads(line) for line in Path(result.files["events"]).read_text().splitlines()]


def failsafes(result: MissionResult, kind: str | None = None) -> list[dict[str, Any]]:
    return [
        e
        for e in events(result)
        if e["kind"] == "failsafe" and (kind is None or e["failsafe"] == kind)
    ]


def no_mission_threads() -> None:
    left = [t.name for t in threading.enumerate() if t.name.startswith("verifly-") and t.is_alive()]
    left = [n for n in left if not n.startswith("verifly-sim")]
    assert not left, left


def fly(
    out: Path,
    *,
    name: str = "demo_fly_behind",
    scenario: Scenario | None = None,
    on_step: Callable[[Simulator, dict[str, Any]], None] | None = None,
    setup: Callable[[Simulator], None] | None = None,
    engine: Engine | None = None,
    rpc_timeout: float = 0.5,
    on_event: Callable[[Any, Any], None] | None = None,
    clock: float = CLOCK,
    **kw: Any,
) -> tuple[MissionResult, Simulator]:
    """Fly a bundled mission; `on_step(sim, {"index": n})` runs each time the drone has
    flown another metre, one grid move (the simulator's own reading, on a thread of the
    test: the pilot flies straight segments, so its step events are few)."""
    # Without the scripted block: it falls where the drone was at 6 s, which is where a
    # drone slowed by the faults still is.
    sc = scenario or replace(load_scenario(resolve(name)), events=())
    sim = Simulator(Scene.from_scenario(sc), port=0, clock_speed=clock, out_dir=out)
    sim.start()
    sim.faults.set(link_hover_after=1.0, link_land_after=20.0)
    if setup is not None:
        setup(sim)

    stop = threading.Event()

    def progress() -> None:
        last, flown, n = None, 0.0, 0
        while not stop.wait(0.0005):
            try:
                here = sim.state().position
            except (SimulatorError, AttributeError):  # restarting
                continue
            if last is not None:
                flown += math.dist(here, last)
            last = here
            while on_step is not None and flown >= n + 1:
                n += 1
                on_step(sim, {"kind": "progress", "index": n})

    watch = threading.Thread(target=progress, name="test-progress", daemon=True)
    watch.start()

    def seen(e: Any, state: Any) -> None:
        if on_event is not None:
            on_event(e, state)

    try:
        result = run_mission(
            sc,
            client_factory=factory(sim.port, rpc_timeout),
            engine=engine or storm(),
            out_dir=out,
            options=MissionOptions(
                clock_speed=clock,
                rpc_timeout=rpc_timeout,
                trajectory_from_sim=True,
                figure=False,
                **kw,
            ),
            on_event=seen,
        )
    finally:
        stop.set()
        watch.join(5)
        sim.stop()
    return result, sim


def sim_drift(sim: Simulator, t0: int, t1: int) -> float:
    """Largest distance (m) the vehicle moved from where it was at sim instant t0 (ns), to t1."""
    samples = sim.trajectory()
    base = next((s for s in reversed(samples) if s.ns <= t0), samples[0])  # type: ignore[operator]
    return max(
        (math.dist(s.pos, base.pos) for s in samples if t0 <= s.ns <= t1),  # type: ignore[operator]
        default=0.0,
    )


def off_path(sc: Scenario, path: list[Any], sim: Simulator, t0: int, t1: int) -> float:
    """Farthest (m) the vehicle was from the checked path's polyline between two instants."""
    pts = [unreal_to_ned(sc.grid.point(tuple(p)), sc.start) for p in path]

    def to_line(q: Any) -> float:
        best = math.inf
        for a, b in zip(pts, pts[1:], strict=False):
            d = [y - x for x, y in zip(a, b, strict=True)]
            n2 = sum(v * v for v in d) or 1.0
            u = max(0.0, min(1.0, sum((q[i] - a[i]) * d[i] for i in range(3)) / n2))
            best = min(best, math.dist(q, [a[i] + u * d[i] for i in range(3)]))
        return best

    samples = [s for s in sim.trajectory() if t0 <= s.ns <= t1]  # type: ignore[operator]
    return max((to_line(s.pos) for s in samples), default=0.0)


def now_ns(sim: Simulator) -> int:
    with sim.world.lock:  # type: ignore[union-attr]
        return sim.world.clock.now_ns  # type: ignore[union-attr]


@pytest.mark.parametrize("down", [0.5, 5.0, math.inf], ids=["0.5s", "5s", "for-good"])
def test_connection_dropped_mid_flight(tmp_path: Path, down: float) -> None:
    latencies, drifts, strays, safe = [], [], [], 0
    for seed in SEEDS[:2] if math.isfinite(down) else SEEDS[:1]:
        marks: dict[str, Any] = {}

        def drop(sim: Simulator, e: dict[str, Any], seed: int = seed, marks: dict = marks) -> None:
            if e.get("index") == 3 + 2 * seed and "drop" not in marks:
                marks["drop"] = now_ns(sim)
                sim.faults.drop_connections(refuse_for=down / LINK_CLOCK)

        out = tmp_path / f"s{seed}"
        # A finite outage must end in a resume: the controller's give-up (link_land_after,
        # wall time at the nominal speed, as no reading comes meanwhile) is set far past
        # it, so a reconnect slowed by a loaded machine is not mistaken for a dead link.
        base = replace(load_scenario(resolve("demo_fly_behind")), events=())
        sc = base if not math.isfinite(down) else replace(base, failsafe=LONG_LINK)
        result, sim = fly(out, scenario=sc, on_step=drop, clock=LINK_CLOCK)
        evs = events(result)
        takeoff = next(e for e in evs if e["kind"] == "takeoff")
        fs = [e for e in evs if e["kind"] == "failsafe"]
        hold = next(e for e in fs if e["action"] == "hold")
        # Event instants are the newest reading of the simulator's clock (ns); during an
        # outage there is none, so the hold reads at most the instant of the drop.
        zero = takeoff["stamp_ns"]
        latencies.append(max(0, zero + hold["sim_ns"] - marks["drop"]) / 1e9)
        end = next((e for e in fs if e["action"] in ("resume", "land")), None)
        end_ns = zero + (end["sim_ns"] if end else hold["sim_ns"] + int(min(down, 3600) * 1e9))
        drifts.append(sim_drift(sim, marks["drop"], end_ns))
        plan = next(e for e in evs if e["kind"] == "plan")["path"]
        strays.append(off_path(sc, plan, sim, marks["drop"], end_ns))
        collided = bool(sim.events("collision"))
        if math.isfinite(down):
            assert result.outcome == "goal", result.message
            assert any(e["action"] == "reconnected" for e in fs)
            assert any(e["action"] == "state_reread" for e in fs)
            # Re-checked before moving again: the rest of the path flown as it was
            # (resume) or, when the re-read position is off it, a new plan (replan).
            assert any(e["action"] in ("resume", "replan") for e in fs)
            safe += result.outcome == "goal" and not collided
        else:
            assert result.outcome == "connection", result.message
            assert any(e["action"] == "land" for e in fs)
            # The vehicle's own failsafe hovered it: it is not flying anywhere.
            state = sim.state()
            safe += not collided and math.dist(state.velocity, (0, 0, 0)) < 0.5
        assert not result.threads_left
        no_mission_threads()
    n = len(latencies)
    print(
        f"\n[figure] link down {down:g} s (sim): detection latency max {max(latencies):.3f} s "
        f"(sim), drift while lost max {max(drifts):.2f} m (off the checked path "
        f"{max(strays):.2f} m), missions ending safe {safe}/{n}"
    )
    assert max(latencies) < 2.0
    # The segment under way goes on (AirSim flies a command to its end on its own), so
    # the drone drifts along it, but stays within half a grid step of the checked path
    # (every point of which is a grid step from any box); the take-off's first
    # half-metre climb, which the first segment flies back down from, is the most seen.
    assert max(strays) < 0.6
    assert safe == n


def assert_rereads_go_on(result: MissionResult) -> None:
    """A reply lost mid-segment leaves the pilot at the segment's point nearest the drone
    (under half a step of it), never back where the segment began: so it goes on."""
    ev = events(result)
    plan = next(e for e in ev if e["kind"] == "plan")
    path_ned = plan["plan"]["path_ned"]
    rereads = [e for e in ev if e["kind"] == "failsafe" and e["action"] == "state_reread"]
    for e in rereads:
        assert math.dist(e["position"], path_ned[e["index"]]) <= 0.5 + 0.1, e
    indices = [e["index"] for e in rereads]
    assert indices == sorted(indices)


def test_dropped_and_late_replies(tmp_path: Path) -> None:
    done, moves_held = 0, 0
    TimedClient.longest[0] = 0.0
    TimedClient.unanswered[0] = 0
    rpc_timeout = 0.25
    for seed in SEEDS:

        def faults(sim: Simulator, e: dict[str, Any], seed: int = seed) -> None:
            if e.get("index") == 1 and sim.faults.reply_drop == 0:  # from mid-flight on
                sim.faults.set(reply_drop=0.05, reply_delay=0.4, delay_share=0.02, seed=seed)

        # At 25x a reply deadline of 0.25 s wall is 6 s simulated: give the link longer.
        sc = replace(load_scenario(resolve("demo_fly_behind")), failsafe=LONG_LINK, events=())
        result, sim = fly(
            tmp_path / f"s{seed}", scenario=sc, on_step=faults, rpc_timeout=rpc_timeout
        )
        fs = failsafes(result)
        moves_held += sum(1 for e in fs if e["action"] == "hold")
        done += result.outcome == "goal"
        assert result.outcome == "goal", result.message
        assert sim.faults.stats.dropped > 0
        assert_rereads_go_on(result)
        no_mission_threads()
    longest = TimedClient.longest[0]
    print(
        f"\n[figure] 5 % replies dropped, 2 % late: longest blocked call {longest:.3f} s wall "
        f"(deadline {rpc_timeout} s), {TimedClient.unanswered[0]} calls ran out of it, holds "
        f"{moves_held}, missions completed {done}/{len(SEEDS)}"
    )
    # Dropped replies were met by the deadline (not waited for forever) and flown through.
    assert TimedClient.unanswered[0] > 0
    assert done == len(SEEDS)


def test_server_killed_and_restarted_mid_flight(tmp_path: Path) -> None:
    reconnects = []
    for seed in SEEDS[:2]:
        box: dict[str, Any] = {}

        def kill(sim: Simulator, e: dict[str, Any], seed: int = seed, box: dict = box) -> None:
            if e.get("index") == 4 + 3 * seed and "t" not in box:
                box["t"] = time.monotonic()
                th = threading.Thread(target=sim.restart, kwargs={"down_for": 0.1})
                th.start()
                box["thread"] = th

        result, sim = fly(tmp_path / f"s{seed}", on_step=kill)
        box["thread"].join(10)
        assert result.outcome == "goal", result.message
        fs = failsafes(result)
        back = [e for e in fs if e["action"] == "reconnected"]
        assert back and any(e["action"] == "resume" for e in fs)
        reconnects.append(max(e["down_for"] for e in back))
        assert not result.threads_left
        no_mission_threads()
    print(
        f"\n[figure] server restarted mid-flight: reconnect time max {max(reconnects):.3f} s "
        f"(wall), threads left 0, missions completed {len(reconnects)}/{len(reconnects)}"
    )
    assert len(reconnects) == 2


def test_the_first_answer_may_be_slower_than_the_reply_bound(tmp_path: Path) -> None:
    """`connect` waits past a short `rpc_timeout` for a slow first answer; a ping on the
    link afterwards is held to the bound (a late reply is a lost link)."""
    sim = Simulator(Scene.from_scenario(load_scenario(resolve("demo"))), port=0, out_dir=tmp_path)
    sim.start()
    try:
        sim.faults.set(reply_delay=1.0, delay_share=1.0, seed=1)
        with AirSimClient("127.0.0.1", sim.port, rpc_timeout=0.5) as client:
            assert client.connect() is True
            with pytest.raises(ConnectionLost, match="within 0.5"):
                client.ping()
        sim.faults.clear()
        with AirSimClient("127.0.0.1", sim.port, rpc_timeout=0.5) as client:
            assert client.ping() is True
    finally:
        sim.stop()
