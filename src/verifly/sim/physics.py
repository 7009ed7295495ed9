"""The simulation itself, the physics without any networking: `SimWorld`.

`SimWorld` owns the clock, the live boxes, the vehicles, the scripted events and the
trajectory recorder, and advances them one fixed physics step at a time. The RPC server
drives it from its event-loop thread; tests (and anything that wants a deterministic run)
can drive the very same object synchronously with `step()` / `run_for()`: that is the
simulator's synchronous twin. Every public method is meant to be called with `lock` held
when another thread may be stepping the world; the server does that for you.
"""

from __future__ import annotations

import math
import random
import threading
from collections.abc import Callable

from verifly.sim.clock import SimClock
from verifly.sim.errors import SimulatorError
from verifly.sim.scene import ObjectStore, Scene, SceneBox, SceneEvent, Vec3, WindConfig
from verifly.sim.trajectory import TrajectoryRecorder
from verifly.sim.vehicle import Collision, Command, Done, Vehicle


class WindField:
    """Steady wind plus a seeded gust: a sum of three sines with random directions and
    phases, scaled so the gust never exceeds `gust` m/s. Same seed, same wind."""

    def __init__(self, config: WindConfig) -> None:
        self.config = config
        rng = random.Random(config.seed)
        self._parts: list[tuple[Vec3, float, float]] = []
        for f in (1.0, 0.5, 0.25):
            theta, phi = rng.uniform(0, 2 * math.pi), rng.uniform(-0.3, 0.3)
            direction = (
                math.cos(theta) * math.cos(phi),
                math.sin(theta) * math.cos(phi),
                math.sin(phi),
            )
            self._parts.append(
                (direction, 2 * math.pi * f / config.gust_period, rng.uniform(0, 2 * math.pi))
            )

    def at(self, t: float) -> Vec3:
        c = self.config
        x, y, z = c.steady
        if c.gust > 0:
            for (dx, dy, dz), omega, phase in self._parts:
                k = c.gust / len(self._parts) * math.sin(omega * t + phase)
                x, y, z = x + k * dx, y + k * dy, z + k * dz
        return (x, y, z)


class SimWorld:
    """Clock, boxes, vehicles, events: the whole simulated state, stepped in fixed steps."""

    def __init__(self, scene: Scene, recorder: TrajectoryRecorder | None = None) -> None:
        self.scene = scene
        self.config = scene.config
        self.lock = threading.RLock()
        self.clock = SimClock(self.config.physics_step)
        self.objects = ObjectStore(scene.boxes)
        self.vehicles: dict[str, Vehicle] = {
            v.name: Vehicle(v.name, v.start, self.config.vehicle) for v in scene.vehicles
        }
        self.default_vehicle = scene.vehicles[0].name
        self.recorder = recorder or TrajectoryRecorder()
        self.wind = WindField(self.config.wind) if self.config.wind else None
        # The main vehicle's first take-off command, or first command while landed.
        self.takeoff_step: int | None = None
        self._pending: list[SceneEvent] = list(scene.events)
        self._record_every = max(1, round(self.config.record_interval / self.clock.step))
        self.listeners: list[Callable[[str, dict], None]] = []
        self._last_sampled: dict[str, tuple[Vec3, Vec3]] = {}
        self.completions = 0  # finished commands so far: the server pauses its batch on one
        self._record_scene()
        self._sample_all()

    # -- lookup -----------------------------------------------------------------------

    def vehicle(self, name: str) -> Vehicle:
        """The named vehicle ('' = the default), or an AirSim-worded error."""
        v = self.vehicles.get(name or self.default_vehicle)
        if v is None:
            raise SimulatorError(
                f"Vehicle API for '{name}' is not available. This could either because this is "
                "simulation-only API or this vehicle does not exist"
            )
        return v

    # -- commands (vehicle-local NED in, like the API) ---------------------------------

    def _command(self, v: Vehicle, cmd: Command, what: str, done: Done | None) -> None:
        if not v.api_enabled:
            raise SimulatorError(
                f"Vehicle '{v.name}' cannot be controlled: enableApiControl(True) was not called"
            )
        if v.name == self.default_vehicle and self.takeoff_step is None and v.landed:
            self.takeoff_step = self.clock.steps  # a landed drone's first command lifts it
        t0 = self.clock.steps

        def finished(ok: bool) -> None:
            self.completions += 1
            steps = self.clock.steps - t0
            took = round(steps * self.clock.step, 6)
            self._note(
                v, "done", command=what, ok=ok, took=took, took_ns=steps * self.clock.step_ns
            )
            if done is not None:
                done(ok)

        cmd.done = finished
        v.command_now(cmd, self.clock.steps)
        self._note(v, "command", command=what)

    def _deadline(self, timeout: float) -> int | None:
        if not math.isfinite(timeout) or timeout >= 1e12:
            return None
        return self.clock.steps + self.clock.steps_for(max(0.0, timeout))

    def move_path(
        self,
        name: str,
        path: list[Vec3],
        speed: float,
        timeout: float,
        done: Done | None = None,
        what: str = "moveOnPath",
    ) -> None:
        """Fly through `path` (vehicle-local NED) at up to `speed` m/s."""
        v = self.vehicle(name)
        if not path:
            raise SimulatorError(f"{what}: the path is empty")
        if not speed > 0:
            raise SimulatorError(f"{what}: velocity must be positive, got {speed}")
        speed = min(speed, v.params.max_speed)
        cmd = Command(
            "path", [v.world(p) for p in path], speed=speed, deadline_step=self._deadline(timeout)
        )
        self._command(v, cmd, what, done)

    def move_velocity(
        self, name: str, vel: Vec3, duration: float, done: Done | None = None
    ) -> None:
        v = self.vehicle(name)
        end = self.clock.steps + self.clock.steps_for(max(0.0, duration))
        self._command(v, Command("velocity", velocity=vel, end_step=end), "moveByVelocity", done)

    def hover(self, name: str, done: Done | None = None) -> None:
        v = self.vehicle(name)
        self._command(v, Command("hover"), "hover", done)

    def takeoff(self, name: str, timeout: float, done: Done | None = None) -> None:
        v = self.vehicle(name)
        x, y, z = v.local(v.pos)
        if v.name == self.default_vehicle and self.takeoff_step is None:
            self.takeoff_step = self.clock.steps
        self.move_path(
            name,
            [(x, y, z - v.params.takeoff_height)],
            v.params.takeoff_speed,
            timeout,
            done,
            "takeoff",
        )

    def land(self, name: str, timeout: float, done: Done | None = None) -> None:
        v = self.vehicle(name)
        x, y, _ = v.local(v.pos)
        self.move_path(name, [(x, y, 0.0)], v.params.landing_speed, timeout, done, "land")
        if v.command is not None:
            v.command.landing = True

    def set_api_control(self, name: str, enabled: bool) -> None:
        v = self.vehicle(name)
        v.api_enabled = bool(enabled)
        if not enabled and v.command is not None:
            v.command.finish(False)
            v.command = None
        if not enabled:
            v.hold, v.hold_velocity = (None if v.landed else v.pos), None

    def reset(self) -> None:
        """AirSim's reset: vehicles back to their starts, scene objects kept."""
        for v in self.vehicles.values():
            v.reset()
        self.takeoff_step = None
        self._sample_all()

    # -- scene ------------------------------------------------------------------------

    def _record_scene(self) -> None:
        """The trajectory's first lines: each vehicle's start and every object held.

        With the scene changes that follow (`_scene_change`), they let the flight's audit
        measure clearance against everything this simulator held, when it held it.
        """
        for v in self.vehicles.values():
            self.recorder.event(
                self.clock.now, "vehicle", ns=self.clock.now_ns, vehicle=v.name, start=list(v.start)
            )
        for b in self.objects.boxes():
            self.recorder.event(
                self.clock.now, "scene", ns=self.clock.now_ns, action="initial", name=b.name,
                min=list(b.min), max=list(b.max),
            )  # fmt: skip

    def _scene_change(self, action: str, name: str, box: SceneBox | None) -> None:
        if action == "destroy":
            self.objects.remove(name)
        elif box is not None:
            self.objects.put(SceneBox(name, box.center, box.size))
        corners = {} if box is None else {"min": list(box.min), "max": list(box.max)}
        self.recorder.event(
            self.clock.now, "scene", ns=self.clock.now_ns, action=action, name=name, **corners
        )
        for fn in self.listeners:
            fn("scene", {"action": action, "name": name})

    def spawn(self, name: str, box: SceneBox) -> str:
        actual = self.objects.unique_name(name)
        self._scene_change("spawn", actual, box)
        return actual

    def move_object(self, name: str, center: Vec3) -> bool:
        b = self.objects.get(name)
        if b is None:
            return False
        self._scene_change("move", name, SceneBox(name, center, b.size))
        return True

    def scale_object(self, name: str, size: Vec3) -> bool:
        b = self.objects.get(name)
        if b is None:
            return False
        self._scene_change("move", name, SceneBox(name, b.center, size))
        return True

    def destroy(self, name: str) -> bool:
        if name not in self.objects:
            return False
        self._scene_change("destroy", name, None)
        return True

    def _event_step(self, e: SceneEvent) -> int | None:
        if e.relative_to == "takeoff":
            if self.takeoff_step is None:
                return None
            return self.takeoff_step + self.clock.steps_for(e.at)
        return self.clock.steps_for(e.at)

    def _fire_events(self) -> None:
        still = []
        for e in self._pending:
            at = self._event_step(e)
            if at is not None and self.clock.steps >= at:
                if e.action == "destroy":
                    self._scene_change("destroy", e.name, None)
                elif e.action == "move" and e.name not in self.objects:
                    self._scene_change("spawn", e.name, e.box)
                else:
                    self._scene_change(e.action, e.name, e.box)
            else:
                still.append(e)
        self._pending = still

    # -- time ---------------------------------------------------------------------------

    def step(self) -> None:
        """One physics step of every vehicle, after any events that are due."""
        if self._pending:
            self._fire_events()
        dt = self.clock.step
        wind = self.wind.at(self.clock.now) if self.wind else (0.0, 0.0, 0.0)
        self.clock.advance()
        now_ns = self.clock.now_ns
        sample = self.clock.steps % self._record_every == 0
        for v in self.vehicles.values():
            hit = v.step(dt, self.clock.steps, self.objects, wind, now_ns)
            if hit is not None:
                self._note(v, "collision", object=hit.object_name)
            elif sample:
                self._sample(v, periodic=True)

    def run_for(self, seconds: float) -> None:
        """Step synchronously for `seconds` of simulated time (the deterministic twin)."""
        for _ in range(self.clock.steps_for(seconds)):
            self.step()

    def run_until(self, predicate: Callable[[], bool], max_seconds: float) -> bool:
        """Step until `predicate()` holds or `max_seconds` pass; returns the predicate."""
        for _ in range(self.clock.steps_for(max_seconds)):
            if predicate():
                return True
            self.step()
        return predicate()

    # -- records ------------------------------------------------------------------------

    def _sample(self, v: Vehicle, periodic: bool = False) -> None:
        state = (v.pos, v.vel)
        if periodic and self._last_sampled.get(v.name) == state:
            return  # a vehicle at rest is not re-recorded every interval
        self._last_sampled[v.name] = state
        self.recorder.sample(self.clock.now, v.name, v.local(v.pos), v.vel, self.clock.now_ns)

    def _sample_all(self) -> None:
        for v in self.vehicles.values():
            self._sample(v)

    def _note(self, v: Vehicle, kind: str, **data: object) -> None:
        self._sample(v)
        self.recorder.event(self.clock.now, kind, ns=self.clock.now_ns, vehicle=v.name, **data)
        for fn in self.listeners:
            fn(kind, {"vehicle": v.name, **data})

    def collision_of(self, name: str) -> Collision | None:
        return self.vehicle(name).collision
