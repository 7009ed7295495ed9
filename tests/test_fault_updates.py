"""10,000 rapid world updates while the checker re-plans: no deadlock, nothing lost.

Polling the simulator's scene coalesces changes (the stress test sees a fraction of what
it makes), so this test counts the updates the *world model* takes: a watcher that,
besides its normal poll, applies a batch of synthetic spawn/move/destroy changes per
round through the watcher's own `_apply` (the path every scene change takes). The
checker and pilot run on their own threads meanwhile, re-checking and re-planning on
every new world version. The boxes keep a few grid steps away from the drone, its start
and its goal, and cut the path often; if the drone gets half way before the feed ends,
a wall across the box holds it there (the checker re-planning, finding no path, on every
version) so the mission cannot end first. Everything is cleared after the last update so
the mission can end at the goal.

Asserted: the mission ends (at the goal), every mission thread is joined, the event log
is numbered without gaps, every applied change is a `world` event (events lost: 0) and
replaying the logged changes gives the world the mission ended with.
"""

from __future__ import annotations

import json
import random
import threading
import time
from pathlib import Path

import pytest

import verifly.controller.mission as mission_mod
from verifly.controller import MissionOptions, client_factory, run_mission
from verifly.controller.watcher import Watcher
from verifly.discovery import Change
from verifly.engines.resolve import make_engine
from verifly.scenario import scenario_from_dict
from verifly.sim import Scene, Simulator
from verifly.world import Box, Index3

pytestmark = pytest.mark.timeout(90)

CLOCK = 8.0
UPDATES = 10_000
BATCH = 40  # synthetic changes per watcher round
NAMES = [f"Synth_{i}" for i in range(24)]
KEEP_CLEAR = 4  # grid steps between a synthetic box and the drone, start or goal
GATE_X, GATE_AFTER_X = 20, 10  # the holding wall's grid x, and the drone's x to raise it
GATE = Box((100.0 * GATE_X - 20, -100.0, -100.0), (100.0 * GATE_X + 20, 2100.0, 1100.0))


def small_scenario():  # type: ignore[no-untyped-def]
    return scenario_from_dict({
        "name": "updates",
        "discretization_factor": 100,
        "x_0": 0, "y_0": 0, "z_0": 0, "x_max": 3000, "y_max": 2000, "z_max": 1000,
        "start_x": 500, "start_y": 1000, "start_z": 200,
        "goal_x": 2500, "goal_y": 1000, "goal_z": 200,
        "fly": {"poll_interval": 0.05, "object_pattern": "Cube_.*"},
    })  # fmt: skip


def _clear_of(lo: Index3, hi: Index3, p: Index3) -> bool:
    """Chebyshev distance from grid point p to the index box [lo, hi] is > KEEP_CLEAR."""
    d = max(max(a - c, 0, c - b) for a, b, c in zip(lo, hi, p, strict=True))
    return d > KEEP_CLEAR


class FeedingWatcher(Watcher):
    """The watcher, plus BATCH synthetic world changes per round until UPDATES are applied."""

    fed = 0
    clears = 0
    cleared = False
    gated = False
    rng = random.Random(7)
    live: dict[str, Box] = {}
    finished_at: float | None = None

    def _box(self, drone: Index3) -> Box | None:
        world = self.state.world
        shape = world.shape
        for _ in range(20):
            c = [self.rng.randrange(n) for n in shape]
            h = [self.rng.randint(0, 2) for _ in shape]
            lo = tuple(max(0, a - b) for a, b in zip(c, h, strict=True))
            hi = tuple(min(n - 1, a + b) for a, b, n in zip(c, h, shape, strict=True))
            keep = (drone, world.start_index, world.goal_index)
            if all(_clear_of(lo, hi, p) for p in keep):  # type: ignore[arg-type]
                # Unreal cm of this world: index * 100 (origin 0, alpha 100).
                return Box(
                    tuple(100.0 * v - 20.0 for v in lo),  # type: ignore[arg-type]
                    tuple(100.0 * v + 20.0 for v in hi),  # type: ignore[arg-type]
                )
        return None

    def act(self) -> None:
        super().act()
        cls = FeedingWatcher
        s = self.state
        with s.cond:
            tel = s.telemetry
            assert tel is not None
            if cls.fed >= UPDATES:
                if not cls.cleared:
                    for name in sorted(cls.live):
                        self._apply(Change("removed", name, None, cls.live.pop(name)), tel)
                        cls.clears += 1
                    cls.cleared = True
                    cls.finished_at = time.monotonic()
                s.world_version = s.world.version
                s.cond.notify_all()
                return
            drone = s.world.ned_to_grid(tel.position)
            if not cls.gated and GATE_AFTER_X <= drone[0] <= GATE_X - KEEP_CLEAR - 1:
                # Half way: a wall across the box holds the drone until the feed ends, so
                # the mission cannot finish first however the machine's load shares time.
                self._apply(Change("added", "Synth_gate", GATE), tel)
                cls.live["Synth_gate"] = GATE
                cls.fed += 1
                cls.gated = True
            for _ in range(min(BATCH, UPDATES - cls.fed)):
                name = self.rng.choice(NAMES)
                box = self._box(drone)
                if name in cls.live and (box is None or self.rng.random() < 0.3):
                    ch = Change("removed", name, None, cls.live.pop(name))
                elif box is None:
                    continue
                elif name in cls.live:
                    ch = Change("moved", name, box, cls.live[name])
                    cls.live[name] = box
                else:
                    ch = Change("added", name, box)
                    cls.live[name] = box
                self._apply(ch, tel)
                cls.fed += 1
            s.world_version = s.world.version
            s.cond.notify_all()


def test_ten_thousand_world_updates_with_concurrent_replans(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(mission_mod, "Watcher", FeedingWatcher)
    FeedingWatcher.fed, FeedingWatcher.clears = 0, 0
    FeedingWatcher.cleared, FeedingWatcher.live = False, {}
    FeedingWatcher.gated = False
    sc = small_scenario()
    before = {t.ident for t in threading.enumerate()}
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=CLOCK, out_dir=tmp_path) as sim:
        t0 = time.monotonic()
        result = run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=make_engine("storm"),
            out_dir=tmp_path,
            options=MissionOptions(
                clock_speed=CLOCK,
                trajectory_from_sim=True,
                hold_timeout=6000.0,
                mission_timeout=6000.0,
                figure=False,
            ),
        )
        wall = time.monotonic() - t0
    assert FeedingWatcher.fed == UPDATES and FeedingWatcher.cleared
    assert result.outcome == "goal", result.message
    assert result.threads_left == []
    left = [
        t.name
        for t in threading.enumerate()
        if t.ident not in before and t.name.startswith("verifly-") and t.is_alive()
    ]
    assert left == [], left

    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert [e["seq"] for e in events] == list(range(len(events))) == list(range(result.events))
    synth = [e for e in events if e["kind"] == "world" and e["name"].startswith("Synth_")]
    applied = FeedingWatcher.fed + FeedingWatcher.clears
    lost = applied - len(synth)
    assert lost == 0
    # One world version per change: discovery, the ground, then every logged change.
    discovered = next(e for e in events if e["kind"] == "discovered")
    ground = [e for e in events if e["kind"] == "ground"]
    world = [e for e in events if e["kind"] == "world" and e["action"] != "ignored"]
    assert result.world_version == discovered["count"] + len(ground) + len(world)
    versions = [e["version"] for e in world]
    assert versions == list(range(versions[0], versions[0] + len(versions)))
    live = {o["name"] for o in discovered["objects"]} | ({"ground"} if ground else set())
    for e in world:
        if e["action"] == "removed":
            live.remove(e["name"])
        else:
            live.add(e["name"])
    assert sorted(live) == result.objects
    replans = sum(1 for e in events if e["kind"] == "replan")
    holds = sum(1 for e in events if e["kind"] in ("hold", "blocked"))
    checks = sum(1 for e in events if e["kind"] == "check")
    assert replans + holds >= 1  # the updates did cut the path while it was flown
    assert FeedingWatcher.finished_at is not None
    fed_in = FeedingWatcher.finished_at - t0
    print(
        f"FIGURE 10k-updates: fed within {fed_in:.2f} s of the start;"
        f" {UPDATES} synthetic world updates (+{FeedingWatcher.clears} "
        f"clears) applied, {len(synth)} logged, events lost {lost}; mission {result.outcome} "
        f"in {wall:.2f} s wall ({result.sim_time or 0:.1f} s simulated); {checks} checks, "
        f"{replans} replans, {holds} blocked/hold events; holding wall raised: "
        f"{FeedingWatcher.gated}; threads left 0"
    )  # the wall-time figures are printed only: speed is the benchmark's business
