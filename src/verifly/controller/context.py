"""`MissionContext`: what every mission loop needs besides the shared state.

Settings, the engine, the scene source, the model folders and the flight strategy
(`strategies`), picked once from the first plan. Loops read it; only the watcher's scene
reading (`known`, `ids`) and the checker's `plan_wall` change during a mission, each
written by its one owner.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from verifly.controller.state import MissionState
from verifly.controller.strategies.base import FlightStrategy
from verifly.controller.strategies.path import PathStrategy
from verifly.errors import ConnectionLost
from verifly.simclient import AirSimClient, ClientFactory, to_ns
from verifly.world import Box

if TYPE_CHECKING:
    from verifly.controller.failsafe import Failsafe
    from verifly.discovery import SceneSource, VoxelSource
    from verifly.engines.base import Engine
    from verifly.model.features import Mission

READ_RETRIES = 2  # unanswered clock readings in a row a running move tolerates


@dataclass
class MissionContext:
    """What every loop needs besides the shared state: settings, engine, folders."""

    state: MissionState
    engine: Engine
    factory: ClientFactory
    out_dir: Path
    velocity: float
    poll_interval: float  # simulated seconds
    hold_timeout: float  # simulated seconds
    rpc_timeout: float
    engine_timeout: float
    encoding: str = "lean"
    collision_stamp: int = 0  # the vehicle's collision time stamp before the mission
    source: SceneSource | VoxelSource | None = None  # how the watcher reads the scene
    known: dict[str, Box] = field(default_factory=dict)  # last reading of the source
    ids: dict[str, int] = field(default_factory=dict)  # source name -> world object id
    # Every object name the scene lists, for the audit (a real AirSim); None where the
    # simulator records its own scene (the built-in one).
    scene_names: set[str] | None = None
    takeoff: bool = True
    failsafe: Failsafe | None = None  # None: no failsafes
    # How the plan is flown: `strategies.strategy_for(plan)`, picked once.
    strategy: FlightStrategy = field(default_factory=PathStrategy)
    features: Mission | None = None  # when the scenario has any
    step_duration: float = 1.0  # simulated seconds per mission time step
    battery_capacity: int | None = None
    plan_wall: float = 0.0  # wall seconds the last engine call took (re-plan lead time)
    pilot_factory: ClientFactory | None = None  # the pilot's link, if not `factory`
    # The vehicle's braking limit and a re-check's latency (simulated s) on
    # top of the reading's age, for the braking horizon (see `Checker.braking`).
    max_acceleration: float = 6.3
    # Segments need a checker running while the pilot flies; the synchronous twin (one
    # thread) flies one grid move at a time instead.
    segments: bool = True
    reaction: float = 0.1
    _model_seq: int = 0
    _model_lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def mode(self) -> str:
        """The strategy's name: path, timed or policy (the summary's `mode`)."""
        return self.strategy.name

    def model_dir(self, kind: str) -> Path:
        """A fresh folder for one engine call, so every model used is kept."""
        with self._model_lock:
            n = self._model_seq
            self._model_seq += 1
        folder = self.out_dir / "models" / f"{n:03d}-{kind}"
        folder.mkdir(parents=True, exist_ok=True)
        return folder

    def wall(self, sim_seconds: float) -> float:
        return self.state.clock.wall_for(sim_seconds)

    def flight_expiry(
        self, client: AirSimClient, sim_seconds: float, *, ours: bool = True
    ) -> Callable[[], bool]:
        """A move's time-out on the simulator's clock, for `AirSimClient.move_to`.

        While the move runs, `client` reads the simulator's time stamp itself (so the
        synchronous twin, with no watcher running meanwhile, is timed the same way); the
        move has expired once `sim_seconds` of simulated time passed since it began.
        A paused simulator therefore makes a move wait, never fail. A reading that gets
        no answer is tolerated `READ_RETRIES` times in a row (a dropped reply; the move
        itself is still under way), then raises `ConnectionLost` (a hung server). `ours`:
        the reading is of our drone (recorded as telemetry), else only its stamp is noted.
        """
        state = self.state
        budget = to_ns(sim_seconds)
        with state.cond:
            start = state.clock.sim_ns()
        failed = 0

        def expired() -> bool:
            nonlocal start, failed
            if state.stopped:
                return True
            try:
                tel = client.telemetry()
            except ConnectionLost:
                failed += 1
                if failed > READ_RETRIES:
                    raise
                return False
            failed = 0
            if ours:
                state.record_telemetry(tel)
            else:
                with state.cond:
                    state.clock.observe(tel.stamp_ns)
            if start is None:
                start = tel.stamp_ns
            return tel.stamp_ns - start >= budget

        return expired
