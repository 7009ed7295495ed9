"""A box dropped on the path ahead of a drone at full speed, judged from the
simulator's own trajectory: the test and `bench/bench_flight.py` share it.

A straight corridor, 40 m along x; the drone flies it as one segment at 5 m/s. When the
simulator says the drone is past `TRIGGER_X` at full speed, a watcher thread (reading
the simulator in-process, not through the controller) drops a box across the corridor
`gap` metres ahead (seeded). A replan can go round it at the corridor's edge.

The oracle, from the trajectory at the instant the box appeared: speed v, the distance
to the box's face less the drone's radius, and the braking distance v²/2a. The horizon
the controller owes is that plus v × (a poll of the scene + a re-check's reaction).
Beyond it (with a grid step of slack for the grid's inflation of boxes) the drone must
stop before the box, without a collision; inside the braking distance itself, it must
brake at once and say so.
"""

from __future__ import annotations

import math
import random
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from verifly.controller import MissionOptions, client_factory, run_mission
from verifly.engines.resolve import make_engine
from verifly.scenario import Scenario, scenario_from_dict
from verifly.sim import Scene, SceneBox, Simulator

CLOCK = 10.0
POLL = 0.1  # simulated s between the watcher's scene readings
TRIGGER_X = 12.0  # m from the start (its own frame) where the box is dropped
SPEED = 5.0
# m: the box's face this far ahead of the drone, uniformly. Nearer than about 0.5 m
# (5 m/s x the 0.1 s poll) the drone hits it before the watcher can even see it.
GAP = (1.0, 9.0)
SLACK = 1.5  # m: a grid step plus the radius's inflation, for the grid's rounding


def corridor() -> Scenario:
    """40 m x 7 m x 4 m, start and goal 37 m apart on one straight line."""
    data: dict[str, Any] = {
        "name": "drop_box",
        "discretization_factor": 100,
        "x_0": 0, "y_0": 0, "z_0": 0, "x_max": 4000, "y_max": 700, "z_max": 400,
        "start_x": 100, "start_y": 300, "start_z": 100,
        "goal_x": 3800, "goal_y": 300, "goal_z": 100,
        "sim": {"drone_radius": 30},
        "fly": {"velocity": SPEED, "poll_interval": POLL, "discovery": "scene"},
    }  # fmt: skip
    return scenario_from_dict(data)


@dataclass
class Drop:
    """One seed's outcome, as the oracle sees it."""

    seed: int
    gap: float  # m from the drone to the box's face (less the radius) when it appeared
    speed: float  # m/s then
    braking: float  # m: v²/2a
    horizon: float  # m: braking + v × (poll + reaction)
    outcome: str
    collided: bool
    stopped_before: bool  # never past the box's face (less the radius) after it appeared
    clearance: float  # m: closest approach to the box after it appeared
    inside_said: bool | None  # the controller's "blocked" event: inside the braking distance?
    brake_after: float | None  # simulated s from the box to the brake (hover) command
    slowed: bool  # after the brake command its speed along the corridor only fell, to 0
    first_command: str | None  # the simulator's first command after the drop
    reacted: float | None  # simulated s from the drop to that command
    at_once: bool  # events: box seen, blocked, stop command, nothing flown in between

    @property
    def beyond(self) -> bool:
        return self.gap > self.horizon + SLACK

    @property
    def inside(self) -> bool:
        return self.gap < self.braking


def fly_drop(seed: int, out: Path, reaction: float) -> Drop:
    """Fly the corridor once with the box `seed` picks; `reaction`: the controller's."""
    sc = corridor()
    gap = random.Random(seed).uniform(*GAP)
    radius = sc.sim.drone_radius / 100.0
    events: list[Any] = []
    fired: dict[str, Any] = {}
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=CLOCK, out_dir=out) as sim:
        stop = threading.Event()

        def watch() -> None:
            w = sim.world
            assert w is not None
            while not stop.wait(0.0005):
                with w.lock:
                    v = w.vehicle("")
                    x = v.pos[0] - v.start[0]
                    if x >= TRIGGER_X and math.dist(v.vel, (0, 0, 0)) >= SPEED - 0.05:
                        face = x + radius + gap
                        centre = (v.start[0] + face + 0.5, v.start[1], v.start[2] - 1.0)
                        w.spawn("TemplateCube_drop", SceneBox("drop", centre, (1.0, 3.0, 6.0)))
                        fired.update(ns=w.clock.now_ns, x=x, v=math.dist(v.vel, (0, 0, 0)),
                                     face=face)  # fmt: skip
                        return

        t = threading.Thread(target=watch, name="drop-watch", daemon=True)
        t.start()
        try:
            result = run_mission(
                sc,
                client_factory=client_factory("127.0.0.1", sim.port),
                engine=make_engine("storm"),
                out_dir=out,
                options=MissionOptions(
                    clock_speed=CLOCK, trajectory_from_sim=True, mission_timeout=60.0, figure=False
                ),  # fmt: skip
                on_event=lambda e, _s: events.append(e),
            )
        finally:
            stop.set()
            t.join(5)
        samples = sim.trajectory()
        collisions = len(sim.events("collision"))
        commands = [e for e in sim.events("command") if e["ns"] >= fired.get("ns", 0)]
    assert fired, "the drone never reached full speed at the trigger"
    a = sc.sim.max_acceleration
    v0 = fired["v"]
    after = [s for s in samples if s.ns is not None and s.ns >= fired["ns"]]
    face = fired["face"]
    lo = (face, -1.5, -4.0)
    hi = (face + 1.0, 1.5, 2.0)

    def dist(p: Any) -> float:
        g = [max(lo[i] - p[i], 0.0, p[i] - hi[i]) for i in range(3)]
        return math.sqrt(sum(q * q for q in g))

    # Up to where it first stopped moving on along x, the corridor (a replan then flies
    # round the box, past its face at the corridor's edge).
    halt = next((n for n, s in enumerate(after) if s.vel[0] <= 0.05), None)
    first_stop = after if halt is None else after[: halt + 1]
    blocked = next((e for e in events if e.kind == "blocked"), None)
    brake = next((e for e in events if e.kind == "brake"), None)
    # The simulator's record of the first command after the drop: what and when.
    first = commands[0] if commands else None
    reacted = None if first is None else (first["ns"] - fired["ns"]) / 1e9
    brake_after = slowed = None
    if brake is not None and first is not None and first["command"] == "hover":
        at = first["ns"]
        brake_after = reacted
        ahead = [s.vel[0] for s in after if s.ns >= at]  # type: ignore[operator]
        rest = next((n for n, v in enumerate(ahead) if v <= 0.05), len(ahead))
        slowed = rest < len(ahead) and all(
            b <= q + 1e-6 for q, b in zip(ahead[:rest], ahead[1 : rest + 1], strict=False)
        )
    # "At once": the box seen (world added), then blocked, then the stop, with no move
    # of the pilot's finishing in between (the order of the events, not a time bound).
    kinds = [e.kind for e in events]
    seen_at = next((n for n, e in enumerate(events) if e.kind == "world"
                    and e.data.get("action") == "added"), None)  # fmt: skip
    said = [n for n, k in enumerate(kinds) if k in ("brake", "preempt")]
    at_once = (
        seen_at is not None and blocked is not None and bool(said)
        and seen_at < events.index(blocked) < said[0]
        and "step" not in kinds[seen_at : said[0]]
    )  # fmt: skip
    inside_said = None if blocked is None else bool(blocked.data.get("inside_braking_distance"))
    return Drop(
        seed=seed,
        gap=gap,
        speed=v0,
        braking=v0 * v0 / (2 * a),
        horizon=v0 * v0 / (2 * a) + v0 * (POLL + reaction),
        outcome=result.outcome,
        collided=collisions > 0 or result.outcome == "collision",
        stopped_before=all(s.pos[0] < face - radius for s in first_stop),
        clearance=min((dist(s.pos) for s in after), default=math.inf),
        inside_said=inside_said,
        brake_after=brake_after,
        slowed=bool(slowed),
        first_command=None if first is None else str(first["command"]),
        at_once=at_once,
        reacted=reacted,
    )
